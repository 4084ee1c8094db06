"""Render the reference of the Cornell box with media (data/media/cornell_media.xml) with Mitsuba 3.

``tests/test_media.py`` compares jaxpt against it: an independent renderer's homogeneous media
(free-flight sampling, a chromatic ``sigma_t``, a Henyey-Greenstein phase function, next-event
estimation from inside a medium, transmittance through a ``null`` boundary, and a medium behind a
smooth dielectric). Writes ``data/media/cornell_media_<res>_{mean,stderr}.npy``: the mean of
``--batches`` independent ``volpath`` renders of ``--spp`` samples per pixel each (seeds 0, 1, ...)
and its standard error ``std(ddof=1) / sqrt(batches)``; ``(H, W, 3)`` linear RGB, row 0 = top.

    pip install mitsuba
    python experiments/make_media_reference.py --res 32 --spp 1024 --batches 64
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "data" / "media" / "cornell_media.xml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=32)
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--batches", type=int, default=64)
    ap.add_argument("--variant", default="scalar_rgb")  # needs no libLLVM
    args = ap.parse_args()
    import mitsuba as mi

    mi.set_variant(args.variant)
    scene = mi.load_file(str(SCENE), spp=str(args.spp), res=str(args.res))
    start = time.perf_counter()
    images = np.stack([np.asarray(mi.render(scene, seed=b, spp=args.spp), np.float64)[..., :3]
                       for b in range(args.batches)])
    seconds = time.perf_counter() - start
    mean, stderr = images.mean(axis=0), images.std(axis=0, ddof=1) / np.sqrt(args.batches)
    out = SCENE.parent / f"cornell_media_{args.res}"
    np.save(f"{out}_mean.npy", mean.astype(np.float32))
    np.save(f"{out}_stderr.npy", stderr.astype(np.float32))
    print(f"Mitsuba {mi.__version__} {args.variant}: {args.res}x{args.res}, {args.batches} x {args.spp} spp "
          f"in {seconds:.1f} s; mean {mean.mean(axis=(0, 1))}; wrote {out}_{{mean,stderr}}.npy")


if __name__ == "__main__":
    main()
