"""Render Mitsuba 3 references of the scenes lit by point, spot and directional lights.

``tests/test_mitsuba_xml_real.py`` renders the same files with jaxpt (strict mode) and compares:

* ``data/delta_lights/cbox_delta.xml``: the Cornell box lit by a point light, a spot (Mitsuba's
  ``to_world`` look-at, cutoff and beam width) and a directional light through its open front,
  path traced to depth 6 (their indirect light too); ``--res`` squared pixels.
* ``data/mitsuba_scenes/hello/hello.xml``: Mitsuba's own "hello world" (a teapot lit by two point
  lights, the ``direct`` integrator), at 64 x 48 instead of its 1024 x 768. Mitsuba shades the
  teapot with smooth vertex normals and jaxpt with face normals (the loader says so), so this
  reference is rendered with ``face_normals`` set on the teapot: what is compared is everything
  else (the lights, the integrator, the transforms). Mitsuba 3.9.1's ``direct`` integrator
  weights a delta light's samples by 1 instead of 1 / emitter_samples, so with hello.xml's
  ``emitter_samples`` 4 it renders the teapot 4x too bright (measured on a plane under a point
  light: 0.1154, 0.2314 and 0.4749 for 1, 2 and 4 emitter samples, against the closed form
  0.1194 times the pixel's cosine falloff and Mitsuba's own ``path`` at 0.1156); the reference
  takes 1 emitter sample.

Writes ``<the scene's folder>/<name>_<res>_{mean,stderr}.npy``: the mean of ``--batches``
independent renders of ``--spp`` samples per pixel (seeds 0, 1, ...) and its standard error
``std(ddof=1) / sqrt(batches)``; ``(H, W, 3)`` linear RGB, row 0 = top.

    pip install mitsuba
    python experiments/make_delta_lights_reference.py --res 32 --spp 1024 --batches 64
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CBOX_DELTA = ROOT / "data" / "delta_lights" / "cbox_delta.xml"
HELLO = ROOT / "data" / "mitsuba_scenes" / "hello" / "hello.xml"
HELLO_SIZE = (64, 48)


def _render(mi, scene, spp: int, batches: int) -> tuple[np.ndarray, np.ndarray, float]:
    start = time.perf_counter()
    images = np.stack([np.asarray(mi.render(scene, seed=b, spp=spp), np.float64)[..., :3] for b in range(batches)])
    return images.mean(axis=0), images.std(axis=0, ddof=1) / np.sqrt(batches), time.perf_counter() - start


def _save(out: Path, mean: np.ndarray, stderr: np.ndarray) -> None:
    np.save(f"{out}_mean.npy", mean.astype(np.float32))
    np.save(f"{out}_stderr.npy", stderr.astype(np.float32))


def hello_for_the_reference(folder: Path) -> Path:
    """A copy of hello.xml in ``folder``: the film at :data:`HELLO_SIZE`, the teapot with face
    normals, one emitter sample (the module docs), its ``<path>`` pointing at the original's mesh
    folder."""
    text = HELLO.read_text()
    w, h = HELLO_SIZE
    text = text.replace('<path value="../common"/>', f'<path value="{(HELLO.parent / "../common").resolve()}"/>')
    text = text.replace('name="width" value="1024"', f'name="width" value="{w}"')
    text = text.replace('name="height" value="768"', f'name="height" value="{h}"')
    text = text.replace('name="emitter_samples" value="4"', 'name="emitter_samples" value="1"')
    text = text.replace('value="meshes/teapot.ply"/>', 'value="meshes/teapot.ply"/>\n'
                        '        <boolean name="face_normals" value="true"/>')
    out = folder / "hello.xml"
    out.write_text(text)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=32)
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--batches", type=int, default=64)
    ap.add_argument("--variant", default="scalar_rgb")  # needs no libLLVM
    args = ap.parse_args()
    import mitsuba as mi

    mi.set_variant(args.variant)
    scene = mi.load_file(str(CBOX_DELTA), spp=str(args.spp), res=str(args.res))
    mean, stderr, seconds = _render(mi, scene, args.spp, args.batches)
    _save(CBOX_DELTA.parent / f"cbox_delta_{args.res}", mean, stderr)
    print(f"cbox_delta: Mitsuba {mi.__version__} {args.variant}, {args.res}x{args.res}, {args.batches} x "
          f"{args.spp} spp in {seconds:.1f} s; mean {mean.mean(axis=(0, 1))}")
    with tempfile.TemporaryDirectory() as tmp:
        scene = mi.load_file(str(hello_for_the_reference(Path(tmp))))
    mean, stderr, seconds = _render(mi, scene, args.spp, args.batches)
    _save(HELLO.parent / f"hello_{HELLO_SIZE[0]}", mean, stderr)
    print(f"hello: {HELLO_SIZE[0]}x{HELLO_SIZE[1]}, {args.batches} x {args.spp} spp in {seconds:.1f} s; "
          f"mean {mean.mean(axis=(0, 1))}")


if __name__ == "__main__":
    main()
