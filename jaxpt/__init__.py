"""jaxpt: a differentiable reference path tracer in JAX.

Public API: :func:`load_scene` / :func:`build_scene` (scene loading), :func:`render` (images and
standard errors), :func:`render_batches`, :func:`albedo_gradient_batches` (path-replay gradients).
"""

from jaxpt.camera import Camera, make_camera
from jaxpt.errors import RenderSettingsError, SceneError
from jaxpt.render import (
    RenderResult,
    albedo_gradient_batches,
    batch_stderr,
    render,
    render_batches,
)
from jaxpt.scene import CameraSpec, MeshSpec, Scene, build_scene, load_scene

__version__ = "0.1.0"

__all__ = [
    "Camera", "CameraSpec", "MeshSpec", "RenderResult", "RenderSettingsError", "Scene", "SceneError",
    "albedo_gradient_batches", "batch_stderr", "build_scene", "load_scene", "make_camera", "render",
    "render_batches",
]
