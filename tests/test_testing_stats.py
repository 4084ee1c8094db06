"""Tests of jaxpt.testing: calibration and power of the statistical tests, sampler tests, I/O.

All randomness is seeded, so every test is deterministic; the bounds are chosen so that a
correct implementation passes with a wide margin while a miscalibrated one (e.g. no
multiplicity correction, z instead of t, ignored stderr dof) fails.
"""

from __future__ import annotations

import math
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxpt.testing import (
    EstimateFileError,
    check_pdf_normalised,
    chi2_direction_test,
    compare_files,
    compare_images,
    load_estimate,
    mean_test,
    mean_test_from_stats,
    pdf_integral,
    plot_chi2,
    read_estimate,
    save_estimate,
    sidak,
)

ALPHA = 0.05


def rate_bounds(alpha: float, n: int) -> tuple[float, float]:
    """alpha -+ 3 binomial standard deviations of a rejection rate over n trials."""
    sd = math.sqrt(alpha * (1 - alpha) / n)
    return alpha - 3 * sd, alpha + 3 * sd


# ------------------------------------------------------------------------------------------
# synthetic renders
# ------------------------------------------------------------------------------------------


def synthetic_scene(rng: np.random.Generator, h: int = 24, w: int = 24, heavy: bool = True):
    """Truth image, and stderr maps for a render A and a reference B.

    heavy: log-normal stderr (a few pixels dominate, like fireflies at light edges); else a
    constant relative stderr. Border ring: exact black in both; a block exact in B only.
    """
    truth = rng.uniform(0.05, 1.0, (h, w, 3))
    if heavy:
        se_a = 0.02 * np.exp(rng.normal(0.0, 1.5, truth.shape))
    else:
        se_a = 0.05 * truth
    se_b = 0.5 * se_a * rng.uniform(0.5, 1.5, truth.shape)
    ring = np.zeros((h, w), bool)
    ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
    truth[ring] = 0.0
    se_a[ring] = 0.0
    se_b[ring] = 0.0
    se_b[2:5, 2:5] = 0.0  # e.g. an analytic reference for a few pixels
    return truth, se_a, se_b


def noisy(rng: np.random.Generator, truth: np.ndarray, se: np.ndarray) -> np.ndarray:
    return truth + se * rng.normal(size=truth.shape)


# ------------------------------------------------------------------------------------------
# compare_images
# ------------------------------------------------------------------------------------------


def test_compare_images_calibrated_under_null():
    n = 400
    rejected, p_values = [], []
    for seed in range(n):
        rng = np.random.default_rng(seed)
        truth, se_a, se_b = synthetic_scene(rng, heavy=seed % 2 == 0)
        a, b = noisy(rng, truth, se_a), noisy(rng, truth, se_b)
        r = compare_images(a, se_a, b, se_b, alpha=ALPHA)
        assert r.n_exact_mismatch == 0
        rejected.append(not r.consistent)
        p_values.append(r.p_value)
    lo, hi = rate_bounds(ALPHA, n)
    rate = float(np.mean(rejected))
    assert lo <= rate <= hi, f"false-rejection rate {rate} outside [{lo:.3f}, {hi:.3f}]"
    # the combined p-value is (close to) uniform under the null: neither liberal nor
    # needlessly conservative anywhere in [0, 1]
    ks = stats.kstest(p_values, "uniform")
    assert ks.pvalue > 1e-3, f"p-values not uniform: KS p = {ks.pvalue:.2g}"


def test_compare_images_calibrated_with_estimated_stderr():
    """stderr from K batch means (dof K-1): dof must be passed, else max|z| is too liberal
    (single-entry mode, block=1: the block sums of the default mode have a high Welch dof)."""
    n, k = 400, 8
    rejected, rejected_ignoring_dof, rejected_blocks = [], [], []
    for seed in range(n):
        rng = np.random.default_rng(10_000 + seed)
        truth, se_a, se_b = synthetic_scene(rng, h=16, w=16)
        est = []
        for se in (se_a, se_b):
            batches = truth + se * math.sqrt(k) * rng.normal(size=(k, *truth.shape))
            est.append((batches.mean(0), batches.std(0, ddof=1) / math.sqrt(k)))
        (a, sa), (b, sb) = est
        r = compare_images(a, sa, b, sb, alpha=ALPHA, a_dof=k - 1, b_dof=k - 1, block=1)
        rejected.append(not r.consistent)
        rejected_ignoring_dof.append(not compare_images(a, sa, b, sb, alpha=ALPHA, block=1).consistent)
        rejected_blocks.append(not compare_images(a, sa, b, sb, alpha=ALPHA, a_dof=k - 1, b_dof=k - 1).consistent)
    lo, hi = rate_bounds(ALPHA, n)
    rate = float(np.mean(rejected))
    assert lo <= rate <= hi, f"false-rejection rate {rate} outside [{lo:.3f}, {hi:.3f}]"
    assert np.mean(rejected_ignoring_dof) > 0.3  # what the dof correction protects against
    rate = float(np.mean(rejected_blocks))
    assert lo <= rate <= hi, f"block-mode false-rejection rate {rate} outside [{lo:.3f}, {hi:.3f}]"


@pytest.mark.parametrize("heavy", [False, True])
def test_compare_images_rejects_global_scale_of_three_sigma(heavy):
    """B scaled by (1 + 3 sigma_image), sigma_image = relative stderr of the image-mean
    difference per channel. With constant relative stderr only the channel test can see it
    (per pixel it is a 0.1-sigma shift): power ~ 0.94 at alpha = 0.05."""
    n = 200
    rejected = []
    for seed in range(n):
        rng = np.random.default_rng(20_000 + seed)
        truth, se_a, se_b = synthetic_scene(rng, heavy=heavy)
        a, b = noisy(rng, truth, se_a), noisy(rng, truth, se_b)
        # the relative stderr of the image-mean difference, from the known truth and stderrs (not
        # from the function under test)
        p = truth.shape[0] * truth.shape[1]
        sigma = np.sqrt(np.sum(se_a**2 + se_b**2, axis=(0, 1))) / p / np.abs(truth.mean(axis=(0, 1)))
        rejected.append(not compare_images(a, se_a, b * (1 + 3 * sigma), se_b, ALPHA).consistent)
    assert np.mean(rejected) >= 0.85


def test_compare_images_detects_single_biased_pixel():
    """A 6-sigma error in one entry of 1728: the single-entry max|z| test (block=1, threshold
    ~4.3) finds it."""
    n = 100
    rejected = []
    for seed in range(n):
        rng = np.random.default_rng(30_000 + seed)
        truth, se_a, se_b = synthetic_scene(rng)
        a, b = noisy(rng, truth, se_a), noisy(rng, truth, se_b)
        a[7, 9, 1] += 6.0 * math.hypot(se_a[7, 9, 1], se_b[7, 9, 1])
        r = compare_images(a, se_a, b, se_b, ALPHA, block=1)
        rejected.append(not r.consistent)
    assert np.mean(rejected) >= 0.85
    assert r.worst_index == (7, 9, 1) or not rejected[-1]


def test_compare_images_blocks_detect_a_biased_region():
    """A 0.8-sigma error on every entry of one 8x8 pixel block of one channel (6.4 sigma for the
    block sum): the default block test finds it (and points at that block); single entries
    (block=1) mostly do not."""
    n = 100
    rejected, rejected_single = [], []
    for seed in range(n):
        rng = np.random.default_rng(40_000 + seed)
        truth, se_a, se_b = synthetic_scene(rng, heavy=False)
        a, b = noisy(rng, truth, se_a), noisy(rng, truth, se_b)
        a[8:16, 16:24, 2] += 0.8 * np.hypot(se_a, se_b)[8:16, 16:24, 2]
        r = compare_images(a, se_a, b, se_b, ALPHA)
        rejected.append(not r.consistent)
        rejected_single.append(not compare_images(a, se_a, b, se_b, ALPHA, block=1).consistent)
    assert np.mean(rejected) >= 0.85
    assert r.worst_block == (1, 2, 2) or not rejected[-1]
    assert np.mean(rejected_single) < 0.5


def test_compare_images_exact_pixels():
    rng = np.random.default_rng(1)
    truth, se_a, se_b = synthetic_scene(rng)
    a, b = noisy(rng, truth, se_a), noisy(rng, truth, se_b)
    # float32 round-off of an exact value is not a mismatch
    a32 = np.where(se_a + se_b == 0, a.astype(np.float32), a)
    r = compare_images(a32, se_a, b, se_b)
    assert r.consistent, str(r)
    assert r.n_exact == int(((se_a == 0) & (se_b == 0)).sum()) > 0
    assert r.n_tested + r.n_exact == a.size
    assert np.all(np.isnan(r.z[(se_a == 0) & (se_b == 0)]))
    assert np.all(np.isfinite(r.z[(se_a > 0) | (se_b > 0)]))
    # one exact pixel differing by 1e-3 -> inconsistent, whatever the noisy pixels say
    a2 = a.copy()
    a2[0, 5, 2] += 1e-3
    r2 = compare_images(a2, se_a, b, se_b)
    assert not r2.consistent and r2.n_exact_mismatch == 1 and r2.p_value == 0.0
    assert "INCONSISTENT" in str(r2) and "exact mismatches: 1" in str(r2)
    # stderr None means exact: identical exact images agree, different ones do not
    assert compare_images(truth, None, truth.copy(), None).consistent
    assert not compare_images(truth, None, truth + 1e-3, None).consistent


def test_compare_images_report_and_fields():
    rng = np.random.default_rng(2)
    truth, se_a, se_b = synthetic_scene(rng)
    a, b = noisy(rng, truth, se_a), noisy(rng, truth, se_b)
    r = compare_images(jnp.asarray(a, dtype=jnp.float32), se_a, b, se_b)  # jax input is fine
    text = str(r)
    assert text.splitlines()[-1].startswith("VERDICT: CONSISTENT")
    for word in ("mean |z|", "std z", "max |z|", "channel z", "p pixels", "p channels"):
        assert word in text
    se_c = np.sqrt((se_a**2 + se_b**2).sum((0, 1))) / (24 * 24)
    np.testing.assert_allclose(r.channel_stderr, se_c)
    np.testing.assert_allclose(r.channel_z, (r.channel_mean_a - r.channel_mean_b) / se_c, rtol=1e-12)
    assert 0.6 < r.mean_abs_z < 1.0 and 0.85 < r.std_z < 1.15
    assert r.p_value == pytest.approx(sidak(min(r.p_pixels, r.p_channels), 2))


def test_compare_images_input_errors():
    x = np.ones((4, 5, 3))
    with pytest.raises(ValueError, match="shape mismatch"):
        compare_images(x, None, np.ones((5, 4, 3)), None)
    bad = x.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="b_mean.*non-finite"):
        compare_images(x, None, bad, None)
    with pytest.raises(ValueError, match="a_stderr.*non-finite"):
        compare_images(x, bad, x, None)
    with pytest.raises(ValueError, match="negative"):
        compare_images(x, -x, x, None)
    with pytest.raises(ValueError, match="a_stderr has shape"):
        compare_images(x, np.ones((4, 5, 2)), x, None)
    with pytest.raises(ValueError, match=r"\(H, W, C\)"):
        compare_images(np.ones((4, 5)), None, np.ones((4, 5)), None)
    with pytest.raises(ValueError, match="alpha"):
        compare_images(x, None, x, None, alpha=1.5)


# ------------------------------------------------------------------------------------------
# mean_test
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(5,), (40, 4)])
def test_mean_test_calibrated(shape):
    """n = 5 scalar samples (t, not z, is needed) and 40 samples of a 4-vector (Sidak)."""
    n = 1000
    rng = np.random.default_rng(3)
    rejected, p_values = [], []
    for _ in range(n):
        samples = 2.0 + 3.0 * rng.normal(size=shape)
        r = mean_test(samples, 2.0, alpha=ALPHA)
        rejected.append(not r.consistent)
        p_values.append(r.p_value)
    lo, hi = rate_bounds(ALPHA, n)
    assert lo <= np.mean(rejected) <= hi
    assert stats.kstest(p_values, "uniform").pvalue > 1e-3


def test_mean_test_detects_one_percent_bias():
    rng = np.random.default_rng(4)
    for _ in range(5):
        unbiased = rng.exponential(1.0, size=400_000)  # skewed like a radiance estimator
        assert mean_test(unbiased, 1.0).consistent
        r = mean_test(1.01 * unbiased, 1.0)
        assert not r.consistent, str(r)
    # vector estimator: only component 2 is biased
    x = rng.exponential(1.0, size=(400_000, 4))
    x[:, 2] *= 1.01
    r = mean_test(x, np.ones(4))
    assert not r.consistent and int(np.nanargmax(np.abs(r.z))) == 2
    assert r.mean.shape == (4,) and r.n_components == 4 and r.dof == 400_000 - 1
    assert "VERDICT: INCONSISTENT" in str(r)


def test_mean_test_from_stats_and_errors():
    r = mean_test_from_stats(1.02, 0.01, 1.0, alpha=0.01)
    assert r.z == pytest.approx(2.0) and r.p_value == pytest.approx(2 * stats.norm.sf(2.0))
    assert r.consistent
    # a zero-stderr component must match exactly
    assert mean_test_from_stats([1.0, 0.0], [0.1, 0.0], [1.0, 0.0]).consistent
    assert not mean_test_from_stats([1.0, 1e-3], [0.1, 0.0], [1.0, 0.0]).consistent
    # t with few dof is wider than z
    assert mean_test_from_stats(3.0, 1.0, 0.0, dof=3).p_value > 2 * stats.norm.sf(3.0)
    with pytest.raises(ValueError, match="at least 2 samples"):
        mean_test(np.ones(1), 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        mean_test(np.array([1.0, np.nan, 2.0]), 1.0)


# ------------------------------------------------------------------------------------------
# sampling tests
# ------------------------------------------------------------------------------------------


@jax.jit
def _cosine_dirs(u):
    r, phi = jnp.sqrt(u[:, 0]), 2.0 * jnp.pi * u[:, 1]  # Malley: uniform disk, project up
    z = jnp.sqrt(jnp.maximum(0.0, 1.0 - u[:, 0]))
    return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)


def cosine_sample(key, n):
    return _cosine_dirs(jax.random.uniform(key, (n, 2)))


def cosine_pdf(d):
    return jnp.maximum(d[:, 2], 0.0) / jnp.pi


def uniform_hemisphere_pdf(d):
    return jnp.where(d[:, 2] > 0, 1.0 / (2.0 * jnp.pi), 0.0)


def sphere_sample(key, n):
    u = jax.random.uniform(key, (n, 2))
    z = 1.0 - 2.0 * u[:, 0]
    r, phi = jnp.sqrt(jnp.maximum(0.0, 1.0 - z * z)), 2.0 * jnp.pi * u[:, 1]
    return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)


def sphere_pdf(d):
    return jnp.full(d.shape[0], 1.0 / (4.0 * jnp.pi))


def test_chi2_cosine_hemisphere(tmp_path):
    key = jax.random.PRNGKey(0)
    ok = chi2_direction_test(cosine_sample, cosine_pdf, key)
    assert ok.consistent, str(ok)
    assert ok.pdf_total == pytest.approx(1.0, abs=1e-6)  # float32 pdf
    assert ok.observed.shape == ok.expected.shape == (32, 64)
    assert ok.observed.sum() == 200_000 and ok.observed[:16].sum() == 0  # all in z > 0
    wrong = chi2_direction_test(cosine_sample, uniform_hemisphere_pdf, key)
    assert not wrong.consistent and wrong.p_value < 1e-12 and wrong.failure is None
    plot_chi2(wrong, tmp_path / "chi2.png")
    assert (tmp_path / "chi2.png").read_bytes()[:4] == b"\x89PNG"


def test_chi2_uniform_sphere_and_phong_lobe():
    ok = chi2_direction_test(sphere_sample, sphere_pdf, jax.random.PRNGKey(1))
    assert ok.consistent and ok.n_bins_used == 32 * 64, str(ok)
    # a narrow lobe: many bins below min_expected get pooled; the quadrature must be exact
    # enough that a correct sampler still passes
    lobe = chi2_direction_test(phong_sampler(40.0), phong_pdf(40.0), jax.random.PRNGKey(2), theta_bins=64)
    assert lobe.consistent and lobe.n_bins_pooled > 0, str(lobe)
    # the same sampler against a 5 % wider lobe is caught
    wrong = chi2_direction_test(phong_sampler(40.0), phong_pdf(38.0), jax.random.PRNGKey(2))
    assert not wrong.consistent, str(wrong)


def phong_sampler(k: float):
    def sample(key, n):
        u = jax.random.uniform(key, (n, 2))
        z = u[:, 0] ** (1.0 / (k + 1.0))
        r, phi = jnp.sqrt(jnp.maximum(0.0, 1.0 - z * z)), 2.0 * jnp.pi * u[:, 1]
        return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)

    return sample


def phong_pdf(k: float):
    def pdf(d):
        return jnp.where(d[:, 2] > 0, (k + 1) / (2 * jnp.pi) * jnp.abs(d[:, 2]) ** k, 0.0)

    return pdf


def test_chi2_immediate_failures_and_calibration():
    def leaky_sample(key, n):  # 1 % of directions flipped below the horizon
        d = cosine_sample(key, n)
        flip = jnp.arange(n) % 100 == 0
        return d.at[:, 2].set(jnp.where(flip, -d[:, 2], d[:, 2]))

    r = chi2_direction_test(leaky_sample, cosine_pdf, jax.random.PRNGKey(3), n_samples=20_000)
    assert not r.consistent and "integrates to 0" in r.failure
    r = chi2_direction_test(lambda key, n: 2.0 * cosine_sample(key, n), cosine_pdf, n_samples=1000)
    assert not r.consistent and "not unit length" in r.failure
    # Sidak level for several tests
    r = chi2_direction_test(cosine_sample, cosine_pdf, n_samples=1000, n_tests=10, alpha=0.01)
    assert r.significance == pytest.approx(1 - 0.99**0.1)
    # p-values of a correct sampler are uniform
    ps = [
        chi2_direction_test(cosine_sample, cosine_pdf, jax.random.PRNGKey(100 + i), 5000, 8, 16).p_value
        for i in range(40)
    ]
    assert stats.kstest(ps, "uniform").pvalue > 1e-3


def test_pdf_integral_and_normalisation():
    value, stderr = pdf_integral(cosine_pdf, n=200_000, key=jax.random.PRNGKey(5))
    assert abs(value - 1.0) < 4 * stderr and stderr < 0.01
    assert check_pdf_normalised(cosine_pdf, n=200_000).consistent

    def double_pdf(d):
        return 2.0 * cosine_pdf(d)

    with pytest.raises(AssertionError, match="not normalised"):
        check_pdf_normalised(double_pdf, n=200_000)
    r = check_pdf_normalised(double_pdf, n=200_000, raise_on_failure=False)
    assert not r.consistent and float(r.mean) == pytest.approx(2.0, rel=0.02)
    # the chi2 test also rejects a wrongly normalised pdf
    assert not chi2_direction_test(cosine_sample, double_pdf, n_samples=20_000).consistent


# ------------------------------------------------------------------------------------------
# compare_io
# ------------------------------------------------------------------------------------------


def test_estimate_round_trip(tmp_path):
    rng = np.random.default_rng(6)
    mean = rng.uniform(size=(6, 7, 3)).astype(np.float32)
    se = rng.uniform(0.01, 0.02, size=(6, 7, 3)).astype(np.float32)
    save_estimate(tmp_path / "a.npz", mean, se, dof=63)
    m, s = load_estimate(tmp_path / "a.npz")
    assert m.dtype == np.float64 and m.shape == (6, 7, 3)
    np.testing.assert_array_equal(m, mean)
    np.testing.assert_array_equal(s, se)
    assert read_estimate(tmp_path / "a.npz").dof == 63.0
    np.save(tmp_path / "exact.npy", mean)
    m, s = load_estimate(tmp_path / "exact.npy")
    np.testing.assert_array_equal(m, mean)
    assert np.all(s == 0)
    # data/cornell layout: X_mean.npy with a sibling X_stderr.npy
    np.save(tmp_path / "ref_mean.npy", mean)
    np.save(tmp_path / "ref_stderr.npy", se)
    np.testing.assert_array_equal(load_estimate(tmp_path / "ref_mean.npy")[1], se)


def test_estimate_file_errors(tmp_path, monkeypatch):
    with pytest.raises(EstimateFileError, match="nope.npz: no such file"):
        load_estimate(tmp_path / "nope.npz")
    np.savez(tmp_path / "mean_only.npz", mean=np.zeros((2, 2, 3)))
    with pytest.raises(EstimateFileError, match=r"mean_only.npz: missing array\(s\) \['stderr'\]"):
        load_estimate(tmp_path / "mean_only.npz")
    np.save(tmp_path / "gray.npy", np.zeros((2, 2)))
    with pytest.raises(EstimateFileError, match=r"gray.npy: mean has shape \(2, 2\)"):
        load_estimate(tmp_path / "gray.npy")
    bad = np.zeros((2, 2, 3))
    bad[0, 0, 0] = np.inf
    np.save(tmp_path / "inf.npy", bad)
    with pytest.raises(EstimateFileError, match="inf.npy: mean has 1 non-finite"):
        load_estimate(tmp_path / "inf.npy")
    (tmp_path / "x.png").write_bytes(b"")
    with pytest.raises(EstimateFileError, match="unknown estimate format"):
        load_estimate(tmp_path / "x.png")
    (tmp_path / "x.exr").write_bytes(b"not an exr")
    monkeypatch.setitem(sys.modules, "OpenEXR", None)  # as if not installed
    with pytest.raises(EstimateFileError, match="pip install OpenEXR"):
        load_estimate(tmp_path / "x.exr")
    assert issubclass(EstimateFileError, ValueError)


def test_exr_round_trip(tmp_path):
    exr = pytest.importorskip("OpenEXR")
    if not hasattr(exr, "File"):
        pytest.skip("writing the test file needs OpenEXR >= 3.3")
    rng = np.random.default_rng(7)
    mean = rng.uniform(size=(5, 4, 3)).astype(np.float32)
    se = rng.uniform(0.01, 0.02, size=(5, 4, 3)).astype(np.float32)
    channels = {c: mean[..., i].copy() for i, c in enumerate("RGB")}
    channels.update({f"stderr.{c}": se[..., i].copy() for i, c in enumerate("RGB")})
    header = {"compression": exr.ZIP_COMPRESSION, "type": exr.scanlineimage}
    with exr.File(header, channels) as f:
        f.write(str(tmp_path / "a.exr"))
    m, s = load_estimate(tmp_path / "a.exr")
    np.testing.assert_array_equal(m, mean)
    np.testing.assert_array_equal(s, se)


def test_compare_files_exit_codes(tmp_path, capsys):
    rng = np.random.default_rng(8)
    truth, se_a, se_b = synthetic_scene(rng, 16, 16)
    save_estimate(tmp_path / "a.npz", noisy(rng, truth, se_a), se_a, dof=np.full(se_a.shape, 1e6))
    save_estimate(tmp_path / "b.npz", noisy(rng, truth, se_b), se_b)
    save_estimate(tmp_path / "c.npz", 1.5 * noisy(rng, truth, se_b), se_b)
    report, code = compare_files(tmp_path / "a.npz", tmp_path / "b.npz", figure=tmp_path / "z.png")
    assert code == 0 and report.consistent, str(report)
    assert (tmp_path / "z.png").read_bytes()[:4] == b"\x89PNG"
    report, code = compare_files(tmp_path / "a.npz", tmp_path / "b.npz", dof_b=1e6)
    assert code == 0
    report, code = compare_files(tmp_path / "a.npz", tmp_path / "c.npz")
    assert code == 1 and not report.consistent
    report, code = compare_files(tmp_path / "a.npz", tmp_path / "missing.npz")
    assert (report, code) == (None, 2)
    assert "missing.npz: no such file" in capsys.readouterr().err
    np.save(tmp_path / "small.npy", np.zeros((4, 4, 3)))
    assert compare_files(tmp_path / "a.npz", tmp_path / "small.npy") == (None, 2)
    assert "shape mismatch" in capsys.readouterr().err
