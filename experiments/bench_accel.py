"""Benchmark of jaxpt.accel (grid build on the host, closest-hit throughput on the device).

Run from the repository root::

    .venv/bin/python experiments/bench_accel.py            # default (modest) sizes
    .venv/bin/python experiments/bench_accel.py --quick    # smaller, for a smoke run
    .venv/bin/python experiments/bench_accel.py --sweep    # density / schedule / crossover sweeps
    .venv/bin/python experiments/bench_accel.py --large bumpy,stadium,thin --rays 8192,65536

Default run: build time of a ~1.3M-triangle mesh (icosphere, subdivisions=8), then for the
36-triangle Cornell box and a >=100k-triangle torus: compile time and closest-hit rays/s for
coherent (pinhole camera) and incoherent (random origins inside the bounds, random directions)
rays, brute force vs grid where sensible, and the peak RSS. Timings are the best of
``--repeat`` runs after a warm-up; rays/s counts rays, not ray-triangle tests.

``--large``: the renderer-sized queries (R rays per call, as the path tracer's lanes) on
meshes of different character, each timed as a jitted call (like inside the renderer):

* ``bumpy``: the displaced icosphere of ``bench_render.py`` (subdivisions 7, 327,680
  triangles) under a light box (12 triangles): a uniform surface mesh;
* ``stadium``: the same on a 6x6 floor ("teapot in a stadium": the floor sets the grid box);
* ``thin``: a torus of 8192 x 16 sections (262,144 long thin triangles, 0.14 x 0.0008);

and three kinds of rays: ``camera`` (closest hit, the bench_render camera, random pixels),
``secondary`` (closest hit from random surface points, area-weighted, cosine-like directions,
skip = the start triangle) and ``shadow`` (any hit from the same points to the light, with
tmax). It only uses the public API, so it can time another version of ``jaxpt/accel`` (loaded
from a directory under a different package name), e.g. the one before the two-level grid::

    mkdir -p /tmp/jaxpt-old && git archive b5a4996 jaxpt | tar -x -C /tmp/jaxpt-old
    .venv/bin/python experiments/bench_accel.py --large bumpy --accel-dir /tmp/jaxpt-old/jaxpt/accel
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import os
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

from jaxpt.accel import TraversalConfig, any_hit, build_accel, closest_hit
from jaxpt.accel._grid_build import build_grid

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def cornell_triangles() -> np.ndarray:
    files = sorted(glob.glob(os.path.join(ROOT, "data", "cornell", "*.obj")))
    tris = [trimesh.load(f, force="mesh").triangles for f in files]
    return np.concatenate(tris).astype(np.float32)


def torus_triangles(major: int, minor: int) -> np.ndarray:
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35,
                               major_sections=major, minor_sections=minor)
    return m.triangles.astype(np.float32)


def camera_rays(tris: np.ndarray, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole rays (w*h, 3) looking at the scene centre from outside its bounds."""
    lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
    c, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
    eye = c + np.array([0.0, 0.15, 1.0]) * 1.4 * diag
    fwd = (c - eye) / np.linalg.norm(c - eye)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    t = np.tan(np.radians(20.0))
    u, v = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    d = fwd + ((2 * u - 1) * t)[..., None] * right + ((1 - 2 * v) * t * h / w)[..., None] * up
    d = d.reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.broadcast_to(eye, d.shape).astype(np.float32), d.astype(np.float32)


def cornell_camera_rays(w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference Cornell camera (eye (0,0,3.9), fov 39.3077 deg along x)."""
    t = np.tan(np.radians(39.3077) / 2)
    u, v = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    d = np.stack([(2 * u - 1) * t, (1 - 2 * v) * t * h / w, -np.ones_like(u)], -1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.broadcast_to([0.0, 0.0, 3.9], d.shape).astype(np.float32), d.astype(np.float32)


def random_rays(tris: np.ndarray, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
    o = rng.uniform(lo, hi, (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o.astype(np.float32), d.astype(np.float32)


def time_query(accel, o, d, repeat: int, fn=closest_hit) -> tuple[float, float, float]:
    """(compile_s, best_run_s, hit_fraction) for one jitted call on R rays."""
    o = jnp.asarray(o)
    d = jnp.asarray(d)
    r = o.shape[0]
    tm = jnp.full((r,), jnp.inf, jnp.float32)
    sk = jnp.full((r,), -1, jnp.int32)
    jax.clear_caches()
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(accel, o, d, tm, sk))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(accel, o, d, tm, sk))
        best = min(best, time.perf_counter() - t0)
    hits = out.tri >= 0 if hasattr(out, "tri") else out
    return max(first - best, 0.0), best, float(jnp.mean(hits))


def report(name: str, accel, o, d, repeat: int, fn=closest_hit) -> float:
    comp, run, hitf = time_query(accel, o, d, repeat, fn)
    r = len(o)
    extra = f"res={accel.res} K={accel.num_entries}" if accel.kind == "grid" else ""
    print(f"  {name:<34} {accel.kind:<10} R={r:>8}  compile {comp:6.2f} s  "
          f"{r / run / 1e6:7.3f} Mrays/s  hit {hitf:5.3f}  {extra}", flush=True)
    return r / run


# ---------------------------------------------------------------------------------------------
# --large: renderer-sized queries on meshes of different character


def bumpy_scene(subdivisions: int = 7, floor: float = 0.0) -> np.ndarray:
    """bench_render.large_scene's geometry: displaced icosphere + light box (+ floor)."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.6)
    v = np.asarray(sphere.vertices)
    v = v * (1.0 + 0.08 * np.sin(9 * v[:, 0]) * np.sin(11 * v[:, 1]) * np.sin(7 * v[:, 2]))[:, None]
    parts = [v[sphere.faces]]
    light = trimesh.creation.box(extents=(0.8, 0.02, 0.8))
    parts.append((np.asarray(light.vertices) + [0, 0.9, 0])[light.faces])
    if floor > 0:
        f = trimesh.creation.box(extents=(floor, 0.02, floor))
        parts.append((np.asarray(f.vertices) - [0, 0.7, 0])[f.faces])
    return np.concatenate(parts).astype(np.float32)


LARGE_SCENES = {
    "bumpy": lambda: bumpy_scene(),
    "stadium": lambda: bumpy_scene(floor=6.0),
    "thin": lambda: torus_triangles(8192, 16),
}


def large_queries(name: str, tris: np.ndarray, r: int, seed: int = 0) -> dict:
    """{query: (any_hit?, (origins, directions, tmax, skip))} for `--large`."""
    rng = np.random.default_rng(seed)
    t = tris.astype(np.float64)
    lo, hi = t.reshape(-1, 3).min(0), t.reshape(-1, 3).max(0)
    centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
    if name == "thin":
        eye, target, light_y = centre + np.array([0.0, 0.35, 1.0]) * 0.9 * diag, centre, hi[1] + 0.5 * (hi[1] - lo[1])
    else:  # the bench_render camera; the light box's lower face is at y = 0.89
        eye, target, light_y = np.array([0.0, 0.3, 1.9]), np.zeros(3), 0.89
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    tan = np.tan(np.radians(22.5))
    u, v = rng.random(r), rng.random(r)
    dc = fwd + ((2 * u - 1) * tan)[:, None] * right + ((1 - 2 * v) * tan)[:, None] * up
    dc /= np.linalg.norm(dc, axis=1, keepdims=True)
    oc = np.broadcast_to(eye, dc.shape)
    # surface points (area-weighted), offset along the outward normal
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    ids = rng.choice(len(t), r, p=area / area.sum())
    a, b = rng.random(r), rng.random(r)
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    p = t[ids, 0] + a[:, None] * (t[ids, 1] - t[ids, 0]) + b[:, None] * (t[ids, 2] - t[ids, 0])
    nrm = np.cross(t[ids, 1] - t[ids, 0], t[ids, 2] - t[ids, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm *= np.where(np.einsum("ij,ij->i", nrm, p - centre) < 0, -1.0, 1.0)[:, None]
    ds = rng.normal(size=(r, 3))
    ds = ds / np.linalg.norm(ds, axis=1, keepdims=True) + nrm
    ds /= np.linalg.norm(ds, axis=1, keepdims=True)
    os_ = p + 1e-5 * diag * nrm
    light = np.stack([rng.uniform(-0.3, 0.3, r), np.full(r, light_y), rng.uniform(-0.3, 0.3, r)], 1)
    dl = light - os_
    dist = np.linalg.norm(dl, axis=1)
    dl /= dist[:, None]
    inf = np.full(r, np.inf, np.float32)
    none = np.full(r, -1, np.int32)
    oc, dc, os_, ds, dl, tm = (np.asarray(x, np.float32) for x in (oc, dc, os_, ds, dl, dist * 0.999))
    return {"camera": (False, (oc, dc, inf, none)),
            "secondary": (False, (os_, ds, inf, ids.astype(np.int32))),
            "shadow": (True, (os_, dl, tm, ids.astype(np.int32)))}


def time_jitted(fn, accel, args, repeat: int) -> tuple[float, float, np.ndarray]:
    """(compile_s, best_run_s, result) of one AOT-compiled jitted call (no eager overhead)."""
    args = [jnp.asarray(x) for x in args]
    t0 = time.perf_counter()
    exe = jax.jit(lambda acc, *x: fn(acc, *x)).lower(accel, *args).compile()
    comp = time.perf_counter() - t0
    out = jax.block_until_ready(exe(accel, *args))
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(exe(accel, *args))
        best = min(best, time.perf_counter() - t0)
    return comp, best, np.asarray(out.tri >= 0 if hasattr(out, "tri") else out)


def load_accel(path: str):
    """The accel package in directory ``path`` (relative imports only), as ``accel_alt``."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(
        "accel_alt", os.path.join(path, "__init__.py"), submodule_search_locations=[path])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["accel_alt"] = mod
    spec.loader.exec_module(mod)
    return mod


def large(scenes: list[str], rays: list[int], repeat: int, accel_dir: str = "") -> None:
    mod = load_accel(accel_dir) if accel_dir else None
    build, closest, anyhit = ((mod.build_accel, mod.closest_hit, mod.any_hit) if mod else
                              (build_accel, closest_hit, any_hit))
    print(f"accel: {accel_dir or 'jaxpt.accel'}")
    print(f"{'scene':8s} {'query':10s} {'R':>6s} {'Mrays/s':>8s} {'ms':>7s} {'compile s':>9s} {'hit':>5s}")
    for name in scenes:
        tris = LARGE_SCENES[name]()
        t0 = time.perf_counter()
        acc = build(tris)
        build_s = time.perf_counter() - t0
        k2 = getattr(acc, "entry_tris", None)
        extra = (f" K2/N={(k2.shape[0] - 1) / len(tris):.2f} refined={getattr(acc, 'num_refined', 0)}"
                 f" sub_shift={getattr(acc, 'sub_shift', 0)}" if k2 is not None else "")
        print(f"# {name}: N={len(tris)} build {build_s:.1f} s res={acc.res} "
              f"K/N={acc.num_entries / len(tris):.2f}{extra}", flush=True)
        for r in rays:
            for q, (is_any, args) in large_queries(name, tris, r).items():
                comp, run, hit = time_jitted(anyhit if is_any else closest, acc, args, repeat)
                print(f"{name:8s} {q:10s} {r:6d} {r / run / 1e6:8.3f} {run * 1e3:7.1f} {comp:9.1f} "
                      f"{hit.mean():5.3f}", flush=True)
        del acc
    print(f"peak RSS {peak_rss_mb():.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--sweep", action="store_true", help="density / schedule / crossover sweeps")
    ap.add_argument("--build-subdiv", type=int, default=8, help="icosphere subdivisions (8: 1.3M)")
    ap.add_argument("--build-repeat", type=int, default=5, help="build_accel runs of the big mesh")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--large", default="", help="comma list of bumpy, stadium, thin (see docstring)")
    ap.add_argument("--rays", default="8192,65536", help="rays per call for --large")
    ap.add_argument("--accel-dir", default="", help="--large: time the accel package in this directory")
    args = ap.parse_args()
    if args.large:
        print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} cpu(s)")
        large(args.large.split(","), [int(x) for x in args.rays.split(",")], args.repeat, args.accel_dir)
        return
    q = args.quick
    n_inc = 65536 if q else 262144
    cam = (128, 128) if q else (256, 256)
    torus = (256, 128) if q else (512, 128)  # 65k / 131k triangles
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} cpu(s)")

    # ---- host build of a ~1M-triangle mesh
    sub = args.build_subdiv - (1 if q else 0)
    big = trimesh.creation.icosphere(subdivisions=sub).triangles.astype(np.float32)
    t0 = time.perf_counter()
    g = build_grid(big)
    tb = time.perf_counter() - t0
    print(f"grid build: icosphere({sub}) N={len(big)}: {tb:.2f} s  res={g.res} "
          f"K={len(g.cell_tris)} ({len(g.cell_tris) / len(big):.2f} refs/tri)  "
          f"peak RSS {peak_rss_mb():.0f} MB", flush=True)
    times = []
    for _ in range(args.build_repeat):
        acc_big = None  # the previous build's memory is free again (as in a fresh process)
        t0 = time.perf_counter()
        acc_big = build_accel(big, kind="grid")
        jax.block_until_ready(acc_big.cell_info)
        times.append(time.perf_counter() - t0)
    print(f"build_accel (incl. transfer): best {min(times):.2f} s, median {np.median(times):.2f} s "
          f"of {len(times)}", flush=True)
    o, d = random_rays(big, n_inc // 4)
    report("icosphere big, incoherent", acc_big, o, d, 1)
    del acc_big, big, g

    # ---- Cornell box (36 triangles)
    cb = cornell_triangles()
    print(f"Cornell box: N={len(cb)}")
    oc, dc = cornell_camera_rays(*cam)
    oi, di = random_rays(cb, n_inc)
    for kind in ("bruteforce", "grid"):
        acc = build_accel(cb, kind=kind)
        report("cornell, coherent (camera)", acc, oc, dc, args.repeat)
        report("cornell, incoherent", acc, oi, di, args.repeat)
    report("cornell, incoherent any_hit", build_accel(cb), oi, di, args.repeat, any_hit)

    # ---- >= 100k triangles
    tt = torus_triangles(*torus)
    print(f"torus: N={len(tt)}")
    acc = build_accel(tt, kind="grid")
    oc, dc = camera_rays(tt, *cam)
    oi, di = random_rays(tt, n_inc)
    report("torus, coherent (camera)", acc, oc, dc, args.repeat)
    report("torus, incoherent", acc, oi, di, args.repeat)
    report("torus, incoherent any_hit", acc, oi, di, args.repeat, any_hit)

    if args.sweep:
        sweep(tt, cb, n_inc, cam, args.repeat)
    print(f"peak RSS {peak_rss_mb():.0f} MB")


def sweep(tt, cb, n_inc, cam, repeat) -> None:
    oi, di = random_rays(tt, n_inc // 2)
    oc, dc = camera_rays(tt, *cam)
    print("sweep: grid density (torus)")
    for dens in (2.0, 4.0, 8.0, 16.0, 32.0):
        acc = build_accel(tt, kind="grid", density=dens)
        report(f"torus incoherent density={dens}", acc, oi, di, repeat)
        report(f"torus coherent density={dens}", acc, oc, dc, repeat)
    acc = build_accel(tt, kind="grid")
    names = ("ray_chunk", "stream_steps", "tail_shrink", "tail_tris_per_step")
    print("sweep: lanes / steps between refills / tail shrink / tail triangles per step (torus)")
    for cfg in ((4096, 8, 4, 4), (1024, 8, 4, 4), (2048, 8, 4, 4), (8192, 8, 4, 4),
                (4096, 4, 4, 4), (4096, 16, 4, 4), (4096, 8, 8, 4), (4096, 8, 4, 1)):
        tuned = dataclasses.replace(acc, traversal=TraversalConfig(**dict(zip(names, cfg, strict=True))))
        name = " ".join(f"{k}={v}" for k, v in zip(names, cfg, strict=True))
        report(f"inc {name}", tuned, oi, di, repeat)
        report(f"cam {name}", tuned, oc, dc, repeat)
    print("sweep: brute force vs grid crossover (incoherent rays)")
    rng = np.random.default_rng(0)
    scenes = [("cornell", cb)]
    scenes += [(f"icosphere({s})", trimesh.creation.icosphere(subdivisions=s).triangles) for s in (1, 2)]
    scenes += [(f"soup({n})", rng.uniform(-1, 1, (n, 1, 3)) + rng.normal(scale=0.3, size=(n, 3, 3)))
               for n in (64, 128, 256)]
    for name, m in scenes:
        m = np.asarray(m, np.float32)
        o, d = random_rays(m, n_inc // 2)
        for kind in ("bruteforce", "grid"):
            acc = build_accel(m, kind=kind)
            report(f"{name} N={len(m)}", acc, o, d, repeat)
            report(f"{name} N={len(m)} any_hit", acc, o, d, repeat, any_hit)


if __name__ == "__main__":
    main()
