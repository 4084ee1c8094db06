"""DEVICE: Möller–Trumbore ray–triangle intersection on scalar x/y/z components (SoA).

All cross and dot products are written out by hand on components. Do NOT replace them with a
broadcast ``jnp.cross`` over (rays, 1, 3) x (1, tris, 3): with jax 0.10.2 on XLA:CPU that form
returned wrong t/u/v under ``jit`` beyond ~32k elements (eager was right), and it was ~23x
slower than this component form.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from ._interface import Hit

#: Barycentric tolerance: accept ``u >= -eps, v >= -eps, u + v <= 1 + eps``. Slightly
#: inclusive so that float32 round-off cannot open cracks along shared edges of a closed mesh.
BARY_EPS = 1e-6

#: Row layout of the packed (9, N) triangle tables of the JAX backends: v0, e1 = v1 - v0, e2 = v2 - v0.
TRI_FIELDS = ("v0x", "v0y", "v0z", "e1x", "e1y", "e1z", "e2x", "e2y", "e2z")


def intersect(
    ox: Array, oy: Array, oz: Array, dx: Array, dy: Array, dz: Array,
    v0x: Array, v0y: Array, v0z: Array,
    e1x: Array, e1y: Array, e1z: Array,
    e2x: Array, e2y: Array, e2z: Array,
) -> tuple[Array, Array, Array, Array]:
    """Two-sided Möller–Trumbore on broadcastable float32 components.

    Ray ``o + t d`` (``d`` need not be unit; ``t`` is in units of ``|d|``), triangle
    ``v0 + u e1 + v e2``. Returns ``(t, u, v, ok)`` broadcast together; ``ok`` is True when the
    ray's line crosses the triangle (``det != 0`` and barycentrics inside, inclusive up to
    ``BARY_EPS``). ``t`` is NOT range-checked here (callers test ``0 < t < tmax``); where
    ``ok`` is False, t/u/v are meaningless (possibly inf/NaN) and must be masked.
    Degenerate triangles stored with ``e1 = e2 = 0`` give ``det == 0`` exactly, so never hit.
    """
    # p = d x e2
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    inv = 1.0 / det
    # s = o - v0
    sx = ox - v0x
    sy = oy - v0y
    sz = oz - v0z
    u = (sx * px + sy * py + sz * pz) * inv
    # q = s x e1
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    ok = (det != 0.0) & (u >= -BARY_EPS) & (v >= -BARY_EPS) & (u + v <= 1.0 + BARY_EPS)
    return t, u, v, ok


def intersect_ids(tris: Array, o: Array, d: Array, tid: Array) -> tuple[Array, Array, Array, Array]:
    """`intersect` of rays ``o``, ``d`` (..., 3) with the triangles ``tid`` (...) of the packed
    (9, N) table ``tris`` (rows as `TRI_FIELDS`), gathered per ray."""
    cols = [jnp.take(tris[j], tid, mode="clip") for j in range(9)]
    return intersect(o[..., 0], o[..., 1], o[..., 2], d[..., 0], d[..., 1], d[..., 2], *cols)


def finish_hit(tris: Array, o: Array, d: Array, best_t: Array, best_id: Array, exceeded: Array) -> Hit:
    """The `Hit` of a traversal that found ``best_t``, ``best_id`` (R,) (id < 0: none): (u, v) are
    recomputed for the chosen triangle only, which keeps them out of the hot loops."""
    hit = best_id >= 0
    _, u, v, _ = intersect_ids(tris, o, d, jnp.maximum(best_id, 0))
    return Hit(
        t=jnp.where(hit, best_t, jnp.inf),
        tri=jnp.where(hit, best_id, -1).astype(jnp.int32),
        u=jnp.where(hit, u, 0.0),
        v=jnp.where(hit, v, 0.0),
        exceeded=exceeded,
    )
