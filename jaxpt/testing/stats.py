"""Calibrated consistency tests for Monte Carlo estimates (pure numpy/scipy).

Conventions
-----------
- An *estimate* is a mean and its standard error (stderr) of the same shape; stderr 0 (or
  ``None``) means the value is exact (analytic, or deterministic such as a black background).
- ``dof`` is the number of degrees of freedom of an estimated stderr (``None`` or ``inf``: the
  stderr is known, or estimated from so many samples that the z-score is normal). For a stderr
  computed from K independent batch means with ``ddof=1`` pass ``dof=K-1``; z-scores are then
  referred to Student's t (Welch-Satterthwaite when two estimates are combined).
- Every test returns a p-value that is already corrected for the multiple comparisons it makes,
  and ``consistent = p_value > alpha``. Under the null hypothesis (both estimates unbiased,
  stderrs correct, independent noise) the probability of ``consistent == False`` is at most
  ``alpha`` and, for independent Gaussian noise, equal to it up to a tiny Sidak slack.
- Inputs may be numpy or jax arrays (converted with ``np.asarray``, computed in float64).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats as _st

__all__ = [
    "ImageComparison",
    "MeanTest",
    "compare_images",
    "mean_test",
    "mean_test_from_stats",
    "sidak",
    "two_sided_p",
]

_EXPECTED_FRAC_ABOVE_4 = float(2.0 * _st.norm.sf(4.0))


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------


def sidak(p_min: float, k: int) -> float:
    """Sidak-corrected p-value of the smallest of ``k`` p-values: ``1 - (1 - p_min)**k``.

    Exact for independent tests; conservative (valid) for two-sided tests of jointly Gaussian
    statistics with any correlation (Sidak's inequality). ``k <= 0`` gives 1.
    """
    p_min = float(p_min)
    if k <= 0 or p_min >= 1.0:
        return 1.0
    if p_min <= 0.0:
        return 0.0
    return float(-np.expm1(k * np.log1p(-p_min)))


def two_sided_p(z: np.ndarray | float, dof: np.ndarray | float | None = None) -> np.ndarray:
    """Two-sided p-value ``P(|T| >= |z|)``: normal for ``dof`` None/inf, else Student's t."""
    a = np.abs(np.asarray(z, dtype=np.float64))
    p = 2.0 * _st.norm.sf(a)
    if dof is None:
        return p
    dof = np.broadcast_to(np.asarray(dof, dtype=np.float64), a.shape)
    finite = np.isfinite(dof)
    if np.any(finite):
        pt = 2.0 * _st.t.sf(a, np.where(finite, dof, 1.0))
        p = np.where(finite, pt, p)
    return p


def _check_alpha(alpha: float) -> float:
    alpha = float(alpha)
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    return alpha


def _finite_array(x: object, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    bad = ~np.isfinite(arr)
    if np.any(bad):
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} has {int(bad.sum())} non-finite value(s) (NaN/inf), first at index {first}")
    return arr


def _stderr_array(x: object | None, shape: tuple[int, ...], name: str) -> np.ndarray:
    if x is None:
        return np.zeros(shape)
    arr = _finite_array(x, name)
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}") from None
    if np.any(arr < 0):
        raise ValueError(f"{name} has {int((arr < 0).sum())} negative value(s)")
    return arr


def _dof_array(x: object | None, shape: tuple[int, ...], name: str) -> np.ndarray:
    if x is None:
        return np.full(shape, np.inf)
    arr = np.asarray(x, dtype=np.float64)
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(f"{name} has shape {arr.shape}, not broadcastable to {shape}") from None
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 (inf or None for a known stderr)")
    return arr


def _welch_dof(va: np.ndarray, dof_a: np.ndarray, vb: np.ndarray, dof_b: np.ndarray) -> np.ndarray:
    """Welch-Satterthwaite dof of a difference with variances va, vb (inf where exact/known)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        den = np.where(np.isfinite(dof_a), va**2 / dof_a, 0.0) + np.where(
            np.isfinite(dof_b), vb**2 / dof_b, 0.0
        )
        return np.where(den > 0, (va + vb) ** 2 / np.where(den > 0, den, 1.0), np.inf)


def _fmt(x: float, spec: str = ".4g") -> str:
    return "nan" if not np.isfinite(x) else format(float(x), spec)


# --------------------------------------------------------------------------------------------
# image comparison
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImageComparison:
    """Result of :func:`compare_images`; ``z = (a - b) / sqrt(se_a**2 + se_b**2)``.

    Arrays are float64: ``z`` (H, W, C), NaN where both stderrs are 0; ``channel_*`` (C,).
    ``p_pixels``: Sidak-corrected p of max |block z| over the tested pixel blocks (``block`` x
    ``block`` pixels per channel; ``block = 1``: single entries), ``block_z`` (ceil(H/b),
    ceil(W/b), C) their z (NaN: untested), ``max_abs_block_z`` / ``worst_block`` the largest.
    ``p_channels``: Sidak-corrected p of max |channel_z| over the channels.
    ``p_value``: 0 if an exact entry mismatches, else Sidak over the two families.
    """

    z: np.ndarray
    mean_abs_z: float
    std_z: float
    max_abs_z: float
    worst_index: tuple[int, int, int] | None
    n_entries: int
    n_tested: int
    n_exact: int
    n_exact_mismatch: int
    frac_above_4: float
    channel_mean_a: np.ndarray
    channel_mean_b: np.ndarray
    channel_stderr: np.ndarray
    channel_z: np.ndarray
    p_pixels: float
    p_channels: float
    p_value: float
    alpha: float
    consistent: bool
    #: the smallest degrees of freedom of a tested entry's stderr (Welch; inf: known stderrs)
    min_dof: float = float("inf")
    block: int = 1
    block_z: np.ndarray | None = None
    max_abs_block_z: float = float("nan")
    worst_block: tuple[int, int, int] | None = None
    #: warnings about the validity of the verdict (e.g. stderrs from too few batches)
    notes: tuple[str, ...] = ()
    #: entries left out: whole blocks too heavy-tailed to judge (``a_third``/``b_third``)
    n_excluded: int = 0

    @property
    def channel_rel_stderr(self) -> np.ndarray:
        """Relative stderr of the image-mean difference per channel (resolution of the test)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            ref = np.maximum(np.abs(self.channel_mean_b), np.abs(self.channel_mean_a))
            return self.channel_stderr / ref

    def __str__(self) -> str:
        h, w, c = self.z.shape

        def vec(x: np.ndarray, spec: str) -> str:
            return " ".join(_fmt(v, spec) for v in x)

        worst = "" if self.worst_index is None else " at (row {}, col {}, ch {})".format(*self.worst_index)
        blk = "" if self.worst_block is None else " at block (row {}, col {}, ch {})".format(*self.worst_block)
        verdict = "CONSISTENT" if self.consistent else "INCONSISTENT"
        cmp = ">" if self.consistent else "<="
        lines = [
            f"image comparison {h}x{w}x{c}, z = (A - B) / sqrt(se_A^2 + se_B^2)",
            (
                f"  tested entries     {self.n_tested} of {self.n_entries}"
                f" (exact: {self.n_exact}, exact mismatches: {self.n_exact_mismatch})"
            ),
            f"  mean |z|           {_fmt(self.mean_abs_z, '.3f')} (N(0,1): 0.798)",
            f"  std z              {_fmt(self.std_z, '.3f')} (N(0,1): 1)",
            f"  max |z|            {_fmt(self.max_abs_z, '.3f')}{worst}",
            (
                f"  |z| > 4            {_fmt(100 * self.frac_above_4, '.4f')} %"
                f" (N(0,1): {100 * _EXPECTED_FRAC_ABOVE_4:.4f} %)"
            ),
            f"  channel mean A     {vec(self.channel_mean_a, '.6g')}",
            f"  channel mean B     {vec(self.channel_mean_b, '.6g')}",
            f"  channel rel. se    {vec(self.channel_rel_stderr, '.2e')}",
            f"  channel z          {vec(self.channel_z, '.3f')}",
            f"  max |block z|      {_fmt(self.max_abs_block_z, '.3f')}{blk} ({self.block}x{self.block} pixel blocks)",
            f"  p pixels           {_fmt(self.p_pixels)} (Sidak on max |block z|)",
            f"  p channels         {_fmt(self.p_channels)} (Sidak on max |channel z|)",
            f"VERDICT: {verdict} (p = {_fmt(self.p_value)} {cmp} alpha = {self.alpha:g})",
        ]
        return "\n".join(lines + [f"WARNING: {n}" for n in self.notes])


#: Below this many degrees of freedom a stderr estimate makes the per-pixel test unreliable on
#: skewed pixels (the README's reference -> compare example gave false alarms at 7; see
#: tests/test_comparison_calibration.py): `compare_images` then adds a note.
MIN_RELIABLE_DOF = 31
#: Pixel block side of the local test of `compare_images` (see there).
DEFAULT_BLOCK = 8
#: The largest skewness of an estimate (or of a block's summed difference) that a z statistic
#: tolerates: ~ 1 / sqrt(k) where k batches met its rare paths, so about ten (see
#: :mod:`jaxpt.reference`, which flags entries by it, and `compare_images`, which leaves out blocks).
MAX_MEAN_SKEW = 0.3


def compare_images(
    a_mean: object,
    a_stderr: object | None,
    b_mean: object,
    b_stderr: object | None,
    alpha: float = 0.01,
    *,
    a_dof: object | None = None,
    b_dof: object | None = None,
    exact_rtol: float = 1e-6,
    exact_atol: float = 1e-12,
    block: int = DEFAULT_BLOCK,
    a_third: object | None = None,
    b_third: object | None = None,
    a_spp: int = 0,
    b_spp: int = 0,
) -> ImageComparison:
    """Test whether two independent estimates of the same (H, W, C) image agree.

    ``*_stderr``: per-entry standard error (same shape, broadcastable, or None = exact).
    ``*_dof``: degrees of freedom of the stderr estimates (None = known / normal z).
    Entries where both stderrs are 0 must agree within ``exact_rtol``/``exact_atol``
    (float32 round-off); any mismatch makes the result inconsistent (p = 0).

    Two families of tests, each Sidak-corrected, combined by Sidak (total size <= alpha):
    max |z| over ``block`` x ``block`` pixel blocks per channel (sensitive to local errors: a
    block's z is the summed difference over its summed variance, with Welch's dof), and
    per-channel whole-image mean (sensitive to small global bias: it resolves a relative bias
    of about 3x ``channel_rel_stderr``). Pixels are assumed independent.

    Why blocks (default `DEFAULT_BLOCK`): per-pixel render estimates are skewed (light found by
    BSDF sampling, caustics), and a Sidak-corrected max over ~10^4 pixels needs the far tail of
    each z to be normal. On the bundled Cornell box (64 spp per batch, against its Mitsuba
    reference) single-pixel tests rejected 17-26 % of unbiased renders at alpha = 0.01, with 8
    to 64 batches; 8x8 blocks, whose sums are near-normal, rejected at about alpha
    (tests/test_comparison_calibration.py). ``block = 1`` tests single entries (valid for
    near-normal data, e.g. batches of many samples).

    Heavy tails: ``*_third`` (H, W, C), the third central moment of each entry's estimate
    (:mod:`jaxpt.reference` saves it). A block whose summed difference is too skewed for a z
    statistic, ``sum kappa3 / (sum v)^1.5 > MAX_MEAN_SKEW`` in absolute value (too few rare
    paths met: its stated error is not to be trusted), is left out of both families, and a note
    says how many entries were not judged. With both sample counts ``*_spp`` (and a third moment
    from at least one), each entry's per-sample variance and third moment are taken from the
    estimate that shows the larger (the one that met its rare paths more often) and scaled to
    each estimate's sample count (``/ n``, ``/ n^2``): so a short estimate that never met a rare
    path the long one met many times is still seen to be too skewed at its own sample count.
    """
    alpha = _check_alpha(alpha)
    if isinstance(block, bool) or int(block) != block or block < 1:
        raise ValueError(f"block must be a positive integer, got {block!r}")
    block = int(block)
    a = _finite_array(a_mean, "a_mean")
    b = _finite_array(b_mean, "b_mean")
    if a.shape != b.shape:
        raise ValueError(f"shape mismatch: a_mean has shape {a.shape}, b_mean has {b.shape}")
    if a.ndim != 3 or a.size == 0:
        raise ValueError(f"images must have shape (H, W, C), got {a.shape}")
    shape = a.shape
    se_a = _stderr_array(a_stderr, shape, "a_stderr")
    se_b = _stderr_array(b_stderr, shape, "b_stderr")
    nu_a = _dof_array(a_dof, shape, "a_dof")
    nu_b = _dof_array(b_dof, shape, "b_dof")

    va, vb = se_a**2, se_b**2
    keep = np.ones(shape, bool)
    if a_third is not None or b_third is not None:
        k3a, k3b = (np.zeros(shape) if t is None else np.broadcast_to(np.asarray(t, np.float64), shape)
                    for t in (a_third, b_third))
        if a_spp > 0 and b_spp > 0:  # per-sample moments from the better-informed estimate
            s2 = np.maximum(va * a_spp, vb * b_spp)
            s3a, s3b = k3a * float(a_spp) ** 2, k3b * float(b_spp) ** 2
            s3 = np.where(np.abs(s3a) >= np.abs(s3b), s3a, s3b)
            k3, vd = s3 / float(a_spp) ** 2 - s3 / float(b_spp) ** 2, s2 / a_spp + s2 / b_spp
        else:
            k3, vd = k3a - k3b, va + vb
        skewed = skewed_blocks(k3, vd, block)
        keep = ~np.repeat(np.repeat(skewed, block, axis=0), block, axis=1)[:shape[0], :shape[1]]
    n_excluded = int((~keep).sum())
    v = np.where(keep, va + vb, 0.0)
    tested = v > 0
    exact = ~tested & keep
    diff = np.where(keep, a - b, 0.0)
    z = np.full(shape, np.nan)
    z[tested] = diff[tested] / np.sqrt(v[tested])
    nu = _welch_dof(va, nu_a, vb, nu_b)

    n_tested = int(tested.sum())
    mismatch = exact & ~np.isclose(a, b, rtol=exact_rtol, atol=exact_atol)
    n_mismatch = int(mismatch.sum())

    block_z, max_block_z, worst_block = _block_z(diff, v, nu, block)
    if n_tested:
        zt = z[tested]
        absz = np.abs(zt)
        bz, bnu = block_z[0], block_z[1]
        btested = np.isfinite(bz)
        p_block = two_sided_p(bz[btested], bnu[btested])
        p_pixels = sidak(float(p_block.min()), int(btested.sum()))
        masked = np.where(tested, np.abs(z), -1.0)
        worst = tuple(int(i) for i in np.unravel_index(int(np.argmax(masked)), shape))
        mean_abs_z, std_z = float(absz.mean()), float(zt.std())
        max_abs_z, frac4 = float(absz.max()), float((absz > 4).mean())
        min_dof = float(np.min(nu[tested]))
    else:
        p_pixels, worst = 1.0, None
        mean_abs_z = std_z = max_abs_z = frac4 = float("nan")
        min_dof = float("inf")
    notes = []
    if min_dof < MIN_RELIABLE_DOF:
        notes.append(
            f"a standard error has only {min_dof:.3g} degrees of freedom (< {MIN_RELIABLE_DOF}): with "
            "skewed pixels (light found by BSDF sampling, caustics) per-pixel t statistics from so few "
            "batches are not t-distributed and the max |z| test can give false alarms; estimate "
            f"stderrs from at least {MIN_RELIABLE_DOF + 1} batches (jaxpt reference: --min-batches)")

    if n_excluded:
        notes.append(f"{n_excluded} entries in whole {block}x{block} pixel blocks not judged: heavy-tailed "
                     "there (too few rare paths met; their stated error is too small, see jaxpt.reference)")
    # whole-image mean per channel (independent pixels, the judged ones): se = sqrt(sum se^2) / n
    n_pix = np.maximum(keep.sum(axis=(0, 1)), 1)
    ch_a, ch_b = np.where(keep, a, 0.0).sum(axis=(0, 1)) / n_pix, np.where(keep, b, 0.0).sum(axis=(0, 1)) / n_pix
    v_sum = v.sum(axis=(0, 1))
    ch_se = np.sqrt(v_sum) / n_pix
    with np.errstate(divide="ignore", invalid="ignore"):
        ch_z = np.where(ch_se > 0, (ch_a - ch_b) / np.where(ch_se > 0, ch_se, 1.0), np.nan)
        den = np.where(np.isfinite(nu), v**2 / np.where(np.isfinite(nu), nu, 1.0), 0.0)
        den = den.sum(axis=(0, 1))
        ch_nu = np.where(den > 0, v_sum**2 / np.where(den > 0, den, 1.0), np.inf)
    has_se = ch_se > 0
    if np.any(has_se):
        p_ch = two_sided_p(ch_z[has_se], ch_nu[has_se])
        p_channels = sidak(float(p_ch.min()), int(has_se.sum()))
    else:
        p_channels = 1.0

    if n_mismatch:
        p_value = 0.0
    elif n_tested:
        p_value = sidak(min(p_pixels, p_channels), 2)
    else:
        p_value = 1.0

    return ImageComparison(
        z=z,
        mean_abs_z=mean_abs_z,
        std_z=std_z,
        max_abs_z=max_abs_z,
        worst_index=worst,  # type: ignore[arg-type]
        n_entries=int(a.size),
        n_tested=n_tested,
        n_exact=int(exact.sum()),
        n_exact_mismatch=n_mismatch,
        frac_above_4=frac4,
        channel_mean_a=ch_a,
        channel_mean_b=ch_b,
        channel_stderr=ch_se,
        channel_z=ch_z,
        p_pixels=float(p_pixels),
        p_channels=float(p_channels),
        p_value=float(p_value),
        alpha=alpha,
        consistent=bool(p_value > alpha),
        min_dof=min_dof,
        notes=tuple(notes),
        block=block,
        block_z=block_z[0],
        max_abs_block_z=max_block_z,
        worst_block=worst_block,
        n_excluded=n_excluded,
    )


def _block_sums(x: np.ndarray, block: int) -> np.ndarray:
    """Sums of ``x`` (H, W, C) over ``block`` x ``block`` pixel blocks per channel (zero-padded):
    (ceil(H/b), ceil(W/b), C)."""
    h, w, c = x.shape
    hb, wb = -(-h // block), -(-w // block)
    pad = np.zeros((hb * block, wb * block, c), x.dtype)
    pad[:h, :w] = x
    return pad.reshape(hb, block, wb, block, c).sum(axis=(1, 3))


def skewed_blocks(third: np.ndarray, v: np.ndarray, block: int = DEFAULT_BLOCK) -> np.ndarray:
    """The ``block`` x ``block`` pixel blocks (per channel) of (H, W, C) third moments and
    variances whose sum has skewness ``sum third / (sum v)^1.5`` above :data:`MAX_MEAN_SKEW` in
    absolute value: (ceil(H/b), ceil(W/b), C) bool."""
    s3, sv = _block_sums(third, block), _block_sums(v, block)
    with np.errstate(divide="ignore", invalid="ignore"):
        skew = np.where(sv > 0, s3 / np.where(sv > 0, sv, 1.0) ** 1.5, 0.0)
    return np.abs(skew) > MAX_MEAN_SKEW


def _block_z(diff: np.ndarray, v: np.ndarray, nu: np.ndarray, block: int):
    """z (and Welch dof) of the summed difference over ``block`` x ``block`` pixel blocks per
    channel: ``sum diff / sqrt(sum v)``; NaN where a block has no variance. Returns
    ``((z, dof), max |z|, worst (block row, block col, channel) or None)``."""
    def sums(x: np.ndarray) -> np.ndarray:
        return _block_sums(np.asarray(x, np.float64), block)

    sv = sums(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        den = sums(np.where(np.isfinite(nu) & (v > 0), v**2 / np.where(np.isfinite(nu), nu, 1.0), 0.0))
        bz = np.where(sv > 0, sums(np.where(v > 0, diff, 0.0)) / np.sqrt(np.where(sv > 0, sv, 1.0)), np.nan)
        bnu = np.where(den > 0, sv**2 / np.where(den > 0, den, 1.0), np.inf)
    if not np.isfinite(bz).any():
        return (bz, bnu), float("nan"), None
    masked = np.where(np.isfinite(bz), np.abs(bz), -1.0)
    worst = tuple(int(i) for i in np.unravel_index(int(np.argmax(masked)), bz.shape))
    return (bz, bnu), float(masked.max()), worst


# --------------------------------------------------------------------------------------------
# mean test
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeanTest:
    """Result of :func:`mean_test` / :func:`mean_test_from_stats`.

    ``mean``, ``stderr``, ``expected``, ``z`` have the shape of one sample (0-d for scalars);
    ``p_value`` is Sidak-corrected over the ``n_components`` components with nonzero stderr
    (0 if a zero-stderr component differs from ``expected``); ``dof`` None means normal z.
    """

    mean: np.ndarray | np.floating | float
    stderr: np.ndarray | np.floating | float
    expected: np.ndarray | np.floating | float
    z: np.ndarray | np.floating | float
    p_value: float
    alpha: float
    consistent: bool
    n_components: int
    n_samples: int | None = None
    dof: float | None = None

    def __str__(self) -> str:
        verdict = "CONSISTENT" if self.consistent else "INCONSISTENT"
        cmp = ">" if self.consistent else "<="
        dist = "normal" if self.dof is None or not np.isfinite(self.dof) else f"t({self.dof:g})"
        head = f"mean test ({self.n_components} component(s), {dist}"
        if self.n_samples is not None:
            head += f", n = {self.n_samples}"
        lines = [head + ")"]
        m, s, e, z = (np.ravel(x) for x in (self.mean, self.stderr, self.expected, self.z))
        order = np.argsort(-np.nan_to_num(np.abs(z), nan=-1.0))
        for i in order[:5]:
            lines.append(
                f"  [{i}] mean {_fmt(m[i], '.6g')} +- {_fmt(s[i], '.3g')}"
                f" expected {_fmt(e[i], '.6g')}  z = {_fmt(z[i], '.3f')}"
            )
        if m.size > 5:
            lines.append(f"  ... ({m.size - 5} more, sorted by |z|)")
        lines.append(f"VERDICT: {verdict} (p = {_fmt(self.p_value)} {cmp} alpha = {self.alpha:g})")
        return "\n".join(lines)


def mean_test_from_stats(
    mean: object,
    stderr: object,
    expected: object,
    alpha: float = 0.01,
    *,
    dof: float | None = None,
    n_samples: int | None = None,
    exact_rtol: float = 1e-6,
    exact_atol: float = 1e-12,
) -> MeanTest:
    """Test ``mean == expected`` given the estimate's standard error (any common shape).

    z = (mean - expected) / stderr, referred to N(0,1) (``dof`` None/inf) or Student's t(dof);
    components are combined by Sidak (valid for correlated Gaussian components, e.g. the
    entries of a gradient). Zero-stderr components must equal ``expected`` within tolerance.
    """
    alpha = _check_alpha(alpha)
    m = _finite_array(mean, "mean")
    e = _finite_array(expected, "expected")
    try:
        m, e = np.broadcast_arrays(m, e)
    except ValueError:
        raise ValueError(f"expected has shape {e.shape}, mean has {m.shape}") from None
    s = _stderr_array(stderr, m.shape, "stderr")
    noisy = s > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(noisy, (m - e) / np.where(noisy, s, 1.0), np.nan)
    exact_bad = ~noisy & ~np.isclose(m, e, rtol=exact_rtol, atol=exact_atol)
    k = int(noisy.sum())
    if np.any(exact_bad):
        p = 0.0
    elif k:
        p_i = two_sided_p(z[noisy], None if dof is None else float(dof))
        p = sidak(float(p_i.min()), k)
    else:
        p = 1.0
    return MeanTest(
        mean=m.copy()[()],
        stderr=np.array(s)[()],
        expected=e.copy()[()],
        z=z[()],
        p_value=float(p),
        alpha=alpha,
        consistent=bool(p > alpha),
        n_components=k,
        n_samples=n_samples,
        dof=None if dof is None else float(dof),
    )


def mean_test(samples: object, expected: object, alpha: float = 0.01) -> MeanTest:
    """One-sample t-test that the mean over axis 0 of i.i.d. ``samples`` equals ``expected``.

    ``samples``: (n,) for a scalar estimator or (n, ...) for a vector one (e.g. gradients);
    ``expected`` broadcasts against one sample. stderr = std(ddof=1) / sqrt(n), dof = n - 1
    (exact for Gaussian samples, the z-test for large n). For heavy-tailed estimators the
    normal approximation needs many samples: average into batches first if in doubt.
    """
    x = _finite_array(samples, "samples")
    if x.ndim == 0 or x.shape[0] < 2:
        raise ValueError(f"need at least 2 samples along axis 0, got shape {x.shape}")
    n = x.shape[0]
    mean = x.mean(axis=0)
    stderr = x.std(axis=0, ddof=1) / np.sqrt(n)
    return mean_test_from_stats(mean, stderr, expected, alpha, dof=n - 1, n_samples=n)
