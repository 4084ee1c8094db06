"""HOST (numpy only): uniform-grid construction over a triangle soup.

Conventions
-----------
* Triangles are ``(N, 3, 3)`` world-space vertices ``[tri, vertex, xyz]``.
* The grid covers the (padded) bounds of the non-degenerate triangles with ``res = (nx, ny, nz)``
  cells; cell ``(ix, iy, iz)`` spans ``lo + [i, i+1) * cell_size`` per axis and has the flat
  index ``ix + nx * (iy + ny * iz)``.
* Output is CSR: triangles of cell ``c`` are ``cell_tris[cell_start[c]:cell_start[c + 1]]``
  (original triangle indices, ascending within a cell).
* Binning is conservative: every triangle is listed in every cell it overlaps (separating-axis
  test in float64 against the cell box grown by a small pad that covers float32 round-off of the
  device traversal and the barycentric tolerance of the intersector).

Everything is vectorised; candidates (triangle, cell) pairs are generated from each triangle's
bounding box and tested in chunks of ``chunk`` pairs to bound memory.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .triangle import BARY_EPS

#: Default target number of cells per (non-degenerate) triangle. Measured with
#: ``experiments/bench_accel.py --sweep`` (XLA:CPU, 2 shared cores, persistent-lane traversal):
#: on a 131k-triangle torus density 0.5 / 1 / 2 / 4 / 8 gave 0.40 / 0.52 / 0.62 / 0.66 / 0.61 M
#: incoherent rays/s and 1.33 / 1.56 / 1.78 / 1.91 / 1.41 M camera rays/s (a second, separate
#: sweep and a 1280-triangle icosphere agreed: 4 best or tied). Memory at 4: ~3 (cell,
#: triangle) pairs per triangle on the torus, 2.1 on a 1.3M-triangle icosphere (res capped).
DEFAULT_DENSITY = 4.0
#: Default per-axis resolution clamp.
MAX_RES = 256
#: Candidate (triangle, cell) pairs tested per chunk (bounds peak memory to ~100s of MB).
DEFAULT_CHUNK = 1 << 20

_F32_EPS = float(np.finfo(np.float32).eps)


class GridData(NamedTuple):
    """Host-side grid: bounds (3,) float64, ``res`` (nx, ny, nz), CSR arrays int32."""

    lo: np.ndarray  # (3,) float64, padded grid minimum corner
    hi: np.ndarray  # (3,) float64, padded grid maximum corner
    res: tuple[int, int, int]
    cell_start: np.ndarray  # (C + 1,) int32
    cell_tris: np.ndarray  # (K,) int32

    @property
    def cell_size(self) -> np.ndarray:
        """(3,) float64 world-space cell extent per axis."""
        return (self.hi - self.lo) / np.asarray(self.res, dtype=np.float64)


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", v, v))


def degenerate_mask(triangles: np.ndarray) -> np.ndarray:
    """(N,) bool: True for (numerically) zero-area or non-finite triangles, never to be hit.

    A triangle is degenerate when ``|e1 x e2| <= 1e-6 |e1| |e2|`` (angle below ~1e-6 rad, or a
    zero-length edge), evaluated in float64; pass the float32-rounded vertices the device uses.
    """
    tri = np.asarray(triangles, dtype=np.float64)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    with np.errstate(invalid="ignore", over="ignore"):
        ok = _norm(np.cross(e1, e2)) > 1e-6 * _norm(e1) * _norm(e2)
    return ~ok | ~np.isfinite(tri).all(axis=(1, 2))


def grid_bounds(triangles: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Padded grid box ``(lo, hi)`` (3,) float64 enclosing all valid triangles strictly.

    Pad per side: ``1e-3 * diagonal + 64 * eps32 * max|coord|`` (and never zero, so flat
    scenes get a finite thickness).
    """
    tri = np.asarray(triangles, dtype=np.float64)
    if valid.all():
        pts = tri.reshape(-1, 3)  # valid triangles are finite
    else:
        pts = tri[valid].reshape(-1, 3)
        if len(pts) == 0:  # nothing valid: any finite vertex, else the origin
            pts = tri.reshape(-1, 3)
            pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            pts = np.zeros((1, 3))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    maxabs = float(np.abs(pts).max())
    pad = 1e-3 * diag + 64.0 * _F32_EPS * maxabs
    if pad == 0.0:
        pad = 1e-3
    return lo - pad, hi + pad


def grid_resolution(
    lo: np.ndarray, hi: np.ndarray, num_triangles: int, density: float = DEFAULT_DENSITY,
    max_res: int = MAX_RES,
) -> tuple[int, int, int]:
    """Cubic-ish cells, about ``density * num_triangles`` in total, each axis in ``[1, max_res]``.

    Axes too thin for one cube-shaped cell get 1 cell and the cell side is re-solved over the
    remaining axes (so flat scenes get 2D grids rather than collapsing).
    """
    ext = np.maximum(np.asarray(hi, np.float64) - np.asarray(lo, np.float64), 1e-300)
    target = max(1.0, float(density) * max(int(num_triangles), 1))
    active = np.ones(3, dtype=bool)
    side = 1.0
    for _ in range(3):
        side = (np.prod(ext[active]) / target) ** (1.0 / active.sum())
        thin = active & (ext < side)
        if not thin.any():
            break
        active &= ~thin
        if not active.any():
            break
    n = np.where(active, np.rint(ext / side), 1.0)
    n = np.clip(n, 1, max_res).astype(np.int64)
    return int(n[0]), int(n[1]), int(n[2])


def _tri_box_overlap(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, half: np.ndarray
) -> np.ndarray:
    """Separating-axis test, triangle (a, b, c) (m, 3) relative to the box centre vs half-size
    (m, 3) or (3,). Returns (m,) bool (True = overlap). The 3 box-normal axes are NOT tested
    (the caller's candidates come from bounding-box overlap)."""
    sep = np.zeros(len(a), dtype=bool)
    hx, hy, hz = (half[..., i] for i in range(3))
    edges = (b - a, c - b, a - c)
    for f in edges:
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        # axes x^ f = (0, -fz, fy), y^ f = (fz, 0, -fx), z^ f = (-fy, fx, 0)
        for ax, ay, az in ((0.0, -fz, fy), (fz, 0.0, -fx), (-fy, fx, 0.0)):
            pa = ax * a[:, 0] + ay * a[:, 1] + az * a[:, 2]
            pb = ax * b[:, 0] + ay * b[:, 1] + az * b[:, 2]
            pc = ax * c[:, 0] + ay * c[:, 1] + az * c[:, 2]
            r = hx * np.abs(ax) + hy * np.abs(ay) + hz * np.abs(az)
            sep |= (np.minimum(np.minimum(pa, pb), pc) > r) | (np.maximum(np.maximum(pa, pb), pc) < -r)
    n = np.cross(edges[0], -edges[2])
    r = hx * np.abs(n[:, 0]) + hy * np.abs(n[:, 1]) + hz * np.abs(n[:, 2])
    sep |= np.abs(np.einsum("ij,ij->i", n, a)) > r
    return ~sep


def binning_pad(triangles: np.ndarray, cell_size: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) float64 world-space pad added to each cell box when binning triangle i.

    ``1e-3 * min(cell_size)`` + the barycentric tolerance ``4 * BARY_EPS * longest edge`` +
    ``64 * eps32 * (max|coord| + diagonal)`` (float32 round-off of positions along rays).
    """
    tri = np.asarray(triangles, dtype=np.float64)
    edge = np.maximum(np.maximum(_norm(tri[:, 1] - tri[:, 0]), _norm(tri[:, 2] - tri[:, 1])),
                      _norm(tri[:, 0] - tri[:, 2]))
    maxabs = float(np.max(np.abs(np.stack([lo, hi]))))
    diag = float(np.linalg.norm(hi - lo))
    return 1e-3 * float(np.min(cell_size)) + 4.0 * BARY_EPS * edge + 64.0 * _F32_EPS * (maxabs + diag)


def build_grid(
    triangles: np.ndarray,
    *,
    resolution: tuple[int, int, int] | None = None,
    density: float = DEFAULT_DENSITY,
    valid: np.ndarray | None = None,
    max_res: int = MAX_RES,
    chunk: int = DEFAULT_CHUNK,
) -> GridData:
    """Bin ``triangles`` (N, 3, 3) into a uniform grid (see module docstring).

    ``valid`` (N,) bool selects the triangles to bin (default: the non-degenerate ones);
    ``resolution`` overrides the automatic ``density``-based resolution.
    """
    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3) or len(tri) < 1:
        raise ValueError(f"triangles must be (N>=1, 3, 3), got {tri.shape}")
    if valid is None:
        valid = ~degenerate_mask(tri)
    valid = np.asarray(valid, dtype=bool)
    lo, hi = grid_bounds(tri, valid)
    if resolution is None:
        res = grid_resolution(lo, hi, int(valid.sum()), density, max_res)
    else:
        res = tuple(int(r) for r in resolution)
        if len(res) != 3 or min(res) < 1:
            raise ValueError(f"resolution must be 3 positive ints, got {resolution}")
    n = np.asarray(res, dtype=np.int64)
    ncell = int(np.prod(n))
    cs = (hi - lo) / n

    ids = np.nonzero(valid)[0].astype(np.int64)
    vt = tri if len(ids) == len(tri) else tri[ids]
    pad = binning_pad(vt, cs, lo, hi)
    bmin = vt.min(axis=1) - pad[:, None]
    bmax = vt.max(axis=1) + pad[:, None]
    i0 = np.clip(np.floor((bmin - lo) / cs), 0, n - 1).astype(np.int64)
    i1 = np.clip(np.floor((bmax - lo) / cs), 0, n - 1).astype(np.int64)
    span = i1 - i0 + 1  # (M, 3)
    counts = span.prod(axis=1)
    # A triangle whose candidate cells form a single row along one axis overlaps all of them
    # (it is connected and reaches both ends of its bbox), so the SAT is only needed otherwise.
    need_sat = (span > 1).sum(axis=1) >= 2
    offsets = np.concatenate([[0], np.cumsum(counts)])
    total = int(offsets[-1])

    out_cells = []
    out_tris = []
    for a in range(0, total, chunk):
        b = min(a + chunk, total)
        t_first = int(np.searchsorted(offsets, a, side="right") - 1)
        t_last = int(np.searchsorted(offsets, b - 1, side="right") - 1)
        tr = np.arange(t_first, t_last + 1)
        cnt = np.minimum(offsets[tr + 1], b) - np.maximum(offsets[tr], a)
        m = np.repeat(tr, cnt)  # local triangle index per candidate
        local = np.arange(a, b, dtype=np.int64) - offsets[m]
        sx, sy = span[m, 0], span[m, 1]
        cx = i0[m, 0] + local % sx
        rem = local // sx
        cy = i0[m, 1] + rem % sy
        cz = i0[m, 2] + rem // sy
        keep = np.ones(len(m), dtype=bool)
        sel = np.nonzero(need_sat[m])[0]
        if len(sel):
            ms = m[sel]
            centre = lo + (np.stack([cx[sel], cy[sel], cz[sel]], axis=1) + 0.5) * cs
            half = 0.5 * cs[None, :] + pad[ms, None]
            keep[sel] = _tri_box_overlap(
                vt[ms, 0] - centre, vt[ms, 1] - centre, vt[ms, 2] - centre, half
            )
        out_cells.append((cx + n[0] * (cy + n[1] * cz))[keep])
        out_tris.append(ids[m[keep]])

    if out_cells:
        cells = np.concatenate(out_cells)
        tris = np.concatenate(out_tris)
    else:
        cells = np.zeros(0, np.int64)
        tris = np.zeros(0, np.int64)
    # candidates were generated in triangle order, so a stable sort by cell keeps ids ascending
    order = np.argsort(cells, kind="stable")
    cell_tris = tris[order].astype(np.int32)
    cell_start = np.zeros(ncell + 1, dtype=np.int64)
    np.cumsum(np.bincount(cells, minlength=ncell), out=cell_start[1:])
    return GridData(lo, hi, res, cell_start.astype(np.int32), cell_tris)


#: Columns of the per-entry triangle table (`entry_table`): v0, e1, e2 (9 float32) and the
#: triangle id bit-cast to float32.
ENTRY_COLS = 10


def skip_distance(counts: np.ndarray, res: tuple[int, int, int]) -> np.ndarray:
    """(C,) int32 chessboard (L-inf) distance, in cells, from each cell to the nearest
    non-empty cell (0 for non-empty cells): the cube of ``d - 1`` cells around an empty cell
    ``c`` with distance ``d`` holds no triangle, so a ray in ``c`` may jump to the cube's exit.
    Cells of a grid without any triangle get ``max(res) + 1`` (a jump leaves the grid)."""
    from scipy import ndimage  # host only

    nx, ny, nz = res
    empty = (np.asarray(counts) == 0).reshape(nz, ny, nx)
    if empty.all():
        return np.full(nx * ny * nz, max(res) + 1, np.int32)
    if not empty.any():
        return np.zeros(nx * ny * nz, np.int32)
    d = ndimage.distance_transform_cdt(empty, metric="chessboard")
    return np.asarray(d, np.int32).reshape(-1)


def cell_table(cell_start: np.ndarray, res: tuple[int, int, int]) -> np.ndarray:
    """(C, 2) int32 per-cell record for the device traversal: ``(start, count)`` for cells
    holding ``count >= 1`` entries (``cell_tris[start:start + count]``), ``(start, -d)`` for
    empty cells with skip distance ``d >= 1`` (see `skip_distance`). One row gather per
    traversal step instead of two ``cell_start`` gathers plus one for the distance."""
    cs = np.asarray(cell_start, np.int64)
    counts = np.diff(cs)
    d = skip_distance(counts, res)
    info = np.empty((len(counts), 2), np.int32)
    info[:, 0] = cs[:-1]
    info[:, 1] = np.where(counts > 0, counts, -d)
    return info


def entry_table(cell_tris: np.ndarray, packed: np.ndarray, pad_rows: int = 1) -> np.ndarray:
    """(K + pad_rows, ENTRY_COLS) float32: row ``k`` holds triangle ``cell_tris[k]`` (its
    ``packed`` (N, 9) v0/e1/e2 row and the id bit-cast to float32), so a traversal step reads
    one contiguous row instead of an id then 9 scattered columns (measured 2.2x cheaper per
    test on XLA:CPU, 327k triangles). Padding rows are zero (never hit) with id -1."""
    ids = np.asarray(cell_tris, np.int32)
    out = np.zeros((len(ids) + pad_rows, ENTRY_COLS), np.float32)
    out[:len(ids), :9] = np.asarray(packed, np.float32)[ids]
    col = np.full(len(out), -1, np.int32)
    col[:len(ids)] = ids
    out[:, 9] = col.view(np.float32)
    return out
