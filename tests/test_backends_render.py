"""Renders do not depend on the ray-query backend: every bundled scene, rendered with each
backend, agrees with brute force (the reference backend).

Two checks per scene and backend: the project's z-test (`jaxpt.testing.compare_images`) on
renders with independent seeds, which a biased backend fails; and, with the same seed (the same
random numbers, so the same paths wherever the hits agree), all but a few pixels equal to float
round-off, which a backend that loses or adds hits fails even where noise would hide it. The
grid's render programs take 10-14 s each to compile on the mesh scenes, so it is rendered on the
box scenes, spot and homer (sub-grids); its hits on the other meshes are checked ray by ray in
`test_traversal_bound.py`. Cow and homer run with ``-m heavy`` (the default run has spot and
teapot in the same box).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import jaxpt
from jaxpt.accel import available_accels
from jaxpt.testing import compare_images

DATA = Path(__file__).resolve().parents[1] / "data"
SCENES = {
    "cornell": DATA / "cornell" / "scene.json",
    "textured": DATA / "textured" / "textured.xml",
    "media": DATA / "media" / "cornell_media.xml",
    "spot": DATA / "meshes" / "spot_cornell.json",
    "cow": DATA / "meshes" / "cow_cornell.json",
    "teapot": DATA / "meshes" / "teapot_cornell.json",
    "homer": DATA / "meshes" / "homer_cornell.json",
}
SIZE, SPP, BATCHES = 16, 32, 16
#: the scenes each backend renders (brute force renders them all, as the reference)
BACKEND_SCENES = {"embree": tuple(SCENES), "grid": ("cornell", "textured", "media", "spot", "homer")}
#: further meshes in the same box, the same code paths as spot and teapot (40 and 14 s): -m heavy
HEAVY = ("cow", "homer")


def render(name: str, kind: str, seed: int):
    scene = jaxpt.load_scene(SCENES[name], accel_kind=kind).with_settings(width=SIZE, height=SIZE)
    return jaxpt.render(scene, spp=SPP, batches=BATCHES, seed=seed, return_stderr=True, progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.heavy) if n in HEAVY else n for n in SCENES])
def test_backends_agree(name):
    kinds = [k for k in available_accels() if k != "bruteforce" and name in BACKEND_SCENES.get(k, SCENES)]
    assert kinds
    base = render(name, "bruteforce", seed=1)
    for kind in kinds:
        other = render(name, kind, seed=2)
        report = compare_images(other.image, other.stderr, base.image, base.stderr, alpha=1e-3,
                                a_dof=BATCHES - 1, b_dof=BATCHES - 1)
        assert report.consistent, f"{name}: {kind} vs bruteforce: {report}"
        same = render(name, kind, seed=1)
        a, b = np.asarray(same.image), np.asarray(base.image)
        differ = np.abs(a - b) > 1e-4 + 1e-3 * np.abs(b)
        assert differ.mean() < 0.03, f"{name}: {kind} vs bruteforce, same seed: {differ.mean():.1%} of entries differ"
