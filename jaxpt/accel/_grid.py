"""The ``grid`` backend: a uniform grid with empty-space skipping and sub-grids of dense cells,
traversed in JAX (the portable backend for GPU and TPU, and the reference for the others).

HOST: :func:`build_grid_accel` (numpy work in `_grid_build` and `_two_level`, then one transfer
to jnp arrays). DEVICE: the traversal in `_traverse`. Every ray stops after at most
``max_steps`` steps (a bounded backend: :attr:`jaxpt.accel.Accel.bounded`).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array
from jaxtyping import Bool, Int

from . import _traverse
from ._config import DEFAULT_GRID, DEFAULT_TRAVERSAL, GridConfig, TraversalConfig
from ._grid_build import build_grid, entry_table
from ._interface import Accel, Hit, Rays, _detached
from ._registry import Backend, Soup, register
from ._two_level import build_tables, step_bound


class GridAccel(Accel):
    """Device pytree of the grid over N triangles (world space, float32).

    ``tris`` (9, N) float32 structure of arrays, rows ``v0x v0y v0z e1x e1y e1z e2x e2y e2z``
    with ``e1 = v1 - v0``, ``e2 = v2 - v0``, columns in the scene's order (degenerate triangles
    have ``e1 = e2 = 0`` and are never hit). The grid box ``[grid_lo, grid_hi]`` (3,) has ``res``
    cells, flat cell index ``x + nx*(y + ny*z)``; the uniform grid's CSR lists stay on the host
    (`_grid_build.build_grid`), the device holds only the traversal tables (see `_two_level`):
    ``cell_info`` (rows, 2) int32 per top cell in a blocked order (static ``top_block``: log2 of
    its brick size; a leaf list, empty-space skip distances or a refined cell's sub-grid),
    ``sub_info`` (M, 2) int32 per sub-grid cell, ``entry_tris`` (K2+1, 10) float32 (see
    `_grid_build.entry_table`: the triangle of every list entry with its id bit-cast into the
    last column), the static ``sub_shift`` (sub-grids live in a lattice of ``2**sub_shift`` fine
    cells per top cell and axis; 0: no refinement) and ``num_refined`` (top cells with a sub-grid).
    """

    tris: Array
    grid_lo: Array
    grid_hi: Array
    cell_size: Array
    inv_cell_size: Array
    cell_info: Array
    sub_info: Array
    entry_tris: Array
    res: tuple[int, int, int] = eqx.field(static=True)
    # K: (top cell, triangle) pairs of the uniform grid; the traversal's table (entry_tris) has
    # K2 >= K rows when dense cells are refined (their sub-grid lists replace the cell's list)
    num_entries: int = eqx.field(static=True)
    sub_shift: int = eqx.field(static=True, default=0)
    num_refined: int = eqx.field(static=True, default=0)  # top cells with a sub-grid
    top_block: int = eqx.field(static=True, default=0)  # log2 brick size of cell_info's layout
    #: iteration bound per ray (`_two_level.step_bound`); a ray reaching it is flagged
    max_steps: int = eqx.field(static=True, default=0)
    #: how the device traverses the grid (lanes, refills, tail; never the hits)
    traversal: TraversalConfig = eqx.field(static=True, default=DEFAULT_TRAVERSAL)

    name: ClassVar[str] = "grid"
    bounded: ClassVar[bool] = True

    @property
    def step_bound(self) -> int:
        return self.max_steps

    def describe(self) -> str:
        return f"grid {'x'.join(map(str, self.res))}"

    def _closest(self, rays: Rays) -> Hit:
        return _traverse.query(self, rays, any_mode=False)

    def _any(self, rays: Rays) -> tuple[Array, Array]:
        return _traverse.query(self, rays, any_mode=True)


def build_grid_accel(soup: Soup, *, resolution: tuple[int, int, int] | None = None, density: float | None = None,
                     grid: GridConfig = DEFAULT_GRID, traversal: TraversalConfig = DEFAULT_TRAVERSAL) -> GridAccel:
    """HOST: the grid over ``soup`` (:class:`jaxpt.accel.Soup`).

    ``resolution`` (nx, ny, nz) overrides the automatic grid resolution of about ``density``
    (default ``grid.density``) cells per triangle (cubic-ish cells, axes in [1, ``grid.max_res``];
    lowered while the estimated (cell, triangle) pairs exceed ``grid.entry_budget_per_tri`` per
    triangle, as for long thin triangles). Top cells that stay dense (a small object in a big
    scene) get sub-grids (`_two_level`). ``grid`` and ``traversal``: :class:`GridConfig`,
    :class:`TraversalConfig` (the traversal's is kept as ``GridAccel.traversal``)."""
    t32, degen = soup.vertices, soup.degenerate
    g = build_grid(t32, resolution=resolution, density=grid.density if density is None else density,
                   valid=~degen, max_res=grid.max_res,
                   max_entries=grid.entry_budget_per_tri * max(int((~degen).sum()), 1))
    tb = build_tables(t32, g, grid)
    cs = g.cell_size
    return GridAccel(
        num_triangles=len(t32),
        scene_scale=soup.scale,
        tris=jnp.asarray(soup.packed.T.astype(np.float32)),
        grid_lo=jnp.asarray(g.lo, jnp.float32),
        grid_hi=jnp.asarray(g.hi, jnp.float32),
        cell_size=jnp.asarray(cs, jnp.float32),
        inv_cell_size=jnp.asarray(1.0 / cs, jnp.float32),
        cell_info=jnp.asarray(tb.top_info, jnp.int32),
        sub_info=jnp.asarray(tb.sub_info, jnp.int32),
        entry_tris=jnp.asarray(entry_table(tb.entry_tris, soup.packed), jnp.float32),
        res=g.res,
        num_entries=len(g.cell_tris),
        sub_shift=tb.shift,
        num_refined=tb.num_refined,
        top_block=tb.block,
        max_steps=step_bound(tb, g.res),
        traversal=traversal,
    )


def traversal_steps(accel: GridAccel, rays: Rays, *, any_mode: bool = False
                    ) -> tuple[Int[Array, " R"], Hit | tuple[Bool[Array, " R"], Bool[Array, " R"]]]:
    """DEVICE, grid only: the traversal steps (R,) int32 each ray of a `closest_hit` (or, with
    ``any_mode``, `any_hit`) query takes, and the query's result (a `Hit`, or the (R,) bool
    occlusion and exceeded flags). Each step tests one list entry (up to ``tail_tris_per_step``
    in the narrow tail loops) or moves to the next region; ``accel.max_steps + 1`` marks a ray
    stopped by the bound. For tests and benchmarks."""
    if not isinstance(accel, GridAccel):
        raise TypeError(f"traversal_steps needs a grid accel, got {accel.name!r}")
    return _traverse.steps(*_detached(accel, rays), any_mode=any_mode)


register(Backend("grid", build_grid_accel, frozenset({"resolution", "density", "grid", "traversal"})))
