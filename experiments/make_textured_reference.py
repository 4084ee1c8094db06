"""Render the reference of the textured Cornell box (data/textured/textured.xml) with Mitsuba 3.

The test ``tests/test_textures.py`` compares jaxpt against it: an independent renderer's bitmap
textures (uv conventions of the OBJ, PLY and rectangle loaders, sRGB decoding, ``raw``, bilinear
filtering, ``repeat`` / ``clamp``). Writes ``data/textured/textured_<res>_{mean,stderr}.npy``:
the mean of ``--batches`` independent renders of ``--spp`` samples per pixel each (seeds 0, 1, ...)
and its standard error ``std(ddof=1) / sqrt(batches)``; ``(H, W, 3)`` linear RGB, row 0 = top.

    pip install mitsuba
    python experiments/make_textured_reference.py --res 32 --spp 1024 --batches 64
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "data" / "textured" / "textured.xml"


def main(scene_path: Path = SCENE, prefix: str = "textured", doc: str = __doc__) -> None:
    """Render ``scene_path`` (a Mitsuba XML with ``$res``/``$spp`` defaults) in independent batches
    and write ``<its folder>/<prefix>_<res>_{mean,stderr}.npy``; ``doc`` is the command's help."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--res", type=int, default=32)
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--batches", type=int, default=64)
    # scalar_rgb needs no libLLVM (llvm_ad_rgb aborts with "Cannot select: fminimum" on LLVM 15, see
    # experiments/bench_peers.py); 64 x 1024 spp at 32x32 took 62 s on 2 cores
    ap.add_argument("--variant", default="scalar_rgb")
    args = ap.parse_args()
    import mitsuba as mi

    mi.set_variant(args.variant)
    scene = mi.load_file(str(scene_path), spp=str(args.spp), res=str(args.res))
    start = time.perf_counter()
    images = np.stack([np.asarray(mi.render(scene, seed=b, spp=args.spp), np.float64)[..., :3]
                       for b in range(args.batches)])
    seconds = time.perf_counter() - start
    mean = images.mean(axis=0)
    stderr = images.std(axis=0, ddof=1) / np.sqrt(args.batches)
    out = scene_path.parent / f"{prefix}_{args.res}"
    np.save(f"{out}_mean.npy", mean.astype(np.float32))
    np.save(f"{out}_stderr.npy", stderr.astype(np.float32))
    print(f"Mitsuba {mi.__version__} {args.variant}: {args.res}x{args.res}, {args.batches} x {args.spp} spp "
          f"in {seconds:.1f} s; mean per channel {mean.mean(axis=(0, 1))}; wrote {out}_{{mean,stderr}}.npy")


if __name__ == "__main__":
    main()
