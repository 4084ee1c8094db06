"""Shared pieces of the BSDF modules: the sample record and small finite-gradient helpers
(device side, batched over a leading lane axis, float32)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.sampling import orthonormal_basis
from jaxpt.vector import dot3

Array = jax.Array

ALPHA_MIN = 1e-4  # GGX roughness floor (Mitsuba clamps alpha to 1e-4 too)
TINY = 1e-30  # floor of squared norms / radicands: keeps values and gradients finite


class BSDFSample(NamedTuple):
    """One sampled direction per lane.

    ``wo`` (L, 3): unit world direction. ``weight`` (L, 3): ``f |cos wo| / pdf`` (for delta lobes the
    ratio of the delta masses), equal to ``albedo`` times a factor independent of ``albedo``; 0 for an
    invalid sample. ``pdf`` (L,): solid-angle density (1/sr); 0 for delta lobes and invalid samples.
    ``is_delta`` (L,) bool: the sample came from a delta lobe (mirror, dielectric).
    """

    wo: Array
    weight: Array
    pdf: Array
    is_delta: Array


def sqrt0(x: Array) -> Array:
    """sqrt of max(x, tiny): finite value and gradient for x <= 0 (off by at most 1e-15)."""
    return jnp.sqrt(jnp.maximum(x, TINY))


def normalize(v: Array) -> Array:
    """v / |v| (0 for v = 0; the 1e-20 floor keeps the gradient of rsqrt finite in float32)."""
    return v * jax.lax.rsqrt(jnp.maximum(dot3(v, v), 1e-20))[..., None]


def reflect(w: Array, n: Array) -> Array:
    """Mirror ``w`` (pointing away from the surface) about ``n``: ``2 (w.n) n - w``; (L, 3)."""
    return 2.0 * dot3(w, n)[..., None] * n - w


def to_local(w: Array, n: Array) -> Array:
    s, t = orthonormal_basis(n)
    return jnp.stack([dot3(w, s), dot3(w, t), dot3(w, n)], axis=-1)


def clean_alpha(alpha: Array) -> Array:
    alpha = jnp.asarray(alpha, jnp.float32)
    return jnp.maximum(jnp.where(jnp.isfinite(alpha), alpha, 1.0), ALPHA_MIN)


def clean_ior(ior: Array) -> Array:
    ior = jnp.asarray(ior, jnp.float32)
    return jnp.where(jnp.isfinite(ior) & (ior > 0.0), ior, 1.0)
