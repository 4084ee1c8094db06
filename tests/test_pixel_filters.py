"""Pixel filters (jaxpt.pixel_filters) against closed forms: the sampled film positions follow the
filter restricted to the film, and an image of a sharp emitting edge is the step convolved with
the filter, pixel by pixel, with the film's border handled as Mitsuba's hdrfilm does
(sample_border=false: the filter is renormalised over the film)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

import jaxpt
from jaxpt import SceneError
from jaxpt.pixel_filters import BOX, film_position, parse_filter
from jaxpt.scene import scene_from_dict
from jaxpt.testing import mean_test_from_stats

W, H = 32, 2
FOV = 20.0
LE = 4.0
Z = 3.0


def _mass(filt, a: float, b: float) -> float:
    """Integral of the filter's profile over offsets [a, b] (scipy quadrature, not jaxpt's table)."""
    a, b = max(a, -filt.radius), min(b, filt.radius)
    if b <= a:
        return 0.0
    return integrate.quad(lambda t: float(filt.profile(np.array([t]))[0]), a, b, limit=200)[0]


def _lit_fraction(filt, edge: float, *, size: int = W, truncate: bool = True) -> np.ndarray:
    """P(film position > edge) for each pixel's samples (pixel units): the filter centred on the
    pixel, over the film [0, size] (or, ``truncate=False``, over its whole support)."""
    out = []
    for c in range(size):
        centre = c + 0.5
        lo, hi = (-centre, size - centre) if truncate else (-np.inf, np.inf)
        out.append(_mass(filt, max(edge - centre, lo), hi) / _mass(filt, lo, hi))
    return np.asarray(out)


@pytest.mark.parametrize("spec", ["tent", {"type": "tent", "radius": 2.5}, "gaussian",
                                  {"type": "gaussian", "stddev": 1.0}, {"type": "box", "radius": 1.0}])
def test_film_positions_follow_the_filter_on_the_film(spec):
    filt = parse_filter(spec, "test")
    n = 200_000
    xi = jnp.asarray(np.random.default_rng(0).random(n), jnp.float32)
    for c in (0, 1, 10):  # at the border the filter is cut at 0
        x = np.asarray(film_position(filt, xi, jnp.full(n, float(c)), 16))
        assert x.min() >= 0.0 and x.max() <= 16.0
        for edge in (c + 0.5 - 0.6 * filt.radius, c + 0.5, c + 0.7, c + 0.5 + 0.5 * filt.radius):
            p = _lit_fraction(filt, edge, size=16)[c]
            got = float(np.mean(x > edge))
            z = (got - p) / np.sqrt(max(p * (1 - p), 1e-12) / n)
            assert abs(z) < 5, (c, edge, got, p, z)


def _scene(pixel_filter, edge: float):
    """An emitting half-plane whose edge projects to film column ``edge`` (pixel units); max_depth 1;
    independent samples (stratified film positions make many of these pixels almost exact, and
    their batch errors too small for a z-test)."""
    x_edge = (edge / W - 0.5) * 2.0 * Z * np.tan(np.radians(FOV) / 2)
    v = np.array([[x_edge, -50, -Z], [x_edge + 50, -50, -Z], [x_edge + 50, 50, -Z], [x_edge, 50, -Z]])
    mesh = jaxpt.MeshSpec(v, np.array([[0, 1, 2], [0, 2, 3]]), "black", (LE, LE, LE))
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov=FOV, width=W, height=H,
                           pixel_filter=pixel_filter)
    return jaxpt.build_scene([mesh], {"black": [0.0, 0.0, 0.0]}, cam, max_depth=1, integrator="path",
                             sampler="independent")


@pytest.mark.parametrize("spec, edge", [("tent", 16.0), ({"type": "tent", "radius": 2.5}, 1.3),
                                        ("gaussian", 16.25), ({"type": "gaussian", "stddev": 1.0}, 1.5)])
def test_an_edge_is_the_step_convolved_with_the_filter(spec, edge):
    filt = parse_filter(spec, "test")
    res = jaxpt.render(_scene(filt, edge), spp=2048, seed=3, batches=16, return_stderr=True, progress=False)
    row = np.asarray(res.image)[:, :, 0].mean(axis=0)
    se = np.sqrt((np.asarray(res.stderr)[:, :, 0] ** 2).sum(axis=0)) / H
    expected = LE * _lit_fraction(filt, edge)
    # pixels whose samples all landed on one side (stderr 0) are exactly lit or dark, and had to:
    # the other side is out of the filter's reach, or so little of it that 4,096 samples miss it
    sure = se == 0
    np.testing.assert_array_equal(np.isin(row[sure], [0.0, LE]), True)
    assert np.all(np.abs(row[sure] - expected[sure]) < LE * 5 / (2048 * H)), (row, expected)
    test = mean_test_from_stats(row[~sure], se[~sure], expected[~sure], alpha=1e-3, dof=15)
    assert test.consistent, f"{filt.describe()}, edge {edge}\n{test}"
    # the test can tell: the box filter's image, or (at the border) the filter not cut at the film
    # edge, is rejected
    others = [LE * _lit_fraction(BOX, edge)]
    if edge < filt.radius:
        others.append(LE * _lit_fraction(filt, edge, truncate=False))
    for other in others:
        assert not mean_test_from_stats(row, np.maximum(se, 1e-6), other, alpha=1e-3, dof=15).consistent


def test_the_box_filter_samples_as_before():
    xi = jnp.asarray(np.random.default_rng(1).random(1000), jnp.float32)
    col = jnp.arange(1000, dtype=jnp.float32) % 7
    np.testing.assert_array_equal(np.asarray(film_position(BOX, xi, col, 7)), np.asarray(col + xi))


@pytest.mark.parametrize("spec, message", [
    ("mitchell", "unknown pixel filter 'mitchell'; jaxpt has box, tent, gaussian"),
    ({"type": "tent", "stddev": 1}, "unknown key.s. stddev for a tent filter; it takes radius"),
    ({"type": "gaussian", "stddev": -1}, "camera.filter.stddev: must be a number > 0, got -1"),
    ({"type": "tent", "radius": 100}, "reaches 100 pixels; at most 16"),
    (3, "expected a filter kind"),
])
def test_bad_filters_are_one_line(spec, message):
    data = {"camera": {"eye": [0, 0, 0], "target": [0, 0, -1], "up": [0, 1, 0], "fov": 40, "width": 4,
                       "height": 4, "filter": spec},
            "materials": {"m": {"albedo": [0.5, 0.5, 0.5]}}, "meshes": [{"shape": "rectangle", "material": "m"}]}
    with pytest.raises(SceneError, match=message):
        scene_from_dict(data, ".", "scene.json")
