"""Subsurface scattering: the Cornell box with its large box made of a scattering medium behind
smooth glass, at three extinction scales, from glassy to waxy.

Scene: ``data/media/cornell_media.xml`` (the large box: glass of IOR 1.5 filled with a chromatic,
forward-scattering "milk", albedo (0.9, 0.8, 0.7), HG g = 0.5; its small "smoke" box is made
transparent here by setting its ``sigma_t`` to 0). The milk's ``sigma_t`` is the XML's
(0.5, 0.75, 1.0) per unit length times ``--scales`` (default 0.5, 8, 128): at 0.5 the box is a
glass block with a faint haze, at 128 (a mean free path of about 1/100 of the box) light enters,
scatters and leaves near where it entered, the waxy look. Volumetric path tracing with MIS; inside
the glass next-event estimation is blocked by the boundary (as in Mitsuba's ``volpath``), so the
milk is lit only by paths that refract out and hit the light, and the dense box is noisier.

A second row has the same media behind an index-matched (``null``) boundary instead: no
refraction, and next-event estimation reaches inside, so the same media render with far less
noise (the translucent look without the glass).

Prints, per boundary and scale, the render time (compile excluded), path samples/s and the mean radiance of
the box's pixels; writes ``--figure``. The dipole diffusion approximation is not drawn (not built).

Usage::

    python experiments/subsurface.py [--res 64] [--spp 256] [--scales 0.5 8 128]
        [--figure experiments/figures/subsurface.png]
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

import jaxpt
from jaxpt.formats.mitsuba_xml import mitsuba_xml_to_dict
from jaxpt.io import srgb_encode
from jaxpt.rendering import samples_per_second
from jaxpt.scene import scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "data" / "media" / "cornell_media.xml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("--scales", type=float, nargs="+", default=[0.5, 8.0, 128.0])
    ap.add_argument("--figure", default=str(ROOT / "experiments" / "figures" / "subsurface.png"))
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jaxpt.JaxptWarning)  # the XML's clip planes and sample count
        data, _ = mitsuba_xml_to_dict(SCENE, params={"res": str(args.res)})
    scenes = {}
    for boundary in ("dielectric", "null"):
        d = {**data, "materials": {**data["materials"], "glass": {"type": "null"}}} if boundary == "null" else data
        scenes[boundary] = scene_from_dict(d, SCENE.parent, f"{SCENE} ({boundary} boundary)").with_params(
            {"smoke.sigma_t": np.zeros(3, np.float32)})
    base = np.asarray(scenes["null"].params()["milk.sigma_t"]) / 8.0  # the XML's sigma_t before its scale of 8
    images = {}
    for boundary, scene in scenes.items():
        for k in args.scales:
            s = scene.with_params({"milk.sigma_t": (k * base).astype(np.float32)})
            start = time.perf_counter()
            r = jaxpt.render(s, args.spp, 0, return_stderr=True, progress=True)
            wall = time.perf_counter() - start
            rate = samples_per_second(r, s)
            print(f"{boundary} boundary, sigma_t = {k:g} x {np.round(base, 3).tolist()}: "
                  f"{r.seconds - r.compile_seconds:.2f} s render (+ {r.compile_seconds:.2f} s compile, {wall:.2f} s "
                  f"wall), {rate / 1e6:.3f} M samples/s, mean stderr {float(np.mean(r.stderr)):.4f}")
            images[boundary, k] = np.asarray(r.image)
    fig, axes = plt.subplots(2, len(args.scales), figsize=(3.2 * len(args.scales), 7.4), squeeze=False)
    for row, boundary in enumerate(scenes):
        for col, k in enumerate(args.scales):
            ax = axes[row, col]
            ax.imshow(np.clip(srgb_encode(images[boundary, k]), 0.0, 1.0))
            ax.set_title(f"{'glass' if boundary == 'dielectric' else 'index-matched'}, sigma_t x {k:g}")
            ax.axis("off")
    fig.suptitle(f"A box of scattering medium ({args.res}x{args.res}, {args.spp} spp, volumetric MIS)")
    fig.tight_layout()
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=100)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
