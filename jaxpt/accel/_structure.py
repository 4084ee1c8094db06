"""The device-side acceleration structure (`Accel`), the hit record (`Hit`) and the HOST
builder `build_accel` (numpy work in `_grid_build`, then a single transfer to jnp arrays)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array

from ._config import DEFAULT_GRID, DEFAULT_TRAVERSAL, GridConfig, TraversalConfig
from ._grid_build import build_grid, degenerate_mask, entry_table, point_bounds
from ._two_level import build_tables, step_bound

#: ``kind="auto"`` uses brute force for at most this many triangles, the grid above.
#: Measured on XLA:CPU (``experiments/bench_accel.py --sweep``, incoherent closest-hit rays,
#: M rays/s brute / grid): 36 tris 9.6 / 3.2, 64: 4.8 / 3.5, 80: 3.5 / 3.2, 128: 3.4 / 2.9,
#: 256: 1.7 / 2.7, 320: 1.4 / 2.3 (any hit favours brute force a little more): crossover
#: ~150-250 triangles.
BRUTEFORCE_MAX_TRIANGLES = 128


class Accel(eqx.Module):
    """Device pytree for ray queries over N triangles (world space, float32).

    ``tris`` (9, N) float32 structure of arrays, rows ``v0x v0y v0z e1x e1y e1z e2x e2y e2z``
    with ``e1 = v1 - v0``, ``e2 = v2 - v0``, columns in the ORIGINAL triangle order
    (degenerate triangles have ``e1 = e2 = 0`` and are never hit). The geometric normal is
    ``normalize(cross(e1, e2))``.
    Grid fields are ``None`` for ``kind == "bruteforce"``; otherwise the grid box
    ``[grid_lo, grid_hi]`` (3,) has ``res`` cells, flat cell index ``x + nx*(y + ny*z)``, and
    the uniform grid's CSR lists stay on the host (`_grid_build.build_grid`); the device holds
    only the traversal tables (see `_two_level`): ``cell_info`` (rows, 2)
    int32 per top cell in a blocked order (static ``top_block``: log2 of its brick size; a leaf
    list, empty-space skip distances or a refined cell's sub-grid), ``sub_info`` (M, 2) int32
    per sub-grid cell, ``entry_tris`` (K2+1, 10) float32 (see `_grid_build.entry_table`: the
    triangle of every list entry with its id bit-cast into the last column), the static
    ``sub_shift`` (sub-grids live in a lattice of ``2**sub_shift`` fine cells per top cell and
    axis; 0: no refinement) and ``num_refined`` (top cells with a sub-grid).
    """

    tris: Array
    grid_lo: Array | None
    grid_hi: Array | None
    cell_size: Array | None
    inv_cell_size: Array | None
    kind: str = eqx.field(static=True)
    num_triangles: int = eqx.field(static=True)
    scene_scale: float = eqx.field(static=True)  # bbox diagonal of the triangles, world units
    res: tuple[int, int, int] = eqx.field(static=True)
    # K: (top cell, triangle) pairs of the uniform grid; the traversal's table (entry_tris) has
    # K2 >= K rows when dense cells are refined (their sub-grid lists replace the cell's list)
    num_entries: int = eqx.field(static=True)
    # traversal tables (None for brute force)
    cell_info: Array | None = None
    sub_info: Array | None = None
    entry_tris: Array | None = None
    sub_shift: int = eqx.field(static=True, default=0)
    num_refined: int = eqx.field(static=True, default=0)  # top cells with a sub-grid
    top_block: int = eqx.field(static=True, default=0)  # log2 brick size of cell_info's layout
    #: iteration bound per grid ray (`_two_level.step_bound`); a ray reaching it is flagged
    max_steps: int = eqx.field(static=True, default=0)
    #: how the device traverses the grid (lanes, refills, tail; never the hits)
    traversal: TraversalConfig = eqx.field(static=True, default=DEFAULT_TRAVERSAL)


class Hit(eqx.Module):
    """Closest-hit record, all (R,).

    ``t`` float32 distance along the given direction (in units of ``|direction|``), +inf on
    miss; ``tri`` int32 original triangle index, -1 on miss; ``u``, ``v`` float32 barycentrics
    of v1 and v2 (point = (1-u-v) v0 + u v1 + v v2), 0 on miss.
    """

    t: Array
    tri: Array
    u: Array
    v: Array
    exceeded: Array  # (R,) bool: the ray was stopped by the traversal bound (`Accel.max_steps`)


def build_accel(
    triangles: np.ndarray,
    *,
    kind: str = "auto",
    resolution: tuple[int, int, int] | None = None,
    density: float | None = None,
    grid: GridConfig = DEFAULT_GRID,
    traversal: TraversalConfig = DEFAULT_TRAVERSAL,
) -> Accel:
    """HOST. Build an `Accel` from ``triangles`` (N, 3, 3) float world-space vertices
    ``[tri, vertex, xyz]``, N >= 1.

    ``kind``: ``"bruteforce"``, ``"grid"`` or ``"auto"`` (brute force for
    N <= ``BRUTEFORCE_MAX_TRIANGLES``). ``resolution`` (nx, ny, nz) overrides the automatic grid
    resolution of about ``density`` (default ``grid.density``) cells per triangle (cubic-ish
    cells, axes in [1, ``grid.max_res``]; lowered while the estimated (cell, triangle) pairs
    exceed ``grid.entry_budget_per_tri`` per triangle, as for long thin triangles). Top cells
    that stay dense (a small object in a big scene) get sub-grids (`_two_level`). ``grid`` and
    ``traversal``: :mod:`jaxpt.accel` (`GridConfig`, `TraversalConfig`) (the traversal's is kept as ``Accel.traversal``).
    """
    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3) or len(tri) < 1:
        raise ValueError(f"triangles must be (N>=1, 3, 3), got {tri.shape}")
    n = len(tri)
    if kind == "auto":
        kind = "bruteforce" if n <= BRUTEFORCE_MAX_TRIANGLES else "grid"
    if kind not in ("bruteforce", "grid"):
        raise ValueError(f"unknown accel kind {kind!r}")

    t32 = tri.astype(np.float32).astype(np.float64)  # the vertices the device will see
    degen = degenerate_mask(t32)
    v0 = t32[:, 0]
    e1 = t32[:, 1] - v0
    e2 = t32[:, 2] - v0
    packed = np.concatenate([v0, e1, e2], axis=1)
    packed[degen] = 0.0
    valid = t32[~degen] if degen.any() else t32  # no copy in the common case
    lo, hi = point_bounds(valid.reshape(-1, 3) if len(valid) else np.zeros((1, 3)))
    scale = float(np.linalg.norm(hi - lo))

    fields: dict = {"grid_lo": None, "grid_hi": None, "cell_size": None, "inv_cell_size": None,
                    "cell_info": None, "sub_info": None,
                    "entry_tris": None,
                    "res": (1, 1, 1), "num_entries": 0}
    if kind == "grid":
        g = build_grid(t32, resolution=resolution, density=grid.density if density is None else density,
                       valid=~degen, max_res=grid.max_res,
                       max_entries=grid.entry_budget_per_tri * max(int((~degen).sum()), 1))
        tb = build_tables(t32, g, grid)
        cs = g.cell_size
        fields = {
            "grid_lo": jnp.asarray(g.lo, jnp.float32),
            "grid_hi": jnp.asarray(g.hi, jnp.float32),
            "cell_size": jnp.asarray(cs, jnp.float32),
            "inv_cell_size": jnp.asarray(1.0 / cs, jnp.float32),
            "cell_info": jnp.asarray(tb.top_info, jnp.int32),
            "sub_info": jnp.asarray(tb.sub_info, jnp.int32),
            "entry_tris": jnp.asarray(entry_table(tb.entry_tris, packed), jnp.float32),
            "sub_shift": tb.shift,
            "num_refined": tb.num_refined,
            "top_block": tb.block,
            "res": g.res,
            "num_entries": len(g.cell_tris),
            "max_steps": step_bound(tb, g.res),
        }
    return Accel(
        tris=jnp.asarray(packed.T, jnp.float32),
        kind=kind,
        num_triangles=n,
        scene_scale=scale,
        traversal=traversal,
        **fields,
    )
