"""Memory of reverse-mode gradients vs path length: path-replay adjoint against plain autodiff.

For max_depth in {4, 8, 16, 32, 64} it compiles ``jax.grad`` of ``sum(render(...))`` on the Cornell
box (32x32, 16 spp, one batch, roulette off so that paths really get that long) in both reverse
modes and prints XLA's own memory analysis of the compiled program (temporary buffers = the tape),
plus the run time.

    python experiments/bench_adjoint_memory.py [--width 32] [--spp 16] [--depths 4,8,16,32,64]
        [--scene data/cornell/scene.json] [--param NAME]

``--scene`` takes any scene file and ``--param`` one of its parameters (default: the albedo
table), e.g. the media box: ``--scene data/media/cornell_media.xml --param milk.sigma_t``.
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
    ap.add_argument("--scene", default="data/cornell/scene.json")
    ap.add_argument("--param", default=None, help="a parameter name of the scene (default: the albedo table)")
    args = ap.parse_args()
    scene = jaxpt.load_scene(args.scene).with_settings(width=args.width, height=args.width)
    x0 = scene.albedo if args.param is None else scene.params()[args.param]
    replace = (lambda x: scene.with_albedo(x)) if args.param is None else (lambda x: scene.with_params({args.param: x}))
    print(f"{args.scene} {args.width}x{args.width}, {args.spp} spp, 1 batch, rr_depth 1000 (no roulette), "
          f"d/d {args.param or 'albedo table'}")
    print(f"{'max_depth':>9s} {'mode':>8s} {'temp MiB':>9s} {'run s':>7s}")
    for depth in (int(d) for d in args.depths.split(",")):
        for mode in ("adjoint", "naive"):
            def loss(x, mode=mode, depth=depth):
                img = jaxpt.render(replace(x), args.spp, 0, batches=1, max_depth=depth,
                                   rr_depth=1000, grad_mode=mode, naive_steps=depth, progress=False)
                return jnp.sum(img)

            compiled = jax.jit(jax.grad(loss)).lower(x0).compile()
            mem = compiled.memory_analysis()
            temp = getattr(mem, "temp_size_in_bytes", float("nan")) / 2**20
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(x0))
            print(f"{depth:9d} {mode:>8s} {temp:9.1f} {time.perf_counter() - t0:7.2f}", flush=True)


if __name__ == "__main__":
    main()
