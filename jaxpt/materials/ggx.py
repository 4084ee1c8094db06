"""GGX (Trowbridge-Reitz) rough conductor, Mitsuba 3's ``roughconductor`` with
``distribution = "ggx"``, isotropic ``alpha`` used directly and Fresnel factor 1 (``material =
"none"``), ``specular_reflectance = albedo``: one-sided, ``f = albedo D(h) G2(wi, wo) / (4 cos wi
cos wo)`` with the SEPARABLE Smith masking-shadowing ``G2 = G1(wi) G1(wo)`` (Mitsuba's choice).

Sampling: visible normals of ``wi`` (Heitz 2018) with ``u[:, :2]``, then ``wo = reflect(wi, h)``;
``pdf = D_wi(h) / (4 |wo.h|) = G1(wi) D(h) / (4 cos wi)``; ``weight = albedo G2 / G1(wi) = albedo
G1(wo)``. A sample below the surface has weight 0 and pdf 0, and :func:`pdf` is 0 below the
surface, so it integrates over the sphere to ``1 - P(sample below the surface)``. ``alpha`` is
clamped to >= 1e-4 (as Mitsuba does). Local frame: z = normal.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpt.materials._common import TINY, clean_alpha, normalize, reflect, sqrt0, to_local
from jaxpt.sampling import orthonormal_basis
from jaxpt.vector import dot3

Array = jax.Array


def ggx_d(alpha: Array, h: Array) -> Array:
    """Isotropic GGX normal distribution ``D(h)`` (1/sr, projected-area normalised:
    ``int D(h) cos(theta_h) dh = 1``) of local unit half vectors ``h`` (L, 3); 0 for ``h.z <= 0``.

    ``D = 1 / (pi alpha^2 ((h.x^2 + h.y^2) / alpha^2 + h.z^2)^2)``.
    """
    a2 = alpha * alpha
    up = h[..., 2] > 0.0
    t = (h[..., 0] ** 2 + h[..., 1] ** 2) / a2 + h[..., 2] ** 2
    t = jnp.where(up, jnp.maximum(t, 1e-12), 1.0)  # (double where: finite gradients where masked)
    return jnp.where(up, 1.0 / (jnp.pi * a2 * t * t), 0.0)


def _g1_over_cos(alpha: Array, w: Array) -> Array:
    """``G1(w) / w.z`` for local unit ``w`` with ``w.z >= 0``: ``2 / (z + sqrt(z^2 + alpha^2 (x^2+y^2)))``.

    Bounded (by ``2 / alpha`` at grazing) and finite for ``z -> 0``."""
    z = jnp.maximum(w[..., 2], 0.0)
    root = sqrt0(z * z + alpha * alpha * (w[..., 0] ** 2 + w[..., 1] ** 2))
    return 2.0 / jnp.maximum(z + root, TINY)


def ggx_g1(alpha: Array, w: Array, h: Array) -> Array:
    """Smith masking ``G1(w, h) = 2 / (1 + sqrt(1 + alpha^2 tan^2 theta_w))`` of local unit directions
    ``w`` (L, 3) for microfacet normals ``h``; 0 unless ``w.z > 0`` and ``w.h > 0``."""
    ok = (w[..., 2] > 0.0) & (dot3(w, h) > 0.0)
    return jnp.where(ok, jnp.minimum(w[..., 2] * _g1_over_cos(alpha, w), 1.0), 0.0)


def _ggx_sample_visible_normal(alpha: Array, wi: Array, u: Array) -> Array:
    """Heitz 2018 visible-normal sampling: local microfacet normals (L, 3) distributed as
    ``D_wi(h) = G1(wi) max(0, wi.h) D(h) / wi.z`` for local ``wi`` with ``wi.z >= 0``; ``u`` (L, 2)."""
    a = alpha[:, None]
    vh = normalize(jnp.concatenate([a * wi[:, :2], wi[:, 2:]], axis=-1))  # stretched (hemisphere config)
    lensq = vh[:, 0] ** 2 + vh[:, 1] ** 2
    has = lensq > 1e-20
    inv = jax.lax.rsqrt(jnp.where(has, lensq, 1.0))
    zero = jnp.zeros_like(lensq)
    t1 = jnp.where(has[:, None], jnp.stack([-vh[:, 1] * inv, vh[:, 0] * inv, zero], -1),
                   jnp.stack([zero + 1.0, zero, zero], -1))
    t2 = jnp.cross(vh, t1)
    r = jnp.sqrt(u[:, 0])
    phi = 2.0 * jnp.pi * u[:, 1]
    p1, p2 = r * jnp.cos(phi), r * jnp.sin(phi)
    s = 0.5 * (1.0 + vh[:, 2])
    p2 = (1.0 - s) * sqrt0(1.0 - p1 * p1) + s * p2
    p3 = sqrt0(1.0 - p1 * p1 - p2 * p2)
    nh = p1[:, None] * t1 + p2[:, None] * t2 + p3[:, None] * vh
    return normalize(jnp.stack([alpha * nh[:, 0], alpha * nh[:, 1], jnp.maximum(nh[:, 2], 0.0)], -1))


def _ggx_pdf_local(alpha: Array, wi: Array, wo: Array) -> Array:
    """Density of ``wo = reflect(wi, h)``, h ~ D_wi, over the WHOLE sphere (local, wi.z > 0 assumed):
    ``D_wi(h) / (4 |wo.h|) = G1(wi) D(h) / (4 wi.z)`` with ``h = normalize(wi + wo)``."""
    h = normalize(wi + wo)
    ok = dot3(wi, h) > 0.0
    return jnp.where(ok, 0.25 * _g1_over_cos(alpha, wi) * ggx_d(alpha, h), 0.0)


def ggx_reflected_pdf(alpha: Array, n: Array, wi: Array, wo: Array) -> Array:
    """Solid-angle density (L,) of the GGX sampler's reflected direction over the whole sphere,
    INCLUDING directions below the surface (which :func:`bsdf_sample` produces with weight 0 and
    :func:`bsdf_pdf` reports as 0). Integrates to 1 over the sphere for ``wi`` on the front side;
    0 for ``wi`` on the back side. World-space ``n``, ``wi``, ``wo`` (L, 3), ``alpha`` (L,)."""
    alpha = clean_alpha(alpha)
    wi_l, wo_l = to_local(wi, n), to_local(wo, n)
    return jnp.where(wi_l[:, 2] > 0.0, _ggx_pdf_local(alpha, wi_l, wo_l), 0.0)


def eval_cos(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, wo: Array) -> Array:
    """``f(wi, wo) cos(n, wo)`` (L, 3) in 1/sr."""
    alpha = clean_alpha(alpha)
    wi_l, wo_l = to_local(wi, n), to_local(wo, n)
    ok = (wi_l[:, 2] > 0.0) & (wo_l[:, 2] > 0.0)
    h = normalize(wi_l + wo_l)
    # f cos(wo) = D G1(wi) G1(wo) / (4 cos wi), with G1(wi) / cos(wi) in its bounded form
    val = 0.25 * ggx_d(alpha, h) * _g1_over_cos(alpha, wi_l) * ggx_g1(alpha, wo_l, h)
    return albedo * jnp.where(ok, val, 0.0)[:, None]


def pdf(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, wo: Array) -> Array:
    """Solid-angle density (L,) of :func:`sample` producing ``wo``; 0 below the surface."""
    alpha = clean_alpha(alpha)
    wi_l, wo_l = to_local(wi, n), to_local(wo, n)
    ok = (wi_l[:, 2] > 0.0) & (wo_l[:, 2] > 0.0)
    return jnp.where(ok, _ggx_pdf_local(alpha, wi_l, wo_l), 0.0)


def sample(albedo: Array, alpha: Array, ior: Array, n: Array, wi: Array, u: Array) -> tuple[Array, Array, Array]:
    """Visible-normal sample: ``(wo (L, 3), weight (L, 3), pdf (L,))`` (module docs)."""
    alpha = clean_alpha(alpha)
    s, t = orthonormal_basis(n)
    wi_l = jnp.stack([dot3(wi, s), dot3(wi, t), dot3(wi, n)], axis=-1)
    front = wi_l[:, 2] > 0.0
    wi_up = wi_l * jnp.where(front, 1.0, -1.0)[:, None]  # keep the math finite on back-side lanes
    # the sampled half vector and direction carry no gradient: a derivative w.r.t. alpha is that of
    # f cos / pdf at the fixed direction, with the pdf held fixed (path replay's convention), i.e.
    # weight x d log(D(h) G1(wi) G1(wo)); pdf / stop_gradient(pdf) is exactly 1 in value
    h = jax.lax.stop_gradient(_ggx_sample_visible_normal(alpha, wi_up, u[:, :2]))
    wo_l = reflect(wi_up, h)
    ok = front & (wo_l[:, 2] > 0.0)
    pdf = jnp.where(ok, 0.25 * _g1_over_cos(alpha, wi_up) * ggx_d(alpha, h), 0.0)
    fixed = jax.lax.stop_gradient(pdf)
    moved = jnp.where(fixed > 0.0, pdf / jnp.where(fixed > 0.0, fixed, 1.0), 1.0)
    g1o = jnp.where(ok, ggx_g1(alpha, wo_l, h), 0.0) * moved
    wo = normalize(wo_l[:, :1] * s + wo_l[:, 1:2] * t + wo_l[:, 2:3] * n)
    return wo, albedo * g1o[:, None], fixed
