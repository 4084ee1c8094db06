"""Built-in shapes with Mitsuba 3's canonical extents (host side): ``(vertices (V, 3) float64,
faces (F, 3) int)``, front sides (``cross(v1 - v0, v2 - v0)``) as Mitsuba's normals.

* ``rectangle``: the square ``[-1, 1]^2`` in the plane z = 0, front +z; 2 triangles (exact).
* ``cube``: ``[-1, 1]^3``, fronts outwards; 12 triangles (exact).
* ``disk``: the unit disk in z = 0, front +z; a regular polygon of ``segments`` sides (default
  64) inscribed in the circle (area ``segments / 2 sin(2 pi / segments)``, 0.16 % below pi at 64).
* ``sphere``: the unit sphere at the origin, fronts outwards; an icosphere of ``subdivisions``
  (default 3: 1,280 triangles, vertices on the sphere).

Place and size them with ``to_world`` (:mod:`jaxpt.transforms`). Texture coordinates
(:func:`shape_uv`): the rectangle has Mitsuba's ``uv = ((x + 1) / 2, (y + 1) / 2)``; the other
shapes have none (a texture on them is an error).
"""

from __future__ import annotations

import numpy as np

SHAPES = ("rectangle", "cube", "disk", "sphere")
DEFAULT_SEGMENTS = 64
DEFAULT_SUBDIVISIONS = 3


def rectangle() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float64)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def cube() -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            # a face at x_axis = sign with its two in-plane axes ordered so the normal points out
            u, w = (axis + 1) % 3, (axis + 2) % 3
            corners = []
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[w] = sign, a, b
                corners.append(p)
            base = len(verts)
            verts.extend(corners)
            quad = [[0, 1, 2], [0, 2, 3]] if sign > 0 else [[0, 2, 1], [0, 3, 2]]
            faces.extend([[base + i for i in t] for t in quad])
    return np.array(verts), np.array(faces)


def disk(segments: int = DEFAULT_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    t = 2 * np.pi * np.arange(segments) / segments
    v = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], 1)])
    i = np.arange(segments)
    return v, np.stack([np.zeros_like(i), 1 + i, 1 + (i + 1) % segments], 1)


def sphere(subdivisions: int = DEFAULT_SUBDIVISIONS) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces)


def make_shape(kind: str, *, segments: int = DEFAULT_SEGMENTS,
               subdivisions: int = DEFAULT_SUBDIVISIONS) -> tuple[np.ndarray, np.ndarray]:
    """The vertices and faces of built-in shape ``kind`` (one of :data:`SHAPES`)."""
    if kind == "rectangle":
        return rectangle()
    if kind == "cube":
        return cube()
    if kind == "disk":
        return disk(segments)
    if kind == "sphere":
        return sphere(subdivisions)
    raise ValueError(f"unknown shape {kind!r}; built-in shapes: {', '.join(SHAPES)}")


def shape_uv(kind: str, vertices: np.ndarray) -> np.ndarray | None:
    """The surface uv ``(V, 2)`` of the vertices of built-in shape ``kind`` (see the module docs),
    ``None`` for shapes without texture coordinates."""
    if kind == "rectangle":
        return (np.asarray(vertices, np.float64)[:, :2] + 1.0) / 2.0
    return None


__all__ = ["SHAPES", "cube", "disk", "make_shape", "rectangle", "shape_uv", "sphere"]
