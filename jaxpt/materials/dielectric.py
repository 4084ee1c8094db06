"""Smooth dielectric, Mitsuba 3's ``dielectric`` (``int_ior = ior``, ``ext_ior = 1``, both specular
reflectance and transmittance = albedo): TWO-SIDED, delta.

``eta`` is the relative IOR along the path across the interface: ``eta = ior`` when ``wi`` is on the
front side (the camera path enters the glass), ``1 / ior`` from the back side. Exact unpolarised
Fresnel reflectance ``F`` (total internal reflection: ``F = 1``); reflection is chosen when
``u[:, 0] < F``, refraction otherwise. Weight: ``albedo`` for reflection, ``albedo / eta**2`` for
refraction (the radiance scaling of Mitsuba's smooth dielectric in radiance mode, from the
solid-angle compression across the interface: a camera path entering glass gets ``1 / ior**2``, one
leaving it ``ior**2``). So ``weight * eta**2`` (the importance-transport weight) has expectation
exactly ``albedo``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpt.materials._common import clean_ior, normalize, reflect, sqrt0
from jaxpt.vector import dot3, safe_div

Array = jax.Array


def fresnel_dielectric(cos_i: Array, ior: Array) -> tuple[Array, Array, Array]:
    """Unpolarised Fresnel reflectance of a smooth interface (inside IOR / outside IOR = ``ior``).

    ``cos_i`` (L,) is ``n.wi`` (signed: > 0 on the front/outside, < 0 inside; 0 counts as outside).
    Returns ``(F, cos_t, eta)``: reflectance in [0, 1] (1 under total internal reflection), the
    unsigned cosine of the refracted direction (0 under TIR) and the relative IOR along the path
    ``eta = eta_transmitted / eta_incident`` (``ior`` from the front, ``1 / ior`` from the back).
    """
    ior = clean_ior(ior)
    eta = jnp.where(cos_i >= 0.0, ior, 1.0 / ior)
    c = jnp.clip(jnp.abs(cos_i), 0.0, 1.0)
    # cos_t^2 = 1 - (1 - c^2) / eta^2 = (c^2 + eta^2 - 1) / eta^2, without the cancellation at grazing c
    cos2_t_eta2 = c * c + (eta * eta - 1.0)
    tir = cos2_t_eta2 <= 0.0
    cos_t = jnp.where(tir, 0.0, sqrt0(cos2_t_eta2) / eta)
    r_s = safe_div(c - eta * cos_t, c + eta * cos_t)
    r_p = safe_div(eta * c - cos_t, eta * c + cos_t)
    f = jnp.where(tir, 1.0, jnp.clip(0.5 * (r_s * r_s + r_p * r_p), 0.0, 1.0))
    return f, cos_t, eta


def sample(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, u: Array) -> tuple[Array, Array, Array]:
    """Reflect with probability ``F`` (``u[:, 0] < F``), else refract: ``(wo, weight, pdf = 0)``."""
    cos_i = dot3(n, wi)
    f, cos_t, eta = fresnel_dielectric(cos_i, ior)
    reflects = u[:, 0] < f
    side = jnp.where(cos_i >= 0.0, 1.0, -1.0)
    # refraction: tangential part -(wi - cos_i n) / eta, normal part -side cos_t n
    wt = -wi / eta[:, None] + (cos_i / eta - side * cos_t)[:, None] * n
    wo = normalize(jnp.where(reflects[:, None], reflect(wi, n), wt))
    factor = jnp.where(reflects, 1.0, 1.0 / (eta * eta))
    return wo, albedo * factor[:, None], jnp.zeros_like(cos_i)
