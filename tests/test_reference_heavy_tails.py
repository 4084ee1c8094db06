"""Error bars on heavy-tailed pixels (jaxpt.reference, jaxpt.testing.compare_images): the
running third moments, the unreliable flags, and compare leaving out the blocks whose stated
error a short estimate cannot back, on synthetic batches with known answers and on the Cornell
box with a glass box, a mirror box, a GGX floor and depth of field against a long reference
(experiments/make_glass_cornell_reference.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from jaxpt.reference import (
    MAX_MEAN_SKEW,
    MomentAccumulator,
    load_reference,
    render_reference,
)
from jaxpt.testing import compare_images

from .conftest import ROOT

GLASS = ROOT / "data" / "caustics" / "glass_cornell_24.npz"


def _accumulate(batches: np.ndarray, groups: list[int]) -> MomentAccumulator:
    acc = MomentAccumulator(batches.shape[1:])
    start = 0
    for n in groups:
        acc.take(acc.merged(batches[start:start + n]))
        start += n
    assert start == len(batches)
    return acc


def test_running_moments_equal_numpy():
    rng = np.random.default_rng(0)
    batches = rng.gamma(0.3, 2.0, size=(45, 4, 5, 3))  # skewed
    acc = _accumulate(batches, [1, 7, 16, 16, 5])
    np.testing.assert_allclose(acc.mean, batches.mean(axis=0), rtol=1e-12)
    dev = batches - batches.mean(axis=0)
    np.testing.assert_allclose(acc.m2, (dev**2).sum(axis=0), rtol=1e-10)
    np.testing.assert_allclose(acc.m3, (dev**3).sum(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(acc.stderr(), batches.std(axis=0, ddof=1) / np.sqrt(45), rtol=1e-10)
    # the estimate's skewness is the batch means' (biased) skewness over sqrt(B), scaled by the ddof of stderr
    g1 = stats.skew(batches, axis=0, bias=True)
    np.testing.assert_allclose(acc.mean_skewness(), g1 / np.sqrt(45) * (44 / 45) ** 1.5, rtol=1e-9)


def test_flags_few_rare_paths_and_not_normal_batches():
    rng = np.random.default_rng(1)
    b = 32
    normal = rng.normal(1.0, 0.1, size=(b, 64, 64, 3))  # 12,288 near-normal entries
    acc = _accumulate(normal, [16, 16])
    flagged = int(acc.unreliable().sum())
    assert flagged <= 3 and acc.heavy_blocks() == 0, flagged  # chance: ~3e-5 per entry, 0.4 expected
    # rare paths: a weight-100 path met in k of the 32 batches, on a base of 1 +- 0.1
    for k, expect in ((1, True), (3, True), (32, False)):
        rare = rng.normal(1.0, 0.1, size=(b, 8, 8, 3))
        rare[:k] += 100.0 / (1 if k < b else 32)
        acc = _accumulate(rare, [b])
        assert bool(acc.unreliable().all()) == expect, (k, acc.mean_skewness().min())
    # blocks: a block is heavy-tailed where its sum meets few rare paths, not where many pixels
    # meet one each (pixels are independent: their rare paths add up to many in the block's sum)
    few = rng.normal(1.0, 0.1, size=(b, 8, 8, 3))
    few[0, 2, 3] += 100.0
    few[5, 6, 1] += 100.0
    many = rng.normal(1.0, 0.1, size=(b, 8, 8, 3))
    many[rng.integers(0, b, size=(8, 8)), np.arange(8)[:, None], np.arange(8)[None, :]] += 100.0
    few_acc, many_acc = _accumulate(few, [b]), _accumulate(many, [b])
    assert few_acc.unreliable().sum() == 6 and few_acc.heavy_blocks() == 3  # one 8x8 block per channel
    assert many_acc.unreliable().all() and many_acc.heavy_blocks() == 0


def _synthetic_pair(rng, *, short_batches=32, short_spp=64, long_batches=64, long_spp=1024, shift=0.0):
    """Estimates A (short) and B (long) of a 16x16 image whose left half is near-normal and whose
    right half has a rare path (rate 2^-16 per sample, weight 6400): A's 2,048 samples meet it in
    one pixel of 32, about two per 8x8 block; B's 65,536 about once per pixel. ``shift``: relative
    change of A's left half."""
    def estimate(batches, spp):
        base = rng.normal(0.5, 0.05 / np.sqrt(spp), size=(batches, 16, 16, 3))
        hits = rng.poisson(spp / 65536, size=(batches, 16, 8, 1)) * (6400.0 / spp)
        base[:, :, 8:] += hits
        acc = _accumulate(base, [batches])
        return acc, batches * spp

    a, a_spp = estimate(short_batches, short_spp)
    b, b_spp = estimate(long_batches, long_spp)
    a.mean[:, :8] *= 1.0 + shift
    return a, a_spp, b, b_spp


def test_compare_leaves_out_what_the_short_estimate_cannot_back():
    rng = np.random.default_rng(2)
    plain_fails = 0
    for _ in range(5):
        a, a_spp, b, b_spp = _synthetic_pair(rng)
        args = (a.mean, a.stderr(), b.mean, b.stderr())
        plain = compare_images(*args, a_dof=31, b_dof=63)
        plain_fails += not plain.consistent
        judged = compare_images(*args, a_dof=31, b_dof=63, a_third=a.third(), b_third=b.third(), a_spp=a_spp,
                                b_spp=b_spp)
        # the right half (rare paths) is left out, whole blocks; the left half is judged and agrees
        assert judged.n_excluded == 16 * 8 * 3 and judged.consistent, str(judged)
        assert any("not judged" in n for n in judged.notes)
    # without the third moments the short estimate's stated errors fail far more often than alpha
    # (0.01: two or more of five has probability 1e-3)
    assert plain_fails >= 2, plain_fails
    # and the judged half still has power: 2 % brighter there is caught
    a, a_spp, b, b_spp = _synthetic_pair(rng, shift=0.02)
    judged = compare_images(a.mean, a.stderr(), b.mean, b.stderr(), a_dof=31, b_dof=63, a_third=a.third(),
                            b_third=b.third(), a_spp=a_spp, b_spp=b_spp)
    assert not judged.consistent


def test_the_threshold_is_the_documented_one():
    assert MAX_MEAN_SKEW == 0.3


@pytest.mark.slow
def test_glass_cornell_short_references_against_a_long_one():
    """Short references (32 batches of 256 spp) of the glass, mirror and GGX Cornell box with depth
    of field (jaxpt.testing.scenes.glass_cornell_scene) at 24x24 against one
    of 64 x 1024 spp: with the third moments, at most one false alarm over three seeds (alpha
    0.01: two or more would have probability 3e-4), more than a third of the image is judged (the
    blocks too heavy-tailed at 8,192 spp are left out), and the white walls 2 % brighter are caught."""
    from jaxpt.testing.scenes import glass_cornell_scene

    long = load_reference(GLASS)
    scene = glass_cornell_scene(24)

    def judged(s, seed):
        r = render_reference(s, 1e-9, max_spp=8192, batch_spp=256, min_batches=32, seed=seed, progress=False)
        return compare_images(r.mean, r.stderr, long.mean, long.stderr, alpha=0.01, a_dof=31, b_dof=63,
                              a_third=r.third, b_third=long.third, a_spp=r.spp, b_spp=long.spp)

    reports = [judged(scene, seed) for seed in range(3)]
    assert sum(not r.consistent for r in reports) <= 1, "\n\n".join(map(str, reports))
    assert all(0 < r.n_excluded < 0.6 * r.n_entries for r in reports), [r.n_excluded for r in reports]
    names = list(scene.material_names)
    albedo = np.asarray(scene.albedo).copy()
    albedo[names.index("white")] *= 1.02
    assert not judged(scene.with_albedo(albedo), 0).consistent
