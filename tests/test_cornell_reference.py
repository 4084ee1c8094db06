"""The Cornell box against the independent Mitsuba 3 reference in data/cornell (64x64, 65,536 spp)."""

from __future__ import annotations

import numpy as np
import pytest

import jaxpt
from jaxpt.testing import compare_images

REF_DOF = 63  # the reference stderr is the std over 64 batches


@pytest.mark.slow
def test_cornell_matches_independent_reference(cornell, cornell_reference):
    ref_mean, ref_se = cornell_reference
    result = jaxpt.render(cornell, spp=1024, seed=2024, batches=32, return_stderr=True, progress=False)
    img, se = np.asarray(result.image), np.asarray(result.stderr)
    report = compare_images(img, se, ref_mean, ref_se, alpha=1e-3, a_dof=31, b_dof=REF_DOF)
    assert report.consistent, str(report)
    assert report.n_exact_mismatch == 0  # the black border ring is exactly 0
    tested = np.isfinite(report.z)
    z = report.z[tested]
    # per-pixel z-scores are ~N(0, 1) (t_31 for our batch stderr: mean |z| ~ 0.81)
    assert 0.7 < np.mean(np.abs(z)) < 0.95, str(report)
    assert np.mean(np.abs(z) > 4) < 2e-3, str(report)
    # whole-image mean per channel within 3 combined standard errors, and sharp enough for a 1.5 % bias
    assert np.all(np.abs(report.channel_z) < 3), str(report)
    assert np.all(report.channel_rel_stderr < 0.005)


def test_cornell_reference_conventions(cornell_reference):
    ref_mean, ref_se = cornell_reference
    assert ref_mean.shape == (64, 64, 3)
    border = np.ones((64, 64), bool)
    border[1:-1, 1:-1] = False
    assert np.all(ref_mean[border] == 0) and np.all(ref_se[border] == 0)
    np.testing.assert_allclose(ref_mean.mean((0, 1)), [0.244403, 0.141429, 0.060002], rtol=1e-4)
