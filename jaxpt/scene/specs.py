"""HOST: plain descriptions of a scene's parts before it is built: meshes as arrays, the look-at
camera and materials (what the parsers produce and :func:`jaxpt.scene.build.build_scene` takes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaxpt.pixel_filters import BOX, PixelFilter
from jaxpt.textures import (
    Texture,
    VertexColors,
)


@dataclass(frozen=True, eq=False)
class MeshSpec:
    """One mesh of a scene built from arrays: ``vertices`` (V, 3), ``faces`` (F, 3) int, optional
    surface texture coordinates ``uv`` (V, 2) per vertex (:mod:`jaxpt.textures`' convention;
    needed by a textured material), optional linear RGB ``colors`` (V, 3) in [0, 1] per vertex
    (needed by a material whose albedo is ``"vertex_colors"``). ``emission``: 3 numbers (the
    front side's radiance) or an emission texture (:class:`jaxpt.Texture`, an ``(H, W, 3)``
    array >= 0, or ``{"texture": file, "wrap", "raw", "scale"}``; needs ``uv``). ``interior``:
    the name of the medium that fills the (closed) mesh (:mod:`jaxpt.media`), or ``None``."""

    vertices: np.ndarray
    faces: np.ndarray
    material: str
    emission: tuple[float, float, float] | Texture | np.ndarray | dict = (0.0, 0.0, 0.0)
    name: str = "mesh"
    uv: np.ndarray | None = None
    colors: np.ndarray | None = None
    interior: str | None = None


@dataclass(frozen=True)
class CameraSpec:
    """Look-at camera parameters (see :func:`jaxpt.camera.make_camera`)."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov: float = 40.0
    width: int = 64
    height: int = 64
    fov_axis: str = "x"
    aperture_radius: float = 0.0
    focus_distance: float | None = None
    shutter_motion: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pixel_filter: PixelFilter = BOX



@dataclass(frozen=True)
class Material:
    """One material: ``type`` (a name of :data:`jaxpt.materials.MATERIAL_TYPES`), linear-RGB ``albedo`` in [0, 1],
    GGX roughness ``alpha`` (Mitsuba's alpha, used as is), ``ior`` (inside over outside) for glass,
    ``two_sided``: an opaque material whose back side shades like its front (Mitsuba's ``twosided``;
    dielectrics are two-sided by nature). ``texture``: a bitmap albedo (:class:`jaxpt.Texture`),
    then ``albedo`` is its mean (for display; the texels are what is rendered), or per-vertex
    colours (:class:`jaxpt.textures.VertexColors`; ``albedo`` becomes their mean)."""

    type: str = "lambertian"
    albedo: tuple[float, float, float] = (0.5, 0.5, 0.5)
    alpha: float = 0.2
    ior: float = 1.5
    two_sided: bool = False
    texture: Texture | VertexColors | None = None

