"""Analytic scenes (:mod:`jaxpt.testing.scenes`): closed forms against jaxpt renders.

Every statistical check is a calibrated test at ``ALPHA`` (from :mod:`jaxpt.testing.stats`) on
i.i.d. batch estimates, and also asserts its own power: a relative bias of ``REL_BIAS`` in any
channel would move that channel's z by at least the Sidak critical value + 1.645 (rejected with
probability >= 95 %). Where an estimator has zero variance (cosine sampling under a uniform dome,
fixed-depth furnaces without roulette) the check is exactness at the float32 rounding bound
instead. Seeds are fixed, so the tests are deterministic.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate
from scipy import stats as st

import jaxpt
from jaxpt.testing import compare_images, mean_test_from_stats
from jaxpt.testing.scenes import (
    _polygon_form_factor,
    disk_light_plane,
    dome_plane,
    furnace_box,
    furnace_series,
    furnace_sphere,
)

ALPHA = 1e-3
REL_BIAS = 0.01
BATCHES = 32
ALBEDO = (0.2, 0.35, 0.5)  # <= 0.5: the roulette keeps the gradient's variance small
EMISSION = (1.0, 0.5, 0.25)
EPS32 = float(np.finfo(np.float32).eps)
DISK = {"light_radius": 0.7, "resolution": 4, "sections": 32}  # a 32-gon: brute-force ray queries, fast


# ----------------------------------------------------------------------------------------------
# helpers


def _batches(scene, spp: int, seed: int) -> np.ndarray:
    """(B, H, W, 3) float64 independent batch images."""
    return np.asarray(jaxpt.render_batches(scene, spp, seed, batches=BATCHES, progress=False), np.float64)


def _gradient_batches(scene, spp: int, seed: int) -> np.ndarray:
    """(B, 3): per-batch d(image mean per channel) / d(albedo of "surface"), path replay."""
    h, w = scene.camera.height, scene.camera.width
    ct = np.full((h, w, 3), 1.0 / (h * w), np.float32)  # channels do not mix: grad[c] = d mean_c / d rho_c
    g = jaxpt.albedo_gradient_batches(scene, ct, spp, seed, batches=BATCHES, progress=False)
    return np.asarray(g, np.float64)[:, scene.material_index("surface")]


def _assert_resolves(test, rel_bias: float = REL_BIAS) -> None:
    """The test would reject a relative bias ``rel_bias`` of any channel with >= 95 % power."""
    k = max(test.n_components, 1)
    level = -np.expm1(np.log1p(-ALPHA) / k)  # Sidak per-component level
    z_crit = st.t.isf(level / 2, test.dof) if test.dof else st.norm.isf(level / 2)
    se = np.atleast_1d(test.stderr)
    shift = rel_bias * np.abs(np.atleast_1d(test.expected))
    assert np.all(shift >= (z_crit + 1.645) * se), (
        f"test too weak for a {rel_bias:.0%} bias: stderr {se}, needs <= {shift / (z_crit + 1.645)}")


def _check(samples: np.ndarray, expected: np.ndarray, *, terms: int, rel_bias: float = REL_BIAS) -> str:
    """Test i.i.d. batch estimates ``samples`` (B, 3) against ``expected`` (3,); returns the report.

    float32 accumulation may shift a mean by up to the worst-case rounding of a sum of ``terms``
    values (+ 16 for the per-path products), ``tol = (terms + 16) eps32 |expected|``: differences
    up to ``tol`` are not counted. Components whose batches all agree within ``tol`` (zero-variance
    estimators) must equal ``expected`` within ``tol``; the others get a one-sample t-test
    (``mean_test_from_stats``, dof B - 1, Sidak over the channels) of the remaining difference.
    """
    x = np.asarray(samples, np.float64)
    e = np.asarray(expected, np.float64)
    n = x.shape[0]
    tol = (terms + 16) * EPS32 * np.abs(e)
    mean = x.mean(axis=0)
    se = x.std(axis=0, ddof=1) / np.sqrt(n)
    exact = np.ptp(x, axis=0) <= tol
    err = np.abs(x - e).max(axis=0)
    assert np.all(err[exact] <= tol[exact]), (
        f"deterministic estimate {mean} != expected {e} (max |err| {err} > rounding bound {tol})")
    if np.all(exact):
        return f"exact: max |err| {err} <= {tol}"
    d = mean - e
    beyond = np.sign(d) * np.maximum(np.abs(d) - tol, 0.0)
    test = mean_test_from_stats(e + beyond, np.where(exact, 0.0, se), e, alpha=ALPHA, dof=n - 1, n_samples=n)
    report = f"(differences beyond the float32 bound {tol})\n{test}"
    assert test.consistent, report
    _assert_resolves(test, rel_bias)
    return report


def _check_pixels(images: np.ndarray, expected: np.ndarray) -> None:
    """Per-pixel test of the batch images (B, H, W, 3) against the constant ``expected`` (3,)."""
    b = images.shape[0]
    mean = images.mean(axis=0)
    se = images.std(axis=0, ddof=1) / np.sqrt(b)
    report = compare_images(mean, se, np.broadcast_to(expected, mean.shape), None, alpha=ALPHA, a_dof=b - 1)
    assert report.consistent, str(report)


def _image_means(images: np.ndarray) -> np.ndarray:
    return images.mean(axis=(1, 2))


# ----------------------------------------------------------------------------------------------
# the closed forms and the geometry themselves (no rendering)


@pytest.mark.parametrize("depth", [1, 2, 5, 9])
def test_furnace_series_is_the_truncated_neumann_series(depth):
    rho, le = np.array(ALBEDO), np.array(EMISSION)
    value, deriv = furnace_series(rho, le, depth)
    for c in range(3):
        poly = np.polynomial.Polynomial(np.ones(depth))  # sum_{k<depth} rho^k
        assert value[c] == pytest.approx(le[c] * poly(rho[c]), rel=1e-12)
        assert deriv[c] == pytest.approx(le[c] * poly.deriv()(rho[c]), rel=1e-12)
    inf_value, inf_deriv = furnace_series(rho, le, -1)
    long_value, long_deriv = furnace_series(rho, le, 400)
    np.testing.assert_allclose(inf_value, long_value, rtol=1e-12)
    np.testing.assert_allclose(inf_deriv, long_deriv, rtol=1e-12)
    assert np.all(furnace_series(rho, le, 0)[0] == 0)


@pytest.mark.parametrize("n", [5, 32, 256])
def test_polygon_form_factor_against_quadrature(n):
    r, h = 0.5, 1.0
    a = r * np.cos(np.pi / n)

    def sector(psi):  # R(psi)^2 / (R^2 + h^2) with R = a / cos(psi)
        rr = (a / np.cos(psi)) ** 2
        return rr / (rr + h * h)

    num = n * integrate.quad(sector, -np.pi / n, np.pi / n, epsabs=1e-14, epsrel=1e-13)[0] / (2 * np.pi)
    assert _polygon_form_factor(r, h, n) == pytest.approx(num, rel=1e-10)
    assert _polygon_form_factor(r, h, 10**6) == pytest.approx(r * r / (r * r + h * h), rel=1e-9)


def _triangles(scene) -> np.ndarray:
    return np.asarray(scene.triangles, np.float64)


@pytest.mark.parametrize("builder", [furnace_box, furnace_sphere])
def test_furnace_geometry_is_closed_and_faces_inward(builder):
    scene, _ = builder(ALBEDO, EMISSION, resolution=4)
    tris = _triangles(scene)
    centroids = tris.mean(axis=1)
    normals = np.asarray(scene.normals, np.float64)
    assert np.all(np.sum(centroids * normals, axis=1) < 0)  # the camera sits at the centre, 0
    # closed: every edge is shared by exactly two triangles, traversed in opposite directions
    keys = np.round(tris, 5)
    directed = {}
    for t in keys:
        for i in range(3):
            edge = (tuple(t[i]), tuple(t[(i + 1) % 3]))
            directed[edge] = directed.get(edge, 0) + 1
    assert all(v == 1 for v in directed.values())
    assert all((b, a) in directed for a, b in directed)
    assert np.allclose(np.asarray(scene.emission), EMISSION) and np.allclose(scene.albedo, [ALBEDO])


def test_dome_and_disk_light_geometry():
    scene, _ = dome_plane(ALBEDO, EMISSION, resolution=4, sections=16)
    tris, normals = _triangles(scene), np.asarray(scene.normals)
    emission = np.asarray(scene.emission)
    disk = np.asarray(scene.tri_material) == scene.material_index("surface")
    assert np.allclose(normals[disk], [0, 1, 0]) and np.allclose(tris[disk][..., 1], 0)
    glowing = emission.max(axis=1) > 0
    assert np.all(tris[glowing][..., 1] >= 0) and np.all(tris[~glowing & ~disk][..., 1] <= 0)
    assert np.all(np.sum(tris.mean(axis=1) * normals, axis=1)[~disk] < 0)  # dome faces inward
    assert np.allclose(emission[glowing], EMISSION) and np.allclose(scene.albedo[1], 0)

    r, h, n = 0.5, 1.0, 32
    scene, _ = disk_light_plane(ALBEDO, EMISSION, light_radius=r, height=h, sections=n)
    tris, normals = _triangles(scene), np.asarray(scene.normals)
    light = np.asarray(scene.emission).max(axis=1) > 0
    assert np.allclose(normals[light], [0, -1, 0]) and np.allclose(tris[light][..., 1], h)
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    assert area[light].sum() == pytest.approx(0.5 * n * r * r * np.sin(2 * np.pi / n), rel=1e-6)
    assert np.allclose(normals[~light], [0, 1, 0]) and np.allclose(tris[~light][..., 1], 0)


# ----------------------------------------------------------------------------------------------
# renders


def test_furnace_box_unbounded_radiance_and_gradient():
    # roulette from depth 10: its tail (~1 % of dL/drho) is what makes gradients noisy; the
    # roulette itself is tested sharply at fixed depth below and in test_render.py
    scene, exp = furnace_box(ALBEDO, EMISSION, resolution=8, rr_depth=10)
    scene = scene.with_settings(integrator="mis")
    spp = 1024
    _check(_image_means(_batches(scene, spp, 1)), exp.radiance, terms=spp // BATCHES)
    # the roulette's rare survivors carry large weights in the gradient (heavy tails): resolve 2 %
    spp = 2048
    _check(_gradient_batches(scene, spp, 2), exp.d_albedo, terms=spp // BATCHES * 64, rel_bias=0.02)


def test_furnace_sphere_unbounded():
    # a curved closed mesh: any leak between its 320 triangles would darken the image
    scene, exp = furnace_sphere(ALBEDO, EMISSION, resolution=8, rr_depth=10)
    spp = 512
    _check(_image_means(_batches(scene.with_settings(integrator="path"), spp, 3)), exp.radiance,
           terms=spp // BATCHES)


@pytest.mark.slow
def test_furnace_fixed_depth_with_roulette():
    scene, exp = furnace_box(ALBEDO, EMISSION, resolution=8, max_depth=6, rr_depth=2)
    scene = scene.with_settings(integrator="path")
    spp = 4096
    images = _batches(scene, spp, 3)
    _check(_image_means(images), exp.radiance, terms=spp // BATCHES)
    _check_pixels(images, exp.radiance)
    # the depth limit matters at this resolution: the unbounded value would be rejected
    unbounded = furnace_series(ALBEDO, EMISSION, -1)[0]
    with pytest.raises(AssertionError, match="INCONSISTENT"):
        _check(_image_means(images), unbounded, terms=spp // BATCHES)


def test_furnace_without_roulette_is_exact():
    # depth 3 < rr_depth and cosine sampling: every path carries exactly Le (1 + rho + rho^2)
    scene, exp = furnace_box(ALBEDO, EMISSION, resolution=4, max_depth=3)
    scene = scene.with_settings(integrator="path")
    spp = 64
    report = _check(_image_means(_batches(scene, spp, 0)), exp.radiance, terms=spp // BATCHES)
    assert report.startswith("exact")
    report = _check(_gradient_batches(scene, spp, 1), exp.d_albedo, terms=spp // BATCHES * 16 * 3)
    assert report.startswith("exact")


def test_dome_plane_with_bsdf_sampling_is_exact():
    # cosine sampling under a uniform dome: every sample is exactly rho Le (zero variance)
    base, exp = dome_plane(ALBEDO, EMISSION, resolution=4, sections=16)
    spp = 64
    scene = base.with_settings(integrator="path")
    report = _check(_image_means(_batches(scene, spp, 0)), exp.radiance, terms=spp // BATCHES)
    assert report.startswith("exact")
    report = _check(_gradient_batches(scene, spp, 1), exp.d_albedo, terms=spp // BATCHES * 16)
    assert report.startswith("exact")
    # the camera sees only the (non-emitting) disk: one segment gives black
    black = _batches(base.with_settings(integrator="path", max_depth=1), spp, 0)
    assert np.all(black == 0)


@pytest.mark.slow
@pytest.mark.parametrize("integrator,spp,rel_bias", [("nee", 10240, 0.02), ("mis", 6144, REL_BIAS)])
def test_dome_plane_with_light_sampling(integrator, spp, rel_bias):
    # light sampling alone is noisy under a dome (each light triangle seen at a grazing angle)
    scene, exp = dome_plane(ALBEDO, EMISSION, resolution=4, sections=16)
    scene = scene.with_settings(integrator=integrator)
    images = _batches(scene, spp, 5)
    _check(_image_means(images), exp.radiance, terms=spp // BATCHES, rel_bias=rel_bias)
    _check_pixels(images, exp.radiance)


@pytest.mark.slow
@pytest.mark.parametrize("integrator,spp,rel_bias", [("path", 49152, 0.02), ("mis", 4096, REL_BIAS)])
def test_disk_light_plane(integrator, spp, rel_bias):
    # BSDF sampling alone hits the light with probability 1/3 (noisy): it resolves a 2 % bias
    base, exp = disk_light_plane(ALBEDO, EMISSION, **DISK)
    scene = base.with_settings(integrator=integrator)
    images = _batches(scene, spp, 6)
    _check(_image_means(images), exp.radiance, terms=spp // BATCHES, rel_bias=rel_bias)
    _check_pixels(images, exp.radiance)
    if rel_bias <= 0.01:
        # negative control: 2 % more emission than the closed form assumes (twice the bias the test
        # resolves with 95 % power) is rejected
        brighter, _ = disk_light_plane(ALBEDO, tuple(1.02 * np.array(EMISSION)), **DISK)
        with pytest.raises(AssertionError, match="INCONSISTENT"):
            _check(_image_means(_batches(brighter.with_settings(integrator=integrator), spp, 7)),
                   exp.radiance, terms=spp // BATCHES)


@pytest.mark.slow
def test_disk_light_plane_gradient():
    scene, exp = disk_light_plane(ALBEDO, EMISSION, **DISK)
    spp = 4096
    _check(_gradient_batches(scene.with_settings(integrator="mis"), spp, 8), exp.d_albedo,
           terms=spp // BATCHES * 16)
