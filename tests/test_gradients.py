"""Albedo gradients: analytic furnace derivatives, finite differences, jvp/vjp duality, path replay
against plain autodiff, and finiteness."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.testing import mean_test
from jaxpt.testing.scenes import furnace_box

from .conftest import adjoint_and_naive

ALBEDO = [0.3, 0.6, 0.7]
EMISSION = [1.0, 0.5, 0.25]


def _mean_pixel_cotangent(scene):
    h, w = scene.camera.height, scene.camera.width
    return jnp.full((h, w, 3), 1.0 / (h * w), jnp.float32)


@pytest.mark.parametrize("integrator", ["mis", "path"])
def test_furnace_gradient_unbounded_with_roulette(integrator):
    scene, exp = furnace_box(ALBEDO, EMISSION, resolution=8)
    scene = scene.with_settings(integrator=integrator)
    per_batch = jaxpt.albedo_gradient_batches(scene, _mean_pixel_cotangent(scene), spp=4096, seed=2026,
                                              batches=64, progress=False)
    test = mean_test(np.asarray(per_batch)[:, 0, :], exp.d_albedo, alpha=1e-3)
    assert test.consistent, str(test)
    # a 2 % error of the derivative would show (4 standard errors)
    assert np.all(0.02 * exp.d_albedo > 4 * test.stderr), str(test)


def test_furnace_gradient_fixed_depth_is_the_truncated_series():
    # depth 4 < rr_depth: deterministic paths, dL/drho = Le (1 + 2 rho + 3 rho^2)
    scene, exp = furnace_box(ALBEDO, EMISSION, resolution=4, max_depth=4)
    scene = scene.with_settings(integrator="path")
    g = jaxpt.albedo_gradient_batches(scene, _mean_pixel_cotangent(scene), spp=4, seed=0, batches=2,
                                      progress=False)
    rho, le = np.asarray(ALBEDO), np.asarray(EMISSION)
    np.testing.assert_allclose(np.asarray(g)[:, 0], np.broadcast_to(le * (1 + 2 * rho + 3 * rho**2), (2, 3)),
                               rtol=1e-5)
    np.testing.assert_allclose(exp.d_albedo, le * (1 + 2 * rho + 3 * rho**2))


def _cornell_small(cornell, **kw):
    return cornell.with_settings(width=8, height=8, **kw)


def test_finite_differences_with_common_random_numbers(cornell):
    # no roulette (its decisions would flip between the two sides) and a bounded depth: for fixed
    # random numbers the image is then a polynomial in the albedos, so central differences are exact
    # up to O(h^2)
    scene = _cornell_small(cornell, max_depth=6, rr_depth=100)
    spp = 8

    def total(albedo, mode):
        return jnp.sum(jaxpt.render(scene.with_albedo(albedo), spp, 7, grad_mode=mode, progress=False))

    u = jnp.asarray(np.random.default_rng(0).normal(size=(3, 3)), jnp.float32)
    h = 1e-2
    fd = (float(total(scene.albedo + h * u, "forward")) - float(total(scene.albedo - h * u, "forward"))) / (2 * h)
    _, jvp = jax.jvp(lambda a: total(a, "forward"), (scene.albedo,), (u,))
    grad = jax.grad(lambda a: total(a, "adjoint"))(scene.albedo)
    assert float(jvp) == pytest.approx(fd, rel=2e-3)
    assert float(jnp.sum(grad * u)) == pytest.approx(fd, rel=2e-3)


def test_jvp_and_vjp_are_transposes(cornell):
    scene = _cornell_small(cornell)
    rng = np.random.default_rng(1)
    u = jnp.asarray(rng.normal(size=(3, 3)), jnp.float32)
    v = jnp.asarray(rng.normal(size=(8, 8, 3)), jnp.float32)

    def img(albedo, mode):
        return jaxpt.render(scene.with_albedo(albedo), 16, 3, grad_mode=mode, progress=False)

    _, ju = jax.jvp(lambda a: img(a, "forward"), (scene.albedo,), (u,))
    _, vjp = jax.vjp(lambda a: img(a, "adjoint"), scene.albedo)
    (jtv,) = vjp(v)
    lhs, rhs = float(jnp.sum(v * ju)), float(jnp.sum(jtv * u))
    assert lhs == pytest.approx(rhs, rel=1e-4, abs=1e-4)
    assert abs(lhs) > 1e-2  # not trivially zero


@pytest.mark.parametrize("integrator", ["mis", "path"])
def test_path_replay_equals_naive_autodiff(cornell, integrator):
    scene = _cornell_small(cornell, integrator=integrator)
    p_adj, g_adj, p_nai, g_nai = adjoint_and_naive(scene, 8, 11, naive_steps=96, weight_seed=2)
    assert p_adj == pytest.approx(p_nai, rel=1e-6)  # same paths, none truncated
    np.testing.assert_allclose(g_adj, g_nai, rtol=2e-5, atol=1e-6)


def test_zero_albedo_channels_have_exact_adjoint(cornell):
    # a channel at exactly 0 cannot be divided out of the replayed radiance; the adjoint must still
    # match forward mode there
    albedo = cornell.albedo.at[2].set(jnp.array([0.6, 0.0, 0.0])).at[1].set(jnp.array([0.0, 0.4, 0.0]))
    scene = _cornell_small(cornell).with_albedo(albedo)

    def total(a, mode):
        return jnp.sum(jaxpt.render(scene.with_albedo(a), 16, 5, grad_mode=mode, progress=False))

    g_adj = jax.grad(lambda a: total(a, "adjoint"))(albedo)
    g_fwd = jax.jacfwd(lambda a: total(a, "forward"))(albedo)
    np.testing.assert_allclose(np.asarray(g_adj), np.asarray(g_fwd), rtol=1e-4, atol=1e-5)
    assert float(g_adj[2, 1]) > 0 and float(g_adj[1, 0]) > 0  # zero channels still get a gradient


def test_gradients_finite_at_grazing_angles():
    # a floor seen edge-on: rays graze it, cosines ~ 0
    import trimesh

    box = trimesh.creation.box(extents=(20.0, 0.01, 20.0))
    light = trimesh.creation.box(extents=(1.0, 0.01, 1.0))
    meshes = [jaxpt.MeshSpec(box.vertices, box.faces, "floor"),
              jaxpt.MeshSpec(light.vertices + [0, 3, 0], light.faces, "floor", (5.0, 5.0, 5.0))]
    cam = jaxpt.CameraSpec(eye=(0, 0.02, 9.0), target=(0, 0.02, 0), fov=20, width=8, height=8)
    scene = jaxpt.build_scene(meshes, {"floor": [0.5, 0.5, 0.5]}, cam)
    g = jax.grad(lambda a: jnp.sum(jaxpt.render(scene.with_albedo(a), 16, 0, progress=False)))(scene.albedo)
    assert np.all(np.isfinite(np.asarray(g)))
    res = jaxpt.render_and_grad(scene, spp=16, seed=0, progress=False)
    assert np.all(np.isfinite(res.grad)) and np.all(np.isfinite(res.stderr))


def test_render_and_grad_matches_jax_grad_and_decorrelates(cornell):
    scene = _cornell_small(cornell)
    target = jnp.full((8, 8, 3), 0.1)
    res = jaxpt.render_and_grad(scene, jaxpt.l2_loss(target), spp=16, seed=3, batches=4, progress=False)
    g = jax.grad(lambda a: 0.5 * jnp.sum((jaxpt.render(scene.with_albedo(a), 16, 3, batches=4, progress=False)
                                          - target) ** 2))(scene.albedo)
    np.testing.assert_allclose(res.grad, np.asarray(g), rtol=1e-4, atol=1e-6)
    other = jaxpt.render_and_grad(scene, jaxpt.l2_loss(target), spp=16, seed=3, grad_seed=99, batches=4,
                                  progress=False)
    assert not np.allclose(other.grad, res.grad)
    assert res.loss == pytest.approx(other.loss)  # same primal


@pytest.mark.parametrize("integrator", ["mis", "nee", "path"])
def test_emission_gradients_by_the_adjoint(cornell, integrator):
    # one emitter: for fixed random numbers the image is linear in its radiance per channel, so
    # d <v, I> / d Le_c = <v_c, I_c> / Le_c exactly; the path-replay adjoint must give it. With MIS it
    # must also agree with plain autodiff of the unrolled renderer, param_gradient_batches must sum
    # it per mesh, and the albedo gradients must not change when emission is differentiated too
    scene = _cornell_small(cornell, max_depth=4, integrator=integrator)
    v = jnp.asarray(np.random.default_rng(3).random((8, 8, 3)), jnp.float32)
    le = scene.params()["light.emission"]

    def f(e, mode):
        img = jaxpt.render(scene.with_params({"light.emission": e}), 8, 2, grad_mode=mode, naive_steps=4,
                           progress=False)
        return jnp.sum(v * img), img

    (_, img), g = jax.value_and_grad(lambda e: f(e, "adjoint"), has_aux=True)(le)
    expected = np.asarray(jnp.sum(v * img, axis=(0, 1)) / le)
    np.testing.assert_allclose(np.asarray(g), expected, rtol=2e-5)
    if integrator != "mis":
        return
    g_naive = jax.grad(lambda e: f(e, "naive")[0])(le)
    np.testing.assert_allclose(np.asarray(g), np.asarray(g_naive), rtol=2e-5)
    per = jaxpt.param_gradient_batches(scene, v, 8, 2, names=["light.emission", "red.albedo"], progress=False)
    np.testing.assert_allclose(np.asarray(per["light.emission"].mean(0)), np.asarray(g), rtol=2e-5)
    albedo_only = jaxpt.albedo_gradient_batches(scene, v, 8, 2, progress=False)  # no emission rows
    np.testing.assert_allclose(np.asarray(per["red.albedo"]), np.asarray(albedo_only[:, 2]), rtol=1e-6)


def test_adjoint_without_kept_radiance_traces_then_replays_to_the_same_gradient(cornell):
    # calls above ExecutionOptions.kept_samples do not keep each sample's radiance: each lane traces its path, then
    # replays it. Both ways give the same gradient (the same paths) to float rounding
    from jaxpt.integrators._schedule import adjoint_gradients
    from jaxpt.rendering.core import plan_render
    from jaxpt.sampling import seed_key

    scene = _cornell_small(cornell)
    plan = plan_render(scene, 8, batches=2)
    ct = jnp.asarray(np.random.default_rng(3).random((2, 64, 3)), jnp.float32)
    run = jax.jit(lambda s, limit: adjoint_gradients(s, seed_key(4), jnp.int32(0), plan.work, ct, True, False,
                                                     replay_samples=limit), static_argnums=1)
    kept, traced = np.asarray(run(scene, 1 << 22)), np.asarray(run(scene, 0))
    assert np.abs(kept).max() > 0
    np.testing.assert_allclose(traced, kept, rtol=1e-5, atol=1e-6 * np.abs(kept).max())


def test_gradient_driver_compiles_once_and_equals_the_exact_program(cornell):
    """The host driver's path-replay gradients: after one call, gradients at other image sizes,
    spp and batch counts compile nothing, and each equals, bit for bit, the exact-size program of
    its plan; a batch larger than a call is cut into pieces whose gradients add up (equal to float
    rounding)."""
    import importlib

    core = importlib.import_module("jaxpt.rendering.core")
    drv = importlib.import_module("jaxpt.rendering.driver")
    from jaxpt.options import ExecutionOptions
    from jaxpt.sampling import seed_key
    from jaxpt.testing.compiles import compiles

    cornell = cornell.with_settings(max_depth=10)  # a depth no other test compiles: the first call compiles

    def both(scene, spp, batches, group):
        h, w = scene.camera.height, scene.camera.width
        ct = np.random.default_rng(h * w).random((h, w, 3)).astype(np.float32)
        plan = core.plan_render(scene, spp, batches=batches, group=group)
        flat = jnp.broadcast_to(jnp.asarray(ct).reshape(1, h * w, 3), (plan.work.num_batches, h * w, 3))
        exact = np.concatenate([np.asarray(core.group_adjoint(scene, seed_key(7), jnp.int32(c * plan.work.num_batches),
                                                            plan.work, flat)) for c in range(plan.calls)])
        driven = np.asarray(jaxpt.albedo_gradient_batches(scene, ct, spp, 7, batches=batches, group=group,
                                                          progress=False))
        return driven, exact

    with compiles() as first:
        both(cornell.with_settings(width=6, height=6), 2, 2, None)
    assert any(n.startswith("_driver_adjoint") for n in first), first
    for (w, h), spp, batches, group in (((9, 7), 12, 4, 2),):  # another size, spp and batches; grouped calls
        with compiles() as seen:
            driven, exact = both(cornell.with_settings(width=w, height=h), spp, batches, group)
        assert not [n for n in seen if n.startswith("_driver_adjoint")], seen  # (the exact programs compile)
        assert np.array_equal(driven, exact), (w, h, spp, np.abs(driven - exact).max())
    scene = cornell.with_settings(width=16, height=16)
    scene = scene.with_options(scene.options.replace(execution=ExecutionOptions(driver_slots=100)))
    assert len(drv._adjoint_jobs(core.plan_render(scene, 4, batches=2), 256, 64)) == 6  # 3 pieces a batch
    driven, exact = both(scene, 4, 2, None)
    np.testing.assert_allclose(driven, exact, rtol=2e-5, atol=1e-7)
