"""Helpers of the ray-query tests (`test_accel.py`, `test_accel_conformance.py`): test meshes and
rays, padded queries on numpy inputs, and the independent references: a float64 numpy
Möller–Trumbore and the comparison of a backend's hits with brute force's."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

from jaxpt.accel import GridAccel, Hit, Rays, closest_hit

INF = np.inf


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def padded(r: int) -> int:
    """Ray counts are padded to powers of two so that tests share compiled kernels."""
    return max(1024, 1 << int(np.ceil(np.log2(r))))


def query(accel, o, d, tmax=None, skip=None, fn=closest_hit, pad_to=None, active=None):
    """closest_hit (or any_hit) on numpy inputs, padded with inactive zero-direction rays."""
    r = len(o)
    n = padded(r) if pad_to is None else pad_to
    tmax = np.full(r, INF, np.float32) if tmax is None else np.asarray(tmax, np.float32)
    skip = np.full(r, -1, np.int32) if skip is None else np.asarray(skip, np.int32)
    active = np.ones(r, bool) if active is None else np.asarray(active, bool)
    args = [np.zeros((n, 3), np.float32), np.zeros((n, 3), np.float32),
            np.zeros(n, np.float32), np.full(n, -1, np.int32), np.zeros(n, bool)]
    for a, x in zip(args, (o, d, tmax, skip, active), strict=True):
        a[:r] = x
    out = fn(accel, Rays(*(jnp.asarray(a) for a in args)))
    return jax.tree.map(lambda x: np.asarray(x)[:r], out)


def np_mt64(o, d, tris, eps=1e-9, block=512):
    """Independent float64 closest hit. Returns (t (R,), tri (R,), margin (R,)) where margin is
    the smallest barycentric slack of the chosen hit, and for misses minus the smallest
    distance (in barycentric units) of any forward plane crossing from a triangle."""
    o = np.asarray(o, np.float64)
    d = np.asarray(d, np.float64)
    tris = np.asarray(tris, np.float64)
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    n = len(o)
    best_t = np.full(n, INF)
    best_i = np.full(n, -1)
    margin = np.full(n, -INF)
    for a in range(0, n, block):
        oo, dd = o[a:a + block, None, :], d[a:a + block, None, :]
        p = np.cross(dd, e2[None])
        det = np.einsum("rtk,tk->rt", p, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = oo - v0[None]
            u = np.einsum("rtk,rtk->rt", s, p) * inv
            q = np.cross(s, e1[None])
            v = np.einsum("rtk,rtk->rt", np.broadcast_to(dd, q.shape), q) * inv
            t = np.einsum("rtk,tk->rt", q, e2) * inv
        slack = np.minimum(np.minimum(u, v), 1.0 - u - v)
        ok = (det != 0) & np.isfinite(t) & (t > eps)
        inside = ok & (slack >= -eps)
        tt = np.where(inside, t, INF)
        j = np.argmin(tt, axis=1)
        rows = np.arange(len(j))
        best_t[a:a + block] = tt[rows, j]
        best_i[a:a + block] = np.where(np.isfinite(tt[rows, j]), j, -1)
        near = np.where(ok, slack, -INF).max(axis=1)
        margin[a:a + block] = np.where(best_i[a:a + block] >= 0, slack[rows, j], np.minimum(near, 0.0))
    return best_t, best_i, margin


def random_soup(n, seed, size=0.3):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1, 1, (n, 1, 3))
    tri = c + rng.normal(scale=size, size=(n, 3, 3))
    return tri.astype(np.float32)


def icosphere(sub=2):
    return trimesh.creation.icosphere(subdivisions=sub)


def torus_mesh():
    return trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=32,
                                  minor_sections=16)


def make_rays(tris: np.ndarray, accel, n_rand: int, seed: int):
    """A mix of random rays inside/outside the grid, axis-parallel rays, rays aimed at
    vertices / edge midpoints, and rays lying in grid planes / through grid lines."""
    rng = np.random.default_rng(seed)
    pts = tris.reshape(-1, 3).astype(np.float64)
    lo, hi = pts.min(0), pts.max(0)
    c, ext = 0.5 * (lo + hi), hi - lo
    os_, ds = [], []
    # random origins in a box 2x the scene (inside and outside the grid), random directions
    os_.append(rng.uniform(c - ext, c + ext, (n_rand, 3)))
    ds.append(rng.normal(size=(n_rand, 3)))
    # axis-parallel rays (direction components exactly zero), both signs
    m = n_rand // 4
    axis = rng.integers(0, 3, m)
    dd = np.zeros((m, 3))
    dd[np.arange(m), axis] = rng.choice([-1.0, 1.0], m)
    os_.append(rng.uniform(c - ext, c + ext, (m, 3)))
    ds.append(dd)
    # two zero components out of three, and one zero component
    dd = rng.normal(size=(m, 3))
    dd[np.arange(m), axis] = 0.0
    os_.append(rng.uniform(c - ext, c + ext, (m, 3)))
    ds.append(dd)
    # rays aimed at vertices and edge midpoints from random points
    sel = rng.integers(0, len(tris), m)
    k = rng.integers(0, 3, m)
    vert = tris[sel, k].astype(np.float64)
    mid = 0.5 * (tris[sel, k] + tris[sel, (k + 1) % 3]).astype(np.float64)
    for target in (vert, mid):
        o = rng.uniform(c - ext, c + ext, (m, 3))
        os_.append(o)
        ds.append(target - o)
    if isinstance(accel, GridAccel):
        glo = np.asarray(accel.grid_lo, np.float64)
        cs = np.asarray(accel.cell_size, np.float64)
        res = np.asarray(accel.res)
        # origins exactly on grid planes, direction within the plane
        o = rng.uniform(c - ext, c + ext, (m, 3))
        o[np.arange(m), axis] = glo[axis] + rng.integers(0, res[axis] + 1) * cs[axis]
        dd = rng.normal(size=(m, 3))
        dd[np.arange(m), axis] = 0.0
        os_.append(o)
        ds.append(dd)
        # rays through grid lines / corners (origin on a lattice point, diagonal directions)
        ijk = np.stack([rng.integers(0, r + 1, m) for r in res], 1)
        os_.append(glo + ijk * cs)
        ds.append(rng.choice([-1.0, 1.0], (m, 3)) * np.where(rng.random((m, 3)) < 0.2, 0.0, 1.0)
                  + 1e-9)
    o = np.concatenate(os_).astype(np.float32)
    d = np.concatenate(ds).astype(np.float32)
    d[np.all(d == 0, axis=1)] = [1.0, 0.0, 0.0]
    return o, d



def slack64(o, d, tri) -> float:
    """Float64 barycentric slack of one ray / triangle pair (>= 0: inside)."""
    tri = tri.astype(np.float64)
    e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
    d = d.astype(np.float64)
    p = np.cross(d, e2)
    det = p @ e1
    s = o.astype(np.float64) - tri[0]
    u = (s @ p) / det
    v = (d @ np.cross(s, e1)) / det
    return float(min(u, v, 1.0 - u - v))


def assert_same_hits(hg: Hit, hb: Hit, tris: np.ndarray, o, d, borderline=2e-5, rare: float = 0.005):
    """A backend (``hg``) vs brute force (``hb``): same hit/miss and t (float32 tolerance);
    different triangle ids only at ties. The JAX backends evaluate the same float32 formula in
    differently fused code, and Embree its own watertight test, so a ray whose hit lies within
    float32 round-off of a triangle boundary (aimed at a vertex or an edge) may be accepted by one
    and not the other: allowed only when the nearer reported hit is such a borderline one (float64
    slack within ``borderline``), and ``rare`` (a fraction of the rays)."""
    hit = hg.tri >= 0
    assert np.all(np.isinf(hg.t[~hit])) and np.all(hg.u[~hit] == 0) and np.all(hg.v[~hit] == 0)
    assert np.all(np.isfinite(hg.t[hit])) and np.all(hg.t[hit] > 0)
    assert np.all(np.isinf(hb.t) == (hb.tri < 0))
    both_miss = ~hit & (hb.tri < 0)
    with np.errstate(invalid="ignore"):
        close = both_miss | np.isclose(hg.t, hb.t, rtol=1e-5, atol=1e-6)
    # same triangle: t differs by round-off only, which grows as 1/cos(angle) at grazing rays
    same = hit & (hg.tri == hb.tri) & ~close
    if same.any():
        tr = tris[hg.tri[same]].astype(np.float64)
        n = np.cross(tr[:, 1] - tr[:, 0], tr[:, 2] - tr[:, 0])
        cos = np.abs(np.einsum("ij,ij->i", unit(n), unit(d[same].astype(np.float64))))
        tol = 1e-5 * np.maximum(1.0, hg.t[same]) / np.maximum(cos, 1e-4)
        assert np.all(np.abs(hg.t[same] - hb.t[same]) <= tol)
        close |= same
    for i in np.nonzero(~close)[0]:
        near = hg if hg.t[i] < hb.t[i] else hb
        tri = tris[near.tri[i]].astype(np.float64)
        s = slack64(o[i], d[i], tri)
        # float32 barycentrics err as 1/|det|, i.e. as 1/cos of the angle to the triangle's normal
        cos = abs(unit(np.cross(tri[1] - tri[0], tri[2] - tri[0])) @ unit(d[i].astype(np.float64)))
        assert abs(s) < borderline / max(cos, 1e-3), f"ray {i}: t={hg.t[i]} tri {hg.tri[i]}, brute "\
            f"t={hb.t[i]} tri {hb.tri[i]}; the nearer hit is not borderline (slack {s:.2e}, cos {cos:.1e})"
    assert np.sum(~close) <= max(2, rare * len(o)), f"{np.sum(~close)} borderline disagreements"
    # different ids at (numerically) the same t: the grid's triangle must really be hit there
    diff = close & hit & (hg.tri != hb.tri)
    for i in np.nonzero(diff)[0]:
        assert slack64(o[i], d[i], tris[hg.tri[i]]) > -borderline
    # u, v describe the reported point
    tr = tris[hg.tri[hit]].astype(np.float64)
    p_bary = ((1 - hg.u[hit] - hg.v[hit])[:, None] * tr[:, 0] + hg.u[hit][:, None] * tr[:, 1]
              + hg.v[hit][:, None] * tr[:, 2])
    p_ray = o[hit].astype(np.float64) + hg.t[hit][:, None] * d[hit].astype(np.float64)
    scale = np.abs(tr).max() + np.abs(o).max()
    # t (so p_ray) errs as 1/cos at grazing angles
    cos = np.abs(np.einsum("ij,ij->i", unit(np.cross(tr[:, 1] - tr[:, 0], tr[:, 2] - tr[:, 0])),
                           unit(d[hit].astype(np.float64))))
    err = np.linalg.norm(p_bary - p_ray, axis=1)
    assert np.all(err < 2e-4 * scale * np.maximum(1.0, 1e-2 / np.maximum(cos, 1e-6)))


SCENES = {
    "soup": lambda: random_soup(300, seed=7),
    "icosphere": lambda: icosphere(2).triangles.astype(np.float32),
    "torus": lambda: torus_mesh().triangles.astype(np.float32),
}



def random_limits(n: int, num_tris: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-ray tmax (half unbounded, half uniform in [0, 3)) and skip ids (half -1)."""
    rng = np.random.default_rng(seed)
    tmax = np.where(rng.random(n) < 0.5, INF, rng.uniform(0.0, 3.0, n)).astype(np.float32)
    skip = np.where(rng.random(n) < 0.5, -1, rng.integers(0, num_tris, n))
    return tmax, skip



class _AllTrianglesTree:
    """Stand-in for trimesh's rtree index (rtree is not installed): every triangle is a
    candidate, so trimesh's own plane/barycentric ray test decides the hits."""

    def __init__(self, mesh):
        self.bounds = np.asarray(mesh.bounds, np.float64).reshape(-1)
        self.n = len(mesh.faces)

    def intersection(self, bounds):
        return range(self.n)
