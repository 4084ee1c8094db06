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

Everything is vectorised; candidate (triangle, cell) pairs come from each triangle's bounding
box (small triangles) or a conservative raster (`bin_boxes`) and are tested in chunks of
``chunk`` pairs to bound memory. Measured: the raster made binning a 262k-sliver torus (3.5M
pairs) 11 -> 2.6 s with identical output, and the two-projection SAT is 3x faster (2.2 ->
0.7 s for 2M tests); triangles whose bbox spans at most 2 cells per axis (most of a fine
mesh) are tested per triangle against all their cells at once (`_tiny_overlap`): binning a
1.31M-triangle icosphere into 256^3 cells 2.7 -> 1.1 s (2 threads), identical output. The
same module builds the per-entry triangle rows and the empty-space skip distances the device
traversal reads (see `_two_level`, and `_octant_bits` for the directional ones).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _host_threads as host_threads
from . import _octant_bits as octant_bits
from ._config import DEFAULT_GRID
from ._host_threads import host_map
from ._triangle import BARY_EPS

#: Triangles binned exactly to calibrate `estimate_entries`.
ESTIMATE_SAMPLE = 5000
#: `bin_boxes` rasterises triangles whose bbox spans more cells than this (else: the bbox).
RASTER_MIN_BBOX = 16
#: Candidate (triangle, cell) pairs tested per chunk (bounds peak memory to ~100s of MB).
DEFAULT_CHUNK = 1 << 20
#: `bin_boxes` splits its items into one block per thread when it has this many per block.
BIN_BLOCK_MIN = 20000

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


def point_bounds(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis (min, max) of ``pts`` (M, 3), one contiguous-stride pass per column (numpy's
    ``min(axis=0)`` over 3 columns is 3x slower)."""
    return (np.array([pts[:, k].min() for k in range(3)]), np.array([pts[:, k].max() for k in range(3)]))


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
    lo, hi = point_bounds(pts)
    diag = float(np.linalg.norm(hi - lo))
    maxabs = float(np.max(np.abs(np.stack([lo, hi]))))
    pad = 1e-3 * diag + 64.0 * _F32_EPS * maxabs
    if pad == 0.0:
        pad = 1e-3
    return lo - pad, hi + pad


def grid_resolution(
    lo: np.ndarray, hi: np.ndarray, num_triangles: int, density: float = DEFAULT_GRID.density,
    max_res: int = DEFAULT_GRID.max_res,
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
    # along an axis orthogonal to edge (p, q), p and q project to the same value, so two
    # projections suffice: (a, c) for edge ab, (a, b) for edges bc and ca
    for f, (p, q) in zip(edges, ((a, c), (a, b), (a, b)), strict=True):
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        px, py, pz, qx, qy, qz = p[:, 0], p[:, 1], p[:, 2], q[:, 0], q[:, 1], q[:, 2]
        # axes x^ f = (0, -fz, fy), y^ f = (fz, 0, -fx), z^ f = (-fy, fx, 0)
        for pp, qq, r in ((fy * pz - fz * py, fy * qz - fz * qy, hy * np.abs(fz) + hz * np.abs(fy)),
                          (fz * px - fx * pz, fz * qx - fx * qz, hx * np.abs(fz) + hz * np.abs(fx)),
                          (fx * py - fy * px, fx * qy - fy * qx, hx * np.abs(fy) + hy * np.abs(fx))):
            sep |= (np.minimum(pp, qq) > r) | (np.maximum(pp, qq) < -r)
    n = np.cross(edges[0], -edges[2])
    r = hx * np.abs(n[:, 0]) + hy * np.abs(n[:, 1]) + hz * np.abs(n[:, 2])
    sep |= np.abs(np.einsum("ij,ij->i", n, a)) > r
    return ~sep


#: The 8 local offsets (dx, dy, dz) of a 2x2x2 block of cells, x fastest, (8, 3).
_OFFSETS2 = np.array([[i & 1, (i >> 1) & 1, i >> 2] for i in range(8)], np.float64)


def _tiny_overlap(v: np.ndarray, half: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Separating-axis test of M triangles whose bbox spans at most 2 cells per axis against
    the cells of that bbox, all at once: ``v`` (M, 3, 3) vertices in lattice units relative
    to the bbox's first cell, ``half`` (M, 3) the padded half cell size, ``span`` (M, 3) the
    cells per axis (1 or 2). Returns (M, 8) bool over the local offsets `_OFFSETS2` (False
    outside the span). Per axis the triangle's interval is computed once per triangle and
    each cell costs one dot product (the per-candidate test of `_tri_box_overlap` gathers
    every vertex per candidate: 3-4x slower)."""
    valid = np.ones((len(v), 8), bool)
    for a in range(3):
        valid &= (_OFFSETS2[:, a][None, :] < span[:, a:a + 1])
    sep = np.zeros_like(valid)
    e = (v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2])
    axes = [np.cross(e[0], -e[2])]  # the normal, then edge x unit axis
    for f in e:
        zero = np.zeros(len(v))
        axes += [np.stack([zero, -f[:, 2], f[:, 1]], 1), np.stack([f[:, 2], zero, -f[:, 0]], 1),
                 np.stack([-f[:, 1], f[:, 0], zero], 1)]
    centres = _OFFSETS2 + 0.5  # (8, 3)
    for ax in axes:
        proj = [np.einsum("mj,mj->m", v[:, k], ax) for k in range(3)]
        r = np.einsum("mj,mj->m", half, np.abs(ax))
        t = ax @ centres.T  # (M, 8) box centres along the axis
        sep |= (np.minimum(np.minimum(proj[0], proj[1]), proj[2]) - r)[:, None] > t
        sep |= (np.maximum(np.maximum(proj[0], proj[1]), proj[2]) + r)[:, None] < t
    return valid & ~sep


def triangle_pad(triangles: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) float64: the per-triangle part of `binning_pad`, the barycentric tolerance
    ``4 * BARY_EPS * longest edge`` + ``64 * eps32 * (max|coord| + diagonal)`` (float32
    round-off of positions along rays) for the grid box [lo, hi]."""
    tri = np.asarray(triangles, dtype=np.float64)
    edge = np.maximum(np.maximum(_norm(tri[:, 1] - tri[:, 0]), _norm(tri[:, 2] - tri[:, 1])),
                      _norm(tri[:, 0] - tri[:, 2]))
    maxabs = float(np.max(np.abs(np.stack([lo, hi]))))
    diag = float(np.linalg.norm(hi - lo))
    return 4.0 * BARY_EPS * edge + 64.0 * _F32_EPS * (maxabs + diag)


def cell_pad(tri_pad: np.ndarray, cell_size: np.ndarray) -> np.ndarray:
    """`binning_pad` from its per-triangle part ``tri_pad`` (`triangle_pad`): plus
    ``1e-3 * min(cell_size)``."""
    return tri_pad + 1e-3 * float(np.min(cell_size))


def binning_pad(triangles: np.ndarray, cell_size: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) float64 world-space pad added to each cell box when binning triangle i:
    ``1e-3 * min(cell_size)`` + `triangle_pad`."""
    return cell_pad(triangle_pad(triangles, lo, hi), cell_size)


def _clamp(x: np.ndarray, hi: np.ndarray | int) -> np.ndarray:
    """``np.clip(x, 0, hi)`` as int64 (np.clip is ~3x slower than a minimum of a maximum)."""
    return np.minimum(np.maximum(x, 0), hi).astype(np.int64)


def _min3(a: np.ndarray) -> np.ndarray:
    """Minimum over the last axis of length 3 (a reduction over 3 columns is ~3x slower)."""
    return np.minimum(np.minimum(a[..., 0], a[..., 1]), a[..., 2])


def _max3(a: np.ndarray) -> np.ndarray:
    """Maximum over the last axis of length 3."""
    return np.maximum(np.maximum(a[..., 0], a[..., 1]), a[..., 2])


def tri_bounds(vt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-triangle bbox corners ``(lo, hi)``, each (M, 3), of ``vt`` (M, 3, 3) (vertex-wise
    minimum / maximum: a reduction over the vertex axis is ~3x slower)."""
    return (np.minimum(np.minimum(vt[:, 0], vt[:, 1]), vt[:, 2]),
            np.maximum(np.maximum(vt[:, 0], vt[:, 1]), vt[:, 2]))


def _expand(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(owner, local): ``owner`` repeats each index i ``counts[i]`` times, ``local`` counts
    0 .. counts[i] - 1 within each run."""
    counts = np.maximum(np.asarray(counts, np.int64), 0)
    owner = np.repeat(np.arange(len(counts)), counts)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return owner, np.arange(len(owner), dtype=np.int64) - starts[owner]


def stable_argsort(keys: np.ndarray) -> np.ndarray:
    """``np.argsort(keys, kind="stable")`` for non-negative integer keys below 2**32, as two
    16-bit radix passes (numpy sorts 16-bit keys by radix): 1.5-2x faster than its merge
    sort for millions of grid cells."""
    keys = np.asarray(keys).astype(np.int64, copy=False)  # also the masks below
    if len(keys) < 1 << 16 or int(keys.max(initial=0)) >= 1 << 32 or int(keys.min(initial=0)) < 0:
        return np.argsort(keys, kind="stable")
    low = np.argsort((keys & 0xFFFF).astype(np.uint16), kind="stable")
    high = (keys[low] >> 16).astype(np.uint16)
    return low[np.argsort(high, kind="stable")]


def _pieces(counts: np.ndarray, chunk: int):
    """Split range(len(counts)) into consecutive (a, b) with sum(counts[a:b]) <= chunk (or a
    single element)."""
    ends = np.cumsum(counts)
    a = 0
    while a < len(counts):
        base = ends[a - 1] if a else 0
        b = max(int(np.searchsorted(ends, base + chunk, side="right")), a + 1)
        yield a, min(b, len(counts))
        a = b


def bin_boxes(
    vt: np.ndarray, pad: np.ndarray, origin: np.ndarray, cs: np.ndarray, n: np.ndarray,
    chunk: int = DEFAULT_CHUNK,
) -> tuple[np.ndarray, np.ndarray]:
    """Conservative binning of M triangles ``vt`` (M, 3, 3) into lattices of boxes: item i's
    lattice has cell ``(cx, cy, cz)`` spanning ``origin_i + [c, c+1) * cs_i`` for
    ``0 <= c < n_i`` (``origin``, ``cs``, ``n`` are (3,) or per item (M, 3)), each cell box
    grown by ``pad_i``. Returns the overlapping pairs as (item, flat cell index
    ``cx + nx * (cy + ny * cz)`` of the item's lattice), int64, in item order.

    Candidates come from a conservative raster instead of the triangle's bounding box (which
    is ~L/cell times too large for a long diagonal sliver): in lattice units, along the
    triangle's dominant normal axis w (|n_w| largest, so the plane moves <= 1 cell in w per
    cell in u or v), each u-column gets the v-range of the triangle clipped to the column's
    slab and each (u, v) column the w-range of the plane over it; every range is grown by the
    pad. The separating-axis test then decides each candidate (for triangles spanning more
    than one cell on two axes; `_tiny_overlap` for bboxes of at most 2 cells per axis).
    Candidates are processed ``chunk`` at a time."""
    m_all = len(vt)
    origin = np.broadcast_to(np.asarray(origin, np.float64), (m_all, 3))
    cs = np.broadcast_to(np.asarray(cs, np.float64), (m_all, 3))
    n = np.broadcast_to(np.asarray(n, np.int64), (m_all, 3))
    blocks = min(host_threads.HOST_THREADS, m_all // BIN_BLOCK_MIN)
    if blocks <= 1:
        return _bin_block(vt, pad, origin, cs, n, chunk)
    edges = np.linspace(0, m_all, blocks + 1).astype(np.int64)

    def block(k: int):
        a, b = edges[k], edges[k + 1]
        out = _bin_block(vt[a:b], pad[a:b], origin[a:b], cs[a:b], n[a:b], chunk)
        return out[0] + a, out[1]

    outs = host_map(block, list(range(blocks)))
    return tuple(np.concatenate(x) for x in zip(*outs, strict=True))


class _Boxes(NamedTuple):
    """Per item (M,) of `_bin_block`: lattice coordinates of its vertices ``p`` (M, 3, 3), pad
    ``pl`` (M, 3) in lattice units, clamped candidate cells ``lo``..``hi`` (M, 3), ``span`` and
    ``bbox`` (their count per axis and in all), and the binning choices: ``inside`` (meets the
    lattice), ``need_sat`` (candidates must pass the triangle-box test), ``small`` (all bbox
    cells; else: the raster) and ``tiny`` (at most 2 cells per axis, tested at once)."""

    p: np.ndarray
    pl: np.ndarray
    lo: np.ndarray
    span: np.ndarray
    bbox: np.ndarray
    inside: np.ndarray
    need_sat: np.ndarray
    small: np.ndarray
    tiny: np.ndarray


def _lattice_boxes(vt: np.ndarray, pad: np.ndarray, origin: np.ndarray, cs: np.ndarray, n: np.ndarray) -> _Boxes:
    """Phase 1 of `_bin_block`: every item's candidate cells and how they are binned."""
    p = (vt - origin[:, None, :]) / cs[:, None, :]  # lattice coordinates (M, 3 vertices, 3)
    pl = pad[:, None] / cs  # pad in lattice units per axis (M, 3)
    p_lo, p_hi = tri_bounds(p)
    raw_lo = np.floor(p_lo - pl)
    raw_hi = np.floor(p_hi + pl)
    lo_b = _clamp(raw_lo, n - 1)
    hi_b = _clamp(raw_hi, n - 1)
    # A triangle whose candidate cells form a single row along one axis overlaps all of them
    # (it is connected and reaches both ends of its bbox), so the SAT is only needed otherwise,
    # or when the bbox leaves the lattice (a sub-grid: the part inside need not be a full row).
    clipped = ((raw_lo < 0) | (raw_hi > n - 1)).any(axis=1)
    inside = ~((raw_hi < 0) | (raw_lo > n - 1)).any(axis=1)  # else no cell (not even clamped ones)
    need_sat = (((hi_b - lo_b) > 0).sum(axis=1) >= 2) | clipped
    span = hi_b - lo_b + 1
    bbox = span[:, 0] * span[:, 1] * span[:, 2]
    # small triangles: all cells of the bbox (the raster would not prune much); others: raster
    small = bbox <= RASTER_MIN_BBOX
    # at most 2 cells per axis, inside the lattice: all candidates tested per triangle at once
    tiny = small & need_sat & ~clipped & (span <= 2).all(axis=1)
    return _Boxes(p, pl, lo_b, span, bbox, inside, need_sat, small, tiny)


class _Frame(NamedTuple):
    """The raster's per-item frame (set for the raster items only, zero elsewhere): the
    dominant normal axis ``wa`` and the two others ``ua``, ``va`` (M,); the vertices' ``U``,
    ``V``, ``W`` coordinates (M, 3); the normal ``nu``, ``nv``, ``nw`` and the pad ``pu``,
    ``pv``, ``pw`` along them (M,); the plane offset ``dpl`` (M,)."""

    wa: np.ndarray
    ua: np.ndarray
    va: np.ndarray
    U: np.ndarray
    V: np.ndarray
    W: np.ndarray
    nu: np.ndarray
    nv: np.ndarray
    nw: np.ndarray
    pu: np.ndarray
    pv: np.ndarray
    pw: np.ndarray
    dpl: np.ndarray


def _raster_frame(bx: _Boxes) -> _Frame:
    """Phase 2 of `_bin_block`: the frame the raster of the items that are not small walks in."""
    m_all = len(bx.p)
    rs = np.nonzero(~bx.small)[0]
    pr = bx.p[rs]
    nrm_r = np.cross(pr[:, 1] - pr[:, 0], pr[:, 2] - pr[:, 0])
    wa_r = np.argmax(np.abs(nrm_r), axis=1)
    wa = np.zeros(m_all, np.int64)
    wa[rs] = wa_r
    uvw = np.zeros((3, m_all, 3))  # U, V, W: (M, 3 vertices) each
    scal = np.zeros((6, m_all))  # the normal and the pad along u, v, w
    rr = np.arange(len(rs))
    for k, axis in enumerate(((wa_r + 1) % 3, (wa_r + 2) % 3, wa_r)):
        uvw[k, rs] = pr[rr, :, axis]
        scal[k, rs] = nrm_r[rr, axis]
        scal[3 + k, rs] = bx.pl[rs, axis]
    U, V, W = uvw
    nu, nv, nw, pu, pv, pw = scal
    dpl = nu * U[:, 0] + nv * V[:, 0] + nw * W[:, 0]
    return _Frame(wa, (wa + 1) % 3, (wa + 2) % 3, U, V, W, nu, nv, nw, pu, pv, pw, dpl)


def _bbox_cells(bx: _Boxes, items: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All cells of the items' candidate boxes: (item, cell (., 3)) in item order."""
    mi, loc = _expand(bx.bbox[items])
    mi = items[mi]
    sx, sy = bx.span[mi, 0], bx.span[mi, 1]
    cell = np.stack([bx.lo[mi, 0] + loc % sx, bx.lo[mi, 1] + (loc // sx) % sy,
                     bx.lo[mi, 2] + loc // (sx * sy)], axis=1)
    return mi, cell


def _raster_cells(bx: _Boxes, fr: _Frame, n: np.ndarray, items: np.ndarray, chunk: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The cells the items' (padded) triangles may touch, column by column: the v range of the
    triangle within each u slab, then the w range of its plane over each (u, v) column."""
    out_m, out_c = [], []
    ua, va, wa, U, V, W = fr.ua, fr.va, fr.wa, fr.U, fr.V, fr.W
    nu, nv, nw, pu, pv, pw, dpl = fr.nu, fr.nv, fr.nw, fr.pu, fr.pv, fr.pw, fr.dpl
    hi_b = bx.lo + bx.span - 1
    u0, u1 = bx.lo[items, ua[items]], hi_b[items, ua[items]]
    mi, loc = _expand(u1 - u0 + 1)  # (item, u) columns
    cu = u0[mi] + loc
    mi = items[mi]
    s0, s1 = cu - pu[mi], cu + 1 + pu[mi]
    Ui, Vi = U[mi], V[mi]
    in_slab = (Ui >= s0[:, None]) & (Ui <= s1[:, None])
    vmin = _min3(np.where(in_slab, Vi, np.inf))
    vmax = _max3(np.where(in_slab, Vi, -np.inf))
    for i, j in ((0, 1), (1, 2), (2, 0)):
        du = Ui[:, j] - Ui[:, i]
        safe = np.where(du == 0, 1.0, du)
        for x in (s0, s1):
            hit = ((Ui[:, i] - x) * (Ui[:, j] - x) <= 0) & (du != 0)
            vx = Vi[:, i] + (x - Ui[:, i]) / safe * (Vi[:, j] - Vi[:, i])
            vmin = np.where(hit, np.minimum(vmin, vx), vmin)
            vmax = np.where(hit, np.maximum(vmax, vx), vmax)
    ok = vmin <= vmax
    nva = n[mi, va[mi]]
    v0 = _clamp(np.floor(np.where(ok, vmin, 0) - pv[mi]), nva - 1)
    v1 = _clamp(np.floor(np.where(ok, vmax, 0) + pv[mi]), nva - 1)
    vcount = np.where(ok, v1 - v0 + 1, 0)
    for a2, b2 in _pieces(vcount, chunk):
        ci, loc2 = _expand(vcount[a2:b2])  # (item, u, v) columns
        ci += a2
        m2, cu2, cv2 = mi[ci], cu[ci], v0[ci] + loc2
        cu_lo, cu_hi = cu2 - pu[m2], cu2 + 1 + pu[m2]
        cv_lo, cv_hi = cv2 - pv[m2], cv2 + 1 + pv[m2]
        wc = [(dpl[m2] - nu[m2] * x - nv[m2] * y) / nw[m2]
              for x in (cu_lo, cu_hi) for y in (cv_lo, cv_hi)]
        wlo = np.maximum(np.minimum(np.minimum(wc[0], wc[1]), np.minimum(wc[2], wc[3])),
                         _min3(W[m2])) - pw[m2]
        whi = np.minimum(np.maximum(np.maximum(wc[0], wc[1]), np.maximum(wc[2], wc[3])),
                         _max3(W[m2])) + pw[m2]
        nwax = n[m2, wa[m2]]
        w0 = _clamp(np.floor(wlo), nwax - 1)
        w1 = _clamp(np.floor(whi), nwax - 1)
        ki, loc3 = _expand(np.where(whi >= wlo, w1 - w0 + 1, 0))
        m3 = m2[ki]
        cell = np.zeros((len(ki), 3), np.int64)
        r3 = np.arange(len(ki))
        cell[r3, ua[m3]] = cu2[ki]
        cell[r3, va[m3]] = cv2[ki]
        cell[r3, wa[m3]] = w0[ki] + loc3
        out_m.append(m3)
        out_c.append(cell)
    if not out_m:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    return np.concatenate(out_m), np.concatenate(out_c)


def _tiny_cells(bx: _Boxes, items: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tiny items' cells that pass the overlap test, all candidates of an item at once."""
    ok = _tiny_overlap(bx.p[items] - bx.lo[items][:, None, :], 0.5 + bx.pl[items], bx.span[items])
    mi, j = np.nonzero(ok)  # item order
    return items[mi], bx.lo[items[mi]] + _OFFSETS2[j].astype(np.int64)


def _bin_block(
    vt: np.ndarray, pad: np.ndarray, origin: np.ndarray, cs: np.ndarray, n: np.ndarray,
    chunk: int = DEFAULT_CHUNK,
) -> tuple[np.ndarray, np.ndarray]:
    """`bin_boxes` of one block of items (serial); ``origin``, ``cs``, ``n`` are per item (M, 3).

    Phases: the candidate boxes (`_lattice_boxes`), the raster frame (`_raster_frame`), then,
    in pieces of bounded size, the candidate cells (`_bbox_cells`, `_raster_cells`), the
    triangle-box test where needed, and the tiny items (`_tiny_cells`)."""
    empty = np.zeros(0, np.int64)
    if len(vt) == 0:
        return empty, empty
    bx = _lattice_boxes(vt, pad, origin, cs, n)
    fr = _raster_frame(bx)
    small, tiny = bx.small, bx.tiny

    def piece(ab: tuple[int, int]):
        a, b = ab
        items = np.arange(a, b)
        items = items[bx.inside[a:b]]
        ms, cs_ = _bbox_cells(bx, items[small[items] & ~tiny[items]])
        ml, cl = _raster_cells(bx, fr, n, items[~small[items]], chunk)
        mi = np.concatenate([ms, ml])
        cell = np.concatenate([cs_, cl])
        keep = np.ones(len(mi), dtype=bool)
        sel = np.nonzero(bx.need_sat[mi])[0]
        if len(sel):
            msel = mi[sel]
            centre = origin[msel] + (cell[sel] + 0.5) * cs[msel]
            half = 0.5 * cs[msel] + pad[msel, None]
            keep[sel] = _tri_box_overlap(
                vt[msel, 0] - centre, vt[msel, 1] - centre, vt[msel, 2] - centre, half)
        mt, ct = _tiny_cells(bx, items[tiny[items]])
        mi, cell = np.concatenate([mi[keep], mt]), np.concatenate([cell[keep], ct])
        if (len(ms) > 0) + (len(ml) > 0) + (len(mt) > 0) > 1:  # sorted runs: a stable sort merges them
            order = np.argsort(mi, kind="stable")
            mi, cell = mi[order], cell[order]
        return mi, cell[:, 0] + n[mi, 0] * (cell[:, 1] + n[mi, 1] * cell[:, 2])

    # pieces of items by bbox count (raster items count far less; a piece holds >= 1 item)
    sizes = np.where(small, bx.bbox, np.minimum(bx.bbox, 64 * bx.span.max(axis=1)))
    outs = [piece(ab) for ab in _pieces(sizes, chunk)]
    if not outs:
        return empty, empty
    return tuple(np.concatenate(x) for x in zip(*outs, strict=True))


def estimate_entries(
    vt: np.ndarray, lo: np.ndarray, hi: np.ndarray, res: tuple[int, int, int],
    pad: np.ndarray | None = None,
) -> float:
    """Estimated (cell, triangle) pairs of binning ``vt`` (M, 3, 3) into the grid [lo, hi] /
    res: the bbox cell counts of all triangles scaled by the exact/bbox ratio of a sample of
    ``ESTIMATE_SAMPLE`` triangles (bbox counts alone overestimate long diagonal slivers ~3x).
    ``pad``: the (M,) `binning_pad` for this grid, if known."""
    if len(vt) == 0:
        return 0.0
    n = np.asarray(res, np.int64)
    cs = (hi - lo) / n
    if pad is None:
        pad = binning_pad(vt, cs, lo, hi)
    tlo, thi = tri_bounds(vt)
    tlo, thi = tlo - pad[:, None], thi + pad[:, None]
    i0 = np.minimum(np.maximum(np.floor((tlo - lo) / cs), 0), n - 1)
    i1 = np.minimum(np.maximum(np.floor((thi - lo) / cs), 0), n - 1)
    span = i1 - i0 + 1
    bbox = span[:, 0] * span[:, 1] * span[:, 2]
    sample = np.linspace(0, len(vt) - 1, min(len(vt), ESTIMATE_SAMPLE)).astype(np.int64)
    exact = len(bin_boxes(vt[sample], pad[sample], lo, cs, n)[0])
    return float(bbox.sum()) * exact / max(float(bbox[sample].sum()), 1.0)


def build_grid(
    triangles: np.ndarray,
    *,
    resolution: tuple[int, int, int] | None = None,
    density: float = DEFAULT_GRID.density,
    valid: np.ndarray | None = None,
    max_res: int = DEFAULT_GRID.max_res,
    chunk: int = DEFAULT_CHUNK,
    max_entries: float | None = None,
) -> GridData:
    """Bin ``triangles`` (N, 3, 3) into a uniform grid (see module docstring).

    ``valid`` (N,) bool selects the triangles to bin (default: the non-degenerate ones);
    ``resolution`` overrides the automatic ``density``-based resolution, which is coarsened
    (density x 0.7) while the estimated number of (cell, triangle) pairs exceeds
    ``max_entries`` (default: ``GridConfig.entry_budget_per_tri`` per valid triangle).
    """
    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3) or len(tri) < 1:
        raise ValueError(f"triangles must be (N>=1, 3, 3), got {tri.shape}")
    if valid is None:
        valid = ~degenerate_mask(tri)
    valid = np.asarray(valid, dtype=bool)
    lo, hi = grid_bounds(tri, valid)
    ids = np.nonzero(valid)[0].astype(np.int64)
    vt = tri if len(ids) == len(tri) else tri[ids]
    tri_pad = triangle_pad(vt, lo, hi)
    if resolution is None:
        nv = int(valid.sum())
        per_tri = DEFAULT_GRID.entry_budget_per_tri if max_entries is None else max_entries / max(nv, 1)
        budget = per_tri * max(nv, 1)
        while True:
            res = grid_resolution(lo, hi, nv, density, max_res)
            pad = cell_pad(tri_pad, (hi - lo) / np.asarray(res))
            if res == (1, 1, 1) or estimate_entries(vt, lo, hi, res, pad) <= budget:
                break
            density *= 0.7  # too many (cell, triangle) pairs: coarser cells (long thin triangles)
    else:
        res = tuple(int(r) for r in resolution)
        if len(res) != 3 or min(res) < 1:
            raise ValueError(f"resolution must be 3 positive ints, got {resolution}")
    n = np.asarray(res, dtype=np.int64)
    ncell = int(np.prod(n))
    cs = (hi - lo) / n

    pad = cell_pad(tri_pad, cs)  # = binning_pad(vt, cs, lo, hi)
    m, cells = bin_boxes(vt, pad, lo, cs, n, chunk)
    tris = ids[m]
    # candidates were generated in triangle order, so a stable sort by cell keeps ids ascending
    order = stable_argsort(cells)
    cell_tris = tris[order].astype(np.int32)
    cell_start = np.zeros(ncell + 1, dtype=np.int64)
    np.cumsum(np.bincount(cells, minlength=ncell), out=cell_start[1:])
    return GridData(lo, hi, res, cell_start.astype(np.int32), cell_tris)


#: Columns of the per-entry triangle table (`entry_table`): v0, e1, e2 (9 float32) and the
#: triangle id bit-cast to float32.
ENTRY_COLS = 10


def skip_distance(counts: np.ndarray, res: tuple[int, int, int], near: np.ndarray | None = None) -> np.ndarray:
    """(C,) int32 chessboard (L-inf) distance, in cells, from each cell to the nearest
    non-empty cell (0 for non-empty cells), or a lower bound of it: the cube of ``d - 1``
    cells around an empty cell ``c`` with distance ``d`` holds no triangle, so a ray in ``c``
    may jump to the cube's exit. Cells of a grid without any triangle get ``max(res) + 1`` (a
    jump leaves the grid).

    ``near`` (C,) or (Z, Y, X) uint8, the smallest of the cell's octant distances
    (`octant_distances`, outside empty), is the exact distance where it is below the cap it was
    computed with; then only the far cells need more, and they get the bound ``2 D - 1`` from the distance ``D`` of
    the 2x coarser grid (an occupied fine cell is at least that far): ``d`` is exact below
    ``cap`` and within 2 of exact above (0.1 s instead of 0.45 s for a full transform of
    256^3 cells). Without ``near``: exact (scipy's chessboard transform)."""
    from scipy import ndimage  # host only

    nx, ny, nz = res
    empty = (np.asarray(counts) == 0).reshape(nz, ny, nx)
    if empty.all():
        return np.full(nx * ny * nz, max(res) + 1, np.int32)
    if not empty.any():
        return np.zeros(nx * ny * nz, np.int32)
    if near is None:
        d = ndimage.distance_transform_cdt(empty, metric="chessboard")
        return np.asarray(d, np.int32).reshape(-1)
    pz, py, px = -(-nz // 2) * 2, -(-ny // 2) * 2, -(-nx // 2) * 2
    near = np.asarray(near).reshape(nz, ny, nx)
    if (pz, py, px) != (nz, ny, nx):  # pad to even sizes: empty and far
        full = np.full((pz, py, px), 255, near.dtype)
        full[:nz, :ny, :nx] = near
        near = full
    coarse = near[::2, ::2, ::2] == 0  # near == 0: occupied
    for a, b, c in np.ndindex(2, 2, 2):
        coarse |= near[a::2, b::2, c::2] == 0
    dc = np.asarray(ndimage.distance_transform_cdt(~coarse, metric="chessboard"), np.int32)
    bound = np.maximum(2 * dc - 1, 0)[:, None, :, None, :, None]  # broadcast over 2x2x2 cells
    d = np.empty((pz, py, px), np.int32)
    np.maximum(bound, near.reshape(pz // 2, 2, py // 2, 2, px // 2, 2), out=d.reshape(bound.shape[0], 2, -1, 2, bound.shape[4], 2))
    return np.ascontiguousarray(d[:nz, :ny, :nx]).reshape(-1)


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


#: Octant skip distances are capped at this (4 bits each, 8 octants packed in one int32).
OCTANT_CAP = 15


def _octant_pass(f: np.ndarray, ax: int, cap: int, outside: int) -> np.ndarray:
    """One separable pass of the forward L-inf distance along +ax:
    ``g(c) = min_{t >= 0} max(t, f(c + t e_ax))`` capped at ``cap`` (beyond the array:
    ``outside``), uint8. With ``f = 0`` on occupied cells and ``cap`` elsewhere this is the
    distance to the first occupied cell along +ax."""
    n = f.shape[ax]
    g = f.copy()
    tmp = np.empty_like(f)
    for t in range(1, min(cap, n + 1) + 1):
        if t & (t - 1) == 0 and t > int(g.max()):  # checked at powers of two (a full read)
            break
        dst = [slice(None)] * f.ndim
        dst[ax] = slice(0, max(n - t, 0))
        if t < n:
            src = [slice(None)] * f.ndim
            src[ax] = slice(t, None)
            view = tmp[tuple(dst)]
            np.maximum(f[tuple(src)], np.uint8(t), out=view)
            np.minimum(g[tuple(dst)], view, out=g[tuple(dst)])
        if outside < cap:  # cells within t of the far end see the outside
            tail = [slice(None)] * f.ndim
            tail[ax] = slice(max(n - t, 0), None)
            np.minimum(g[tuple(tail)], np.uint8(max(outside, t)), out=g[tuple(tail)])
    return g


#: Slabs of about this many cells per task of the uint8 passes (they stay in cache over the
#: up to ``cap`` steps of a pass: 0.13 -> 0.10 s per pass of 256^3 cells).
OCTANT_SLAB = 1 << 18


def _passes(fs: list[np.ndarray], ax: int, cap: int, outside: int) -> list[np.ndarray]:
    """`_octant_pass` along +ax (even k) and -ax (odd k) of ``fs[k // 2]``: ``2 len(fs)``
    arrays, computed in slabs along another axis, spread over `host_map`."""
    shape = fs[0].shape
    others = [a for a in range(len(shape)) if a != ax]
    bax = max(others, key=lambda a: shape[a]) if others else ax  # the slab axis
    per = shape[ax] if bax == ax else max(1, OCTANT_SLAB * shape[bax] // max(int(np.prod(shape)), 1))
    outs = [np.empty(shape, np.uint8) for _ in range(2 * len(fs))]
    tasks = [(k, s) for k in range(len(outs)) for s in range(0, max(shape[bax], 1), per)]

    def run(task):
        k, s = task
        sl = [slice(None)] * len(shape)
        if bax != ax:
            sl[bax] = slice(s, s + per)
        sl = tuple(sl)
        f = fs[k // 2][sl]
        if k & 1:
            outs[k][sl] = np.flip(_octant_pass(np.flip(f, axis=ax), ax, cap, outside), axis=ax)
        else:
            outs[k][sl] = _octant_pass(f, ax, cap, outside)

    host_map(run, tasks)
    return outs


def octant_distances(
    occ: np.ndarray, cap: int = OCTANT_CAP, outside_empty: bool = True, method: str = "auto",
) -> list[np.ndarray]:
    """Directional skip distances of every cell of ``occ`` (..., Z, Y, X) bool: 8 uint8 arrays,
    one per octant ``o = (dx < 0) + 2 (dy < 0) + 4 (dz < 0)``, the largest cube (<= cap
    cells) starting at the cell and extending towards the octant that is empty (the L-inf
    distance to the nearest occupied cell of that octant); cells beyond the array count as
    empty (``outside_empty``) or occupied. Their minimum is the chessboard distance where it is
    below ``cap``.

    ``method``: ``"bits"`` (`_octant_bits`, bit-sliced dilation, 7x faster), ``"passes"``
    (separable uint8 passes, x then y then z, sharing the passes of octants with the same signs
    so far: 2 + 4 + 8 passes) or ``"auto"`` (bits where `_octant_bits.supported`)."""
    occ = np.asarray(occ, dtype=bool)
    if method == "bits" or (method == "auto" and octant_bits.supported(occ, cap)):
        return octant_bits.octant_distances_bits(occ, cap, outside_empty)
    if method not in ("auto", "passes"):
        raise ValueError(f"unknown method {method!r}")
    nd = occ.ndim
    out = cap if outside_empty else 0
    f0 = np.where(occ, np.uint8(0), np.uint8(cap))
    fx = _passes([f0], nd - 1, cap, out)
    fxy = _passes(fx, nd - 2, cap, out)  # index 2 sx + sy
    dz = _passes(fxy, nd - 3, cap, out)  # index 4 sx + 2 sy + sz
    return [dz[4 * (o & 1) + 2 * ((o >> 1) & 1) + (o >> 2)] for o in range(8)]


def pack_octants(ds: list[np.ndarray]) -> np.ndarray:
    """The 8 octant distances (`octant_distances`, each <= 15) packed into int32 per cell, 4 bits
    per octant ``o`` at bit ``4 o``."""
    shape = ds[0].shape
    packed = np.empty(shape + (4,), np.uint8)  # little-endian bytes of the uint32
    for k in range(4):
        np.bitwise_or(ds[2 * k], np.left_shift(ds[2 * k + 1], np.uint8(4)), out=packed[..., k])
    return packed.view("<u4").reshape(shape).astype(np.uint32, copy=False).view(np.int32)


def octant_table(
    occ: np.ndarray, cap: int = OCTANT_CAP, outside_empty: bool = True, method: str = "auto",
) -> np.ndarray:
    """Packed directional skip distances, int32 per cell of ``occ`` (..., Z, Y, X) bool:
    `pack_octants` of `octant_distances` (``method`` as there). A ray moving into octant o
    may jump to that cube's exit: unlike the symmetric chessboard distance it is not limited
    by geometry behind the ray (rays leaving a surface)."""
    occ = np.asarray(occ, dtype=bool)
    if method == "bits" or (method == "auto" and octant_bits.supported(occ, cap)):
        return octant_bits.octant_table_bits(occ, cap, outside_empty)
    return pack_octants(octant_distances(occ, cap, outside_empty, method))
