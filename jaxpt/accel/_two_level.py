"""HOST (numpy only): the device tables of the grid traversal, with dense cells refined.

The uniform grid of `_grid_build.build_grid` (the "top" grid) is turned into three tables:

* ``top_info`` (rows, 2) int32, one row per top cell, in the blocked order of `blocked_rows`:
  ``(start, count)`` with ``count >= 1``: a leaf, its triangles are entries
  ``start .. start + count - 1``; ``(octants, -d)`` with ``d >= 1``: an empty cell whose
  chessboard distance to the nearest non-empty cell is ``d`` (the cube of ``d - 1`` cells
  around it is empty; `_grid_build.skip_distance`: exact below ``OCTANT_CAP``, a lower bound
  within 2 of it above) and whose ``octants`` (`_grid_build.octant_table`, 0 if disabled) give
  the empty cube towards each direction octant: a ray may jump to the exit of the larger;
  ``(base, REFINED - lg)``: a refined cell, its own uniform sub-grid of ``m = 2**lg`` cells
  per axis has the rows ``base .. base + m**3 - 1`` of ``sub_info`` (local cell ``(a, b, c)``
  at ``base + a + m * (b + m * c)``).
* ``sub_info`` (M, 2) int32, one row per sub-grid cell, ``(start, count)`` or
  ``(octants, -d)`` as above (measured inside the sub-grid: cells outside it count as
  non-empty, so a jump never leaves it).
* ``entry_tris`` (K2,) int32: the triangle of every entry (leaf lists first, then the
  sub-grid lists, each in row order), ascending ids within a list.

All sub-grids live in ONE fine lattice of ``2**shift`` cells per top cell and axis
(``shift`` = the largest ``lg``): a sub-grid cell of a block with ``lg`` covers
``2**(shift - lg)`` fine cells per axis, so every region the traversal visits (a leaf, an
empty cube of top cells, a sub-grid cell or an empty cube inside a sub-grid) is an
axis-aligned box of fine cells, and the device walk is one DDA in fine indices.

Refinement (thresholds: :class:`jaxpt.accel.GridConfig`): a top cell with more than
``dense_min`` triangles gets ``m = 2**lg`` with ``lg = ceil(log2(sqrt(count / target_per_cell)))``
clipped to ``[1, max_lg]`` (a surface crossing a cell meets ~m^2 of its m^3 sub-cells); cells are
taken densest first while the estimated total of (cell, triangle) pairs stays within
``entry_budget_per_tri`` per triangle (bbox counts scaled by the exact/bbox ratio of a binned
sample) and the sub-cells within ``max_sub_cells``; nothing is refined unless the dense cells
hold ``refine_min_share`` of all entries. The measurements behind these thresholds are in ``docs/benchmarks.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._config import DEFAULT_GRID, GridConfig
from ._grid_build import (
    GridData,
    bin_boxes,
    cell_pad,
    octant_distances,
    octant_table,
    pack_octants,
    skip_distance,
    stable_argsort,
    tri_bounds,
    triangle_pad,
)

#: ``top_info[:, 1] <= REFINED`` marks a refined top cell (``REFINED - lg``).
REFINED = -(1 << 24)
#: Entries binned exactly to calibrate the bbox estimate of the refinement's entry count.
REFINE_SAMPLE = 5000


class Tables(NamedTuple):
    top_info: np.ndarray  # (rows, 2) int32, in the blocked layout of `blocked_rows`
    sub_info: np.ndarray  # (M, 2) int32, M >= 1
    entry_tris: np.ndarray  # (K2,) int32
    shift: int
    num_refined: int
    block: int = 0  # log2 brick size of the top_info layout


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(s, s + c)`` for each (s, c), vectorised."""
    counts = np.asarray(counts, np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    first = np.repeat(np.asarray(starts, np.int64) - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return first + np.arange(total, dtype=np.int64)


def _block_distance(empty: np.ndarray, m: int) -> np.ndarray:
    """(nb, m**3) int32 chessboard distance inside each block of ``empty`` (nb, m**3) bool
    (flat local index ``a + m * (b + m * c)``); cells outside a block count as non-empty."""
    from scipy import ndimage  # host only

    nb = len(empty)
    if nb == 0:
        return np.zeros((0, m ** 3), np.int32)
    e = empty.reshape(nb, m, m, m)
    padded = np.zeros((nb, m + 2, m + 2, m + 2), bool)  # False = non-empty border
    padded[:, 1:-1, 1:-1, 1:-1] = e
    d = ndimage.distance_transform_cdt(padded.reshape(nb * (m + 2), m + 2, m + 2),
                                       metric="chessboard")
    d = np.asarray(d, np.int32).reshape(nb, m + 2, m + 2, m + 2)[:, 1:-1, 1:-1, 1:-1]
    return d.reshape(nb, m ** 3)


def block_rows(cells: np.ndarray, res: tuple[int, int, int], lb: int) -> np.ndarray:
    """Rows in the blocked layout of ``top_info`` of top cells ``cells`` (x-major flat
    indices): bricks of 2**lb cells per axis, bricks in x-major order, cells x-major inside a
    brick (lb = 0: plain x-major). Neighbouring cells share pages, so a DDA step along y or z
    mostly stays in memory the previous step touched. Same formula as the device lookup."""
    nx, ny, _ = res
    b = 1 << lb
    nbx, nby = -(-nx // b), -(-ny // b)
    c = np.asarray(cells, np.int64)
    x, y, z = c % nx, (c // nx) % ny, c // (nx * ny)
    brick = ((z >> lb) * nby + (y >> lb)) * nbx + (x >> lb)
    local = (((z & (b - 1)) << lb) + (y & (b - 1)) << lb) + (x & (b - 1))
    return (brick << (3 * lb)) + local


def blocked_rows(res: tuple[int, int, int], lb: int) -> tuple[np.ndarray, int]:
    """(row of every top cell in x-major order (`block_rows`), number of rows incl. the
    padding of partial bricks)."""
    b = 1 << lb
    nrows = int(np.prod([-(-n // b) for n in res])) * b ** 3
    return block_rows(np.arange(int(np.prod(res))), res, lb), nrows


def _blocked_table(cols: list[np.ndarray], fills: list[int], res: tuple[int, int, int], lb: int) -> np.ndarray:
    """(rows, len(cols)) int32 in the blocked layout (`blocked_rows`) from dense per-cell
    columns ``cols`` (each (C,) in x-major cell order), written in one transposing pass each
    (no x-major table in between); padding rows of partial bricks take ``fills``."""
    nx, ny, nz = res
    b = 1 << lb
    nbx, nby, nbz = (-(-n // b) for n in res)
    out = np.empty((nbz, nby, nbx, b, b, b, len(cols)), np.int32)
    for j, (col, fill) in enumerate(zip(cols, fills, strict=True)):
        src = col.reshape(nz, ny, nx)
        if (nbz * b, nby * b, nbx * b) != (nz, ny, nx):
            full = np.full((nbz * b, nby * b, nbx * b), fill, src.dtype)
            full[:nz, :ny, :nx] = src
            src = full
        out[..., j] = src.reshape(nbz, b, nby, b, nbx, b).transpose(0, 2, 4, 1, 3, 5)
    return out.reshape(-1, len(cols))


class _TriBounds(NamedTuple):
    """Per-triangle data the refinement reuses: bbox corners (N, 3) and the per-triangle part
    of the binning pad (N,) (`_grid_build.triangle_pad`)."""

    lo: np.ndarray
    hi: np.ndarray
    pad: np.ndarray


def _tri_bounds(tri: np.ndarray, g: GridData) -> _TriBounds:
    return _TriBounds(*tri_bounds(tri), triangle_pad(tri, g.lo, g.hi))


def _refine_entries(tb: _TriBounds, g: GridData, cells: np.ndarray, lg: np.ndarray) -> dict:
    """Per (top cell, triangle) entry of ``cells`` (in that order): the triangle, its cell and
    position in ``cells``, the sub-grid origin / cell size / resolution (m = 2**lg), binning
    pad, and the bbox count of sub-cells (an upper bound of the entries it will make)."""
    nx, ny, _ = g.res
    cstart = np.asarray(g.cell_start, np.int64)
    counts = np.diff(cstart)[cells]
    ent = _ranges(cstart[cells], counts)
    cell_pos = np.repeat(np.arange(len(cells)), counts)
    cell_e = cells[cell_pos]
    tri_e = np.asarray(g.cell_tris, np.int64)[ent]
    m_e = np.left_shift(1, lg[cell_e])
    cxyz = np.stack([cell_e % nx, (cell_e // nx) % ny, cell_e // (nx * ny)], axis=1)
    origin = g.lo + cxyz * g.cell_size
    csub = g.cell_size / m_e[:, None]
    shift = int(lg[cells].max()) if len(cells) else 0
    pad = cell_pad(tb.pad[tri_e], g.cell_size / (1 << shift))  # binning_pad at the finest level
    n = np.repeat(m_e[:, None], 3, axis=1)
    i0 = np.minimum(np.maximum(np.floor((tb.lo[tri_e] - pad[:, None] - origin) / csub), 0), n - 1)
    i1 = np.minimum(np.maximum(np.floor((tb.hi[tri_e] + pad[:, None] - origin) / csub), 0), n - 1)
    span = i1 - i0 + 1
    return {"tri": tri_e, "cell": cell_e, "cell_pos": cell_pos, "origin": origin,
            "csub": csub, "n": n, "pad": pad, "bbox": span[:, 0] * span[:, 1] * span[:, 2]}


def build_tables(triangles: np.ndarray, g: GridData, config: GridConfig = DEFAULT_GRID) -> Tables:
    """Device tables for the top grid ``g`` of ``triangles`` (N, 3, 3) float64 (the
    float32-rounded vertices the device uses), in three phases: choose the dense cells to refine
    (:func:`_refinement`), the top table of leaf lists and skip distances (:func:`_top_table`),
    the refined cells' sub-grids (:func:`_sub_tables`). ``config``: the thresholds
    (:class:`jaxpt.accel.GridConfig`; ``refine=False``: a plain uniform grid with
    empty-space skipping)."""
    tri = np.asarray(triangles, np.float64)
    counts = np.diff(np.asarray(g.cell_start, np.int64))
    lg, refined, tb = _refinement(tri, g, counts, config)
    shift = int(lg.max()) if len(refined) else 0
    if max(g.res) << shift >= 1 << 24:  # the traversal keeps fine cell indices in exact float32
        raise ValueError(f"grid of {g.res} cells x 2**{shift} sub-cells is too fine (at most 2**24 per axis)")
    if counts.sum() >= 2**31 - 1:
        raise ValueError("too many (cell, triangle) pairs for int32 tables; use a coarser grid")
    top_info, leaf_tris = _top_table(g, counts, lg, config)
    if not len(refined):
        return Tables(top_info, np.zeros((1, 2), np.int32), leaf_tris.astype(np.int32), 0, 0, config.top_block)
    sub_info, sub_tris = _sub_tables(tri, g, tb, refined, lg, top_info, len(leaf_tris), config)
    entry_tris = np.concatenate([leaf_tris, sub_tris])
    if len(entry_tris) >= 2**31 - 1:
        raise ValueError("too many (sub-cell, triangle) pairs for int32 tables; lower GridConfig.entry_budget_per_tri")
    return Tables(top_info, sub_info, entry_tris.astype(np.int32), shift, len(refined), config.top_block)


def _refinement(tri: np.ndarray, g: GridData, counts: np.ndarray, config: GridConfig
                ) -> tuple[np.ndarray, np.ndarray, _TriBounds | None]:
    """Phase 1: the sub-grid level ``lg`` (C,) of every top cell (0: a leaf), the refined cells
    and their triangles' bounds. Cells with more than ``dense_min`` triangles are taken densest
    first while the estimated (cell, triangle) pairs stay within the entry budget (bbox counts
    scaled by the exact/bbox ratio of a binned sample) and the sub-cells within
    ``max_sub_cells``; none unless they hold ``refine_min_share`` of all pairs."""
    lg = np.zeros(len(counts), np.int64)
    if config.refine and config.max_lg > 0:
        refined = np.nonzero(counts > config.dense_min)[0]
    else:
        refined = np.zeros(0, np.int64)
    want = np.ceil(np.log2(np.sqrt(counts[refined] / config.target_per_cell)))
    lg[refined] = np.clip(want, 1, config.max_lg).astype(np.int64)
    if counts[refined].sum() < config.refine_min_share * counts.sum():
        lg[:] = 0  # a few dense cells: not worth the sub-grid lookup every step costs
        return lg, refined[:0], None
    if not len(refined):
        return lg, refined, None
    tb = _tri_bounds(tri, g)  # (refined only shrinks from here)
    budget = config.entry_budget_per_tri * max(len(tri), 1)
    refined = refined[np.argsort(-counts[refined], kind="stable")]
    e = _refine_entries(tb, g, refined, lg)
    bbox_cell = np.bincount(e["cell_pos"], weights=e["bbox"], minlength=len(refined))
    take = len(refined)
    for _ in range(2):  # the exact/bbox ratio, measured on the cells taken so far
        pool = np.nonzero(e["cell_pos"] < take)[0]
        sample = pool[np.linspace(0, len(pool) - 1, min(len(pool), REFINE_SAMPLE)).astype(np.int64)]
        exact = len(bin_boxes(tri[e["tri"][sample]], e["pad"][sample], e["origin"][sample],
                              e["csub"][sample], e["n"][sample])[0])
        est = bbox_cell * (exact / max(float(e["bbox"][sample].sum()), 1.0))
        # entries if the first j candidates are refined: the others stay leaves
        total = counts.sum() - np.cumsum(counts[refined]) + np.cumsum(est)
        fits = (total <= budget) & (np.cumsum(np.left_shift(1, 3 * lg[refined])) <= config.max_sub_cells)
        take = min(take, int(np.argmin(fits)) if not fits.all() else len(refined))
        if take == 0:
            break
    if counts[refined[:take]].sum() < config.refine_min_share * counts.sum():
        take = 0  # the budget leaves too little to be worth it
    lg[refined[take:]] = 0
    return lg, refined[:take], tb


def _top_table(g: GridData, counts: np.ndarray, lg: np.ndarray, config: GridConfig
               ) -> tuple[np.ndarray, np.ndarray]:
    """Phase 2: ``top_info`` (rows, 2) int32 with the leaves' ``(start, count)`` and the empty
    cells' ``(octants, -d)`` (refined cells count as non-empty and are filled by phase 3), and
    the leaves' entries (K1,) int64 in row order."""
    res, block = g.res, config.top_block
    nx, ny, nz = res
    cstart = np.asarray(g.cell_start, np.int64)
    nonempty = np.nonzero(counts)[0]
    leaf_cells = nonempty[lg[nonempty] == 0]
    leaf_rows = block_rows(leaf_cells, res, block)
    order = stable_argsort(leaf_rows)
    leaf_cells, leaf_rows = leaf_cells[order], leaf_rows[order]
    leaf_ent = _ranges(cstart[leaf_cells], counts[leaf_cells])  # entries in row order
    leaf_tris = np.asarray(g.cell_tris, np.int64)[leaf_ent]
    if config.octants:
        ds = octant_distances((counts > 0).reshape(nz, ny, nx))
        octs = pack_octants(ds)
        near = ds[0].copy()
        for d in ds[1:]:
            np.minimum(near, d, out=near)
        del ds
        d_top = skip_distance(counts, res, near=near)
    else:
        octs = np.zeros(len(counts), np.int32)
        d_top = skip_distance(counts, res)
    np.negative(d_top, out=d_top)
    top_info = _blocked_table([octs, d_top], [0, -1], res, block)
    del octs, d_top
    top_info[block_rows(nonempty, res, block), 0] = 0
    top_info[leaf_rows, 0] = np.cumsum(counts[leaf_cells]) - counts[leaf_cells]
    top_info[leaf_rows, 1] = counts[leaf_cells]
    return top_info, leaf_tris


def _sub_tables(tri: np.ndarray, g: GridData, tb: _TriBounds, refined: np.ndarray, lg: np.ndarray,
                top_info: np.ndarray, k_leaf: int, config: GridConfig) -> tuple[np.ndarray, np.ndarray]:
    """Phase 3: bin the refined cells' triangles into their sub-grids; sets the refined rows of
    ``top_info`` to ``(base, REFINED - lg)`` and returns ``sub_info`` (M, 2) int32 (entries after
    the ``k_leaf`` leaf entries) and the sub-grid entries (K2 - K1,) int64."""
    res, block = g.res, config.top_block
    refined = refined[np.argsort(block_rows(refined, res, block), kind="stable")]  # row order
    e = _refine_entries(tb, g, refined, lg)
    origin, csub, cell_e, tri_e = e["origin"], e["csub"], e["cell"], e["tri"]
    block_cells = np.left_shift(1, 3 * lg[refined])
    base = np.concatenate([[0], np.cumsum(block_cells)[:-1]])
    base_of = np.zeros(len(lg), np.int64)
    base_of[refined] = base
    refined_rows = block_rows(refined, res, block)
    top_info[refined_rows, 0] = base
    top_info[refined_rows, 1] = REFINED - lg[refined]
    nsub = int(block_cells.sum())

    item, local = bin_boxes(tri[tri_e], e["pad"], origin, csub, e["n"])
    sub = base_of[cell_e[item]] + local
    order = stable_argsort(sub)  # items are in (cell, triangle) order
    sub_tris = tri_e[item][order]
    sub_counts = np.bincount(sub, minlength=nsub)
    sub_start = np.concatenate([[0], np.cumsum(sub_counts)[:-1]])

    # distances inside each block, grouped by block size
    d_sub = np.zeros(nsub, np.int64)
    o_sub = np.zeros(nsub, np.int64)
    for value in np.unique(lg[refined]):
        m = 1 << int(value)
        blocks = refined[lg[refined] == value]
        rows = base_of[blocks][:, None] + np.arange(m ** 3)[None, :]
        d_sub[rows] = _block_distance(sub_counts[rows] == 0, m)
        if config.octants:
            occ = (sub_counts[rows] > 0).reshape(len(blocks), m, m, m)
            o_sub[rows] = octant_table(occ, outside_empty=False).reshape(len(blocks), m ** 3)
    sub_info = np.zeros((nsub, 2), np.int64)
    sub_info[:, 0] = np.where(sub_counts > 0, k_leaf + sub_start, o_sub)
    sub_info[:, 1] = np.where(sub_counts > 0, sub_counts, -d_sub)
    return sub_info.astype(np.int32), sub_tris


#: Cells a ray may cross more than a straight line does (float32 round-off at region corners
#: can add a region), and steps more than the bound below counts (the pipelined last step).
STEP_SLACK = 16


def step_bound(tables: Tables, res: tuple[int, int, int]) -> int:
    """The iteration bound of one grid ray (`_traverse`), from the tables' construction.

    Every traversal step either moves to the next region or tests at least one entry of the
    current region's list. A line crosses at most ``C = fx + fy + fz`` cells of the fine
    lattice (``fa = res[a] * 2**shift``), every region the walk visits holds one of the cells
    the ray crosses, and a leaf's list is tested once per visit; so a ray takes at most
    ``C`` moves plus the sum of the ``C`` longest lists, if each region is entered once. The
    bound doubles that (each region entered twice: float32 round-off at region corners) and
    adds `STEP_SLACK`."""
    cells = sum(int(n) << tables.shift for n in res)
    counts = np.concatenate([tables.top_info[:, 1], tables.sub_info[:, 1]]).astype(np.int64)
    counts = counts[counts > 0]
    c = min(cells, len(counts))
    longest = int(np.partition(counts, len(counts) - c)[len(counts) - c:].sum()) if c else 0
    bound = 2 * (cells + longest) + STEP_SLACK
    if bound >= 2**31 - 2:
        raise ValueError(f"traversal step bound {bound} does not fit int32")
    return bound
