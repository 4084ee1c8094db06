"""Benchmark of jaxpt.accel (grid build on the host, closest-hit throughput on the device).

Run from the repository root::

    .venv/bin/python experiments/bench_accel.py            # default (modest) sizes
    .venv/bin/python experiments/bench_accel.py --quick    # smaller, for a smoke run
    .venv/bin/python experiments/bench_accel.py --sweep    # density / chunk / crossover sweeps

Prints: build time of a ~1.3M-triangle mesh (icosphere, subdivisions=8), then for the
36-triangle Cornell box and a >=100k-triangle torus: compile time and closest-hit rays/s for
coherent (pinhole camera) and incoherent (random origins inside the bounds, random directions)
rays, brute force vs grid where sensible, and the peak RSS. Timings are the best of
``--repeat`` runs after a warm-up; rays/s counts rays, not ray-triangle tests.
"""

from __future__ import annotations

import argparse
import glob
import os
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

from jaxpt.accel import any_hit, build_accel, closest_hit
from jaxpt.accel import traverse as _traverse
from jaxpt.accel.grid_build import build_grid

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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--sweep", action="store_true", help="density / chunk / crossover sweeps")
    ap.add_argument("--build-subdiv", type=int, default=8, help="icosphere subdivisions (8: 1.3M)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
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
    t0 = time.perf_counter()
    acc_big = build_accel(big, kind="grid")
    print(f"build_accel (incl. transfer): {time.perf_counter() - t0:.2f} s", flush=True)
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
    for dens in (0.5, 1.0, 2.0, 4.0, 8.0):
        acc = build_accel(tt, kind="grid", density=dens)
        report(f"torus incoherent density={dens}", acc, oi, di, repeat)
        report(f"torus coherent density={dens}", acc, oc, dc, repeat)
    acc = build_accel(tt, kind="grid")
    saved = (_traverse.GRID_SCHEDULE, _traverse.RAY_CHUNK, _traverse.STREAM_STEPS,
             _traverse.TRIS_PER_STEP)
    print("sweep: grid schedule / lanes / steps between refills / triangles per step (torus)")
    for sched, lanes, steps, per in (("chunked", 4096, 8, 1), ("stream", 1024, 8, 1),
                                     ("stream", 2048, 8, 1), ("stream", 4096, 8, 1),
                                     ("stream", 8192, 8, 1), ("stream", 4096, 4, 1),
                                     ("stream", 4096, 16, 1), ("stream", 4096, 8, 2)):
        (_traverse.GRID_SCHEDULE, _traverse.RAY_CHUNK, _traverse.STREAM_STEPS,
         _traverse.TRIS_PER_STEP) = sched, lanes, steps, per
        name = f"{sched} lanes={lanes} steps={steps} tris/step={per}"
        report(f"inc {name}", acc, oi, di, repeat)
        report(f"cam {name}", acc, oc, dc, repeat)
    (_traverse.GRID_SCHEDULE, _traverse.RAY_CHUNK, _traverse.STREAM_STEPS,
     _traverse.TRIS_PER_STEP) = saved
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
