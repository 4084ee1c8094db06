"""Command-line interface: ``jaxpt render | grad | fit | reference | compare``.

Every command that takes a scene accepts the same overrides: ``--width``, ``--height`` (the
horizontal field of view is kept), ``--max-depth``, ``--rr-depth``, ``--spp``, ``--seed``,
``--batches``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

DEFAULT_SCENE = "data/cornell/scene.json"


def _default_scene() -> str:
    here = Path(DEFAULT_SCENE)
    if here.is_file():
        return str(here)
    repo = Path(__file__).resolve().parents[1] / DEFAULT_SCENE
    return str(repo if repo.is_file() else here)


def _enable_compile_cache() -> None:
    """JAX's persistent compilation cache, so a second run of the same shapes starts fast."""
    import jax

    cache = os.environ.get("JAXPT_CACHE_DIR", str(Path.home() / ".cache" / "jaxpt" / "xla"))
    if cache.lower() in ("", "0", "off", "none"):
        return
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def _add_scene_args(p: argparse.ArgumentParser, *, spp: int) -> None:
    p.add_argument("scene", nargs="?", default=None,
                   help=f"scene JSON file (default: the bundled Cornell box, {DEFAULT_SCENE})")
    p.add_argument("--spp", type=int, default=spp, help=f"samples per pixel (default {spp})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--batches", type=int, default=None,
                   help="independent batches for standard errors (default: largest divisor of spp <= 16)")
    p.add_argument("--width", type=int, default=None, help="override the image width in pixels")
    p.add_argument("--height", type=int, default=None, help="override the image height in pixels")
    p.add_argument("--max-depth", type=int, default=None,
                   help="path segments (Mitsuba convention: 1 = emitters only, 2 = direct, -1 = unbounded)")
    p.add_argument("--rr-depth", type=int, default=None, help="Russian roulette from this depth (default 5)")
    p.add_argument("--lanes", type=int, default=None, help="paths in flight (memory bound; default 8192)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _load(args):
    from jaxpt.scene import load_scene

    scene = load_scene(args.scene or _default_scene())
    return scene.with_settings(width=args.width, height=args.height, max_depth=args.max_depth,
                               rr_depth=args.rr_depth)


def _cmd_render(args) -> int:
    import numpy as np

    from jaxpt.io import save_image
    from jaxpt.render import render, samples_per_second

    scene = _load(args)
    t0 = time.perf_counter()
    result = render(scene, args.spp, args.seed, batches=args.batches, lanes=args.lanes,
                    progress=not args.no_progress, return_stderr=True)
    image = np.asarray(result.image)
    elapsed = time.perf_counter() - t0
    save_image(args.output, image)
    if args.stderr_output:
        save_image(args.stderr_output, np.asarray(result.stderr))
    cam = scene.camera
    print(f"rendered {scene.source} {cam.width}x{cam.height} at {args.spp} spp "
          f"({result.batches} batches, max_depth {scene.max_depth}) in {elapsed:.2f} s "
          f"({samples_per_second(result._replace(seconds=elapsed), scene) / 1e6:.3f} M samples/s, "
          f"compile included) -> {args.output}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxpt", description="jaxpt: a differentiable reference path tracer")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", help="render a scene to an image",
                       description="Render a scene. The output extension picks the format: .exr (linear "
                                   "float), .npy (linear float32 (H, W, 3)), .png (sRGB, clipped).")
    _add_scene_args(p, spp=64)
    p.add_argument("-o", "--output", required=True, help="output image (.exr, .npy or .png)")
    p.add_argument("--stderr-output", default=None, help="also write the per-pixel standard error (.npy/.exr)")
    p.set_defaults(func=_cmd_render)
    return parser


def main(argv: list[str] | None = None) -> int:
    from jaxpt.errors import RenderSettingsError, SceneError
    from jaxpt.io import ImageFileError

    parser = build_parser()
    args = parser.parse_args(argv)
    _enable_compile_cache()
    try:
        return int(args.func(args))
    except (SceneError, RenderSettingsError, ImageFileError) as exc:
        print(f"jaxpt {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["build_parser", "main"]
