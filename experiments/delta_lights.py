"""Point, spot and directional lights side by side with Mitsuba 3: the Cornell box of
``data/delta_lights/cbox_delta.xml`` (a point light under the ceiling, a spot on the small box, a
directional light through the open front; path traced to depth 6), rendered by jaxpt and compared
with Mitsuba 3.9.1's reference (``experiments/make_delta_lights_reference.py``), pixel by pixel.

Panels: Mitsuba's mean, jaxpt's mean (``--spp`` in ``--batches`` batches), and the per-pixel z-score of
their difference in the green channel (each pixel's two standard errors combined; about 99.7 %
of |z| below 3 when they agree), with the verdict of :func:`jaxpt.testing.compare_images` (all
channels, blocks and means) in its title. Prints the
render time, samples/s and the image means.

Usage::

    python experiments/delta_lights.py [--spp 2048] [--batches 32]
        [--figure experiments/figures/delta_lights.png]
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

import jaxpt
from jaxpt.io import srgb_encode
from jaxpt.testing import compare_images

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "data" / "delta_lights" / "cbox_delta.xml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=2048)
    ap.add_argument("--batches", type=int, default=32)
    ap.add_argument("--figure", default=str(ROOT / "experiments" / "figures" / "delta_lights.png"))
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref_mean = np.load(SCENE.parent / "cbox_delta_32_mean.npy").astype(np.float64)
    ref_se = np.load(SCENE.parent / "cbox_delta_32_stderr.npy").astype(np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jaxpt.JaxptWarning)
        scene = jaxpt.load_scene(SCENE)
    jaxpt.render(scene, 8, 0, progress=False)  # compile
    start = time.perf_counter()
    result = jaxpt.render(scene, args.spp, 1, batches=args.batches, return_stderr=True, progress=False)
    image, stderr = np.asarray(result.image, np.float64), np.asarray(result.stderr, np.float64)
    seconds = time.perf_counter() - start
    report = compare_images(image, stderr, ref_mean, ref_se, alpha=1e-3, a_dof=args.batches - 1, b_dof=63)
    z = (image - ref_mean) / np.maximum(np.hypot(stderr, ref_se), 1e-12)
    print(f"jaxpt: {scene.camera.width}x{scene.camera.height}, {args.spp} spp in {args.batches} batches, {seconds:.1f} s "
          f"({image[..., 0].size * args.spp / seconds / 1e6:.2f} M samples/s); "
          f"mean {image.mean(axis=(0, 1)).round(4)}, Mitsuba {ref_mean.mean(axis=(0, 1)).round(4)}; "
          f"{'consistent' if report.consistent else 'INCONSISTENT'} (max block |z| {report.max_abs_block_z:.2f})")
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.6))
    scale = 1.0 / np.percentile(ref_mean, 99)
    for ax, img, title in [(axes[0], ref_mean, "Mitsuba 3.9.1 (64 x 1024 spp)"),
                           (axes[1], image, f"jaxpt ({args.spp} spp, {args.batches} batches)")]:
        ax.imshow(srgb_encode(np.clip(img * scale, 0, 1)), interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    im = axes[2].imshow(z[..., 1], cmap="coolwarm", vmin=-4, vmax=4, interpolation="nearest")
    axes[2].set_title(f"z, green channel ({'consistent' if report.consistent else 'INCONSISTENT'})", fontsize=9)
    axes[2].axis("off")
    fig.colorbar(im, ax=axes[2], fraction=0.046)
    fig.suptitle("A point light, a spot and a directional light (cbox_delta.xml), 32x32", fontsize=10)
    fig.tight_layout()
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=110)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
