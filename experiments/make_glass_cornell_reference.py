"""Render the long reference of the Cornell box with a glass box, a mirror box, a GGX floor and a
thin lens (jaxpt.testing.scenes.glass_cornell_scene) that ``tests/test_reference_heavy_tails.py``
compares short references against.

Its pixels are heavy-tailed: the caustics and the light seen through the glass and in the mirror are found only by
BSDF-sampled paths. A short reference states too small an error there; the test checks that
``jaxpt compare``, from the references' third moments, leaves those blocks unjudged and agrees
with this long one elsewhere. Writes ``data/caustics/glass_cornell_<size>.npz`` (a
:class:`jaxpt.reference.Reference`: mean, stderr, third moments, the entries still unreliable).

    python experiments/make_glass_cornell_reference.py --size 24 --batch-spp 1024 --batches 64
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from jaxpt.reference import render_reference, save_reference
from jaxpt.testing.scenes import glass_cornell_scene

OUT = Path(__file__).resolve().parents[1] / "data" / "caustics"

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=24)
    ap.add_argument("--batch-spp", type=int, default=1024)
    ap.add_argument("--batches", type=int, default=64)
    ap.add_argument("--seed", type=int, default=12345)
    args = ap.parse_args()
    start = time.perf_counter()
    ref = render_reference(glass_cornell_scene(args.size), 1e-12, max_spp=args.batches * args.batch_spp,
                           batch_spp=args.batch_spp, min_batches=args.batches, seed=args.seed)
    path = save_reference(OUT / f"glass_cornell_{args.size}.npz", ref)
    print(f"{args.size}x{args.size}: {ref.batches} x {args.batch_spp} spp in {time.perf_counter() - start:.1f} s; "
          f"mean stderr {ref.meta['error']:.4g}, {ref.meta['unreliable']} unreliable entries -> {path}")
