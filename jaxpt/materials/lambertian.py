"""Lambertian reflection, Mitsuba 3's ``diffuse``: one-sided, ``f = albedo / pi`` when both
directions lie on the front side of the geometric normal, 0 otherwise. Sampling is
cosine-weighted with ``u[:, :2]``, so the sample weight ``f cos / pdf`` equals the albedo exactly.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpt.sampling import cosine_hemisphere_pdf, square_to_cosine_hemisphere, to_world
from jaxpt.vector import dot3

Array = jax.Array


def eval_cos(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, wo: Array) -> Array:
    """BSDF value times the cosine at ``wo``: ``albedo/pi * cos(wo)`` for front-side pairs; (L, 3)."""
    ci, co = dot3(n, wi), dot3(n, wo)
    ok = (ci > 0.0) & (co > 0.0)
    return jnp.where(ok[:, None], albedo * (co / jnp.pi)[:, None], 0.0)


def pdf(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, wo: Array) -> Array:
    """Solid-angle density of :func:`sample` producing ``wo``; (L,)."""
    ok = dot3(n, wi) > 0.0
    return jnp.where(ok, jnp.maximum(dot3(n, wo), 0.0) / jnp.pi, 0.0)


def sample(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, u: Array
           ) -> tuple[Array, Array, Array]:
    """Cosine-weighted sample: ``(wo (L, 3), weight (L, 3) = f cos / pdf, pdf (L,))``; ``weight`` is
    ``albedo`` on the front side and 0 if ``wi`` is on the back side."""
    local = square_to_cosine_hemisphere(u[:, :2])
    wo = to_world(local, n)
    density = cosine_hemisphere_pdf(local)
    front = dot3(n, wi) > 0.0
    weight = jnp.where(front[:, None], albedo, 0.0)
    return wo, weight, jnp.where(front, density, 0.0)
