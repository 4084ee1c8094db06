"""The shapes in the signatures (jaxtyping annotations) are true: real calls of the annotated
functions give arguments and results of the annotated shapes, with the dimension names bound
consistently across one call (R rays, L lanes, B batches, H x W pixels ...)."""

from __future__ import annotations

import inspect
import types
import typing

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import AbstractArray, Array, Float, jaxtyped

import jaxpt
from jaxpt import materials, sampling
from jaxpt.accel import Rays, any_hit, available_accels, build_accel, closest_hit
from jaxpt.camera import generate_rays
from jaxpt.render_core import plan_render, render_images


def _array_types(hint) -> list:
    """The jaxtyping types in an annotation (itself, or the members of a union)."""
    if isinstance(hint, type) and issubclass(hint, AbstractArray):
        return [hint]
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return [h for h in typing.get_args(hint) if isinstance(h, type) and issubclass(h, AbstractArray)]
    return []


def _conforms(value, hint) -> bool:
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if Ellipsis in args:  # tuple[X, ...]: each element an X
            return all(_conforms(v, args[0]) for v in value)
        return all(_conforms(v, h) for v, h in zip(value, args, strict=True))
    if typing.get_origin(hint) is dict or not _array_types(hint):
        return True  # no array shape stated
    return any(isinstance(value, h) for h in _array_types(hint)) or (
        not isinstance(value, (jax.Array, np.ndarray)) and len(_array_types(hint)) < len(typing.get_args(hint)))


def check_call(fn, *args, **kwargs):
    """Call ``fn`` and assert that every annotated array argument and the result have their
    annotated shapes and dtypes, one binding of the dimension names for the whole call."""
    hints = typing.get_type_hints(fn)
    bound = inspect.signature(fn).bind(*args, **kwargs)
    out = fn(*args, **kwargs)

    @jaxtyped(typechecker=None)
    def verify():
        for name, value in bound.arguments.items():
            assert _conforms(value, hints.get(name)), f"{fn.__name__}: argument {name} {np.shape(value)}"
        assert _conforms(out, hints["return"]), f"{fn.__name__}: result {jax.tree.map(np.shape, out)}"

    verify()
    return out


R = 37


def _unit(key, n=R):
    v = jax.random.normal(key, (n, 3))
    return v / jnp.linalg.norm(v, axis=1, keepdims=True)


def test_sampling_signatures():
    u = jax.random.uniform(jax.random.PRNGKey(0), (R, 2))
    n = _unit(jax.random.PRNGKey(1))
    local = check_call(sampling.square_to_cosine_hemisphere, u)
    check_call(sampling.cosine_hemisphere_pdf, local)
    check_call(sampling.to_world, local, n)
    check_call(sampling.orthonormal_basis, n)
    keys = check_call(sampling.batch_keys, sampling.seed_key(3), jnp.arange(R, dtype=jnp.int32))
    check_call(sampling.stream_uniforms, keys, 2, 5)
    check_call(sampling.sample_key_in_batch, keys, jnp.arange(R, dtype=jnp.int32), jnp.zeros(R, jnp.int32))


def test_camera_accel_and_bsdf_signatures(cornell):
    cam = cornell.with_settings(width=8, height=5).camera
    o, d = check_call(generate_rays, cam, jnp.arange(R, dtype=jnp.int32) % 40,
                      jax.random.uniform(jax.random.PRNGKey(2), (R, 5)))
    tris = np.random.default_rng(0).uniform(-1, 1, (300, 3, 3)).astype(np.float32)
    rays = Rays.make(o, d)
    for kind in available_accels():
        acc = build_accel(tris, kind=kind)
        hit = check_call(closest_hit, acc, rays)
        assert hit.t.shape == (R,)
        check_call(any_hit, acc, rays)
    lanes = {"mtype": jnp.zeros(R, jnp.int32), "albedo": jnp.full((R, 3), 0.5), "alpha": jnp.full(R, 0.2),
             "ior": jnp.full(R, 1.5), "n": jnp.tile(jnp.array([[0.0, 0.0, 1.0]]), (R, 1))}
    wi = jnp.abs(_unit(jax.random.PRNGKey(3)))
    wo = jnp.abs(_unit(jax.random.PRNGKey(4)))
    types_ = (0,)
    check_call(materials.bsdf_eval, types_, **lanes, wi=wi, wo=wo)
    check_call(materials.bsdf_pdf, types_, **lanes, wi=wi, wo=wo)
    check_call(materials.bsdf_sample, types_, **lanes, wi=wi, u=jax.random.uniform(jax.random.PRNGKey(5), (R, 3)))


def test_render_signatures(cornell):
    scene = cornell.with_settings(width=5, height=3)
    images = check_call(jaxpt.render_batches, scene, 4, 1, batches=2, progress=False)
    assert images.shape == (2, 3, 5, 3)
    check_call(jaxpt.batch_stderr, images)
    check_call(render_images, scene, plan_render(scene, 4, batches=2), 1)
    check_call(jaxpt.albedo_gradient_batches, scene, np.ones((3, 5, 3), np.float32), 4, 1, batches=2,
               progress=False)


def _wrong_result(u: Float[Array, "R 2"]) -> Float[Array, "R 3"]:
    return u


def _first(a: Float[Array, "R 3"], b: Float[Array, " R"]) -> Float[Array, " R"]:
    return a[:, 0]


def test_the_check_can_fail():
    """A result that contradicts its annotation is caught, and so is an argument whose dimension
    disagrees with another argument's (one binding of R per call)."""
    with pytest.raises(AssertionError, match="result"):
        check_call(_wrong_result, jnp.zeros((R, 2)))
    with pytest.raises(AssertionError, match="argument b"):
        check_call(_first, jnp.zeros((R, 3)), jnp.zeros((R + 1,)))
    check_call(_first, jnp.zeros((R, 3)), jnp.zeros((R,)))
