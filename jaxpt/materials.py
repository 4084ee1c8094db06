"""Materials: the closed set of BSDFs and their eval / sample / pdf (device side, batched).

Only one-sided Lambertian reflection is implemented: ``f = albedo / pi`` when both directions lie
on the front side of the geometric normal, 0 otherwise. Sampling is cosine-weighted, so the sample
weight ``f cos / pdf`` equals the albedo exactly.

Directions are world space, unit, ``(R, 3)``; ``wi`` points away from the surface towards where the
light (or the previous vertex) is, as does ``wo``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpt.sampling import cosine_hemisphere_pdf, square_to_cosine_hemisphere, to_world
from jaxpt.vector import dot3

LAMBERTIAN = 0



def lambertian_eval(albedo: jax.Array, n: jax.Array, wi: jax.Array, wo: jax.Array) -> jax.Array:
    """BSDF value times the cosine at ``wo``: ``albedo/pi * cos(wo)`` for front-side pairs; (R, 3)."""
    ci, co = dot3(n, wi), dot3(n, wo)
    ok = (ci > 0.0) & (co > 0.0)
    return jnp.where(ok[:, None], albedo * (co / jnp.pi)[:, None], 0.0)


def lambertian_pdf(n: jax.Array, wi: jax.Array, wo: jax.Array) -> jax.Array:
    """Solid-angle density of :func:`lambertian_sample` producing ``wo``; (R,)."""
    ok = dot3(n, wi) > 0.0
    return jnp.where(ok, jnp.maximum(dot3(n, wo), 0.0) / jnp.pi, 0.0)


def lambertian_sample(albedo: jax.Array, n: jax.Array, wi: jax.Array, u: jax.Array
                      ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Cosine-weighted sample: returns ``(wo (R,3), weight (R,3) = f cos / pdf, pdf (R,))``.

    ``weight`` is ``albedo`` on the front side and 0 if ``wi`` is on the back side.
    """
    local = square_to_cosine_hemisphere(u)
    wo = to_world(local, n)
    pdf = cosine_hemisphere_pdf(local)
    front = dot3(n, wi) > 0.0
    weight = jnp.where(front[:, None], albedo, 0.0)
    return wo, weight, jnp.where(front, pdf, 0.0)
