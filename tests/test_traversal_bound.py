"""The grid traversal's iteration bound, on meshes in the Cornell box (issue 11).

Every step of the traversal either moves to the next region or tests an entry of the current
region's list, so the steps of a ray are bounded by what it crosses. Here that bound is computed
independently of the traversal code: a float64 numpy walk over the fine lattice lists the
*units* (a top cell, or a sub-grid cell of a refined top cell) the ray's segment crosses up to
its closest hit (from brute force), and a ray may take at most one move per unit plus one test
per entry of every leaf unit, plus a small slack (the pipelined last step, round-off at
corners). The traversal code is only asked for its step counts (`traversal_steps`) and hits.

The rays include camera rays, rays that start on a triangle (with and without the skip id),
rays that graze the triangle they start on, rays in the planes of the lattice, shadow rays with
tmax, and the secondary ray of the spot scene that once spun for ~2^32 steps (an empty cell's
octant word read as an entry range).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.accel import GridConfig, Rays, build_accel, closest_hit, traversal_steps
from jaxpt.accel import _two_level as two_level
from jaxpt.camera import generate_rays

MESHES = Path(__file__).resolve().parents[1] / "data" / "meshes"
SLACK = 4
N_RAYS = 1024


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def triangles_of(accel) -> np.ndarray:
    t = np.asarray(accel.tris, np.float64).T
    v0, e1, e2 = t[:, 0:3], t[:, 3:6], t[:, 6:9]
    return np.stack([v0, v0 + e1, v0 + e2], axis=1)


def unit_tables(accel):
    """Per top cell (x-major flat index) its row (a, b) of cell_info, undoing the blocked layout."""
    nx, ny, nz = accel.res
    lb = accel.top_block
    x, y, z = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    nbx, nby = -(-nx // (1 << lb)), -(-ny // (1 << lb))
    m = (1 << lb) - 1
    brick = ((z >> lb) * nby + (y >> lb)) * nbx + (x >> lb)
    local = (((z & m) << lb) + (y & m) << lb) + (x & m)
    rows = np.asarray(accel.cell_info)[(brick << (3 * lb)) + local]  # (nx, ny, nz, 2)
    return rows, np.asarray(accel.sub_info)


def independent_bound(accel, o, d, t_end) -> np.ndarray:
    """Upper bound on the traversal steps of each ray over [grid entry, t_end] (float64)."""
    rows, sub = unit_tables(accel)
    lo = np.asarray(accel.grid_lo, np.float64)
    hi = np.asarray(accel.grid_hi, np.float64)
    sh = accel.sub_shift
    fres = np.asarray(accel.res) << sh
    fcs = (hi - lo) / fres
    out = np.zeros(len(o), np.int64)
    for i in range(len(o)):
        oi, di = o[i].astype(np.float64), d[i].astype(np.float64)
        if not np.any(di):  # zero-length padding rays miss without a step
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = np.where(di != 0, (lo - oi) / di, -np.inf)
            t1 = np.where(di != 0, (hi - oi) / di, np.inf)
        inside = (oi >= lo) & (oi <= hi)
        t_in = max(0.0, np.max(np.where(di != 0, np.minimum(t0, t1), np.where(inside, -np.inf, np.inf))))
        t_out = min(t_end[i], np.min(np.where(di != 0, np.maximum(t0, t1), np.where(inside, np.inf, -np.inf))))
        if not t_in <= t_out:
            continue
        ts = [np.array([t_in, t_out])]
        for a in range(3):
            if di[a] == 0:
                continue
            planes = lo[a] + np.arange(fres[a] + 1) * fcs[a]
            tp = (planes - oi[a]) / di[a]
            ts.append(tp[(tp > t_in) & (tp < t_out)])
        ts = np.unique(np.concatenate(ts))
        mids = 0.5 * (ts[:-1] + ts[1:]) if len(ts) > 1 else ts
        cells = np.floor((oi[None, :] + mids[:, None] * di[None, :] - lo) / fcs).astype(np.int64)
        cells = np.clip(cells, 0, fres - 1)
        top = cells >> sh
        a, b = rows[top[:, 0], top[:, 1], top[:, 2]].T
        # unit key: the top cell, or (for refined top cells) -1 - the sub-grid row
        key = (top[:, 0] * fres[1] + top[:, 1]) * fres[2] + top[:, 2]
        count = b
        refined = b <= two_level.REFINED
        if refined.any():
            lg = np.where(refined, two_level.REFINED - b, 0)
            loc = (cells & ((1 << sh) - 1)) >> (sh - lg)[:, None]
            m = 1 << lg
            srow = np.where(refined, a + loc[:, 0] + m * (loc[:, 1] + m * loc[:, 2]), 0)
            key = np.where(refined, -1 - srow, key)
            count = np.where(refined, sub[srow, 1], b)
        _, first = np.unique(key, return_index=True)  # each unit counted once
        out[i] = len(first) + int(np.maximum(count[first], 0).sum()) + SLACK
    return out


def scene_rays(scene, rng: np.random.Generator, n: int):
    """Camera rays, rays starting on hit triangles (skip id or none, random and grazing
    directions), axis-aligned rays in lattice planes, and shadow rays to the light; padded
    with zero-length rays (which miss) to a multiple of 4096 rays, so shapes are shared."""
    acc = scene.accel
    cam = scene.camera
    pix = rng.integers(0, cam.num_pixels, n).astype(np.int32)
    o, d = generate_rays(cam, jnp.asarray(pix), jnp.asarray(rng.random((n, 5)), jnp.float32))
    o, d = np.asarray(o), np.asarray(d)
    brute = build_accel(triangles_of(acc), kind="bruteforce")
    h = closest_hit(brute, Rays.make(o, d))
    t, tri = np.asarray(h.t), np.asarray(h.tri)
    ok = tri >= 0
    p = (o + np.where(ok, t, 0.0)[:, None] * d)[ok]
    tri = tri[ok]
    normals = np.asarray(scene.normals)[tri]
    m = len(p)
    rays = [(o, d, np.full(n, np.inf), np.full(n, -1))]
    rays.append((p, unit(rng.normal(size=(m, 3))), np.full(m, np.inf), tri))          # from the surface
    rays.append((p, unit(rng.normal(size=(m, 3))), np.full(m, np.inf), np.full(m, -1)))  # no skip id
    tangent = unit(np.cross(normals, rng.normal(size=(m, 3))))
    rays.append((p, unit(tangent + 1e-4 * normals), np.full(m, np.inf), tri))        # grazing
    lo = np.asarray(acc.grid_lo, np.float64)
    cs = (np.asarray(acc.grid_hi, np.float64) - lo) / (np.asarray(acc.res) << acc.sub_shift)
    k = n // 4
    axis = rng.integers(0, 3, k)
    ol = lo + rng.integers(1, 8, (k, 3)) * cs * (np.asarray(acc.res) << acc.sub_shift) / 8  # on lattice planes
    dl = np.zeros((k, 3))
    dl[np.arange(k), axis] = rng.choice([-1.0, 1.0], k)
    rays.append((ol, dl, np.full(k, np.inf), np.full(k, -1)))
    light = np.asarray(scene.lights.v0)[0] + 0.5 * (np.asarray(scene.lights.e1)[0] + np.asarray(scene.lights.e2)[0])
    sd = light - p
    rays.append((p + 1e-4 * normals, sd, np.full(m, 0.999), tri))                      # shadow rays
    cat = [np.concatenate([r[j] for r in rays]) for j in range(4)]
    pad = -len(cat[0]) % 4096
    cat = [np.concatenate([c, np.full((pad,) + c.shape[1:], fill, c.dtype)])
           for c, fill in zip(cat, (0.0, 0.0, np.inf, -1), strict=True)]
    return (cat[0].astype(np.float32), cat[1].astype(np.float32), cat[2].astype(np.float32),
            cat[3].astype(np.int32))


def check_bound(accel, o, d, tmax, skip):
    """Steps within the independent bound, and the hits equal brute force's."""
    brute = build_accel(triangles_of(accel), kind="bruteforce")
    rays = Rays.make(o, d, tmax, skip)
    ref = closest_hit(brute, rays)
    steps, got = traversal_steps(accel, rays)
    steps = np.asarray(steps)
    np.testing.assert_allclose(np.asarray(got.t), np.asarray(ref.t), rtol=1e-5, atol=1e-6)
    assert not np.asarray(got.exceeded).any()
    t_end = np.minimum(np.asarray(ref.t, np.float64), tmax)
    bound = independent_bound(accel, o, d, t_end)
    worst = int(np.argmax(steps - bound))
    assert (steps <= bound).all(), (
        f"{int((steps > bound).sum())} of {len(steps)} rays take more steps than they cross; worst ray "
        f"{worst}: {steps[worst]} steps, bound {bound[worst]}, o={o[worst].tolist()}, d={d[worst].tolist()}")
    assert (steps <= accel.max_steps).all()
    return steps, bound


class _MeshScenes(dict):
    """The mesh scenes on the grid, each loaded when first asked for."""

    def __missing__(self, name: str):
        self[name] = jaxpt.load_scene(MESHES / f"{name}_cornell.json", accel_kind="grid")
        return self[name]


@pytest.fixture(scope="module")
def mesh_scenes():
    return _MeshScenes()


# spot and homer (sub-grids) by default; cow and teapot, the same code paths, with -m heavy
@pytest.mark.parametrize("name", ["spot", "homer", *(pytest.param(n, marks=pytest.mark.heavy) for n in ("cow", "teapot"))])
def test_steps_within_independent_bound(mesh_scenes, name):
    scene = mesh_scenes[name]
    o, d, tmax, skip = scene_rays(scene, np.random.default_rng(11), N_RAYS)
    steps, bound = check_bound(scene.accel, o, d, tmax, skip)
    assert steps.mean() < 0.5 * bound.mean()  # the skip distances do skip


def test_homer_has_subgrids(mesh_scenes):
    """The sub-grids for dense cells are exercised in a mesh in a box (homer's head)."""
    assert mesh_scenes["homer"].accel.num_refined > 0


def test_entry_budget_on_mesh_in_box(mesh_scenes):
    """A tight entry budget coarsens the top grid (as for long thin triangles); the bound holds."""
    scene = mesh_scenes["spot"]
    tris = triangles_of(scene.accel)
    acc = build_accel(tris, kind="grid", grid=GridConfig(entry_budget_per_tri=2.5))
    assert np.prod(acc.res) < 0.5 * np.prod(scene.accel.res)
    o, d, tmax, skip = scene_rays(scene, np.random.default_rng(12), N_RAYS // 2)
    check_bound(acc, o, d, tmax, skip)


def test_the_ray_that_spun(mesh_scenes):
    """The secondary ray of the spot scene (from the green wall, triangle 8) that entered an empty
    cell whose octant word was 2^31 - 1 and then tested ~2^32 'entries'."""
    o = np.array([[0.9999653, 0.48951516, 0.59026515]], np.float32)
    d = np.array([[-0.720152, -0.68110764, 0.13218723]], np.float32)
    tmax = np.array([np.inf], np.float32)
    skip = np.array([8], np.int32)
    steps, _ = check_bound(mesh_scenes["spot"].accel, o, d, tmax, skip)
    assert steps[0] < 200


def test_step_bound_flags_and_poisons(mesh_scenes):
    """A ray stopped by the bound is flagged (Hit.exceeded), and a render with such rays raises
    instead of returning an image (the bound is forced down to 3 steps here)."""
    scene = mesh_scenes["spot"]
    tiny = dataclasses.replace(scene.accel, max_steps=3)
    o, d, tmax, skip = scene_rays(scene, np.random.default_rng(13), 256)
    h = closest_hit(tiny, Rays.make(o, d, tmax, skip))
    assert np.asarray(h.exceeded).any()
    assert (np.asarray(h.tri)[np.asarray(h.exceeded)] == -1).all()
    import equinox as eqx

    small = eqx.tree_at(lambda s: s.accel, scene, tiny).with_settings(width=8, height=8, max_depth=2)
    with pytest.raises(jaxpt.TraversalBoundError, match="traversal bound of 3 steps"):
        jaxpt.render(small, spp=1, progress=False)
