"""jaxpt: a differentiable reference path tracer in JAX.

Public API: :func:`load_scene` / :func:`build_scene` (scene loading), :class:`RenderOptions` (the
integrator, depths, sampler and scheduler settings: one frozen record, ``Scene.options``),
:func:`render` (images and standard errors), :func:`render_batches`, :func:`render_and_grad` / :func:`albedo_gradient_batches`
(path-replay gradients w.r.t. albedo), :func:`param_gradient_batches` (w.r.t. named parameters,
albedo textures included: :meth:`Scene.params`), :class:`Texture` / :func:`load_texture` (bitmap
albedos), :func:`fit` (optimistix fits of albedos to target images),
:func:`render_sppm` (stochastic progressive photon mapping: consistent, not unbiased).

The public names are imported on first use (:pep:`562`), so ``import jaxpt`` and the command
line's ``--help`` do not load JAX; ``jaxpt.render`` is the function (its module is
:mod:`jaxpt.rendering.entry_points`, re-exported by the package :mod:`jaxpt.rendering`).
"""

from typing import TYPE_CHECKING

#: Where each public name lives: the module imported when the name is first used.
_EXPORTS = {
    "jaxpt.camera": ("Camera", "make_camera"),
    "jaxpt.diagnostics": ("JaxptWarning",),
    "jaxpt.errors": ("FitError", "RenderSettingsError", "SceneError", "TraversalBoundError"),
    "jaxpt.fitting": ("FitResult", "Target", "fit"),
    "jaxpt.gradients": ("GradResult", "l2_loss", "render_and_grad", "sum_loss"),
    "jaxpt.media": ("Medium",),
    "jaxpt.options": ("ExecutionOptions", "RenderOptions", "SPPMOptions"),
    "jaxpt.rendering": ("RenderResult", "albedo_gradient_batches", "batch_stderr", "param_gradient_batches",
                        "render", "render_batches"),
    "jaxpt.rendering.sppm": ("SPPMResult", "render_sppm", "sppm_image"),
    "jaxpt.scene": ("CameraSpec", "Material", "MeshSpec", "Scene", "build_scene", "load_scene"),
    "jaxpt.textures": ("Texture", "load_texture"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}


def __getattr__(name: str):
    """Import the module that defines the public ``name`` and bind the name here."""
    import importlib

    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'jaxpt' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_MODULE_OF))


if TYPE_CHECKING:  # what the lazy names are, for type checkers and IDEs
    from jaxpt.camera import Camera, make_camera
    from jaxpt.diagnostics import JaxptWarning
    from jaxpt.errors import FitError, RenderSettingsError, SceneError, TraversalBoundError
    from jaxpt.fitting import FitResult, Target, fit
    from jaxpt.gradients import GradResult, l2_loss, render_and_grad, sum_loss
    from jaxpt.media import Medium
    from jaxpt.options import ExecutionOptions, RenderOptions, SPPMOptions
    from jaxpt.rendering import (
        RenderResult,
        albedo_gradient_batches,
        batch_stderr,
        param_gradient_batches,
        render,
        render_batches,
    )
    from jaxpt.rendering.sppm import SPPMResult, render_sppm, sppm_image
    from jaxpt.scene import CameraSpec, Material, MeshSpec, Scene, build_scene, load_scene
    from jaxpt.textures import Texture, load_texture

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "CameraSpec",
    "ExecutionOptions",
    "FitError",
    "FitResult",
    "GradResult",
    "JaxptWarning",
    "Material",
    "Medium",
    "MeshSpec",
    "RenderOptions",
    "RenderResult",
    "RenderSettingsError",
    "SPPMOptions",
    "SPPMResult",
    "Scene",
    "SceneError",
    "Target",
    "Texture",
    "TraversalBoundError",
    "albedo_gradient_batches",
    "batch_stderr",
    "build_scene",
    "fit",
    "l2_loss",
    "load_scene",
    "load_texture",
    "make_camera",
    "param_gradient_batches",
    "render",
    "render_and_grad",
    "render_batches",
    "render_sppm",
    "sppm_image",
    "sum_loss",
]
