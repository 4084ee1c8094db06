"""Tests for direction samplers and their densities (BSDF / light / phase-function sampling).

Conventions: directions are unit 3-vectors, shape (n, 3), in the frame the sampler uses
(for a local shading frame the normal is +z). ``sample(key, n) -> (n, 3)`` takes a
``jax.random`` key; ``pdf(dirs) -> (m,)`` is the density with respect to solid angle and
must integrate to 1 over the sphere. Both may return jax or numpy arrays. Spherical
coordinates: z = cos(theta) in [-1, 1], phi = atan2(y, x) in [0, 2 pi); the solid angle
element is dz dphi, so bins uniform in (z, phi) have equal area.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats as _st

from jaxpt.plotting import plot_chi2
from jaxpt.testing.stats import MeanTest, mean_test_from_stats

__all__ = [
    "Chi2Result",
    "check_pdf_normalised",
    "chi2_direction_test",
    "pdf_integral",
    "plot_chi2",
    "sphere_directions",
]

SampleFn = Callable[[object, int], object]
PdfFn = Callable[[object], object]

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(3)  # on [-1, 1]


def _default_key(key: object | None, seed: int = 0) -> object:
    import jax

    return jax.random.PRNGKey(seed) if key is None else key


def sphere_directions(z: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit directions (..., 3) from z = cos(theta) and phi (same shapes)."""
    z = np.asarray(z, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def _composite_nodes(edges: np.ndarray, sub: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite 3-point Gauss-Legendre nodes/weights, ``sub`` cells per interval.

    Returns (nbins, sub*3) arrays; nodes never lie on bin edges (so a density that jumps
    at an edge, e.g. a hemisphere, is integrated exactly per bin).
    """
    lo, hi = edges[:-1, None], edges[1:, None]
    t = (np.arange(sub)[:, None] + 0.5 * (_GL_NODES[None, :] + 1.0)) / sub  # (sub, 3) in (0,1)
    t = t.reshape(-1)
    w = np.tile(0.5 * _GL_WEIGHTS, sub) / sub
    return lo + (hi - lo) * t[None, :], (hi - lo) * w[None, :]


def _eval_pdf(pdf: PdfFn, dirs: np.ndarray) -> np.ndarray:
    vals = np.asarray(pdf(dirs), dtype=np.float64)
    if vals.shape != (dirs.shape[0],):
        vals = vals.reshape(-1)
        if vals.shape != (dirs.shape[0],):
            raise ValueError(f"pdf returned shape {vals.shape} for {dirs.shape[0]} directions")
    return vals


@dataclass(frozen=True)
class Chi2Result:
    """Result of :func:`chi2_direction_test`.

    ``observed`` (int) and ``expected`` (float) are (theta_bins, phi_bins) histograms over
    (z = cos theta from -1 to 1, phi from 0 to 2 pi), before pooling. ``p_value`` is the raw
    chi-square p; the test rejects when ``p_value <= significance`` (Sidak-adjusted alpha for
    ``n_tests``) or when ``failure`` is set (an immediate failure, explained in words).
    """

    statistic: float
    dof: int
    p_value: float
    significance: float
    alpha: float
    n_tests: int
    consistent: bool
    observed: np.ndarray
    expected: np.ndarray
    n_samples: int
    n_bins_used: int
    n_bins_pooled: int
    pdf_total: float
    failure: str | None = None

    def __str__(self) -> str:
        t, p = self.observed.shape
        verdict = "CONSISTENT" if self.consistent else "INCONSISTENT"
        lines = [
            f"chi2 direction test: {self.n_samples} samples, {t}x{p} bins (cos theta x phi)",
            f"  bins used          {self.n_bins_used} ({self.n_bins_pooled} pooled into one)",
            f"  integral of pdf    {self.pdf_total:.6f} (should be 1)",
            f"  chi2 / dof         {self.statistic:.2f} / {self.dof}",
            (
                f"  p-value            {self.p_value:.4g} (reject at <= {self.significance:.3g},"
                f" alpha {self.alpha:g} over {self.n_tests} test(s))"
            ),
        ]
        if self.failure:
            lines.append(f"  FAILURE            {self.failure}")
        lines.append(f"VERDICT: {verdict}")
        return "\n".join(lines)


def chi2_direction_test(
    sample: SampleFn,
    pdf: PdfFn,
    key: object | None = None,
    n_samples: int = 200_000,
    theta_bins: int = 32,
    phi_bins: int = 64,
    alpha: float = 0.01,
    min_expected: float = 5.0,
    *,
    n_tests: int = 1,
    subdivisions: int = 4,
    unit_tol: float = 1e-3,
) -> Chi2Result:
    """Pearson chi-square test that ``sample`` draws directions distributed as ``pdf``.

    Bins are equal-area in (z = cos theta, phi) over the whole sphere; expected counts are
    ``n_samples * integral of pdf over the bin`` (composite 3-point Gauss-Legendre,
    ``subdivisions`` cells per bin and axis; use an even ``theta_bins`` so z = 0 is an edge).
    Bins with expected < ``min_expected`` are pooled into one (merged into the smallest
    other bin if the pool is still too small); bins with zero expected and zero observed
    are dropped. Immediate failures: non-finite or non-unit samples (``unit_tol``),
    negative / non-finite pdf values, samples in a bin where the pdf integrates to 0.
    ``n_tests``: how many such tests the caller runs; the significance is the Sidak level
    ``1 - (1 - alpha)**(1/n_tests)``. The pdf must be normalised (its total enters the
    expected counts, so a wrongly normalised pdf is rejected too).
    """
    if n_tests < 1:
        raise ValueError(f"n_tests must be >= 1, got {n_tests}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if theta_bins < 1 or phi_bins < 1 or subdivisions < 1:
        raise ValueError("theta_bins, phi_bins and subdivisions must be >= 1")
    significance = float(-np.expm1(np.log1p(-alpha) / n_tests))
    key = _default_key(key)

    # --- expected counts --------------------------------------------------------------------
    z_edges = np.linspace(-1.0, 1.0, theta_bins + 1)
    phi_edges = np.linspace(0.0, 2.0 * np.pi, phi_bins + 1)
    zn, zw = _composite_nodes(z_edges, subdivisions)  # (T, q)
    pn, pw = _composite_nodes(phi_edges, subdivisions)  # (P, q)
    q = zn.shape[1]
    phi_flat = pn.reshape(-1)
    integral = np.empty((theta_bins, phi_bins))
    bad_pdf = 0
    for i in range(theta_bins):  # one pdf call per theta row: same shape every call (jit once)
        zz, pp = np.meshgrid(zn[i], phi_flat, indexing="ij")  # (q, P*q)
        vals = _eval_pdf(pdf, sphere_directions(zz, pp).reshape(-1, 3)).reshape(q, phi_bins, q)
        bad = ~np.isfinite(vals) | (vals < 0)
        if np.any(bad):
            bad_pdf += int(bad.sum())
            vals = np.where(bad, 0.0, vals)
        integral[i] = np.einsum("a,abc,bc->b", zw[i], vals, pw)
    expected = n_samples * integral
    pdf_total = float(integral.sum())

    # --- observed counts --------------------------------------------------------------------
    dirs = np.asarray(sample(key, n_samples), dtype=np.float64)
    failures = []
    if dirs.shape != (n_samples, 3):
        raise ValueError(f"sample(key, {n_samples}) returned shape {dirs.shape}")
    finite = np.all(np.isfinite(dirs), axis=1)
    if not np.all(finite):
        failures.append(f"{int((~finite).sum())} non-finite sample(s)")
        dirs = dirs[finite]
    norm = np.linalg.norm(dirs, axis=1)
    off = np.abs(norm - 1.0) > unit_tol
    if np.any(off):
        failures.append(f"{int(off.sum())} sample(s) not unit length (e.g. |d| = {norm[off][0]:.6g})")
    iz = np.clip(np.floor((dirs[:, 2] + 1.0) * 0.5 * theta_bins), 0, theta_bins - 1)
    phi = np.mod(np.arctan2(dirs[:, 1], dirs[:, 0]), 2.0 * np.pi)
    ip = np.clip(np.floor(phi / (2.0 * np.pi) * phi_bins), 0, phi_bins - 1)
    flat = iz.astype(np.int64) * phi_bins + ip.astype(np.int64)
    observed = np.bincount(flat, minlength=theta_bins * phi_bins).reshape(theta_bins, phi_bins)

    if bad_pdf:
        failures.append(f"pdf returned {bad_pdf} negative or non-finite value(s)")
    zero = (expected <= 0) & (observed > 0)
    if np.any(zero):
        i, j = np.argwhere(zero)[0]
        failures.append(
            f"{int(observed[zero].sum())} sample(s) in {int(zero.sum())} bin(s) where the pdf"
            f" integrates to 0 (e.g. z in [{z_edges[i]:.3f}, {z_edges[i + 1]:.3f}],"
            f" phi in [{phi_edges[j]:.3f}, {phi_edges[j + 1]:.3f}])"
        )

    # --- pooling and statistic --------------------------------------------------------------
    e = expected.reshape(-1)
    o = observed.reshape(-1).astype(np.float64)
    keep = e > 0
    e, o = e[keep], o[keep]
    small = e < min_expected
    n_pooled = int(small.sum())
    e_big, o_big = e[~small], o[~small]
    if n_pooled:
        e_pool, o_pool = float(e[small].sum()), float(o[small].sum())
        if e_pool >= min_expected or e_big.size == 0:
            e_big, o_big = np.append(e_big, e_pool), np.append(o_big, o_pool)
        else:
            k = int(np.argmin(e_big))
            e_big, o_big = e_big.copy(), o_big.copy()
            e_big[k] += e_pool
            o_big[k] += o_pool
    # samples outside every used bin (in zero-expected bins) were reported above
    n_used = int(e_big.size)
    dof = max(n_used - 1, 0)
    if n_used:
        statistic = float(np.sum((o_big - e_big) ** 2 / e_big))
        p_value = float(_st.chi2.sf(statistic, dof)) if dof > 0 else 1.0
    else:
        statistic, p_value = float("nan"), 0.0
        failures.append("pdf integrates to 0 everywhere")
    failure = "; ".join(failures) if failures else None
    return Chi2Result(
        statistic=statistic,
        dof=dof,
        p_value=p_value,
        significance=significance,
        alpha=float(alpha),
        n_tests=int(n_tests),
        consistent=bool(failure is None and p_value > significance),
        observed=observed,
        expected=expected,
        n_samples=int(n_samples),
        n_bins_used=n_used,
        n_bins_pooled=n_pooled,
        pdf_total=pdf_total,
        failure=failure,
    )


def pdf_integral(
    pdf: PdfFn, n: int = 1_000_000, key: object | None = None, *, batch: int = 262_144
) -> tuple[float, float]:
    """Monte Carlo integral of ``pdf`` over the sphere with uniform directions: (value, stderr).

    value = 4 pi * mean(pdf(d)), stderr = 4 pi * std(pdf(d)) / sqrt(n). Should be 1. For a
    sharply peaked pdf the stderr is large and itself unreliable: prefer the deterministic
    total reported by :func:`chi2_direction_test` (``pdf_total``) there. Raises ValueError on
    negative or non-finite pdf values.
    """
    import jax

    key = _default_key(key, seed=1)
    n = int(n)
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    total, total_sq, done = 0.0, 0.0, 0
    while done < n:
        m = min(batch, n - done)
        key, sub = jax.random.split(key)
        u = np.asarray(jax.random.uniform(sub, (m, 2), dtype=np.float32), dtype=np.float64)
        dirs = sphere_directions(1.0 - 2.0 * u[:, 0], 2.0 * np.pi * u[:, 1])
        vals = _eval_pdf(pdf, dirs)
        if not np.all(np.isfinite(vals)) or np.any(vals < 0):
            raise ValueError("pdf returned negative or non-finite values")
        total += float(vals.sum())
        total_sq += float(np.square(vals).sum())
        done += m
    mean = total / n
    var = max(total_sq / n - mean * mean, 0.0) * n / (n - 1)
    four_pi = 4.0 * np.pi
    return four_pi * mean, four_pi * float(np.sqrt(var / n))


def check_pdf_normalised(
    pdf: PdfFn,
    n: int = 1_000_000,
    key: object | None = None,
    *,
    z_threshold: float = 4.0,
    raise_on_failure: bool = True,
) -> MeanTest:
    """Check that ``pdf`` integrates to 1 over the sphere: ``|value - 1| < z_threshold * se``.

    Returns the :class:`~jaxpt.testing.stats.MeanTest` (alpha = two-sided p of
    ``z_threshold``); raises AssertionError with the report if it fails and
    ``raise_on_failure``.
    """
    value, stderr = pdf_integral(pdf, n=n, key=key)
    alpha = float(2.0 * _st.norm.sf(z_threshold))
    result = mean_test_from_stats(value, stderr, 1.0, alpha=alpha, n_samples=int(n))
    if raise_on_failure and not result.consistent:
        raise AssertionError(
            f"pdf is not normalised: integral = {value:.6g} +- {stderr:.3g}"
            f" (|z| = {abs(float(result.z)):.2f} >= {z_threshold:g})"
        )
    return result


