"""Perfect mirror, Mitsuba 3's ``conductor`` with ``specular_reflectance = albedo``: one-sided,
delta; ``wo = reflect(wi, n)``, weight = albedo if ``wi`` is on the front side, else 0."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpt.materials._common import reflect
from jaxpt.vector import dot3

Array = jax.Array


def sample(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, u: Array) -> tuple[Array, Array, Array]:
    """The reflected direction: ``(wo, weight, pdf = 0)``."""
    front = dot3(n, wi) > 0.0
    return reflect(wi, n), jnp.where(front[:, None], albedo, 0.0), jnp.zeros(front.shape, jnp.float32)
