"""Inverse rendering: recover known albedos with optimistix, and bad fit inputs."""

from __future__ import annotations

import numpy as np
import pytest

import jaxpt
from jaxpt import FitError, Target

TRUE = {"red": [0.570068, 0.0430135, 0.0443706], "green": [0.105421, 0.37798, 0.076425]}


@pytest.fixture(scope="module")
def small(cornell):
    scene = cornell.with_settings(width=16, height=16)
    # high-spp target with another seed; pixels that see the light directly carry box-filter noise
    # that does not depend on any albedo, so they get zero weight
    target = np.asarray(jaxpt.render(scene, spp=2048, seed=99, progress=False))
    direct = np.asarray(jaxpt.render(scene, spp=16, seed=0, max_depth=1, progress=False)).max(-1) > 0
    return scene, Target(target, weights=(~direct).astype(np.float32))


@pytest.mark.slow
def test_levenberg_marquardt_recovers_albedos_from_grey(small):
    scene, target = small
    res = jaxpt.fit(scene, [target], ["red", "green"], solver="lm", spp=64, seed=1, steps=40, start=0.5,
                    progress=False)
    for name, true in TRUE.items():
        np.testing.assert_allclose(res.albedo[name], true, atol=0.02, err_msg=f"{name}: {res.albedo[name]}")
    # the optimum of the fixed-seed objective is at least as good as the true albedos
    truth = 0.5 * float(np.sum(target.weights[..., None] * (np.asarray(
        jaxpt.render(scene, spp=64, seed=1, batches=1, progress=False)) - target.image) ** 2))
    assert res.loss <= truth * (1 + 1e-2) and res.history[0] > 5 * truth
    np.testing.assert_allclose(res.albedo["white"], np.asarray(scene.albedo[0]))  # not fitted: unchanged
    assert res.steps > 1 and res.status in ("successful", "max_steps_reached")


@pytest.mark.slow
def test_reverse_mode_solvers_reduce_the_loss(small):
    scene, target = small
    # the loss (fixed seed) at the true albedos: the fit's minimum can only be lower
    truth = 0.5 * float(np.sum(target.weights[..., None] * (np.asarray(
        jaxpt.render(scene, spp=16, seed=1, batches=1, progress=False)) - target.image) ** 2))
    bfgs = jaxpt.fit(scene, [target], ["red"], solver="bfgs", spp=16, seed=1, steps=40, start=0.5,
                     progress=False)
    assert bfgs.loss <= truth * (1 + 2e-2) < 0.7 * bfgs.history[0], (bfgs.loss, truth, bfgs.history[0])
    adam = jaxpt.fit(scene, [target], ["red"], solver="adam", spp=16, seed=1, steps=25, start=0.5,
                     learning_rate=0.3, progress=False)
    assert adam.loss < adam.history[0]
    assert abs(adam.albedo["red"][1] - TRUE["red"][1]) < abs(0.5 - TRUE["red"][1])
    res = jaxpt.fit(scene, [target], ["red"], solver="adam", spp=8, seed=1, steps=10, start=0.5,
                    fresh_noise=True, learning_rate=0.3, progress=False)
    assert len(res.history) == 10 and res.loss < res.history[0]


def test_multiple_targets_with_own_cameras(cornell):
    scene = cornell.with_settings(width=8, height=8)
    side = jaxpt.make_camera([1.5, 0.5, 3.5], [0, 0, 0], [0, 1, 0], 45.0, 6, 4)
    t1 = np.asarray(jaxpt.render(scene, spp=64, seed=5, batches=1, progress=False))
    t2 = np.asarray(jaxpt.render(scene.with_camera(side), spp=64, seed=5, batches=1, progress=False))
    res = jaxpt.fit(scene, [t1, Target(t2, camera=side)], ["green"], solver="gn", spp=64, seed=5, steps=20,
                    start=0.3, progress=False)
    # same seed as the targets: the objective's minimum is exactly the true albedo
    np.testing.assert_allclose(res.albedo["green"], TRUE["green"], atol=2e-3)


def test_bad_fit_inputs(cornell):
    scene = cornell.with_settings(width=8, height=8)
    good = np.zeros((8, 8, 3), np.float32)
    with pytest.raises(FitError, match="shape"):
        jaxpt.fit(scene, [np.zeros((4, 4, 3))], ["red"], progress=False)
    with pytest.raises(FitError, match="unknown material 'gold'"):
        jaxpt.fit(scene, [good], ["gold"], progress=False)
    with pytest.raises(FitError, match="non-finite"):
        jaxpt.fit(scene, [np.full((8, 8, 3), np.nan)], ["red"], progress=False)
    with pytest.raises(FitError, match="solver"):
        jaxpt.fit(scene, [good], ["red"], solver="newton", progress=False)
    with pytest.raises(FitError, match="fresh_noise"):
        jaxpt.fit(scene, [good], ["red"], solver="lm", fresh_noise=True, progress=False)
    with pytest.raises(FitError, match="weights"):
        jaxpt.fit(scene, [Target(good, weights=-np.ones((8, 8)))], ["red"], progress=False)
