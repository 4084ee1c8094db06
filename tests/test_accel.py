"""Tests of the grid backend and the registry: grid build (host), Möller–Trumbore, the grid's
traversal against brute force (device). What every backend must do is in
`test_accel_conformance.py`.

Independent references used here: a float64 numpy Möller–Trumbore (`accel_helpers`) and polygon
clipping for triangle/box overlap.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpt.accel import (
    BRUTEFORCE_MAX_TRIANGLES,
    REGISTRY,
    GridAccel,
    GridConfig,
    any_hit,
    build_accel,
)
from jaxpt.accel import _two_level as two_level
from jaxpt.accel._grid_build import (
    bin_boxes,
    binning_pad,
    build_grid,
    degenerate_mask,
    grid_resolution,
    octant_distances,
    octant_table,
    skip_distance,
)
from jaxpt.accel._triangle import intersect
from tests.accel_helpers import (
    SCENES,
    assert_same_hits,
    icosphere,
    make_rays,
    query,
    random_limits,
    random_soup,
    unit,
)

# ------------------------------------------------------------------------------------------
# host: grid build


def clip_overlap(tri: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Exact-ish triangle/box overlap by Sutherland–Hodgman clipping (float64)."""
    poly = [p for p in tri.astype(np.float64)]
    for a in range(3):
        for sign, bound in ((1.0, lo[a]), (-1.0, hi[a])):
            out = []
            for i in range(len(poly)):
                p, q = poly[i], poly[(i + 1) % len(poly)]
                fp, fq = sign * (p[a] - bound), sign * (q[a] - bound)
                if fp >= 0:
                    out.append(p)
                if (fp >= 0) != (fq >= 0):
                    out.append(p + (q - p) * (fp / (fp - fq)))
            poly = out
            if not poly:
                return False
    return True


@pytest.mark.parametrize("resolution", [(5, 4, 3), None, (1, 1, 1), (9, 1, 6)])
def test_grid_binning_is_exact_and_conservative(resolution):
    tris = random_soup(40, seed=1, size=0.4).astype(np.float64)
    extra = np.array([
        [[-1, -1, 0.0], [1, -1, 0.0], [0, 1, 0.0]],       # big, in a plane z = 0
        [[-2, -2, -2], [2, 2, 2], [2, -2, 2]],            # huge diagonal sliver-free triangle
        [[-1.5, -1.4, -1.0], [1.5, 1.3, 0.9], [1.52, 1.31, 0.92]],  # long thin diagonal slivers
        [[1.2, -1.3, 0.4], [-1.1, 1.4, -0.3], [-1.1, 1.41, -0.29]],  # (rasterised by bin_boxes)
        [[0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [0.3, 0.3, 0.3]],  # degenerate (collinear)
        [[0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0.7, 0.1, 0.2]],  # degenerate (repeated vertex)
    ])
    tris = np.concatenate([tris, extra]).astype(np.float32).astype(np.float64)
    g = build_grid(tris, resolution=resolution, density=2.0, chunk=97)  # tiny chunks on purpose
    nx, ny, nz = g.res
    if resolution is not None:
        assert g.res == resolution
    cs = g.cell_size
    cell_start, cell_tris = g.cell_start, g.cell_tris
    assert cell_start.dtype == np.int32 and cell_tris.dtype == np.int32
    assert cell_start.shape == (nx * ny * nz + 1,)
    assert cell_start[0] == 0 and cell_start[-1] == len(cell_tris)
    assert np.all(np.diff(cell_start) >= 0)
    pad = binning_pad(tris, cs, g.lo, g.hi)
    n_deg = 0
    for cz in range(nz):
        for cy in range(ny):
            for cx in range(nx):
                c = cx + nx * (cy + ny * cz)
                listed = cell_tris[cell_start[c]:cell_start[c + 1]]
                assert np.all(np.diff(listed) > 0), "ids ascending, no duplicates"
                blo = g.lo + np.array([cx, cy, cz]) * cs
                bhi = blo + cs
                for i, tri in enumerate(tris):
                    if i >= len(tris) - 2:
                        assert i not in listed, "degenerate triangles are never binned"
                        n_deg += 1
                        continue
                    if clip_overlap(tri, blo, bhi):
                        assert i in listed, f"tri {i} overlaps cell {(cx, cy, cz)} but is missing"
                    elif i in listed:
                        # conservative only within the pad
                        assert clip_overlap(tri, blo - 2 * pad[i], bhi + 2 * pad[i])
    assert n_deg > 0
    # the padded grid box encloses every valid triangle strictly
    assert np.all(tris[:-2].reshape(-1, 3) > g.lo) and np.all(tris[:-2].reshape(-1, 3) < g.hi)


def test_grid_resolution_rules():
    lo, hi = np.zeros(3), np.array([2.0, 1.0, 1.0])
    for n, dens in [(1000, 1.0), (5000, 4.0), (64, 0.5)]:
        res = grid_resolution(lo, hi, n, dens)
        cells = np.prod(res)
        assert 0.5 * dens * n < cells < 2.0 * dens * n, (res, n, dens)
        side = (hi - lo) / np.asarray(res)
        assert side.max() / side.min() < 1.6, "cubic-ish cells"
    assert grid_resolution(lo, hi, 10**9, 10.0) == (256, 256, 256)
    assert grid_resolution(lo, hi, 1, 1.0) == (1, 1, 1)
    # flat scene: a thin axis gets one cell and the others share the budget
    res = grid_resolution(np.zeros(3), np.array([1.0, 1.0, 1e-3]), 10000, 1.0)
    assert res[2] == 1 and 50 < res[0] < 200 and res[0] == res[1]
    # explicit override through the public builder
    acc = build_accel(random_soup(100, 0), kind="grid", resolution=(3, 5, 7))
    assert acc.res == (3, 5, 7) and acc.cell_info.shape[0] >= 3 * 5 * 7


def test_build_accel_kinds_and_fields():
    small = random_soup(BRUTEFORCE_MAX_TRIANGLES, 0)
    big = random_soup(BRUTEFORCE_MAX_TRIANGLES + 1, 0)
    engine = REGISTRY["embree"].unavailable() is None
    assert build_accel(small).name == ("embree" if engine else "bruteforce")
    auto = build_accel(big)
    assert auto.name == ("embree" if engine else "grid")
    acc = build_accel(big, kind="grid")
    assert isinstance(acc, GridAccel) and acc.bounded and acc.num_triangles == len(big)
    assert acc.tris.shape == (9, len(big)) and acc.tris.dtype == jnp.float32
    pts = big.reshape(-1, 3).astype(np.float64)
    for a in (auto, acc, build_accel(small)):
        assert a.scene_scale == pytest.approx(np.linalg.norm(a_pts(a, small, big).max(0) - a_pts(a, small, big).min(0)),
                                              rel=1e-6)
    assert acc.scene_scale == pytest.approx(np.linalg.norm(pts.max(0) - pts.min(0)), rel=1e-6)
    with pytest.raises(ValueError, match="unknown accel 'bvh'; supported: auto, bruteforce"):
        build_accel(big, kind="bvh")
    with pytest.raises(ValueError):
        build_accel(np.zeros((0, 3, 3), np.float32))


def a_pts(acc, small, big) -> np.ndarray:
    return (small if acc.num_triangles == len(small) else big).reshape(-1, 3).astype(np.float64)


# ------------------------------------------------------------------------------------------
# device: Möller–Trumbore


def test_moller_trumbore_matches_float64():
    rng = np.random.default_rng(3)
    n = 50000  # jitted at a size beyond the ~32k where a broadcast-cross MT went wrong
    tri = rng.normal(size=(n, 3, 3))
    o = rng.normal(size=(n, 3)) * 2
    target = (tri * rng.dirichlet([1, 1, 1], n)[:, :, None]).sum(1)
    target[::2] += rng.normal(scale=0.5, size=(n // 2 + n % 2, 3))  # half of them miss-ish
    d = target - o
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    args = [o[:, 0], o[:, 1], o[:, 2], d[:, 0], d[:, 1], d[:, 2],
            *v0.T, *e1.T, *e2.T]
    t, u, v, ok = jax.jit(intersect)(*[jnp.asarray(a, jnp.float32) for a in args])
    t, u, v, ok = map(np.asarray, (t, u, v, ok))
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", p, e1)
    s = o - v0
    u64 = np.einsum("ij,ij->i", s, p) / det
    q = np.cross(s, e1)
    v64 = np.einsum("ij,ij->i", d, q) / det
    t64 = np.einsum("ij,ij->i", e2, q) / det
    slack = np.minimum(np.minimum(u64, v64), 1 - u64 - v64)
    cond = np.abs(det) / (np.linalg.norm(d, axis=1) * np.linalg.norm(np.cross(e1, e2), axis=1))
    well = (np.abs(slack) > 1e-4) & (cond > 1e-2)  # away from edges and from grazing angles
    assert np.array_equal(ok[well], (slack >= 0)[well])
    sel = ok & well
    assert sel.sum() > n // 4
    np.testing.assert_allclose(t[sel], t64[sel], rtol=2e-4, atol=1e-5)
    np.testing.assert_allclose(u[sel], u64[sel], atol=1e-4)
    np.testing.assert_allclose(v[sel], v64[sel], atol=1e-4)


# ------------------------------------------------------------------------------------------
# device: grid == brute force


def test_grid_with_a_given_resolution_equals_bruteforce():
    """A grid of a resolution given by the caller (7 x 2 x 5 cells; the grid at its own resolution
    is checked on every scene in test_accel_conformance.py::test_equals_bruteforce)."""
    tris = SCENES["soup"]()
    brute = build_accel(tris, kind="bruteforce")
    for res in ((7, 2, 5),):
        grid = build_accel(tris, kind="grid", resolution=res)
        o, d = make_rays(tris, grid, 2500, seed=11)
        hg, hb = query(grid, o, d), query(brute, o, d)
        assert hb.tri.min() == -1 and (hb.tri >= 0).mean() > 0.2, "test rays must hit and miss"
        assert_same_hits(hg, hb, tris, o, d)


def test_grid_equals_bruteforce_stream_path_with_tmax_and_skip():
    """More rays than one lane batch (persistent-lane refill path), random tmax and skip."""
    tris = random_soup(500, seed=5, size=0.2)
    grid = build_accel(tris, kind="grid", density=3.0)
    brute = build_accel(tris, kind="bruteforce")
    o, d = make_rays(tris, grid, 9000, seed=2)
    tmax, skip = random_limits(len(o), len(tris), seed=0)
    hg, hb = query(grid, o, d, tmax, skip), query(brute, o, d, tmax, skip)
    assert len(o) > 4096
    assert_same_hits(hg, hb, tris, o, d)
    assert np.all(hg.t[hg.tri >= 0] < tmax[hg.tri >= 0])
    assert not np.any((hg.tri == skip) & (skip >= 0))


# ------------------------------------------------------------------------------------------
# two-level grid: refined dense cells, skip distances, blocked layout


def stadium_scene() -> np.ndarray:
    """"Teapot in a stadium": a dense little sphere on a huge floor. The floor sets the grid
    box, so the top cells around the sphere hold many triangles and get sub-grids."""
    ico = icosphere(3).triangles.astype(np.float32) * np.float32(0.3)
    floor = np.array([[[-6, -0.4, -6], [6, -0.4, -6], [6, -0.4, 6]],
                      [[-6, -0.4, -6], [6, -0.4, 6], [-6, -0.4, 6]]], np.float32)
    return np.concatenate([ico, floor])


def refined_levels(acc) -> set:
    b = np.asarray(acc.cell_info)[:, 1]
    return set((two_level.REFINED - b[b <= two_level.REFINED]).tolist())


def sphere_rays(tris, n, seed):
    """Rays from all around a sphere of radius ~0.3 at the origin, aimed near it."""
    rng = np.random.default_rng(seed)
    o = unit(rng.normal(size=(n, 3))) * rng.uniform(0.35, 2.0, (n, 1))
    d = rng.uniform(-0.35, 0.35, (n, 3)) - o
    return o.astype(np.float32), d.astype(np.float32)


def test_stadium_is_refined_and_equals_bruteforce():
    tris = stadium_scene()
    grid = build_accel(tris, kind="grid")
    assert isinstance(grid, GridAccel) and grid.sub_shift > 0 and grid.num_refined > 0
    brute = build_accel(tris, kind="bruteforce")
    o1, d1 = make_rays(tris, grid, 2000, seed=12)
    o2, d2 = sphere_rays(tris, 3000, seed=13)
    o, d = np.concatenate([o1, o2]), np.concatenate([d1, d2])
    hg, hb = query(grid, o, d), query(brute, o, d)
    assert (hb.tri[len(o1):] >= 0).mean() > 0.3
    assert_same_hits(hg, hb, tris, o, d)
    # any-hit against the closest hit, with finite tmax
    rng = np.random.default_rng(3)
    tmax = rng.uniform(0.0, 2.0, len(o)).astype(np.float32)
    occ = query(grid, o, d, tmax, fn=any_hit)
    with np.errstate(invalid="ignore"):
        clear = ~(np.abs(hb.t - tmax) <= 1e-4 * np.maximum(1, tmax)) & (np.abs(hb.t - hg.t) < 1e-5)
    assert np.mean(occ[clear] != ((hb.tri >= 0) & (hb.t < tmax))[clear]) < 0.002


def test_forced_refinement_with_mixed_levels():
    """Refine nearly every cell (sub-grids of 2, 4 and 8 cells per axis side by side with
    leaves and empty cells), then compare with brute force incl. tmax and skip."""
    forced = GridConfig(dense_min=1, target_per_cell=0.5, refine_min_share=0.0, entry_budget_per_tri=1000.0)
    tris = random_soup(300, seed=7)
    grid = build_accel(tris, kind="grid", density=2.0, grid=forced)
    assert grid.sub_shift == forced.max_lg and len(refined_levels(grid)) >= 2
    assert np.any(np.asarray(grid.cell_info)[:, 1] > 0), "some leaves stay"
    brute = build_accel(tris, kind="bruteforce")
    o, d = make_rays(tris, grid, 3000, seed=5)
    tmax, skip = random_limits(len(o), len(tris), seed=1)
    hg, hb = query(grid, o, d, tmax, skip), query(brute, o, d, tmax, skip)
    assert_same_hits(hg, hb, tris, o, d)
    # without octant distances (symmetric cubes only) and with the plain x-major layout
    grid0 = build_accel(tris, kind="grid", density=2.0, grid=dataclasses.replace(forced, octants=False, top_block=0))
    assert grid0.top_block == 0
    assert_same_hits(query(grid0, o, d, tmax, skip), hb, tris, o, d)


def test_sub_grid_binning_is_conservative():
    """Every sub-cell lists exactly the triangles that overlap it (up to the binning pad),
    checked by polygon clipping on a sample of refined cells of the stadium scene."""
    tris = stadium_scene().astype(np.float64)
    valid = ~degenerate_mask(tris)
    g = build_grid(tris, valid=valid)
    tb = two_level.build_tables(tris, g)
    assert tb.num_refined > 0
    nx, ny, _ = g.res
    perm, _ = two_level.blocked_rows(g.res, tb.block)
    rows = tb.top_info[perm]  # back to x-major cell order
    refined = np.nonzero(rows[:, 1] <= two_level.REFINED)[0]
    rng = np.random.default_rng(0)
    for c in rng.choice(refined, min(6, len(refined)), replace=False):
        lg = two_level.REFINED - rows[c, 1]
        m = 1 << lg
        cell_lo = g.lo + np.array([c % nx, (c // nx) % ny, c // (nx * ny)]) * g.cell_size
        csub = g.cell_size / m
        in_cell = g.cell_tris[g.cell_start[c]:g.cell_start[c + 1]]
        pad = binning_pad(tris, g.cell_size / (1 << tb.shift), g.lo, g.hi)
        for local in range(m ** 3):
            a, b = tb.sub_info[rows[c, 0] + local]
            listed = tb.entry_tris[a:a + b] if b > 0 else np.zeros(0, np.int32)
            assert np.all(np.diff(listed) > 0)
            lo = cell_lo + np.array([local % m, (local // m) % m, local // (m * m)]) * csub
            hi = lo + csub
            for i in in_cell:
                if clip_overlap(tris[i], lo, hi):
                    assert i in listed, f"tri {i} overlaps sub-cell {local} of {c} but is missing"
                elif i in listed:
                    assert clip_overlap(tris[i], lo - 2 * pad[i], hi + 2 * pad[i])
            if b <= 0:  # empty sub-cells: their skip distance keeps within the sub-grid
                assert 1 <= -b <= m


def test_skip_distances_match_brute_force():
    rng = np.random.default_rng(0)
    occ = rng.random((6, 7, 9)) < 0.06
    occ[0, 0, 0] = True
    d = skip_distance((occ.reshape(-1)).astype(np.int64), (9, 7, 6)).reshape(occ.shape)
    oct_ = octant_table(occ).view(np.uint32)
    z, y, x = np.nonzero(occ)
    for cz, cy, cx in np.ndindex(occ.shape):
        cheb = np.max(np.abs(np.stack([z - cz, y - cy, x - cx])), axis=0)
        assert d[cz, cy, cx] == cheb.min()
        for o in range(8):
            s = [1 - 2 * ((o >> a) & 1) for a in range(3)]  # x, y, z
            ahead = (s[0] * (x - cx) >= 0) & (s[1] * (y - cy) >= 0) & (s[2] * (z - cz) >= 0)
            want = min(cheb[ahead].min() if ahead.any() else 99, 15)
            assert (oct_[cz, cy, cx] >> (4 * o)) & 15 == want


def chebyshev_to(occ: np.ndarray) -> np.ndarray:
    """Brute-force chessboard distance of every cell of ``occ`` (Z, Y, X) to its nearest
    occupied cell."""
    idx = np.indices(occ.shape)
    best = np.full(occ.shape, 10**6)
    for p in np.argwhere(occ):
        best = np.minimum(best, np.abs(idx - p[:, None, None, None]).max(axis=0))
    return best


def test_skip_bound_from_octants_and_coarse_grid():
    """With the octant minimum, `skip_distance` is exact below the octant cap and a lower
    bound within 2 of exact above it (from the 2x coarser grid); odd sizes test the padding."""
    occ = np.zeros((35, 40, 37), bool)
    for p in [(0, 0, 0), (34, 39, 36), (17, 3, 30), (5, 33, 8), (30, 20, 2)]:
        occ[p] = True
    exact = chebyshev_to(occ)
    near = np.minimum.reduce(octant_distances(occ))
    assert np.array_equal(near, np.minimum(exact, 15))
    d = skip_distance(occ.reshape(-1).astype(np.int64), (37, 40, 35), near=near.reshape(-1)).reshape(occ.shape)
    below = exact < 15
    assert np.array_equal(d[below], exact[below])
    assert np.all(d <= exact) and np.all(d >= exact - 2) and np.mean(d[~below] == exact[~below]) > 0.3
    assert exact.max() > 25


def test_octant_distances_with_occupied_outside():
    """Sub-grid tables (a batch of blocks, cells beyond a block count as occupied) against a
    brute-force search that includes the nearest outside cell of each octant."""
    rng = np.random.default_rng(4)
    occ = rng.random((3, 5, 6, 4)) < 0.08
    got = octant_distances(occ, outside_empty=False)
    for b in range(len(occ)):
        z, y, x = np.nonzero(occ[b])
        for cz, cy, cx in np.ndindex(occ.shape[1:]):
            cheb = np.max(np.abs(np.stack([z - cz, y - cy, x - cx])), axis=0)
            for o in range(8):
                s = [1 - 2 * ((o >> a) & 1) for a in range(3)]
                ahead = (s[0] * (x - cx) >= 0) & (s[1] * (y - cy) >= 0) & (s[2] * (z - cz) >= 0)
                edge = min(n - c if sa > 0 else c + 1
                           for sa, c, n in zip(s, (cx, cy, cz), occ.shape[:0:-1], strict=True))
                want = min(cheb[ahead].min() if ahead.any() else 99, edge, 15)
                assert got[o][b, cz, cy, cx] == want


@pytest.mark.parametrize("tiny_blocks", [False, True])
def test_bit_sliced_octants_equal_the_separable_passes(monkeypatch, tiny_blocks):
    """`octant_bits` (bit-packed along x, slabs along z, batches side by side) against the
    separable uint8 passes (themselves checked by brute force above) on shapes around the
    64-bit word boundaries, densities from empty to full, batches of sub-grids, both outside
    conventions and several caps; ``tiny_blocks``: one plane per slab and chunk."""
    from jaxpt.accel import _octant_bits as octant_bits

    if tiny_blocks:
        monkeypatch.setattr(octant_bits, "SLAB_WORDS", 1)
        monkeypatch.setattr(octant_bits, "CHUNK_WORDS", 1)
    rng = np.random.default_rng(0)
    shapes = [(7, 5, 3), (1, 1, 1), (3, 1, 70), (1, 1, 64), (2, 3, 65), (2, 3, 1), (5, 6, 8),
              (4, 4, 63), (3, 5, 129), (17, 19, 23), (2, 3, 300), (2, 4, 5, 6), (37, 4, 4, 4),
              (9, 8, 8, 8), (2, 3, 4, 5, 6)]
    for k, shape in enumerate(shapes):
        for dens in (0.0, 1.0, 0.03, 0.3):
            occ = rng.random(shape) < dens
            for outside_empty in (True, False):
                for cap in ((15, 7, 1) if k < 3 else (15,)):
                    want = octant_distances(occ, cap, outside_empty, method="passes")
                    got = octant_distances(occ, cap, outside_empty, method="bits")
                    assert all(np.array_equal(a, b) and b.dtype == np.uint8 for a, b in zip(want, got, strict=True)), \
                        (shape, dens, outside_empty, cap)
                    assert np.array_equal(octant_table(occ, cap, outside_empty, method="bits"),
                                          octant_table(occ, cap, outside_empty, method="passes"))


@pytest.mark.parametrize("shift", [0.0, 0.37])
def test_small_triangle_binning_matches_clipping(shift):
    """Triangles of about a cell (the per-triangle SAT path for bboxes of <= 2 cells per axis,
    and the per-candidate one for the rest) against polygon clipping; ``shift`` moves the
    lattice so that some triangles leave it (the clipped path)."""
    rng = np.random.default_rng(11)
    n = np.array([6, 5, 4])
    centres = rng.uniform(0, 1, (500, 1, 3)) * n
    tris = centres + rng.normal(scale=0.45, size=(500, 3, 3))
    origin = np.full(3, shift)
    cs = np.ones(3)
    pad = np.full(len(tris), 1e-6)
    item, flat = bin_boxes(tris, pad, origin, cs, n)
    assert np.all(np.diff(item) >= 0), "item order"
    listed = set(zip(item.tolist(), flat.tolist(), strict=True))
    assert len(listed) == len(item), "no duplicates"
    small = 0
    for i, tri in enumerate(tris):
        lo_c = np.clip(np.floor((tri.min(0) - origin) / cs), 0, n - 1).astype(int)
        hi_c = np.clip(np.floor((tri.max(0) - origin) / cs), 0, n - 1).astype(int)
        small += bool(np.all(hi_c - lo_c <= 1) and np.sum(hi_c > lo_c) >= 2)
        for c in np.ndindex(*n):
            lo = origin + np.array(c) * cs
            got = (i, c[0] + n[0] * (c[1] + n[1] * c[2])) in listed
            if clip_overlap(tri, lo, lo + cs):
                assert got, f"tri {i} overlaps cell {c} but is missing"
            elif got:
                assert clip_overlap(tri, lo - 2e-6, lo + cs + 2e-6), f"tri {i} listed in cell {c}"
    assert small > 100


def test_blocked_rows_is_a_permutation():
    for res, lb in [((7, 5, 6), 2), ((1, 1, 1), 2), ((9, 4, 3), 0), ((16, 8, 4), 3)]:
        perm, nrows = two_level.blocked_rows(res, lb)
        assert len(np.unique(perm)) == np.prod(res) and perm.min() >= 0 and perm.max() < nrows
        if lb == 0:
            assert np.array_equal(perm, np.arange(np.prod(res)))


def test_long_thin_triangles_coarsen_the_grid():
    """The automatic resolution keeps (cell, triangle) pairs within the entry budget: slivers
    spanning the whole scene get coarser cells than compact triangles of the same count."""
    rng = np.random.default_rng(2)
    n = 4000
    a = rng.uniform(-1, 1, (n, 3))
    b = -a + rng.normal(scale=0.05, size=(n, 3))
    slivers = np.stack([a, b, b + rng.normal(scale=1e-3, size=(n, 3))], 1).astype(np.float32)
    compact = random_soup(n, seed=3, size=0.02)
    gs, gc = build_grid(slivers), build_grid(compact)
    assert np.prod(gs.res) < np.prod(gc.res)
    assert len(gs.cell_tris) <= 1.25 * GridConfig().entry_budget_per_tri * n


# ------------------------------------------------------------------------------------------
# device vs independent references


