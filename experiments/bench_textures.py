"""Textures benchmark: primal and reverse-mode cost of albedo textures against constant albedos.

Scenes: the bundled Cornell box (constant albedos) and the textured box of ``data/textured``
(three 16x12 bitmap albedos; the same geometry), at ``--res`` x ``--res``, MIS, unbounded depth.
For each: compile time (first call's extra time), primal samples/s (``jaxpt.render``), the time of
``jax.grad`` of ``sum(w * image)`` through the path-replay adjoint (forward pass + replay), called
eagerly (it re-traces the render's Python each call) and jitted (as ``jaxpt.fit`` runs it), with
their ratios to the primal, and the process's peak memory (max RSS).

    python experiments/bench_textures.py [--res 128] [--spp 16]
"""

from __future__ import annotations

import argparse
import resource
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxpt

ROOT = Path(__file__).resolve().parents[1]


def timed(fn, repeats: int = 3) -> tuple[float, float]:
    """(first call's seconds, best of ``repeats`` later calls)."""
    t = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return first, best


def bench(name: str, scene: jaxpt.Scene, spp: int) -> None:
    w = jnp.asarray(np.random.default_rng(0).random((scene.camera.height, scene.camera.width, 3)), jnp.float32)
    primal = lambda: jaxpt.render(scene, spp, 1, progress=False)

    def loss(albedo, texels):
        return jnp.sum(w * jaxpt.render(scene.with_albedo(albedo).with_texels(texels), spp, 1, progress=False))

    grad = jax.grad(loss, argnums=(0, 1))
    jitted = jax.jit(grad)
    first_p, t_p = timed(primal)
    first_g, t_g = timed(lambda: grad(scene.albedo, scene.texels))
    first_j, t_j = timed(lambda: jitted(scene.albedo, scene.texels))
    samples = spp * scene.camera.num_pixels
    print(f"{name:10s} textured={scene.textured!s:5s} texels {scene.texels.shape[0]:5d}: primal {t_p:.3f} s "
          f"({samples / t_p / 1e6:.2f} M samples/s, compile {first_p - t_p:.1f} s); reverse mode: "
          f"jax.grad {t_g:.3f} s = {t_g / t_p:.2f} x primal (compile {first_g - t_g:.1f} s), "
          f"jax.jit(jax.grad) {t_j:.3f} s = {t_j / t_p:.2f} x primal (compile {first_j - t_j:.1f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--spp", type=int, default=16)
    args = ap.parse_args()
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; {args.res}x{args.res}, {args.spp} spp, MIS")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jaxpt.JaxptWarning)
        plain = jaxpt.load_scene(ROOT / "data" / "cornell" / "scene.json")
        textured = jaxpt.load_scene(ROOT / "data" / "textured" / "textured.xml")
    for name, scene in (("constant", plain), ("textured", textured)):
        bench(name, scene.with_settings(width=args.res, height=args.res), args.spp)
    print(f"peak memory (max RSS) {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
