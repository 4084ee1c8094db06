"""Photon lookup for photon mapping: a hashed uniform grid over photon positions (device side).

Build (:func:`build_photon_grid`): each valid photon's cell ``floor(x / h)`` (``h`` the cell size)
is hashed into one of ``T`` buckets (``T`` static, a power of two); photons are sorted on their
bucket (``jnp.argsort``) and each bucket's range in that order is found with ``searchsorted``.
Invalid photons sort after every bucket and are never found. Memory: ``O(P + T)`` int32.

Gather (:func:`gather`): a query point ``x`` with radius ``r <= h / 2`` can only see photons in the
2x2x2 cells that its box ``[x - r, x + r]`` overlaps. Their buckets (duplicates removed, so a bucket
shared by two of the cells after a hash collision is read once) hold every candidate photon. The
candidates of all queries are enumerated as one flat list of (query, photon) pairs, cut into
chunks of ``chunk`` pairs; a chunk tests ``|x - x_p| < r``, evaluates the caller's contribution and
adds it to its query with ``segment_sum``. The work is exactly the number of candidate pairs (no
padding to the fullest cell), and the memory is ``O(Q x 8 + chunk)`` beyond the grid: no query is
ever capped, so no photon inside a radius is lost. The loop over chunks is a ``lax.while_loop``
(forward only: photon gathering is not differentiated).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array

#: Pairs (query, photon) evaluated per chunk of :func:`gather` (memory ~ chunk x 100 bytes).
DEFAULT_CHUNK = 1 << 16
_PRIMES = (73856093, 19349663, 83492791)  # the usual spatial-hash multipliers


class PhotonGrid(NamedTuple):
    """A hashed grid over ``P`` photons: ``cell_size`` () float32 ``h``; ``order`` (P,) int32
    photon indices sorted by bucket; ``start``/``count`` (T,) int32 each bucket's range in
    ``order``."""

    cell_size: Array
    order: Array
    start: Array
    count: Array


def table_size(photons: int) -> int:
    """Buckets for ``photons`` photons: the power of two >= 2 x photons (few collisions)."""
    return 1 << max(4, int(np.ceil(np.log2(max(2 * photons, 2)))))


def _bucket(cell: Array, buckets: int) -> Array:
    """Bucket (R,) int32 of integer cells (R, 3) int32."""
    c = cell.astype(jnp.uint32)
    h = (c[:, 0] * jnp.uint32(_PRIMES[0])) ^ (c[:, 1] * jnp.uint32(_PRIMES[1])) ^ (c[:, 2] * jnp.uint32(_PRIMES[2]))
    return (h & jnp.uint32(buckets - 1)).astype(jnp.int32)


def _cell(x: Array, cell_size: Array) -> Array:
    return jnp.floor(x / cell_size).astype(jnp.int32)


def build_photon_grid(positions: Array, valid: Array, cell_size: Array | float, buckets: int) -> PhotonGrid:
    """The grid of photons at ``positions`` (P, 3) where ``valid`` (P,) bool, with cells of
    ``cell_size`` (scalar > 0) hashed into ``buckets`` (static power of two) buckets."""
    cell_size = jnp.asarray(cell_size, jnp.float32)
    key = jnp.where(valid, _bucket(_cell(positions, cell_size), buckets), buckets)
    order = jnp.argsort(key).astype(jnp.int32)
    sorted_key = key[order]
    ids = jnp.arange(buckets, dtype=jnp.int32)
    start = jnp.searchsorted(sorted_key, ids, side="left").astype(jnp.int32)
    end = jnp.searchsorted(sorted_key, ids, side="right").astype(jnp.int32)
    return PhotonGrid(cell_size, order, start, end - start)


def _query_segments(grid: PhotonGrid, x: Array, radius: Array) -> tuple[Array, Array]:
    """For queries (Q, 3) with radii (Q,): the (Q, 8) start in ``grid.order`` and length of each
    candidate bucket (length 0 for a bucket already listed for the same query, and for queries of
    radius <= 0)."""
    buckets = grid.start.shape[0]
    lo = _cell(x - radius[:, None], grid.cell_size)
    offsets = jnp.asarray([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], jnp.int32)
    cells = lo[:, None, :] + offsets[None]                        # (Q, 8, 3)
    b = _bucket(cells.reshape(-1, 3), buckets).reshape(-1, 8)     # (Q, 8)
    earlier = jnp.tril(jnp.ones((8, 8), bool), k=-1)              # [a, c]: c < a
    repeated = jnp.any((b[:, :, None] == b[:, None, :]) & earlier[None], axis=2)
    # a query of radius 0 (an unused slot of a pixel pool) has no candidates
    return grid.start[b], jnp.where(repeated | (radius[:, None] <= 0.0), 0, grid.count[b])


def candidate_pairs(grid: PhotonGrid, x: Array, radius: Array) -> Array:
    """The number of (query, photon) candidate pairs :func:`gather` evaluates: () int32."""
    return jnp.sum(_query_segments(grid, x, radius)[1])


def gather(grid: PhotonGrid, photons: Array, x: Array, radius: Array,
           contribution: Callable[[Array, Array, Array], tuple[Array, Array]],
           *, chunk: int = DEFAULT_CHUNK) -> tuple[Array, Array]:
    """Sum ``contribution`` over the photons within ``radius`` of each query.

    ``photons`` (P, 3) the positions the grid was built from, ``x`` (Q, 3) query points, ``radius`` (Q,) float32 with ``radius <= grid.cell_size / 2``
    (larger radii would miss photons; the caller sizes the cells). ``contribution(q, p, inside)``
    gets (S,) query and photon indices and the (S,) bool ``|x_q - x_p| < r_q`` mask of a chunk and
    returns ``(value (S, 3), count (S,))``; both must be 0 where ``inside`` is False.
    Returns ``(value sums (Q, 3), count sums (Q,))`` float32.
    """
    start, length = _query_segments(grid, x, radius)
    start, length = start.reshape(-1), length.reshape(-1)   # segment s = 8 q + cell
    ends = jnp.cumsum(length)
    total = ends[-1]
    firsts = ends - length
    q_count = x.shape[0]

    def body(carry):
        done, value, count = carry
        pair = done + jnp.arange(chunk, dtype=jnp.int32)
        live = pair < total
        seg = jnp.minimum(jnp.searchsorted(ends, pair, side="right"), ends.shape[0] - 1).astype(jnp.int32)
        photon = grid.order[jnp.clip(start[seg] + pair - firsts[seg], 0, grid.order.shape[0] - 1)]
        q = seg // 8
        d = x[q] - photons[photon]
        inside = live & (jnp.sum(d * d, axis=1) < radius[q] * radius[q])
        v, c = contribution(q, photon, inside)
        value = value + jax.ops.segment_sum(v, q, num_segments=q_count)
        count = count + jax.ops.segment_sum(c, q, num_segments=q_count)
        return done + chunk, value, count

    init = (jnp.int32(0), jnp.zeros((q_count, 3), jnp.float32), jnp.zeros((q_count,), jnp.float32))
    _, value, count = jax.lax.while_loop(lambda c: c[0] < total, body, init)
    return value, count
