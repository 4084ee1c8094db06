"""The image comparison's verdicts are calibrated on real renders: independent unbiased renders of the
same scene are rejected at about the rate alpha, and a render scaled by (1 + 3 sigma_image) is caught."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import jaxpt
from jaxpt.testing import compare_images

ALPHA = 0.2  # large, so that 40 pairs measure the false-rejection rate with a useful precision
PAIRS = 40


@pytest.mark.slow
def test_false_rejection_rate_and_power_on_renders(cornell):
    scene = cornell.with_settings(width=6, height=6)
    renders = [jaxpt.render(scene, 128, seed, batches=16, return_stderr=True, progress=False)
               for seed in range(2 * PAIRS)]
    rejected, caught = 0, 0
    for k in range(PAIRS):
        a, b = renders[2 * k], renders[2 * k + 1]
        r = compare_images(a.image, a.stderr, b.image, b.stderr, alpha=ALPHA, a_dof=15, b_dof=15)
        rejected += not r.consistent
        # the relative stderr of the image-mean difference, computed here from the renders' own
        # stderrs (not taken from the comparison under test)
        se2 = np.asarray(a.stderr, np.float64) ** 2 + np.asarray(b.stderr, np.float64) ** 2
        sigma = np.sqrt(se2.sum(axis=(0, 1))) / se2[..., 0].size / np.abs(np.asarray(b.image).mean(axis=(0, 1)))
        scaled = np.asarray(a.image) * (1 + 3 * sigma)
        s = compare_images(scaled, np.asarray(a.stderr) * (1 + 3 * sigma), b.image, b.stderr,
                           alpha=ALPHA, a_dof=15, b_dof=15)
        caught += not s.consistent
    # the number of false rejections is Binomial(PAIRS, <= ALPHA): not above its 99.9 % quantile
    assert rejected <= stats.binom.ppf(0.999, PAIRS, ALPHA), rejected
    # not absurdly conservative either (the test does use its alpha)
    assert rejected >= 1
    assert caught >= 0.8 * PAIRS, caught
