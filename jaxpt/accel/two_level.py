"""HOST (numpy only): the device tables of the grid traversal, with dense cells refined.

The uniform grid of `grid_build.build_grid` (the "top" grid) is turned into three tables:

* ``top_info`` (C, 2) int32, one row per top cell:
  ``(start, count)`` with ``count >= 1``: a leaf, its triangles are entries
  ``start .. start + count - 1``; ``(0, -d)`` with ``d >= 1``: an empty cell whose chessboard
  distance to the nearest non-empty cell is ``d`` (the cube of ``d - 1`` cells around it is
  empty, a ray may jump to its exit); ``(base, REFINED - lg)``: a refined cell, its own uniform
  sub-grid of ``m = 2**lg`` cells per axis has the rows ``base .. base + m**3 - 1`` of
  ``sub_info`` (local cell ``(a, b, c)`` at ``base + a + m * (b + m * c)``).
* ``sub_info`` (M, 2) int32, one row per sub-grid cell, ``(start, count)`` or ``(0, -d)`` as
  above (``d`` measured inside the sub-grid: cells outside it count as non-empty).
* ``entry_tris`` (K2,) int32: the triangle of every entry (leaf lists first, then the
  sub-grid lists), ascending ids within a list.

All sub-grids live in ONE fine lattice of ``2**shift`` cells per top cell and axis
(``shift`` = the largest ``lg``): a sub-grid cell of a block with ``lg`` covers
``2**(shift - lg)`` fine cells per axis, so every region the traversal visits (a leaf, an
empty cube of top cells, a sub-grid cell or an empty cube inside a sub-grid) is an
axis-aligned box of fine cells, and the device walk is one DDA in fine indices.

Refinement (measured with ``experiments/bench_accel.py``, XLA:CPU): a top cell with more than
``dense_min`` triangles gets ``m = 2**lg`` with ``lg = ceil(log2(sqrt(count / target)))``
clipped to ``[1, max_lg]`` (a surface crossing a cell meets ~m^2 of its m^3 sub-cells); the
total number of (sub-cell, triangle) pairs is bounded by ``entry_budget`` (bbox estimate; the
largest lg is lowered until it fits) and the sub-cells by ``max_sub_cells``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .grid_build import GridData, bin_boxes, binning_pad, skip_distance

#: Refine dense top cells at all (False: a plain uniform grid with empty-space skipping).
REFINE = True
#: ``top_info[:, 1] <= REFINED`` marks a refined top cell (``REFINED - lg``).
REFINED = -(1 << 24)
#: Refine top cells holding more than this many triangles ...
DENSE_MIN = 8
#: ... into sub-grids of about this many triangles per (non-empty) sub-cell ...
TARGET_PER_CELL = 2.0
#: ... with at most 2**MAX_LG cells per axis.
MAX_LG = 3
#: Sub-grid (cell, triangle) pairs allowed, per triangle of the scene (bbox estimate).
ENTRY_BUDGET_PER_TRI = 8.0
#: At most this many sub-grid cells in all.
MAX_SUB_CELLS = 1 << 24


class Tables(NamedTuple):
    top_info: np.ndarray  # (C, 2) int32
    sub_info: np.ndarray  # (M, 2) int32, M >= 1
    entry_tris: np.ndarray  # (K2,) int32
    shift: int
    num_refined: int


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


def build_tables(
    triangles: np.ndarray,
    g: GridData,
    *,
    refine: bool | None = None,
    dense_min: int | None = None,
    target: float | None = None,
    max_lg: int | None = None,
    entry_budget: float | None = None,
    max_sub_cells: int | None = None,
) -> Tables:
    """Device tables for the top grid ``g`` of ``triangles`` (N, 3, 3) float64 (the
    float32-rounded vertices the device uses). ``refine=False``: no sub-grids (a plain
    uniform grid with empty-space skipping). Parameters left ``None`` take the module
    defaults (``REFINE``, ``DENSE_MIN``, ...) at call time."""
    refine = REFINE if refine is None else refine
    dense_min = DENSE_MIN if dense_min is None else dense_min
    target = TARGET_PER_CELL if target is None else target
    max_lg = MAX_LG if max_lg is None else max_lg
    max_sub_cells = MAX_SUB_CELLS if max_sub_cells is None else max_sub_cells
    tri = np.asarray(triangles, np.float64)
    res = g.res
    nx, ny, nz = res
    cs_top = g.cell_size
    cstart = np.asarray(g.cell_start, np.int64)
    counts = np.diff(cstart)
    ncell = len(counts)
    if entry_budget is None:
        entry_budget = ENTRY_BUDGET_PER_TRI * max(len(tri), 1)

    lg = np.zeros(ncell, np.int64)
    if refine and max_lg > 0:
        dense = counts > dense_min
        want = np.ceil(np.log2(np.sqrt(np.maximum(counts, 1) / target)))
        lg = np.where(dense, np.clip(want, 1, max_lg), 0).astype(np.int64)
    refined = np.nonzero(lg > 0)[0]

    # entries (top cell, triangle) of the refined cells, and the per-entry bbox estimate of
    # how many sub-cells each would touch; lower the largest lg until the budget holds
    while len(refined):
        cap = int(lg[refined].max())
        ent = _ranges(cstart[refined], counts[refined])
        cell_e = np.repeat(refined, counts[refined])
        tri_e = np.asarray(g.cell_tris, np.int64)[ent]
        lg_e = lg[cell_e]
        m_e = np.left_shift(1, lg_e)
        cxyz = np.stack([cell_e % nx, (cell_e // nx) % ny, cell_e // (nx * ny)], axis=1)
        origin = g.lo + cxyz * cs_top
        csub = cs_top / m_e[:, None]
        vt = tri[tri_e]
        i0 = np.clip(np.floor((vt.min(axis=1) - origin) / csub), 0, m_e[:, None] - 1)
        i1 = np.clip(np.floor((vt.max(axis=1) - origin) / csub), 0, m_e[:, None] - 1)
        estimate = float(np.prod(i1 - i0 + 1, axis=1).sum())
        sub_cells = int(np.sum(np.left_shift(1, 3 * lg[refined])))
        if (estimate <= entry_budget and sub_cells <= max_sub_cells) or cap <= 1:
            if estimate > entry_budget or sub_cells > max_sub_cells:
                lg[:] = 0  # even lg = 1 is too big: no refinement
                refined = refined[:0]
            break
        lg = np.minimum(lg, cap - 1)

    shift = int(lg.max()) if len(refined) else 0
    # top-level empty-space distances (refined cells count as non-empty: they hold triangles)
    d_top = skip_distance(counts, res)
    leaf = (counts > 0) & (lg == 0)
    leaf_cells = np.nonzero(leaf)[0]
    leaf_ent = _ranges(cstart[leaf_cells], counts[leaf_cells])
    leaf_tris = np.asarray(g.cell_tris, np.int64)[leaf_ent]
    leaf_start = np.zeros(ncell, np.int64)
    leaf_start[leaf_cells] = np.concatenate([[0], np.cumsum(counts[leaf_cells])[:-1]]) if len(leaf_cells) else 0
    top_info = np.zeros((ncell, 2), np.int64)
    top_info[:, 0] = np.where(leaf, leaf_start, 0)
    top_info[:, 1] = np.where(leaf, counts, -d_top)
    k_leaf = len(leaf_tris)

    if not len(refined):
        return Tables(top_info.astype(np.int32), np.zeros((1, 2), np.int32),
                      leaf_tris.astype(np.int32), 0, 0)

    block_cells = np.left_shift(1, 3 * lg[refined])
    base = np.concatenate([[0], np.cumsum(block_cells)[:-1]])
    base_of = np.zeros(ncell, np.int64)
    base_of[refined] = base
    top_info[refined, 0] = base
    top_info[refined, 1] = REFINED - lg[refined]
    nsub = int(block_cells.sum())

    # bin the refined cells' triangles into their sub-grids
    pad = binning_pad(vt, cs_top / (1 << shift), g.lo, g.hi)
    item, lx, ly, lz = bin_boxes(vt, pad, origin, csub, np.repeat(m_e[:, None], 3, axis=1))
    sub = base_of[cell_e[item]] + lx + m_e[item] * (ly + m_e[item] * lz)
    order = np.argsort(sub, kind="stable")  # items are in (cell, triangle) order
    sub_tris = tri_e[item][order]
    sub_counts = np.bincount(sub, minlength=nsub)
    sub_start = np.concatenate([[0], np.cumsum(sub_counts)[:-1]])

    # distances inside each block, grouped by block size
    d_sub = np.zeros(nsub, np.int64)
    for value in np.unique(lg[refined]):
        m = 1 << int(value)
        blocks = refined[lg[refined] == value]
        rows = base_of[blocks][:, None] + np.arange(m ** 3)[None, :]
        d_sub[rows] = _block_distance(sub_counts[rows] == 0, m)
    sub_info = np.zeros((nsub, 2), np.int64)
    sub_info[:, 0] = np.where(sub_counts > 0, k_leaf + sub_start, 0)
    sub_info[:, 1] = np.where(sub_counts > 0, sub_counts, -d_sub)
    entry_tris = np.concatenate([leaf_tris, sub_tris]).astype(np.int32)
    return Tables(top_info.astype(np.int32), sub_info.astype(np.int32), entry_tris, shift,
                  len(refined))
