"""Object-to-world transforms of scene meshes (host side, numpy float64).

A mesh's ``"to_world"`` is a 4x4 matrix (a list of 4 rows, or 16 numbers row-major), or a list of
steps applied in Mitsuba 3's order (each later step acts after the earlier ones, i.e. the matrix is
``M = S_n ... S_2 S_1``)::

    {"translate": [x, y, z]}
    {"rotate": {"axis": [x, y, z], "angle": degrees}}     (right-handed, about the origin)
    {"scale": s} or {"scale": [sx, sy, sz]}
    {"matrix": [[...], [...], [...], [...]]} or 16 numbers row-major
    {"lookat": {"origin": [...], "target": [...], "up": [...]}}

``lookat`` is Mitsuba's ``look_at``: its columns are ``left = normalize(up x dir)``,
``dir x left``, ``dir = normalize(target - origin)`` and ``origin``. Points transform as
``M [x, y, z, 1]``; the last row must be ``[0, 0, 0, 1]`` (no projective transforms) and the
upper 3x3 part must be invertible. A transform with a negative determinant mirrors: the winding of
every face is then swapped, so the front side (the side of ``cross(v1 - v0, v2 - v0)``) stays the
image of the original front side (geometric normals follow as ``M^-T n``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jaxpt.errors import SceneError

STEPS = ("translate", "rotate", "scale", "matrix", "lookat")


def _numbers(value: Any, n: int, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=object).reshape(-1) if isinstance(value, (list, tuple)) else None
    if arr is None or arr.size != n or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in arr):
        raise SceneError(f"{where}: expected {n} finite numbers, got {value!r}")
    return np.asarray(arr, np.float64)


def _matrix(value: Any, where: str) -> np.ndarray:
    if isinstance(value, (list, tuple)) and len(value) == 4 and all(isinstance(r, (list, tuple)) for r in value):
        rows = [_numbers(r, 4, f"{where}[{i}]") for i, r in enumerate(value)]
        return np.stack(rows)
    return _numbers(value, 16, where).reshape(4, 4)


def translate(v) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = v
    return m


def scale(v) -> np.ndarray:
    return np.diag([*np.broadcast_to(np.asarray(v, np.float64), (3,)), 1.0])


def rotate(axis, degrees: float) -> np.ndarray:
    """Right-handed rotation by ``degrees`` about the unit direction of ``axis`` (Rodrigues)."""
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    t = math.radians(degrees)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * (k @ k)
    return m


def look_at(origin, target, up) -> np.ndarray:
    """Mitsuba's ``look_at``: object +z towards ``target``, +y near ``up``, placed at ``origin``."""
    o, t, u = (np.asarray(x, np.float64) for x in (origin, target, up))
    d = t - o
    if np.linalg.norm(d) == 0:
        raise ValueError("origin and target coincide")
    d = d / np.linalg.norm(d)
    left = np.cross(u, d)
    if np.linalg.norm(left) < 1e-12:
        raise ValueError("up is parallel to the viewing direction")
    left = left / np.linalg.norm(left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, np.cross(d, left), d, o
    return m


def _step(step: Any, where: str) -> np.ndarray:
    if not isinstance(step, dict) or len(step) != 1 or next(iter(step)) not in STEPS:
        raise SceneError(f"{where}: a step is one of {{{', '.join(STEPS)}: ...}}, got {step!r}")
    kind, value = next(iter(step.items()))
    w = f"{where}.{kind}"
    if kind == "translate":
        return translate(_numbers(value, 3, w))
    if kind == "scale":
        return scale(_numbers([value] * 3 if isinstance(value, (int, float)) and not isinstance(value, bool)
                              else value, 3, w))
    if kind == "matrix":
        return _matrix(value, w)
    if not isinstance(value, dict):
        raise SceneError(f"{w}: expected an object, got {value!r}")
    if kind == "rotate":
        if set(value) != {"axis", "angle"}:
            raise SceneError(f"{w}: expected {{'axis': [x, y, z], 'angle': degrees}}, got {value!r}")
        axis = _numbers(value["axis"], 3, f"{w}.axis")
        if not np.any(axis):
            raise SceneError(f"{w}.axis: must not be zero")
        return rotate(axis, float(_numbers([value["angle"]], 1, f"{w}.angle")[0]))
    if set(value) != {"origin", "target", "up"}:
        raise SceneError(f"{w}: expected {{'origin', 'target', 'up'}}, got {sorted(value)}")
    try:
        return look_at(*(_numbers(value[k], 3, f"{w}.{k}") for k in ("origin", "target", "up")))
    except ValueError as exc:
        raise SceneError(f"{w}: {exc}") from None


def parse_to_world(value: Any, where: str) -> np.ndarray:
    """The 4x4 float64 matrix of a ``"to_world"`` value; raises :class:`SceneError` naming
    ``where`` (e.g. ``"scene.json: meshes[2].to_world"``) and the step."""
    if isinstance(value, list) and value and all(isinstance(s, dict) for s in value):
        m = np.eye(4)
        for i, step in enumerate(value):
            m = _step(step, f"{where}[{i}]") @ m
    else:
        m = _matrix(value, where)
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise SceneError(f"{where}: the last row must be [0, 0, 0, 1] (no projective transforms), got {m[3]}")
    det = float(np.linalg.det(m[:3, :3]))
    scale_ = float(np.abs(m[:3, :3]).max())
    if not math.isfinite(det) or abs(det) <= 1e-12 * max(scale_, 1e-300) ** 3:
        raise SceneError(f"{where}: the matrix is singular (determinant {det:.3g}): it flattens the mesh")
    return m


def apply(m: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Transformed ``(vertices (V, 3), faces (F, 3))``: points by ``m``, the winding swapped when
    ``det(m) < 0`` (see the module docs)."""
    v = np.asarray(vertices, np.float64) @ m[:3, :3].T + m[:3, 3]
    f = np.asarray(faces)
    if np.linalg.det(m[:3, :3]) < 0:
        f = f[:, [0, 2, 1]]
    return v, f


__all__ = ["STEPS", "apply", "look_at", "parse_to_world", "rotate", "scale", "translate"]
