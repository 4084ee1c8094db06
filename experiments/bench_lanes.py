"""Paths in flight (``RenderOptions.lanes``) against samples/s, per ray-query backend, in one process.

For each backend and lane count (repeated in the given order, so an A/B alternates), it renders
the scene once to compile and then ``--repeat`` times, printing the best samples/s, and for the
Embree backend the rays and seconds its handler spent on closest hits and shadow rays (its own
counters), with the load average. Run from the repository root::

    python experiments/bench_lanes.py data/meshes/spot_cornell.json --accels embree --lanes 8192,32768,8192,32768
    python experiments/bench_lanes.py data/cornell/scene.json --accels bruteforce,embree
"""

from __future__ import annotations

import argparse
import ctypes
import os
import time

import jax

import jaxpt
from jaxpt.accel import available_accels


def counters(lib, kind: int) -> tuple[int, int]:
    rays, ns = ctypes.c_int64(), ctypes.c_int64()
    lib.jaxpt_embree_counters(kind, ctypes.byref(rays), ctypes.byref(ns), 1)
    return rays.value, ns.value


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene")
    p.add_argument("--accels", default="embree")
    p.add_argument("--lanes", default="8192,32768,65536,8192,32768,65536")
    p.add_argument("--res", type=int, default=128)
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    lib = None
    if "embree" in available_accels():
        from jaxpt.accel import _embree

        lib = _embree.native()
    print(f"{args.scene}, {args.res}x{args.res}, {args.spp} spp; {time.strftime('%Y-%m-%d %H:%M')}")
    for kind in args.accels.split(","):
        scene = jaxpt.load_scene(args.scene, accel_kind=kind).with_settings(width=args.res, height=args.res)
        for lanes in (int(x) for x in args.lanes.split(",")):
            t0 = time.perf_counter()
            jaxpt.render(scene, spp=1, seed=0, lanes=lanes, progress=False)
            first = time.perf_counter() - t0
            best, traced = float("inf"), None
            for rep in range(args.repeat):
                if lib is not None:
                    counters(lib, 0), counters(lib, 1)
                t0 = time.perf_counter()
                jax.block_until_ready(jaxpt.render(scene, spp=args.spp, seed=1 + rep, lanes=lanes, progress=False))
                dt = time.perf_counter() - t0
                if dt < best:
                    best = dt
                    traced = (counters(lib, 0), counters(lib, 1)) if lib is not None and kind == "embree" else None
            samples = args.res * args.res * args.spp
            line = f"{kind} lanes {lanes:>6}: first call {first:.2f} s, {samples / best / 1e6:.3f} M samples/s"
            if traced is not None:
                (cr, cn), (sr, sn) = traced
                line += (f"; handler: closest {cr / 1e6:.2f} M rays in {cn / 1e9:.3f} s, shadow {sr / 1e6:.2f} M "
                         f"in {sn / 1e9:.3f} s of {best:.3f} s")
            print(line + f"; load average {os.getloadavg()[0]:.2f}", flush=True)


if __name__ == "__main__":
    main()
