"""Which CPU engine answers jaxpt's ray queries: the candidates measured in one run on the same rays.

For each scene (the four meshes in the Cornell box and a 100k+ triangle scan) and each ray set
(coherent camera rays and incoherent random rays, ``--rays`` per query), the closest-hit rays/s of:

* ``ffi-embree``: Embree 4 through jaxpt's XLA FFI handler (the ``embree`` backend), from jit;
* ``callback-embreex``: ``jax.pure_callback`` into embreex's ``EmbreeScene.run`` from jit, with the
  BVH built once and kept host-side (only the rays cross the callback);
* ``jnp-grid``: the JAX uniform grid (the ``grid`` backend), from jit;
* ``embreex-alone``: embreex called directly from Python (one thread), no JAX at all.

Each engine is also timed on a small query (``--small`` rays: the renderer's lane count) to show
the per-call overhead, and its first call (compile, or BVH build) is printed. Run from the
repository root::

    python experiments/bench_engines.py
    python experiments/bench_engines.py --scenes spot,scan --rays 65536 --small 8192
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from bench_meshes import load, scene_paths
from bench_peers import load_embree, random_rays
from bench_textures import timed

import jaxpt
from jaxpt.accel import Rays, build_accel, closest_hit
from jaxpt.camera import generate_rays


def callback_engine(tris: np.ndarray, embreex):
    """closest hit through jax.pure_callback into embreex (BVH built once, host-side)."""
    rtcore_scene, TriangleMesh = embreex
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, tris.astype(np.float32))

    def host(o, d):
        res = scene.run(np.asarray(o, np.float32), np.asarray(d, np.float32), output=1)
        prim = np.asarray(res["primID"]).astype(np.int64)
        hit = prim >= 0
        return (np.where(hit, res["tfar"], np.inf).astype(np.float32), np.where(hit, prim, -1).astype(np.int32),
                np.asarray(res["u"], np.float32), np.asarray(res["v"], np.float32))

    @jax.jit
    def query(o, d):
        n = o.shape[0]
        shapes = (jax.ShapeDtypeStruct((n,), jnp.float32), jax.ShapeDtypeStruct((n,), jnp.int32),
                  jax.ShapeDtypeStruct((n,), jnp.float32), jax.ShapeDtypeStruct((n,), jnp.float32))
        return jax.pure_callback(host, shapes, o, d, vmap_method="broadcast_all")

    return scene, query


def bench(name: str, path: Path, args, embreex) -> None:
    scene = jaxpt.load_scene(path)
    tris = np.asarray(scene.triangles)
    side = int(np.sqrt(args.rays))
    cam = scene.camera.with_resolution(side, side)
    pix = jnp.arange(side * side, dtype=jnp.int32)
    o_c, d_c = (np.asarray(x) for x in generate_rays(cam, pix, jnp.full((side * side, 5), 0.5)))
    o_i, d_i = random_rays(tris, side * side)
    engines = {}
    t0 = time.perf_counter()
    acc_e = build_accel(tris, kind="embree")
    build_e = time.perf_counter() - t0
    t0 = time.perf_counter()
    acc_g = build_accel(tris, kind="grid")
    build_g = time.perf_counter() - t0
    q_e = jax.jit(lambda o, d: closest_hit(acc_e, Rays.make(o, d)))
    q_g = jax.jit(lambda o, d: closest_hit(acc_g, Rays.make(o, d)))
    engines["ffi-embree"] = (q_e, f"BVH build {build_e:.3f} s")
    if embreex is not None:
        t0 = time.perf_counter()
        esc, q_cb = callback_engine(tris, embreex)
        esc.run(o_c[:16], d_c[:16], output=1)  # commits (builds) the BVH
        engines["callback-embreex"] = (q_cb, f"BVH build {time.perf_counter() - t0:.3f} s")
        engines["embreex-alone"] = (lambda o, d: esc.run(np.asarray(o), np.asarray(d), output=1), "")
    engines["jnp-grid"] = (q_g, f"grid build {build_g:.2f} s")
    print(f"\n{name}: {len(tris):,} triangles; {load()}", flush=True)
    print(f"  {'engine':<18} {'rays':<10} {'R':>7} {'M rays/s':>9} {'small R':>7} {'M rays/s':>9} "
          f"{'first call s':>12}  notes")
    for rays, o, d in (("coherent", o_c, d_c), ("incoherent", o_i, d_i)):
        oj, dj = jnp.asarray(o), jnp.asarray(d)
        os_, ds_ = oj[:args.small], dj[:args.small]
        ref = None
        for label, (fn, note) in engines.items():
            first, best = timed(lambda fn=fn, oj=oj, dj=dj: fn(oj, dj), args.repeat)
            _, best_small = timed(lambda fn=fn, os_=os_, ds_=ds_: fn(os_, ds_), args.repeat)
            out = fn(oj, dj)
            tri = np.asarray(out["primID"] if isinstance(out, dict) else out[1] if isinstance(out, tuple)
                             else out.tri).astype(np.int64)
            tri = np.where(tri >= 2**31, -1, tri)
            ref = tri if ref is None else ref
            agree = float(np.mean(tri == ref))
            print(f"  {label:<18} {rays:<10} {len(o):>7} {len(o) / best / 1e6:>9.2f} {args.small:>7} "
                  f"{args.small / best_small / 1e6:>9.2f} {first:>12.3f}  {note}; same triangle as ffi-embree "
                  f"{agree:.4f}", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", default="spot,cow,teapot,homer,scan")
    p.add_argument("--rays", type=int, default=65536)
    p.add_argument("--small", type=int, default=8192)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--scan-subdiv", type=int, default=7)
    args = p.parse_args()
    embreex, why = load_embree()
    if why:
        print(why)
    print(f"jaxpt {jaxpt.__version__}, jax {jax.__version__}, {os.cpu_count()} CPUs, XLA:CPU; "
          f"{time.strftime('%Y-%m-%d %H:%M')}; {load()}")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for name, path in scene_paths(args.scenes, Path(tmp), args.scan_subdiv, None):
            bench(name, path, args, embreex)


if __name__ == "__main__":
    main()
