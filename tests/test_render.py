"""Estimator tests of the path tracer: white furnace, roulette, reproducibility, batching."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.testing import compare_images, mean_test
from jaxpt.testing.scenes import furnace_box, furnace_series

ALBEDO = [0.3, 0.6, 0.9]
EMISSION = [1.0, 0.5, 0.25]


def _pixel_means(images) -> np.ndarray:
    """Per-batch whole-image means (B, 3): i.i.d. samples of the furnace estimator."""
    return np.asarray(images).mean(axis=(1, 2))


def _assert_sensitive(test, rel_bias: float = 0.01, z: float = 4.0) -> None:
    """The test would have caught a relative bias ``rel_bias`` at ``z`` standard errors."""
    stderr = np.atleast_1d(test.stderr)
    expected = np.atleast_1d(test.expected)
    assert np.all(rel_bias * np.abs(expected) > z * stderr), f"test too weak: stderr {stderr}"


INTEGRATORS = ["mis", "nee", "path"]


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_white_furnace_unbounded_with_roulette(integrator):
    scene, exp = furnace_box(ALBEDO, EMISSION, resolution=16)
    scene = scene.with_settings(integrator=integrator)
    images = jaxpt.render_batches(scene, spp=1024, seed=1, batches=16, progress=False)
    test = mean_test(_pixel_means(images), exp.radiance, alpha=1e-3)
    assert test.consistent, str(test)
    # light sampling only adds noise in a furnace (BSDF sampling is perfect there)
    _assert_sensitive(test, rel_bias=0.01 if integrator == "path" else 0.02)


# The curved furnace (a closed sphere) and the exact fixed-depth furnace without roulette are in
# test_analytic_scenes.py, with the independent check of furnace_series itself.


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_white_furnace_fixed_depth_with_roulette(integrator):
    scene, exp = furnace_box(ALBEDO, EMISSION, resolution=16, max_depth=12, rr_depth=2)
    scene = scene.with_settings(integrator=integrator)
    images = jaxpt.render_batches(scene, spp=256 if integrator == "path" else 1024, seed=3, batches=16,
                                  progress=False)
    test = mean_test(_pixel_means(images), exp.radiance, alpha=1e-3)
    assert test.consistent, str(test)
    _assert_sensitive(test, rel_bias=0.01 if integrator == "path" else 0.04)
    # and the depth is really honoured: the unbounded value is far away
    unbounded, _ = furnace_series(ALBEDO, EMISSION, -1)
    assert np.all(np.abs(unbounded - test.mean)[2] > 20 * np.atleast_1d(test.stderr)[2])


def test_max_depth_one_sees_emitters_only(cornell):
    scene = cornell.with_settings(width=16, height=16, max_depth=1, integrator="mis")
    image = np.asarray(jaxpt.render(scene, spp=8, seed=0, progress=False))
    values = np.unique(np.round(image.reshape(-1, 3), 4), axis=0)
    # each pixel is a fraction of the light's radiance (box filter), nothing else
    assert np.all(np.abs(values / np.array([18.387, 13.9873, 6.75357]) - values[:, :1] / 18.387) < 1e-3)
    assert image.max() > 1.0 and (image == 0).mean() > 0.9


def test_roulette_is_unbiased_on_the_cornell_box(cornell):
    scene = cornell.with_settings(width=16, height=16)
    a = jaxpt.render(scene, spp=512, seed=10, batches=16, return_stderr=True, progress=False)
    b = jaxpt.render(scene, spp=512, seed=11, batches=16, rr_depth=10_000, return_stderr=True,
                     progress=False)
    report = compare_images(a.image, a.stderr, b.image, b.stderr, alpha=1e-3, a_dof=15, b_dof=15)
    assert report.consistent, str(report)
    # BSDF sampling alone is noisy here: this catches a ~10 % bias of a channel mean; the sharp
    # (1 %) check of the roulette is the fixed-depth furnace above
    assert np.all(report.channel_rel_stderr < 0.035)


def test_same_seed_same_image_bit_for_bit_and_seeds_independent(cornell):
    scene = cornell.with_settings(width=12, height=10)
    a = np.asarray(jaxpt.render(scene, spp=8, seed=5, progress=False))
    b = np.asarray(jaxpt.render(scene, spp=8, seed=5, progress=False))
    c = np.asarray(jaxpt.render(scene, spp=8, seed=6, progress=False))
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    # independent seeds: the noise of two renders of a uniform scene is uncorrelated (|r| < 4/sqrt(n))
    furnace, exp = furnace_box(0.5, 1.0, resolution=32, rr_depth=1)
    x = np.asarray(jaxpt.render(furnace, spp=1, seed=1, progress=False))[..., 0].ravel()
    y = np.asarray(jaxpt.render(furnace, spp=1, seed=2, progress=False))[..., 0].ravel()
    z = np.asarray(jaxpt.render(furnace, spp=1, seed=1, progress=False))[..., 0].ravel()
    assert np.std(x) > 0.1 * exp.radiance[0]
    assert abs(np.corrcoef(x, y)[0, 1]) < 4 / np.sqrt(x.size)
    assert np.corrcoef(x, z)[0, 1] == pytest.approx(1.0)


def test_result_does_not_depend_on_lanes_or_grouping(cornell):
    scene = cornell.with_settings(width=16, height=8)
    a = np.asarray(jaxpt.render(scene, spp=16, seed=3, batches=4, lanes=4096, progress=False))
    b = np.asarray(jaxpt.render(scene, spp=16, seed=3, batches=4, lanes=100, group=1, progress=False))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_batches_are_independent_and_stderr_is_right():
    # the batch stderr of the image mean agrees with the spread across independent renders
    scene, exp = furnace_box(0.8, 1.0, resolution=4)
    means, ses = [], []
    for seed in range(12):
        r = jaxpt.render(scene, spp=64, seed=seed, batches=8, return_stderr=True, progress=False)
        # one channel (the grey furnace's channels are identical, hence fully correlated); pixels
        # are independent, so the stderr of their mean is sqrt(sum se^2) / n
        means.append(np.asarray(r.image)[..., 0].mean())
        ses.append(np.sqrt(np.sum(np.asarray(r.stderr)[..., 0] ** 2)) / (r.image.shape[0] * r.image.shape[1]))
    spread = np.std(means, ddof=1)
    # ratio of a std estimated from 12 values: within a factor ~1.7 at 3 sigma
    assert 0.5 < spread / np.mean(ses) < 2.0
    test = mean_test(np.array(means), exp.radiance[0], alpha=1e-3)
    assert test.consistent, str(test)


def test_bad_render_settings(cornell):
    with pytest.raises(jaxpt.RenderSettingsError, match="spp"):
        jaxpt.render(cornell, spp=0)
    with pytest.raises(jaxpt.RenderSettingsError, match="divisor"):
        jaxpt.render(cornell, spp=10, batches=3)
    with pytest.raises(jaxpt.RenderSettingsError, match="grad_mode"):
        jaxpt.render(cornell, spp=4, grad_mode="magic")


def test_host_driver_matches_one_call_and_reports_partial_progress(cornell):
    """The host driver advances a scheduler call a few bounces at a time: the same bits as one
    whole call, and the finished-sample count grows within the call (progress tells a slow
    render from a hung one)."""
    import importlib

    core = importlib.import_module("jaxpt.rendering.core")
    drv = importlib.import_module("jaxpt.rendering.driver")
    from jaxpt.sampling import seed_key

    scene = cornell.with_settings(width=16, height=16)
    plan = core.plan_render(scene, 4, batches=2)
    root = seed_key(5)
    whole = np.concatenate([np.asarray(core.group_images(scene, root, jnp.int32(c * plan.work.num_batches),
                                                       plan.work, "adjoint", 64)) for c in range(plan.calls)])
    driven = np.asarray(jaxpt.render_batches(scene, 4, 5, batches=2, progress=False))
    assert np.array_equal(whole, driven)
    kernel, job = drv.driver_kernel(plan), drv.driver_jobs(scene, plan, 0)[0]
    carry = jax.device_put(drv._call_start(kernel))
    seen = []
    running = True
    while running:
        carry, done, running = drv._call_advance(drv.driver_scene(scene), root, kernel, job, carry, jnp.int32(3))
        seen.append(int(done))
    total = plan.work.num_batches * plan.work.spp * scene.camera.num_pixels
    assert seen[-1] == total and len(seen) > 3
    assert all(0 <= a <= b for a, b in itertools.pairwise(seen)) and 0 < seen[1] < total


def test_one_compile_serves_every_image_size_spp_and_batch_count(cornell):
    """The host driver's programs do not depend on the image size, spp or batches: after one
    render, renders at other sizes compile nothing (the jit caches do not grow), and each equals,
    bit for bit, the exact-size program of its plan (so the traced film, strata and slots are
    right); a batch larger than the driver's accumulator is cut into pieces (equal to float
    rounding: the pieces sum a pixel's samples in another order)."""
    import importlib

    core = importlib.import_module("jaxpt.rendering.core")
    drv = importlib.import_module("jaxpt.rendering.driver")
    from jaxpt.options import ExecutionOptions
    from jaxpt.sampling import seed_key
    from jaxpt.testing.compiles import compiles

    cornell = cornell.with_settings(max_depth=9)  # a depth no other test compiles: the first render compiles

    def exact(scene, spp, seed, batches):
        plan = core.plan_render(scene, spp, batches=batches)
        return np.concatenate([np.asarray(core.group_images(scene, seed_key(seed), jnp.int32(c * plan.work.num_batches),
                                                          plan.work, "adjoint", 64)) for c in range(plan.calls)])

    with compiles() as first:
        jaxpt.render_batches(cornell.with_settings(width=8, height=8), 2, 0, progress=False)
    assert any(n.startswith("_call_advance") for n in first), first  # the counter sees the driver's programs
    for (w, h), spp, batches in (((16, 12), 6, 3), ((7, 5), 9, 1)):
        scene = cornell.with_settings(width=w, height=h)
        with compiles() as seen:
            driven = np.asarray(jaxpt.render_batches(scene, spp, 4, batches=batches, progress=False))
        assert not [n for n in seen if n.startswith("_call_")], seen  # (small host-side helpers may compile)
        assert np.array_equal(driven, exact(scene, spp, 4, batches)), (w, h, spp)
    small = ExecutionOptions(driver_slots=100)  # a batch of 256 pixels is cut into 3 pieces
    scene = cornell.with_settings(width=16, height=16)
    scene = scene.with_options(scene.options.replace(execution=small))
    plan = core.plan_render(scene, 4, batches=2)
    assert sum(len(drv.driver_jobs(scene, plan, c)) for c in range(plan.calls)) == 6  # 512 slots
    pieces = np.asarray(jaxpt.render_batches(scene, 4, 4, batches=2, progress=False))
    np.testing.assert_allclose(pieces, exact(scene, 4, 4, 2), rtol=1e-5, atol=1e-6)
