"""The ``bruteforce`` backend: every ray against every triangle, in JAX (small scenes, and the
independent reference the other backends are tested against).

DEVICE: closest hit is a ``fori_loop`` over the triangles with a running (t, id) minimum,
elementwise over the rays; any hit is an (N, R) SoA broadcast reduced over the triangle axis.
Both are fused loops with no iteration bound (unbounded: :attr:`Accel.bounded` is False).
"""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from ._interface import Accel, Hit, Rays
from ._registry import Backend, Soup, register
from ._triangle import finish_hit, intersect


class BruteForceAccel(Accel):
    """``tris`` (9, N) float32: rows ``v0x v0y v0z e1x e1y e1z e2x e2y e2z`` with
    ``e1 = v1 - v0``, ``e2 = v2 - v0`` (zero for degenerate triangles), columns in the scene's
    order."""

    tris: Array

    name: ClassVar[str] = "bruteforce"
    lean_codegen: ClassVar[bool] = True

    def _closest(self, rays: Rays) -> Hit:
        return _closest(self, rays)

    def _any(self, rays: Rays) -> tuple[Array, Array]:
        blocked = _any(self, rays)
        return blocked, jnp.zeros_like(blocked)


@jax.jit
def _closest(acc: BruteForceAccel, rays: Rays) -> Hit:
    """Closest hit: a fori_loop over the triangles keeping a running (t, id) minimum, every step
    elementwise over the rays (faster on XLA:CPU than an (R, N) array + argmin, which evaluates
    the MT arithmetic once per reduction). The id follows from the new best t (``nbt < bt``), not
    from the hit test: with both taken from the test XLA:CPU evaluated the Möller–Trumbore in
    both output fusions (Cornell mis 1.09 -> 1.25 M samples/s). No lax.map chunking: it made
    these fused loops 2-7x slower on XLA:CPU, and the intermediates are fused away."""
    o, d = rays.origin, rays.direction
    ox, oy, oz, dx, dy, dz = o[:, 0], o[:, 1], o[:, 2], d[:, 0], d[:, 1], d[:, 2]
    skip = rays.skip

    def body(j, c):
        bt, bi = c
        t, _, _, ok = intersect(ox, oy, oz, dx, dy, dz, *(acc.tris[k, j] for k in range(9)))
        valid = ok & (t > 0.0) & (t < bt) & (j != skip)
        nbt = jnp.where(valid, t, bt)
        return nbt, jnp.where(nbt < bt, j, bi)  # from the new best t: no second Möller–Trumbore

    tmax = jnp.where(rays.active, rays.tmax, -1.0)
    init = (tmax, jnp.where(rays.active, -1, -1))  # from the rays: varying like them inside shard_map
    bt, bi = lax.fori_loop(0, acc.num_triangles, body, init, unroll=4)
    return finish_hit(acc.tris, o, d, jnp.where(bi >= 0, bt, jnp.inf), bi, jnp.zeros(bi.shape, bool))


@jax.jit
def _any(acc: BruteForceAccel, rays: Rays) -> Array:
    """Any hit: (N, R) SoA broadcast reduced over the leading (triangle) axis (no early exit: a
    fused reduction is faster here than a loop that could stop)."""
    o, d = rays.origin, rays.direction
    cols = [acc.tris[k][:, None] for k in range(9)]
    t, _, _, ok = intersect(o[None, :, 0], o[None, :, 1], o[None, :, 2],
                            d[None, :, 0], d[None, :, 1], d[None, :, 2], *cols)
    ids = jnp.arange(acc.num_triangles, dtype=jnp.int32)[:, None]
    valid = ok & (t > 0.0) & (t < rays.tmax[None, :]) & (ids != rays.skip[None, :])
    return jnp.any(valid, axis=0) & rays.active


def build_bruteforce(soup: Soup) -> BruteForceAccel:
    """HOST: the brute-force structure (the packed triangles on the device)."""
    return BruteForceAccel(num_triangles=len(soup.vertices), scene_scale=soup.scale,
                           tris=jnp.asarray(soup.packed.T.astype(np.float32)))


register(Backend("bruteforce", build_bruteforce))
