"""Memory of reverse-mode gradients vs path length: path-replay adjoint against plain autodiff.

For max_depth in {4, 8, 16, 32, 64} it compiles ``jax.grad`` of ``sum(render(...))`` on the Cornell
box (32x32, 16 spp, one batch, roulette off so that paths really get that long) in both reverse
modes and prints XLA's own memory analysis of the compiled program (temporary buffers = the tape),
plus the run time.

    python experiments/bench_adjoint_memory.py [--width 32] [--spp 16]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

import jaxpt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--width", type=int, default=32)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--depths", default="4,8,16,32,64")
    args = ap.parse_args()
    scene = jaxpt.load_scene("data/cornell/scene.json").with_settings(width=args.width, height=args.width)
    print(f"Cornell {args.width}x{args.width}, {args.spp} spp, 1 batch, rr_depth 1000 (no roulette)")
    print(f"{'max_depth':>9s} {'mode':>8s} {'temp MiB':>9s} {'run s':>7s}")
    for depth in (int(d) for d in args.depths.split(",")):
        for mode in ("adjoint", "naive"):
            def loss(albedo, mode=mode, depth=depth):
                img = jaxpt.render(scene.with_albedo(albedo), args.spp, 0, batches=1, max_depth=depth,
                                   rr_depth=1000, grad_mode=mode, naive_steps=depth, progress=False)
                return jnp.sum(img)

            compiled = jax.jit(jax.grad(loss)).lower(scene.albedo).compile()
            mem = compiled.memory_analysis()
            temp = getattr(mem, "temp_size_in_bytes", float("nan")) / 2**20
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(scene.albedo))
            print(f"{depth:9d} {mode:>8s} {temp:9.1f} {time.perf_counter() - t0:7.2f}", flush=True)


if __name__ == "__main__":
    main()
