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


def _fit_stderr(scene, target, names, spp: int, target_spp: int) -> np.ndarray:
    """Standard errors ``(k, 3)`` of albedos fitted by weighted least squares to ``target`` with
    ``spp``-sample renders: the linearised (sandwich) covariance ``A^-1 J^T W S W J A^-1``,
    ``A = J^T W J``, with J the forward-mode Jacobian at the scene's albedos, W the weights and S
    the per-pixel variance of the fit's render plus the target's (from a 16-batch render)."""
    import jax
    import jax.numpy as jnp

    idx = jnp.array([scene.material_index(n) for n in names])
    a0 = scene.albedo[idx].ravel()
    img = lambda a: jaxpt.render(scene.with_albedo(scene.albedo.at[idx].set(a.reshape(-1, 3))), spp, 5,
                                 batches=1, grad_mode="forward", progress=False)
    jac = np.asarray(jax.jacfwd(img)(a0)).reshape(-1, a0.size)
    se = np.asarray(jaxpt.render(scene, spp, 6, batches=16, return_stderr=True, progress=False).stderr)
    var = (se**2 * (1.0 + spp / target_spp)).ravel()
    w = np.broadcast_to(np.asarray(target.weights)[..., None], se.shape).ravel()
    a_inv = np.linalg.inv(jac.T @ (w[:, None] * jac))
    cov = a_inv @ (jac.T @ ((w * w * var)[:, None] * jac)) @ a_inv
    return np.sqrt(np.diag(cov)).reshape(-1, 3)


@pytest.mark.slow
def test_levenberg_marquardt_recovers_albedos_from_grey(small):
    scene, target = small
    res = jaxpt.fit(scene, [target], ["red", "green"], solver="lm", spp=64, seed=1, steps=40, start=0.5,
                    progress=False)
    # within 4 standard errors of the fitted albedos (the noise of the fit's own 64-spp renders)
    stderr = _fit_stderr(scene, target, ["red", "green"], 64, 2048)
    for k, (name, true) in enumerate(TRUE.items()):
        err = np.abs(np.asarray(res.albedo[name]) - true)
        assert np.all(err < 4 * stderr[k]), f"{name}: {res.albedo[name]}, |error| {err}, stderr {stderr[k]}"
    assert np.all(stderr < 0.02), stderr  # and they are sharp: a 0.08 error would show
    # the optimum of the fixed-seed objective is at least as good as the true albedos
    truth = 0.5 * float(np.sum(target.weights[..., None] * (np.asarray(
        jaxpt.render(scene, spp=64, seed=1, batches=1, progress=False)) - target.image) ** 2))
    assert res.loss <= truth * (1 + 1e-2) and res.history[0] > 5 * truth
    np.testing.assert_allclose(res.albedo["white"], np.asarray(scene.albedo[0]))  # not fitted: unchanged
    assert res.steps > 1 and res.status in ("successful", "max_steps_reached")
    # the trajectory's rows follow res.materials (the order asked for, not the sorted order of
    # the solver's dict pytree): its last row is the fitted albedos
    assert res.materials == ("red", "green")
    for k, name in enumerate(res.materials):
        np.testing.assert_allclose(res.trajectory[-1, k], res.albedo[name], rtol=1e-5)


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
                     progress=False)
    assert adam.loss < adam.history[0]
    assert abs(adam.albedo["red"][1] - TRUE["red"][1]) < abs(0.5 - TRUE["red"][1])
    res = jaxpt.fit(scene, [target], ["red"], solver="adam", spp=8, seed=1, steps=10, start=0.5,
                    fresh_noise=True, progress=False)
    assert len(res.history) == 10 and res.loss < res.history[0]
    # and the parameters move to the truth, not only the loss down: from 0.5, the green and blue
    # channels (truth 0.04) end within a quarter of their starting error (measured: 0.02 of 0.46)
    err = np.abs(np.asarray(res.albedo["red"]) - TRUE["red"])
    start = np.abs(0.5 - np.asarray(TRUE["red"]))
    assert err[0] < start[0] and np.all(err[1:] < 0.25 * start[1:]), (res.albedo["red"], err)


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
    with pytest.raises(FitError, match="unknown parameter 'red.emission'; the scene's parameters: white.albedo"):
        jaxpt.fit(scene, [good], params=["red.emission"], progress=False)
    with pytest.raises(FitError, match="named twice"):
        jaxpt.fit(scene, [good], params=["red", "red.albedo"], progress=False)
    with pytest.raises(FitError, match="smoothness"):
        jaxpt.fit(scene, [good], params=["red"], smoothness=-1.0, progress=False)
    with pytest.raises(FitError, match="either as materials"):
        jaxpt.fit(scene, [good], progress=False)


def test_adam_recovers_a_texture_from_two_views():
    # a smooth 12x16 texture on the textured box's back wall (~20 pixels wide in 32x32 views), seen
    # from the front and obliquely, started grey: projected Adam with fresh noise and a smoothness
    # prior. Measured: texel RMSE 0.161 -> 0.094 (0.58x) by step 20, then a plateau (the noise
    # floor of constant-rate Adam at 4 spp); a texture recovered mirrored or shifted would not get
    # below 0.7x
    import warnings

    from .test_textures import TEXTURED

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jaxpt.JaxptWarning)
        scene = jaxpt.load_scene(TEXTURED / "textured.xml").with_settings(width=32, height=32, max_depth=3)
    y, x = (np.mgrid[0:12, 0:16] + 0.5) / np.array([12, 16])[:, None, None]
    truth = np.stack([0.2 + 0.6 * x, 0.8 - 0.6 * y, 0.3 + 0.4 * x * y], -1).astype(np.float32)
    scene = scene.with_params({"back.albedo": truth})
    side = jaxpt.make_camera([1.2, 0.3, 3.5], [0, 0, -1], [0, 1, 0], 39.3, 32, 32)
    targets = [np.asarray(jaxpt.render(scene, 256, 7, progress=False)),
               Target(np.asarray(jaxpt.render(scene.with_camera(side), 256, 7, progress=False)), camera=side)]
    seen = []
    res = jaxpt.fit(scene, targets, params=["back.albedo"], solver="adam", fresh_noise=True, spp=4, steps=25,
                    start=0.5, smoothness=1e-2, progress=False,
                    callback=lambda i, v: seen.append(float(np.sqrt(np.mean((v["back.albedo"] - truth) ** 2)))))
    rmse0 = float(np.sqrt(np.mean((0.5 - truth) ** 2)))
    fitted = res.params["back.albedo"]
    assert fitted.shape == (12, 16, 3) and fitted.min() >= 0 and fitted.max() <= 1
    assert len(seen) == 25 and seen[0] == pytest.approx(rmse0, rel=1e-6)
    rmse = float(np.sqrt(np.mean((fitted - truth) ** 2)))
    assert rmse < 0.7 * rmse0, (rmse, rmse0)


def test_emission_in_the_parameter_tree(cornell):
    # "light.emission" (the emissive mesh light.obj): with one emitter the image is linear in its
    # radiance, so forward mode gives image / Le per channel, and a Levenberg-Marquardt fit (log
    # parametrisation) recovers it exactly from a same-seed target
    import jax
    import jax.numpy as jnp

    scene = cornell.with_settings(width=8, height=8, max_depth=3)
    assert "light.emission" in scene.param_names()
    le = np.asarray(scene.params()["light.emission"])
    img, tangent = jax.jvp(lambda e: jaxpt.render(scene.with_params({"light.emission": e}), 8, 2,
                                                  grad_mode="forward", progress=False),
                           (jnp.asarray(le),), (jnp.array([0.0, 1.0, 0.0]),))
    np.testing.assert_allclose(np.asarray(tangent)[..., 1], np.asarray(img)[..., 1] / le[1], rtol=1e-4, atol=1e-7)
    assert np.all(np.asarray(tangent)[..., [0, 2]] == 0)
    target = np.asarray(jaxpt.render(scene, 16, 4, batches=1, progress=False))
    res = jaxpt.fit(scene, [target], params=["light.emission"], solver="lm", spp=16, seed=4, steps=30,
                    start={"light.emission": [10.0, 10.0, 10.0]}, progress=False)
    np.testing.assert_allclose(res.params["light.emission"], le, rtol=1e-3)
    # reverse mode too (the adjoint differentiates emission): projected Adam with fresh noise moves
    # the light from 10 towards its true radiance
    res = jaxpt.fit(scene, [target], params=["light.emission"], solver="adam", fresh_noise=True, spp=4, steps=20,
                    start={"light.emission": [10.0, 10.0, 10.0]}, learning_rate=1.0, progress=False)
    assert np.all(np.abs(res.params["light.emission"] - le) < 0.5 * np.abs(10.0 - le)), res.params


def test_fit_figure_labels_every_curve_with_its_own_parameter():
    """Made-up trajectories in a non-sorted order (zeta before alpha), each channel at its own
    level: every curve's label names the parameter and channel whose values it draws, and each
    true value is a horizontal line at that value, labelled as such."""
    from jaxpt.fitting import FitResult
    from jaxpt.plotting import fit_figure

    names = ("zeta", "alpha")
    levels = np.array([[0.1, 0.2, 0.3], [0.6, 0.7, 0.8]])
    traj = levels[None] * np.linspace(0.5, 1.0, 7)[:, None, None]  # (7 steps, 2 parameters, 3)
    res = FitResult(albedo={n: list(levels[k]) for k, n in enumerate(names)}, albedo_table=levels, loss=0.0,
                    history=[1.0, 0.5], trajectory=traj, materials=names, status="successful", steps=7, seconds=0.0)
    truth = {"zeta": [0.11, 0.21, 0.31], "alpha": [0.61, 0.71, 0.81]}
    img = np.zeros((2, 2, 3), np.float32)
    fig = fit_figure(res, [img], [img], [img], true_albedo=truth)
    ax = fig.axes[1]
    curves = {line.get_label(): line for line in ax.get_lines()}
    assert "thin lines: true values" in ax.get_title()
    for k, name in enumerate(names):
        for c, channel in enumerate("RGB"):
            np.testing.assert_allclose(curves[f"{name} {channel}"].get_ydata(), traj[:, k, c])
            np.testing.assert_allclose(curves[f"{name} {channel} (true)"].get_ydata(), truth[name][c])
    assert len(curves) == 12  # nothing else drawn
    assert "true values" not in fit_figure(res, [img], [img], [img]).axes[1].get_title()


@pytest.mark.slow  # eight fits; one compiled solve serves them all (26 s alone)
def test_fit_standard_errors_cover_the_truth_over_independent_noise(cornell):
    """Eight fits of the red wall's albedo, each to its own independent target (256 spp, with its
    standard errors) with its own seed (16 spp, the CLI's default): the stated standard errors
    (Gauss-Newton sandwich) must describe the spread of the fitted values about the truth.

    z = (fitted - true) / stderr for the 24 fitted values (0.1 % per check):
    * their mean square lies in the chi-square band of 8 independent draws (the three channels of
      one fit are strongly correlated, so 8 is the conservative count), [0.107, 3.27]: stated
      errors 2x too small give about 4, 3x too large about 0.11;
    * per channel, the mean z of the 8 fits is within 3.29 / sqrt(8) = 1.16 of 0 (no bias);
    * at least 8 of the 24 intervals hold the truth (68 % would be 16; 3x too small gives ~6).
    Measured: mean square 0.59, 19 of 24 inside, red-channel mean z +0.34. The plain fixed-seed
    objective (``decorrelate=False``: residuals and Jacobian from the same samples) gave mean
    square 1.88, 15 inside and a red-channel mean z of -2.0: the bias check fails it."""
    scene = cornell.with_settings(width=16, height=16)
    truth = np.asarray(TRUE["red"])
    direct = np.asarray(jaxpt.render(scene, spp=16, seed=0, max_depth=1, progress=False)).max(-1) > 0
    weights = (~direct).astype(np.float32)  # the light's own pixels carry no albedo information
    zs = []
    for k in range(8):
        tgt = jaxpt.render(scene, 256, 1000 + k, batches=16, return_stderr=True, progress=False)
        res = jaxpt.fit(scene, [Target(np.asarray(tgt.image), weights=weights, stderr=np.asarray(tgt.stderr))],
                        ["red"], solver="gn", spp=16, seed=k, steps=5, start=0.5, progress=False)
        assert res.uncertainty.target_stderr["red.albedo"].max() > 0  # the target's noise is propagated
        zs.append((np.asarray(res.albedo["red"]) - truth) / res.stderr["red.albedo"])
    z = np.concatenate(zs)
    msq, inside = float(np.mean(z**2)), int(np.sum(np.abs(z) < 1))
    assert 0.107 < msq < 3.27, (msq, np.round(z, 2))
    assert np.all(np.abs(np.mean(zs, axis=0)) < 1.16), np.round(zs, 2)
    assert inside >= 8, (inside, np.round(z, 2))


def test_the_spp_that_meets_a_tolerance():
    """The render part of a standard error shrinks as 1 / sqrt(spp), the target's does not."""
    from jaxpt.fit_uncertainty import FitUncertainty

    def unc(render, target):
        r, t = np.asarray(render), np.asarray(target)
        return FitUncertainty({"a.albedo": np.hypot(r, t)}, {"a.albedo": r}, {"a.albedo": t}, 16, "test")

    only_render = unc([0.02, 0.01, 0.005], [0.0, 0.0, 0.0])
    assert only_render.spp_for(0.01) == 64 and only_render.spp_for(0.05) == 16  # never fewer than used
    assert "about 64 spp (now 16)" in only_render.verdict(0.01) and "too wide" in only_render.verdict(0.01)
    assert only_render.verdict(0.05) == "largest standard error 0.02 (within the tolerance 0.05)"
    mixed = unc([0.03, 0.0, 0.0], [0.008, 0.0, 0.0])  # 0.03^2 16 / (0.01^2 - 0.008^2) = 400 spp
    assert mixed.spp_for(0.01) == 400
    target_bound = unc([0.001, 0.0, 0.0], [0.02, 0.0, 0.0])
    assert target_bound.spp_for(0.01) is None and "less noisy target" in target_bound.verdict(0.01)
