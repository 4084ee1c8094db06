"""What a bare model gets so that it renders (host side, numpy): a camera that frames its bounding
box and a default environment light; and the command line's camera and environment overrides.

A glTF model without a camera, or a mesh file loaded as a scene (``.obj``, ``.ply``, ``.stl``),
gets :func:`framing_camera`; a scene with no emitter (no emitting surface, no environment) gets
:data:`DEFAULT_ENVIRONMENT`, a uniform white sky, which lights a diffuse white model to the
brightness of its albedo where it sees the whole sky. Each addition is announced by the loader in
one line. :class:`SceneOverrides` (``--look-at``, ``--fov``, ``--env``) replace a scene's camera
and environment in the scene dictionary before it is built, whatever the file format.

Conventions: +Y is up (glTF's, and the usual one of OBJ/PLY exports); the framing camera looks at
the centre of the bounding box from the direction ``(sin az cos el, sin el, cos az cos el)``
(``az`` :data:`FRAMING_AZIMUTH`, ``el`` :data:`FRAMING_ELEVATION`, degrees: in front of the model's
+Z side, to its right and above), at the distance where the bounding sphere just fits the field of
view :data:`FRAMING_FOV` along the image's smaller side.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from jaxtyping import Float

from jaxpt.errors import SceneError

__all__ = ["DEFAULT_ENVIRONMENT", "FRAMING_FOV", "SceneOverrides", "apply_overrides", "emits_light",
           "framing_camera", "parse_environment_spec", "parse_look_at"]

#: Field of view of the framing camera (degrees), along the image's smaller side.
FRAMING_FOV = 40.0
#: Direction of the framing camera from the model's centre (degrees).
FRAMING_AZIMUTH, FRAMING_ELEVATION = 30.0, 20.0
#: The light of a scene that has none: a uniform sky of radiance 1 (the scene format's environment).
DEFAULT_ENVIRONMENT: dict = {"type": "constant", "radiance": [1.0, 1.0, 1.0]}


def framing_camera(vertices: list[Float[np.ndarray, "V 3"]], width: int, height: int) -> dict:
    """The scene dictionary's ``camera`` that frames all ``vertices`` (world space), ``width`` x
    ``height`` pixels (see the module docs)."""
    points = np.concatenate([np.asarray(v, np.float64).reshape(-1, 3) for v in vertices])
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6 * max(1.0, float(np.abs(points).max())))
    az, el = math.radians(FRAMING_AZIMUTH), math.radians(FRAMING_ELEVATION)
    direction = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    distance = radius / math.sin(math.radians(FRAMING_FOV) / 2)
    eye = centre + distance * direction
    return {"eye": eye.tolist(), "target": centre.tolist(), "up": [0.0, 1.0, 0.0], "fov": FRAMING_FOV,
            "fov_axis": "y" if height <= width else "x", "width": int(width), "height": int(height)}


def emits_light(data: dict) -> bool:
    """Whether a scene dictionary has an emitter: an environment, a point, spot or directional
    light, or a mesh with a non-zero ``emission`` (a colour, or an emission texture)."""
    if data.get("environment") is not None or data.get("lights"):
        return True
    for mesh in data.get("meshes", []):
        e = mesh.get("emission")
        if e is not None and (not isinstance(e, (list, tuple)) or any(float(c) > 0 for c in e)):
            return True
    return False


def _vector(text: str, what: str) -> list[float]:
    parts = [p for p in re.split(r"[\s,]+", text.strip()) if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise SceneError(f"{what}: expected three numbers x,y,z, got {text!r}")
    return values


def parse_look_at(values: list[str]) -> tuple[list[float], list[float], list[float]]:
    """``(eye, target, up)`` from ``EYE TARGET [UP]``, each ``x,y,z`` (up defaults to +Y)."""
    if len(values) not in (2, 3):
        raise SceneError(f"--look-at: expected EYE TARGET [UP], each x,y,z; got {' '.join(values)!r}")
    eye = _vector(values[0], "--look-at EYE")
    target = _vector(values[1], "--look-at TARGET")
    up = _vector(values[2], "--look-at UP") if len(values) == 3 else [0.0, 1.0, 0.0]
    return eye, target, up


def parse_environment_spec(text: str) -> dict:
    """The scene format's ``environment`` from ``--env``: one radiance (``0.8``), an RGB radiance
    (``1,0.9,0.8``), or an image file (an environment map in the equirectangular layout of
    :mod:`jaxpt.environment`), its path absolute or relative to the working directory."""
    parts = [p for p in re.split(r"[\s,]+", text.strip()) if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = None
    if values is not None:
        if len(values) not in (1, 3) or not all(math.isfinite(v) and v >= 0 for v in values):
            raise SceneError(f"--env: expected one radiance, three (r,g,b), >= 0, or an image file; got {text!r}")
        return {"type": "constant", "radiance": values * 3 if len(values) == 1 else values}
    path = Path(text).expanduser()
    if not path.is_file():
        raise SceneError(f"--env: {text}: no such image file (or give a radiance: --env 1 or --env 1,0.9,0.8)")
    return {"type": "envmap", "file": str(path.resolve())}


@dataclass(frozen=True)
class SceneOverrides:
    """Replacements for a scene's camera and environment (the command line's ``--look-at``,
    ``--fov`` and ``--env``); ``None`` keeps the scene's. ``look_at``: ``(eye, target, up)``;
    ``fov``: degrees along the camera's ``fov_axis``; ``environment``: the scene format's
    ``environment`` object."""

    look_at: tuple[list[float], list[float], list[float]] | None = None
    fov: float | None = None
    environment: dict | None = None

    def __post_init__(self) -> None:
        if self.fov is not None and not 0.0 < self.fov < 180.0:
            raise SceneError(f"--fov: must be in (0, 180) degrees, got {self.fov:g}")

    @property
    def empty(self) -> bool:
        return self.look_at is None and self.fov is None and self.environment is None


def apply_overrides(data: dict, overrides: SceneOverrides | None) -> dict:
    """A copy of scene dictionary ``data`` with ``overrides`` applied (``data`` itself if none)."""
    if overrides is None or overrides.empty:
        return data
    out: dict[str, Any] = dict(data)
    camera = dict(out.get("camera", {}))
    if overrides.look_at is not None:
        camera["eye"], camera["target"], camera["up"] = (list(v) for v in overrides.look_at)
        camera.pop("focus_distance", None)  # it followed the old target
    if overrides.fov is not None:
        camera["fov"] = overrides.fov
    out["camera"] = camera
    if overrides.environment is not None:
        out["environment"] = overrides.environment
    return out
