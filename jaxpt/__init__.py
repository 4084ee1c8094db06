"""jaxpt: a differentiable reference path tracer in JAX.

Public API: :func:`load_scene` / :func:`build_scene` (scene loading), :func:`render` (images and
standard errors), :func:`render_batches`, :func:`render_and_grad` / :func:`albedo_gradient_batches`
(path-replay gradients w.r.t. albedo), :func:`fit` (optimistix fits of albedos to target images),
:func:`render_sppm` (stochastic progressive photon mapping: consistent, not unbiased).
"""

from jaxpt.camera import Camera, make_camera
from jaxpt.diagnostics import JaxptWarning
from jaxpt.errors import FitError, RenderSettingsError, SceneError, TraversalBoundError
from jaxpt.fit import FitResult, Target, fit
from jaxpt.gradients import GradResult, l2_loss, render_and_grad, sum_loss
from jaxpt.render import (
    RenderResult,
    albedo_gradient_batches,
    batch_stderr,
    render,
    render_batches,
)
from jaxpt.render_sppm import SPPMResult, render_sppm, sppm_image
from jaxpt.scene import CameraSpec, MeshSpec, Scene, SPPMOptions, build_scene, load_scene

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "CameraSpec",
    "FitError",
    "FitResult",
    "GradResult",
    "JaxptWarning",
    "MeshSpec",
    "RenderResult",
    "RenderSettingsError",
    "SPPMOptions",
    "SPPMResult",
    "Scene",
    "SceneError",
    "Target",
    "TraversalBoundError",
    "albedo_gradient_batches",
    "batch_stderr",
    "build_scene",
    "fit",
    "l2_loss",
    "load_scene",
    "make_camera",
    "render",
    "render_and_grad",
    "render_batches",
    "render_sppm",
    "sppm_image",
    "sum_loss",
]
