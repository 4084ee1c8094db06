"""Compile once per scene: render one scene at several image sizes, spp and batch counts in ONE
process and print each render's compile and render seconds.

After the first render of a scene, a render at another size, spp or batch count should reuse the
compiled programs (compile ~0 s). Run from the repository root::

    python experiments/bench_compile.py                                  # the bundled Cornell box
    python experiments/bench_compile.py --scene data/meshes/spot_cornell.json
    python experiments/bench_compile.py --settings 16x16x1,64x48x16x4,128x128x16
    python experiments/bench_compile.py --grad        # also the path-replay albedo gradients
    python experiments/bench_compile.py --grad --devices 4   # sharded over 4 forced CPU devices

``--settings``: comma-separated ``WxHxSPP[xBATCHES]`` (default batches: the largest divisor of spp
up to 16). Compile time is what :class:`jaxpt.RenderResult` reports (``compile_seconds``). With
``--grad`` each setting also times :func:`jaxpt.albedo_gradient_batches` (a mean-pixel cotangent);
it reports no compile time of its own, so its wall time is printed (the first includes the compile).
``--devices N``: on a CPU, force N host devices (``XLA_FLAGS``, set before JAX starts) and shard
every render and gradient over them; the sharded driver measures no compile time apart either,
so compare the wall times.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

DEFAULT_SETTINGS = "32x32x4,48x40x8x2,64x64x16,96x64x2x1,128x128x16"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="data/cornell/scene.json")
    ap.add_argument("--settings", default=DEFAULT_SETTINGS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grad", action="store_true", help="also time the albedo gradients")
    ap.add_argument("--devices", type=int, default=0, help="force N CPU devices and shard over them")
    args = ap.parse_args(argv)
    if args.devices:  # before JAX starts its CPU backend
        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={args.devices}".strip()
    import jax

    import jaxpt

    devices = jax.local_devices() if args.devices else None
    if devices is not None:
        print(f"sharded over {len(devices)} devices: {devices}")
    t = time.perf_counter()
    base = jaxpt.load_scene(args.scene)
    print(f"{args.scene}: loaded in {time.perf_counter() - t:.2f} s ({base.num_triangles} triangles)")
    total_compile = 0.0
    for item in args.settings.split(","):
        parts = [int(x) for x in item.split("x")]
        w, h, spp = parts[:3]
        batches = parts[3] if len(parts) > 3 else None
        scene = base.with_settings(width=w, height=h)
        t = time.perf_counter()
        r = jaxpt.render(scene, spp, args.seed, batches=batches, return_stderr=True, progress=False,
                         devices=devices)
        wall = time.perf_counter() - t
        total_compile += r.compile_seconds
        rate = spp * w * h / max(r.seconds - r.compile_seconds, 1e-9)
        comp = "   n/a  " if devices is not None else f"{r.compile_seconds:6.2f} s"
        print(f"{w:4d}x{h:<4d} spp {spp:4d} batches {r.batches:3d}: compile {comp}, "
              f"render {r.seconds - r.compile_seconds:6.2f} s ({rate / 1e6:.3f} M samples/s), wall {wall:6.2f} s")
        if args.grad:
            ct = np.full((h, w, 3), 1.0 / (h * w), np.float32)
            t = time.perf_counter()
            jaxpt.albedo_gradient_batches(scene, ct, spp, args.seed, batches=batches, progress=False,
                                          devices=devices)
            print(f"{'':31s}gradient wall {time.perf_counter() - t:6.2f} s")
    if devices is None:
        print(f"total compile {total_compile:.2f} s")


if __name__ == "__main__":
    main()
