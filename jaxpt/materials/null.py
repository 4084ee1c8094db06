"""Mitsuba 3's ``null``: an index-matched boundary that light passes straight through, ``wo = -wi``
with weight 1, two-sided, delta. The path integrators do not make a vertex of it (it bounds a
medium, see :mod:`jaxpt.media`); the sample is here so that every type has one."""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


def sample(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, u: Array) -> tuple[Array, Array, Array]:
    """Straight on: ``(-wi, 1, pdf = 0)``."""
    return -wi, jnp.ones_like(albedo), jnp.zeros(wi.shape[:1], jnp.float32)
