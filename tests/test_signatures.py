"""The types in jaxpt's signatures are true: jaxtyping's pytest hook (``--jaxtyping-packages`` in
pyproject.toml's ``addopts``, with beartype and PEP 484's numeric tower: an ``int`` passes for a
``float``) checks every call of every jaxpt function in every test, arguments and result, array
dtypes and shapes with one binding of the dimension names per call (R rays, L lanes, B batches,
H x W pixels ...). This module checks that the hook is on and catches a wrong shape, and calls
the annotated kernels once each on real data."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import TypeCheckError

import jaxpt
from jaxpt import materials, sampling
from jaxpt.accel import Rays, any_hit, available_accels, build_accel, closest_hit
from jaxpt.camera import generate_rays
from jaxpt.rendering.core import plan_render, render_images

R = 37


def _unit(key, n=R):
    v = jax.random.normal(key, (n, 3))
    return v / jnp.linalg.norm(v, axis=1, keepdims=True)


def test_the_hook_checks_jaxpt_and_can_fail():
    """A wrong shape, a dimension that disagrees between two arguments, and a wrong type are each
    refused at the call (without the hook these calls would run)."""
    with pytest.raises(TypeCheckError, match="square_to_cosine_hemisphere"):
        sampling.square_to_cosine_hemisphere(jnp.zeros((R, 3)))  # annotated (R, 2)
    with pytest.raises(TypeCheckError, match="to_world"):
        sampling.to_world(_unit(jax.random.PRNGKey(0)), _unit(jax.random.PRNGKey(1), R + 1))
    with pytest.raises(TypeCheckError, match="orthonormal_basis"):
        sampling.orthonormal_basis(np.zeros((R, 3), np.float32))  # a numpy array where a jax.Array is annotated
    local = sampling.square_to_cosine_hemisphere(jnp.zeros((R, 2)))
    assert local.shape == (R, 3)


def test_sampling_kernels():
    u = jax.random.uniform(jax.random.PRNGKey(0), (R, 2))
    n = _unit(jax.random.PRNGKey(1))
    local = sampling.square_to_cosine_hemisphere(u)
    sampling.cosine_hemisphere_pdf(local)
    sampling.to_world(local, n)
    sampling.orthonormal_basis(n)
    keys = sampling.batch_keys(sampling.seed_key(3), jnp.arange(R, dtype=jnp.int32))
    sampling.stream_uniforms(keys, 2, 5)
    sampling.sample_key_in_batch(keys, jnp.arange(R, dtype=jnp.int32), jnp.zeros(R, jnp.int32))


def test_camera_accel_and_bsdf_kernels(cornell):
    cam = cornell.with_settings(width=8, height=5).camera
    o, d = generate_rays(cam, jnp.arange(R, dtype=jnp.int32) % 40, jax.random.uniform(jax.random.PRNGKey(2), (R, 5)))
    tris = np.random.default_rng(0).uniform(-1, 1, (300, 3, 3)).astype(np.float32)
    rays = Rays.make(o, d)
    for kind in available_accels():
        acc = build_accel(tris, kind=kind)
        assert closest_hit(acc, rays).t.shape == (R,)
        assert any_hit(acc, rays).shape == (R,)
    lanes = {"mtype": jnp.zeros(R, jnp.int32), "albedo": jnp.full((R, 3), 0.5), "alpha": jnp.full(R, 0.2),
             "ior": jnp.full(R, 1.5), "n": jnp.tile(jnp.array([[0.0, 0.0, 1.0]]), (R, 1))}
    wi = jnp.abs(_unit(jax.random.PRNGKey(3)))
    wo = jnp.abs(_unit(jax.random.PRNGKey(4)))
    materials.bsdf_eval((0,), **lanes, wi=wi, wo=wo)
    materials.bsdf_pdf((0,), **lanes, wi=wi, wo=wo)
    materials.bsdf_sample((0,), **lanes, wi=wi, u=jax.random.uniform(jax.random.PRNGKey(5), (R, 3)))


def test_render_entry_points(cornell):
    scene = cornell.with_settings(width=5, height=3)
    images = jaxpt.render_batches(scene, 4, 1, batches=2, progress=False)
    assert images.shape == (2, 3, 5, 3)
    jaxpt.batch_stderr(images)
    render_images(scene, plan_render(scene, 4, batches=2), 1)
    jaxpt.albedo_gradient_batches(scene, np.ones((3, 5, 3), np.float32), 4, 1, batches=2, progress=False)
