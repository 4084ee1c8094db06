"""GGX roughness (``"<material>.alpha"``) in the parameter tree: the path-replay adjoint against
forward mode, plain autodiff, a dot-product test and central finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.scene import Material

from .test_materials_render import _ggx_box

NAMES = ("metal.alpha", "metal.albedo", "walls.albedo")


def _scene(alpha: float = 0.2, **kw):
    return _ggx_box("mis", alpha).with_settings(width=6, height=6, **{"max_depth": 6, **kw})


def _loss(scene, v, spp: int, seed: int, mode: str):
    def f(params):
        img = jaxpt.render(scene.with_params(params), spp, seed, grad_mode=mode, naive_steps=128, progress=False)
        return jnp.sum(v * img)

    return f


def test_roughness_is_a_parameter_of_ggx_materials_only():
    scene = _scene()
    params = scene.params()
    assert params["metal.alpha"].shape == ()
    assert float(params["metal.alpha"]) == pytest.approx(0.2)
    assert "walls.alpha" not in params and "glass.alpha" not in params
    moved = scene.with_params({"metal.alpha": 0.45})
    assert float(moved.mat_alpha[scene.material_index("metal")]) == pytest.approx(0.45)
    with pytest.raises(jaxpt.SceneError, match="unknown parameter 'walls.alpha'"):
        scene.with_params({"walls.alpha": 0.3})


def test_roughness_adjoint_equals_forward_mode_and_autodiff():
    # the same paths in all three modes, so the same estimator of d/d alpha (the BSDF value's
    # derivative at the sampled direction, pdf and MIS weights held fixed): equal to float precision.
    # alpha = 1e-3, near the 1e-4 floor, must stay finite. (One test for both values: alpha is
    # data, so the second reuses the first's compiled programs.)
    for alpha in (0.2, 1e-3):
        scene = _scene(alpha)
        v = jnp.asarray(np.random.default_rng(3).random((6, 6, 3)), jnp.float32)
        p0 = {n: scene.params()[n] for n in NAMES}
        g_adj = jax.grad(_loss(scene, v, 8, 5, "adjoint"))(p0)
        g_nai = jax.grad(_loss(scene, v, 8, 5, "naive"))(p0)
        for n in NAMES:
            assert np.all(np.isfinite(np.asarray(g_adj[n]))), (alpha, n)
            np.testing.assert_allclose(g_adj[n], g_nai[n], rtol=2e-4, atol=1e-5 * float(np.abs(g_nai[n]).max()),
                                       err_msg=f"{alpha} {n}")
        assert abs(float(g_adj["metal.alpha"])) > 1e-3  # the roughness matters in this image
        # dot-product test: <grad (adjoint), t> = jvp (forward mode) along a random t of all three
        rng = np.random.default_rng(4)
        t = {n: jnp.asarray(rng.normal(size=np.shape(p0[n])), jnp.float32) for n in NAMES}
        _, jvp = jax.jvp(_loss(scene, v, 8, 5, "forward"), (p0,), (t,))
        dot = sum(float(jnp.sum(g_adj[n] * t[n])) for n in NAMES)
        assert dot == pytest.approx(float(jvp), rel=2e-4), alpha


def _glossy_floor():
    """A GGX floor (alpha 0.2) under a small downward-facing area light, its highlight in view;
    direct lighting only (max_depth 2), next-event estimation with MIS."""
    def quad(y, half, down):
        v = np.array([[-half, y, -half], [half, y, -half], [half, y, half], [-half, y, half]], float)
        return v, np.array([[0, 1, 2], [0, 2, 3]] if down else [[0, 2, 1], [0, 3, 2]])

    meshes = [jaxpt.MeshSpec(*quad(0.0, 2.0, False), "floor"),
              jaxpt.MeshSpec(*quad(1.0, 0.15, True), "lamp", (20.0, 20.0, 20.0))]
    mats = {"floor": Material("ggx", (0.8, 0.8, 0.8), alpha=0.2), "lamp": [0.0, 0.0, 0.0]}
    cam = jaxpt.CameraSpec(eye=(0.0, 0.6, 1.2), target=(0.0, 0.0, -0.3), fov=50.0, width=8, height=8)
    return jaxpt.build_scene(meshes, mats, cam, integrator="mis", accel_kind="bruteforce", max_depth=2)


def test_roughness_gradient_against_central_differences():
    # central differences of the per-batch images with common random numbers (the sampled
    # directions move with alpha there, so the two estimators differ per sample but share their
    # mean), against the adjoint at an independent seed: a z-test from both batch spreads
    scene = _glossy_floor()
    spp, batches, h = 64, 32, 0.02
    # weights: the sign of a pilot derivative image (forward mode, another seed), so that the
    # pixels' derivatives add up instead of cancelling
    _, pilot = jax.jvp(lambda a: jaxpt.render(scene.with_params({"floor.alpha": a}), 64, 9, grad_mode="forward",
                                              progress=False), (jnp.float32(0.2),), (jnp.float32(1.0),))
    v = jnp.sign(pilot)

    def batch_losses(alpha):
        imgs = jaxpt.render_batches(scene.with_params({"floor.alpha": alpha}), spp, 1, batches=batches,
                                    progress=False)
        return np.asarray(jnp.sum(imgs * v[None], axis=(1, 2, 3)), np.float64)

    fd = (batch_losses(0.2 + h) - batch_losses(0.2 - h)) / (2 * h)
    adj = np.asarray(jaxpt.param_gradient_batches(scene, v, spp, 2, batches=batches, names=["floor.alpha"],
                                                  progress=False)["floor.alpha"], np.float64)
    se_fd, se_adj = fd.std(ddof=1) / np.sqrt(batches), adj.std(ddof=1) / np.sqrt(batches)
    z = (fd.mean() - adj.mean()) / np.hypot(se_fd, se_adj)
    assert abs(z) < 4.0, (fd.mean(), se_fd, adj.mean(), se_adj)
    # measured: both ~85 with standard errors ~2, so a 10 % error of the gradient would show
    assert abs(adj.mean()) > 20 * se_adj


def test_fit_recovers_roughness_within_its_standard_error():
    # Levenberg-Marquardt (forward-mode Jacobian, log parametrisation) from alpha 0.08 to the
    # truth 0.2. The fit minimises ||render_seed(alpha) - target||^2, so its error is, to first
    # order, J^T (noise_target - noise_render) / J^T J, J = d image / d alpha: sigma from the two
    # renders' per-pixel standard errors
    scene = _glossy_floor()
    truth = jaxpt.render(scene, 1024, 11, batches=16, return_stderr=True, progress=False)
    fit = jaxpt.fit(scene, [truth.image], params=["floor.alpha"], solver="lm", spp=64, seed=3,
                    start={"floor.alpha": 0.08}, steps=30, progress=False)
    alpha = float(fit.params["floor.alpha"])
    _, jac = jax.jvp(lambda a: jaxpt.render(scene.with_params({"floor.alpha": a}), 64, 3, grad_mode="forward",
                                            progress=False), (jnp.float32(alpha),), (jnp.float32(1.0),))
    # the noise of a 64-spp render at the fit: that of a 1024-spp one (the same program as the
    # target's) times 4
    at_fit = jaxpt.render(scene.with_params({"floor.alpha": alpha}), 1024, 12, batches=16, return_stderr=True,
                          progress=False)
    j = np.asarray(jac, np.float64).ravel()
    var = (np.asarray(truth.stderr, np.float64).ravel() ** 2
           + 16.0 * np.asarray(at_fit.stderr, np.float64).ravel() ** 2)
    sigma = np.sqrt(np.sum(j * j * var)) / np.sum(j * j)
    assert abs(alpha - 0.2) < 4 * sigma + 1e-3, (alpha, sigma)
    assert abs(0.08 - 0.2) > 20 * sigma  # the start was far outside the fit's noise
