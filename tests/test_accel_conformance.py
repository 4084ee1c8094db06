"""The traversal contract (`jaxpt.accel._interface`), checked on every registered backend.

Each backend is compared with brute force and with independent references (a float64 numpy
Möller–Trumbore and trimesh's own ray–triangle code, `accel_helpers`): random rays inside and
outside the scene, axis-parallel and grazing rays, rays aimed at vertices and edges (shared
edges of closed meshes must not leak), rays that start on a triangle, ``tmax`` and ``skip``,
inactive lanes, invalid rays, and the JAX transformations a renderer puts queries under.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpt.accel import REGISTRY, Rays, any_hit, build_accel, closest_hit
from tests.accel_helpers import (
    INF,
    SCENES,
    _AllTrianglesTree,
    assert_same_hits,
    icosphere,
    make_rays,
    np_mt64,
    query,
    random_limits,
    random_soup,
    slack64,
    torus_mesh,
    unit,
)

KINDS = list(REGISTRY)


def rare(kind: str) -> float:
    """The fraction of rays on which a backend may disagree with brute force at a borderline hit
    (`assert_same_hits`). The JAX backends evaluate brute force's own float32 formula (0.5 %);
    Embree's watertight test differs from it within round-off of every edge, and `make_rays` aims
    2 in 7 of its rays exactly at a vertex or an edge midpoint (measured: 1.6 % on the soup)."""
    return 0.03 if kind == "embree" else 0.005


def backend(kind: str):
    """Skip a backend that cannot run here (the Embree engine without its native part; see
    `test_the_cpu_engine_is_installed`, which fails instead)."""
    reason = REGISTRY[kind].unavailable()
    if reason is not None:
        pytest.skip(f"{kind}: {reason}")
    return kind


def test_the_cpu_engine_is_installed():
    """The CPU engine loads in this install (a build without it is legal, but must be asked
    for: JAXPT_NO_NATIVE=1 at install and test time), and ``auto`` picks it for scenes of any size."""
    if os.environ.get("JAXPT_NO_NATIVE", "") in ("1", "true", "yes"):
        pytest.skip("JAXPT_NO_NATIVE is set")
    assert REGISTRY["embree"].unavailable() is None, REGISTRY["embree"].unavailable()
    assert build_accel(random_soup(500, 0)).name == build_accel(random_soup(20, 0)).name == "embree"


@pytest.mark.parametrize("scene", list(SCENES))
@pytest.mark.parametrize("kind", KINDS)
def test_equals_bruteforce(kind, scene):
    tris = SCENES[scene]()
    acc = build_accel(tris, kind=backend(kind))
    brute = build_accel(tris, kind="bruteforce")
    o, d = make_rays(tris, build_accel(tris, kind="grid"), 2500, seed=11)
    tmax, skip = random_limits(len(o), len(tris), seed=4)
    for t, s in ((None, None), (tmax, skip)):
        ha, hb = query(acc, o, d, t, s, pad_to=16384), query(brute, o, d, t, s, pad_to=16384)
        assert hb.tri.min() == -1 and (hb.tri >= 0).mean() > 0.2, "test rays must hit and miss"
        assert_same_hits(ha, hb, tris, o, d, rare=rare(kind))
        if s is not None:
            assert np.all(ha.t[ha.tri >= 0] < t[ha.tri >= 0])
            assert not np.any((ha.tri == s) & (s >= 0))


@pytest.mark.parametrize("kind", KINDS)
def test_agrees_with_trimesh(kind):
    from trimesh.ray.ray_triangle import ray_triangle_id

    backend(kind)
    rng = np.random.default_rng(4)
    for mesh in (icosphere(2), torus_mesh()):
        tris = mesh.triangles.astype(np.float32)
        n = 1000
        o = unit(rng.normal(size=(n, 3))) * 3.0
        target = rng.uniform(mesh.bounds[0], mesh.bounds[1], (n, 3))
        d = unit(target - o)
        o, d = o.astype(np.float32), d.astype(np.float32)
        _, iray, loc = ray_triangle_id(tris.astype(np.float64), o.astype(np.float64), d.astype(np.float64),
                                       tree=_AllTrianglesTree(mesh), multiple_hits=True)
        dist = np.einsum("ij,ij->i", loc - o[iray], d[iray])
        ref_t = np.full(n, INF)
        np.minimum.at(ref_t, iray, dist)
        _, _, margin = np_mt64(o, d, tris)
        clear = np.abs(margin) > 1e-5  # away from silhouettes, where float32 may legally differ
        assert clear.mean() > 0.98
        h = query(build_accel(tris, kind=kind), o, d, pad_to=16384)
        hit = h.tri >= 0
        assert np.array_equal(hit[clear], np.isfinite(ref_t)[clear]), kind
        both = hit & np.isfinite(ref_t)
        np.testing.assert_allclose(h.t[both], ref_t[both], rtol=1e-5, atol=1e-5)
        assert 0.2 < hit.mean() < 0.95


@pytest.mark.parametrize("kind", ["grid", "embree"])
def test_one_million_rays_through_shared_edges(kind):
    """>= 1M rays from inside a closed icosphere all hit (no ray leaks through a shared edge or
    vertex), at the right distance (a float64 reference on a subset); rays from outside aimed at
    the centre all hit too."""
    mesh = icosphere(3)
    tris = mesh.triangles.astype(np.float32)
    rng = np.random.default_rng(9)
    n = 1 << 20
    o = (unit(rng.normal(size=(n, 3))) * rng.uniform(0, 0.9, (n, 1)) ** (1 / 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    acc = build_accel(tris, kind=backend(kind))
    h = query(acc, o, d)
    assert np.all(h.tri >= 0), f"{np.sum(h.tri < 0)} rays leaked out of a closed mesh"
    assert np.all(np.isfinite(h.t)) and not np.any(np.isnan(h.u))
    sub = rng.choice(n, 3000, replace=False)
    t64, i64, _ = np_mt64(o[sub], d[sub], tris)
    assert np.all(i64 >= 0)
    np.testing.assert_allclose(h.t[sub], t64, rtol=1e-5, atol=1e-6)
    assert np.mean(h.tri[sub] == i64) > 0.995
    p = o + h.t[:, None] * d  # the hit point lies on the unit sphere's inscribed polyhedron
    r = np.linalg.norm(p, axis=1)
    assert r.min() > 0.98 and r.max() < 1.0 + 1e-5
    assert query(acc, o, d, fn=any_hit).all()
    oo = (unit(rng.normal(size=(n, 3))) * rng.uniform(1.05, 4.0, (n, 1))).astype(np.float32)
    dd = (rng.normal(scale=0.02, size=(n, 3)) - oo).astype(np.float32)
    ho = query(acc, oo, dd)
    assert np.all(ho.tri >= 0), f"{np.sum(ho.tri < 0)} rays missed"


def test_bruteforce_shared_edges():
    """Brute force on a small closed mesh: rays from inside its inscribed ball all hit."""
    small = icosphere(1).triangles.astype(np.float32)
    rng = np.random.default_rng(9)
    n = 1 << 16
    o = (unit(rng.normal(size=(n, 3))) * rng.uniform(0, 0.7, (n, 1))).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    assert np.all(query(build_accel(small, kind="bruteforce"), o, d).tri >= 0)


@pytest.mark.parametrize("kind", KINDS)
def test_grazing_rays(kind):
    """Rays at grazing angles to the surfaces of a closed mesh (direction nearly in the plane of
    the triangle they aim at): the same hits as brute force, up to borderline ties."""
    tris = SCENES["icosphere"]()
    acc = build_accel(tris, kind=backend(kind))
    rng = np.random.default_rng(21)
    n = 4000
    sel = rng.integers(0, len(tris), n)
    t = tris[sel].astype(np.float64)
    normal = unit(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]))
    target = (t * rng.dirichlet([1, 1, 1], n)[:, :, None]).sum(1)
    along = unit(np.cross(normal, rng.normal(size=(n, 3))))
    tilt = rng.choice([-1, 1], n)[:, None] * 10.0 ** rng.uniform(-5, -2, (n, 1))
    d = unit(along + tilt * normal)
    o = target - 0.5 * d
    o, d = o.astype(np.float32), d.astype(np.float32)
    ha, hb = query(acc, o, d, pad_to=16384), query(build_accel(tris, kind="bruteforce"), o, d, pad_to=16384)
    assert (hb.tri >= 0).mean() > 0.5
    assert_same_hits(ha, hb, tris, o, d, rare=rare(kind))


@pytest.mark.parametrize("kind", KINDS)
def test_rays_that_start_on_a_triangle(kind):
    """A ray leaving a point on triangle k with skip = k never reports k, whichever side it
    leaves to, and finds what brute force finds; t = 0 is never a hit."""
    tris = SCENES["torus"]()
    acc = build_accel(tris, kind=backend(kind))
    rng = np.random.default_rng(5)
    n = 4000
    sel = rng.integers(0, len(tris), n).astype(np.int32)
    t = tris[sel].astype(np.float64)
    o = (t * rng.dirichlet([1, 1, 1], n)[:, :, None]).sum(1).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    ha = query(acc, o, d, skip=sel, pad_to=16384)
    hb = query(build_accel(tris, kind="bruteforce"), o, d, skip=sel, pad_to=16384)
    assert not np.any(ha.tri == sel)
    assert np.all(ha.t[ha.tri >= 0] > 0)
    assert_same_hits(ha, hb, tris, o, d, rare=rare(kind))
    occluded = query(acc, o, d, np.full(n, 1e-7, np.float32), sel, fn=any_hit, pad_to=16384)
    assert occluded.mean() < 0.01  # nothing else lies within 1e-7 of a point on the surface


@pytest.mark.parametrize("kind", KINDS)
def test_any_hit_agrees_with_closest_hit(kind):
    tris = SCENES["soup"]()
    rng = np.random.default_rng(1)
    acc = build_accel(tris, kind=backend(kind))
    o, d = make_rays(tris, build_accel(tris, kind="grid"), 2000, seed=3)
    r = len(o)
    tmax = rng.uniform(0.0, 2.5, r).astype(np.float32)
    tmax[::7] = INF
    skip = np.where(rng.random(r) < 0.3, rng.integers(0, len(tris), r), -1).astype(np.int32)
    h = query(acc, o, d, None, skip, pad_to=16384)
    occ = query(acc, o, d, tmax, skip, fn=any_hit, pad_to=16384)
    expect = (h.tri >= 0) & (h.t < tmax)
    with np.errstate(invalid="ignore"):
        clear = ~(np.abs(h.t - tmax) <= 1e-5 * np.maximum(1, tmax))
    # the two queries are evaluated differently: a hit within float32 round-off of a triangle
    # boundary may count for one and not the other (see assert_same_hits)
    bad = np.nonzero(clear & (occ != expect))[0]
    assert len(bad) <= max(2, 0.005 * r), f"{kind}: {len(bad)} disagreements"
    for i in bad:
        cand = np.nonzero(np.arange(len(tris)) != skip[i])[0]
        t64 = np.array([np_mt64(o[i:i + 1], d[i:i + 1], tris[j:j + 1], eps=2e-5)[0][0] for j in cand])
        border = [abs(slack64(o[i], d[i], tris[j])) < 2e-5 for j in cand[t64 < tmax[i]]]
        assert any(border), f"{kind}: ray {i} disagrees without a borderline hit"
    assert 0.1 < expect.mean() < 0.9


@pytest.mark.parametrize("kind", KINDS)
def test_skip_tmax_and_self_intersection(kind):
    # two parallel quads z = 0 and z = 1 (4 triangles) plus filler above the brute-force size
    quad = lambda z: [[[-1, -1, z], [1, -1, z], [1, 1, z]], [[-1, -1, z], [1, 1, z], [-1, 1, z]]]
    tris = np.array(quad(0.0) + quad(1.0), np.float32)
    tris = np.concatenate([tris, random_soup(200, 0, 0.05) + np.float32(5.0)])
    acc = build_accel(tris, kind=backend(kind))
    o = np.array([[0.3, 0.2, 0.0]] * 4 + [[0.3, 0.2, -1.0]] * 2, np.float32)
    d = np.array([[0, 0, 1.0]] * 4 + [[0, 0, 2.0]] * 2, np.float32)
    tmax = np.array([INF, INF, 0.99, 1.01, INF, 0.49], np.float32)
    skip = np.array([0, -1, 0, 0, 2, -1], np.int32)
    h = query(acc, o, d, tmax, skip)
    # (0.3, 0.2) lies in the first triangle of each quad: tri 0 at z = 0, tri 2 at z = 1
    assert h.tri[0] == 2 and h.t[0] == pytest.approx(1.0)   # skips its own triangle
    assert h.tri[1] == 2 and h.t[1] == pytest.approx(1.0)   # t = 0 is not a hit
    assert h.tri[2] == -1                                   # beyond tmax
    assert h.tri[3] == 2                                    # within tmax
    assert h.tri[4] == 0 and h.t[4] == pytest.approx(0.5)   # t in units of |d|
    assert h.tri[5] == -1
    assert h.u[4] + h.v[4] <= 1 and min(h.u[4], h.v[4]) >= 0
    # any hit: a triangle at t = 0.5 blocks a ray with tmax just above, not one just below
    below = query(acc, o[4:5], d[4:5], np.float32([0.4999]), fn=any_hit)
    beyond = query(acc, o[4:5], d[4:5], np.float32([0.5001]), fn=any_hit)
    assert not below[0] and beyond[0]


@pytest.mark.parametrize("kind", KINDS)
def test_inactive_lanes(kind):
    """Inactive lanes miss and are never blocked; the active lanes get what a query of them
    alone gets."""
    tris = SCENES["torus"]()
    acc = build_accel(tris, kind=backend(kind))
    o, d = make_rays(tris, build_accel(tris, kind="grid"), 1500, seed=8)
    active = np.random.default_rng(3).random(len(o)) < 0.6
    h_all = query(acc, o, d, pad_to=16384)
    h = query(acc, o, d, active=active, pad_to=16384)
    assert np.all(h.tri[~active] == -1) and np.all(np.isinf(h.t[~active]))
    assert np.all(h.u[~active] == 0) and np.all(h.v[~active] == 0)
    np.testing.assert_array_equal(h.tri[active], h_all.tri[active])
    np.testing.assert_array_equal(h.t[active], h_all.t[active])
    blocked = query(acc, o, d, fn=any_hit, active=active, pad_to=16384)
    assert not blocked[~active].any()
    np.testing.assert_array_equal(blocked[active], query(acc, o, d, fn=any_hit, pad_to=16384)[active])


@pytest.mark.parametrize("kind", KINDS)
def test_degenerate_triangles_and_invalid_rays(kind):
    rng = np.random.default_rng(6)
    good = random_soup(160, 1)
    a = rng.normal(size=(40, 3))
    b = rng.normal(size=(40, 3))
    collinear = np.stack([a, b, 0.3 * a + 0.7 * b], 1)
    point = np.repeat(a[:, None], 3, 1)
    tris = np.concatenate([good, collinear, point]).astype(np.float32)
    degen = np.arange(len(tris)) >= len(good)
    acc = build_accel(tris, kind=backend(kind))
    # aim at points on the degenerate triangles (and at the good ones)
    target = np.concatenate([tris[:, 0], 0.5 * (tris[:, 0] + tris[:, 1])]).astype(np.float64)
    o = rng.normal(size=(len(target), 3)) * 3
    d = target - o
    h = query(acc, o, d)
    assert not np.any(degen[h.tri[h.tri >= 0]]), "degenerate triangles must never be hit"
    assert np.all(np.isfinite(h.u)) and np.all(np.isfinite(h.v)) and not np.any(np.isnan(h.t))
    # all-degenerate scene: builds, never hits
    acc0 = build_accel(np.concatenate([collinear, point]).astype(np.float32), kind=kind)
    h0 = query(acc0, o, d)
    assert np.all(h0.tri == -1) and np.all(np.isinf(h0.t))
    # zero-length, NaN and inf rays miss without NaN output
    o2 = np.array([[0, 0, 0], [np.nan, 0, 0], [0, 0, 0], [0, 0, 0]], np.float32)
    d2 = np.array([[0, 0, 0], [1, 0, 0], [np.inf, 0, 0], [np.nan, 1, 0]], np.float32)
    h2 = query(acc, o2, d2)
    assert np.all(h2.tri == -1) and np.all(np.isinf(h2.t)) and not np.any(np.isnan(h2.u))
    assert not query(acc, o2, d2, fn=any_hit).any()


@pytest.mark.parametrize("kind", KINDS)
def test_transformations(kind):
    """The same hits under jit, vmap, a while_loop body, a cond branch and shard_map."""
    from jax.sharding import Mesh, PartitionSpec

    tris = icosphere(2).triangles.astype(np.float32)
    acc = build_accel(tris, kind=backend(kind))
    rng = np.random.default_rng(2)
    o = jnp.asarray(rng.uniform(-0.5, 0.5, (4, 64, 3)), jnp.float32)
    d = jnp.asarray(rng.normal(size=(4, 64, 3)), jnp.float32)
    flat = Rays.make(o.reshape(-1, 3), d.reshape(-1, 3))
    ref = closest_hit(acc, flat)
    ref_tri = np.asarray(ref.tri)

    hv = jax.jit(jax.vmap(lambda a, r: closest_hit(a, r), in_axes=(None, 0)))(acc, Rays.make(o, d))
    np.testing.assert_array_equal(np.asarray(hv.tri).reshape(-1), ref_tri)
    np.testing.assert_allclose(np.asarray(hv.t).reshape(-1), np.asarray(ref.t), rtol=1e-6)
    av = jax.vmap(lambda r: any_hit(acc, r))(Rays.make(o, d))
    assert av.shape == (4, 64) and bool(av.all())

    def walk(acc, rays):  # a while_loop whose body queries, as the path integrators do
        def body(c):
            i, acc_tri = c
            return i + 1, acc_tri + closest_hit(acc, rays).tri
        return jax.lax.while_loop(lambda c: c[0] < 3, body, (0, jnp.zeros_like(rays.skip)))[1]

    np.testing.assert_array_equal(np.asarray(jax.jit(walk)(acc, flat)), 3 * ref_tri)
    branch = jax.jit(lambda p, acc, r: jax.lax.cond(p, lambda: closest_hit(acc, r).tri,
                                                    lambda: jnp.full_like(r.skip, -7)))
    np.testing.assert_array_equal(np.asarray(branch(True, acc, flat)), ref_tri)
    assert np.all(np.asarray(branch(False, acc, flat)) == -7)

    mesh = Mesh(np.array(jax.devices()[:1]), ("rays",))  # as the render driver runs it (check_vma off)
    sharded = jax.jit(jax.shard_map(lambda r: closest_hit(acc, r).tri, mesh=mesh, in_specs=(PartitionSpec("rays"),),
                                    out_specs=PartitionSpec("rays"), check_vma=False))
    np.testing.assert_array_equal(np.asarray(sharded(flat)), ref_tri)


@pytest.mark.parametrize("kind", KINDS)
def test_autodiff_transforms_pass_through(kind):
    """closest_hit / any_hit inside jax.grad / jax.jvp: geometry is not differentiated, the
    caller's arithmetic with a differentiated variable is."""
    tris = icosphere(1).triangles.astype(np.float32)
    acc = build_accel(tris, kind=backend(kind))
    rng = np.random.default_rng(0)
    o0 = jnp.asarray(rng.uniform(-0.3, 0.3, (32, 3)), jnp.float32)
    d = jnp.asarray(rng.normal(size=(32, 3)), jnp.float32)

    def f(theta):
        o = o0 * theta  # the query inputs themselves depend on theta (gradient is stopped)
        h = closest_hit(acc, Rays.make(o, d))
        vis = any_hit(acc, Rays.make(o, d, h.t * 1.5))
        return jnp.sum(h.t * theta ** 2 + h.u * theta) + jnp.sum(jnp.where(vis, theta, 0.0))

    theta = jnp.float32(1.3)
    h = closest_hit(acc, Rays.make(o0 * theta, d))
    vis = any_hit(acc, Rays.make(o0 * theta, d, h.t * 1.5))
    assert bool(vis.all())
    expect = float(jnp.sum(2 * theta * h.t + h.u) + jnp.sum(vis.astype(jnp.float32)))
    g = jax.grad(f)(theta)
    _, tangent = jax.jvp(f, (theta,), (jnp.float32(1.0),))
    assert np.isfinite(float(g))
    assert float(g) == pytest.approx(expect, rel=1e-5)
    assert float(tangent) == pytest.approx(expect, rel=1e-5)


def _run(code: str, env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True, text=True,
                          env={**os.environ, **env}, timeout=300, check=False)


def test_persistent_compilation_cache_holds_no_stale_scene(tmp_path):
    """A program loaded from JAX's persistent cache in a fresh process queries that process's
    BVH: the scene id is a runtime operand, never a constant of the compiled program."""
    backend("embree")
    code = """
        import sys, numpy as np, jax
        jax.config.update("jax_compilation_cache_dir", sys.argv[1])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        import trimesh
        from jaxpt.accel import Rays, build_accel, closest_hit
        rng = np.random.default_rng(0)
        if "--decoy" in sys.argv:  # takes scene id 1
            decoy = build_accel(np.random.default_rng(1).normal(size=(300, 3, 3)).astype(np.float32), kind="embree")
        tris = trimesh.creation.icosphere(2).triangles.astype(np.float32)
        acc = build_accel(tris, kind="embree")
        o = rng.uniform(-0.3, 0.3, (256, 3)).astype(np.float32)
        d = rng.normal(size=(256, 3)).astype(np.float32)
        h = closest_hit(acc, Rays.make(o, d))
        print(int((np.asarray(h.tri) >= 0).sum()), int(np.asarray(h.tri).sum()))
    """
    cache = str(tmp_path / "cache")
    first = _run(code, {}, cache)  # a fresh process: compiles, the sphere has scene id 1
    second = _run(code, {}, cache, "--decoy")  # another: the cached program, the sphere has id 2
    assert first.returncode == 0 and second.returncode == 0, first.stderr[-2000:] + second.stderr[-2000:]
    assert any((tmp_path / "cache").iterdir()), "nothing was cached"
    assert first.stdout.split()[0] == "256" and first.stdout == second.stdout


def test_missing_engine_falls_back_to_the_grid_with_one_warning():
    """Where Embree cannot be loaded, ``auto`` builds the JAX grid and warns once per process;
    asking for ``embree`` by name is a one-line error naming the reason."""
    code = """
        import warnings, numpy as np
        from jaxpt.accel import build_accel
        tris = np.random.default_rng(0).normal(size=(500, 3, 3)).astype(np.float32)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            names = [build_accel(tris).name for _ in range(2)]
        print(names, len(caught))
        print(caught[0].message)
        try:
            build_accel(tris, kind="embree")
        except ValueError as exc:
            print("error:", exc)
    """
    out = _run(code, {"JAXPT_EMBREE_LIBRARY": "/nonexistent/libembree4.so"})
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert lines[0] == "['grid', 'grid'] 1"
    assert "Embree CPU engine is unavailable" in lines[1] and "/nonexistent/libembree4.so" in lines[1]
    assert lines[2].startswith("error: accel 'embree' is unavailable: ") and "nonexistent" in lines[2]
