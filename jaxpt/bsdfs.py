"""The closed set of BSDFs: eval / sample / pdf, batched over lanes with a per-lane material type.

Conventions (all functions, device side, float32):

- Everything is batched over a leading lane axis of size L. Directions are unit world-space vectors
  (L, 3). ``wi`` points AWAY from the surface towards the previous path vertex (``-ray.direction``);
  ``wo`` points away from the surface towards the next vertex. ``n`` is the unit GEOMETRIC normal;
  its direction is the front side.
- ``types`` is a static tuple of the material types present (a subset of
  ``(LAMBERTIAN, MIRROR, DIELECTRIC, GGX, NULL)``); only those branches are traced and they are combined per
  lane with ``jnp.where(mtype == T, ...)``. Lanes whose ``mtype`` is not in ``types`` get weight 0,
  pdf 0, eval 0, ``wo = n``. The parameters of a lane that its type does not use may hold anything.
- ``bsdf_eval`` returns ``f(wi, wo) * |cos(n, wo)|`` (L, 3), unit 1/sr; ``bsdf_pdf`` the solid-angle
  density (1/sr) of ``bsdf_sample`` producing ``wo`` (L,); both are 0 for the delta types (mirror,
  dielectric). ``bsdf_sample`` returns a :class:`BSDFSample` whose ``weight = f |cos wo| / pdf`` is
  ``albedo`` times a factor that does not depend on ``albedo`` (so albedo gradients are exact).
- Radiance transport throughout (``wi`` is on the camera side).

The types follow Mitsuba 3 so that scenes can be checked against it:

- ``LAMBERTIAN`` (``diffuse``): one-sided, ``f = albedo / pi`` when ``wi`` and ``wo`` are both on the
  front side; cosine-weighted sampling with ``u[:, :2]``, weight = albedo.
- ``MIRROR`` (``conductor``, perfect reflector, ``specular_reflectance = albedo``): one-sided;
  ``wo = reflect(wi, n)``, weight = albedo if ``wi`` is on the front side, else 0. Delta.
- ``DIELECTRIC`` (smooth ``dielectric``, ``int_ior = ior``, ``ext_ior = 1``, both specular
  reflectance and transmittance = albedo): TWO-SIDED. ``eta`` is the relative IOR along the path
  across the interface: ``eta = ior`` when ``wi`` is on the front side (the camera path enters the
  glass), ``1 / ior`` from the back side. Exact unpolarised Fresnel reflectance ``F`` (total internal
  reflection: ``F = 1``); reflection is chosen when ``u[:, 0] < F``, refraction otherwise. Weight:
  ``albedo`` for reflection, ``albedo / eta**2`` for refraction (the radiance scaling of Mitsuba's
  smooth dielectric in radiance mode, from the solid-angle compression across the interface: a camera
  path entering glass gets ``1 / ior**2``, one leaving it ``ior**2``). So ``weight * eta**2`` (the
  importance-transport weight) has expectation exactly ``albedo``. Delta.
- ``GGX`` (``roughconductor``, ``distribution = "ggx"``, isotropic ``alpha`` used directly, Fresnel
  factor 1 as for ``material = "none"``, ``specular_reflectance = albedo``): one-sided,
  ``f = albedo D(h) G2(wi, wo) / (4 cos wi cos wo)`` with the SEPARABLE Smith masking-shadowing
  ``G2 = G1(wi) G1(wo)`` (Mitsuba's choice). Sampling: visible normals of ``wi`` (Heitz 2018) with
  ``u[:, :2]``, then ``wo = reflect(wi, h)``; ``pdf = D_wi(h) / (4 |wo.h|) = G1(wi) D(h) / (4 cos wi)``;
  ``weight = albedo G2 / G1(wi) = albedo G1(wo)``. A sample below the surface has weight 0 and pdf 0,
  and :func:`bsdf_pdf` is 0 below the surface, so ``bsdf_pdf`` integrates over the sphere to
  ``1 - P(sample below the surface)``. ``alpha`` is clamped to >= 1e-4 (as Mitsuba does).

- ``NULL`` (Mitsuba's ``null``): an index-matched boundary that light passes straight through,
  ``wo = -wi`` with weight 1, two-sided. The path integrators do not make a vertex of it (it
  bounds a medium, see :mod:`jaxpt.media`); it is here so that every type has a sample.

``u[:, 2]`` is currently unused (reserved for lobe selection of future multi-lobe types).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.materials import lambertian_eval, lambertian_pdf, lambertian_sample
from jaxpt.sampling import orthonormal_basis
from jaxpt.vector import dot3, safe_div

Array = jax.Array

LAMBERTIAN, MIRROR, DIELECTRIC, GGX, NULL = 0, 1, 2, 3, 4
TWO_SIDED = (False, False, True, False, True)  # indexed by type
DELTA = (False, True, True, False, True)  # indexed by type
N_TYPES = 5

ALPHA_MIN = 1e-4  # GGX roughness floor (Mitsuba clamps alpha to 1e-4 too)
_TINY = 1e-30  # floor of squared norms / radicands: keeps values and gradients finite

__all__ = [
    "DELTA",
    "DIELECTRIC",
    "GGX",
    "LAMBERTIAN",
    "MIRROR",
    "NULL",
    "TWO_SIDED",
    "BSDFSample",
    "bsdf_eval",
    "bsdf_pdf",
    "bsdf_sample",
    "fresnel_dielectric",
    "ggx_d",
    "ggx_g1",
    "ggx_reflected_pdf",
]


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


# ---------------------------------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------------------------------



def _sqrt0(x: Array) -> Array:
    """sqrt of max(x, tiny): finite value and gradient for x <= 0 (off by at most 1e-15)."""
    return jnp.sqrt(jnp.maximum(x, _TINY))


def _normalize(v: Array) -> Array:
    """v / |v| (0 for v = 0; the 1e-20 floor keeps the gradient of rsqrt finite in float32)."""
    return v * jax.lax.rsqrt(jnp.maximum(dot3(v, v), 1e-20))[..., None]


def _reflect(w: Array, n: Array) -> Array:
    """Mirror ``w`` (pointing away from the surface) about ``n``: ``2 (w.n) n - w``; (L, 3)."""
    return 2.0 * dot3(w, n)[..., None] * n - w


def _to_local(w: Array, n: Array) -> Array:
    s, t = orthonormal_basis(n)
    return jnp.stack([dot3(w, s), dot3(w, t), dot3(w, n)], axis=-1)


def _clean_alpha(alpha: Array) -> Array:
    alpha = jnp.asarray(alpha, jnp.float32)
    return jnp.maximum(jnp.where(jnp.isfinite(alpha), alpha, 1.0), ALPHA_MIN)


def _clean_ior(ior: Array) -> Array:
    ior = jnp.asarray(ior, jnp.float32)
    return jnp.where(jnp.isfinite(ior) & (ior > 0.0), ior, 1.0)


# ---------------------------------------------------------------------------------------------------
# GGX (Trowbridge-Reitz) microfacet distribution, local frame (z = normal)
# ---------------------------------------------------------------------------------------------------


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
    root = _sqrt0(z * z + alpha * alpha * (w[..., 0] ** 2 + w[..., 1] ** 2))
    return 2.0 / jnp.maximum(z + root, _TINY)


def ggx_g1(alpha: Array, w: Array, h: Array) -> Array:
    """Smith masking ``G1(w, h) = 2 / (1 + sqrt(1 + alpha^2 tan^2 theta_w))`` of local unit directions
    ``w`` (L, 3) for microfacet normals ``h``; 0 unless ``w.z > 0`` and ``w.h > 0``."""
    ok = (w[..., 2] > 0.0) & (dot3(w, h) > 0.0)
    return jnp.where(ok, jnp.minimum(w[..., 2] * _g1_over_cos(alpha, w), 1.0), 0.0)


def _ggx_sample_visible_normal(alpha: Array, wi: Array, u: Array) -> Array:
    """Heitz 2018 visible-normal sampling: local microfacet normals (L, 3) distributed as
    ``D_wi(h) = G1(wi) max(0, wi.h) D(h) / wi.z`` for local ``wi`` with ``wi.z >= 0``; ``u`` (L, 2)."""
    a = alpha[:, None]
    vh = _normalize(jnp.concatenate([a * wi[:, :2], wi[:, 2:]], axis=-1))  # stretched (hemisphere config)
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
    p2 = (1.0 - s) * _sqrt0(1.0 - p1 * p1) + s * p2
    p3 = _sqrt0(1.0 - p1 * p1 - p2 * p2)
    nh = p1[:, None] * t1 + p2[:, None] * t2 + p3[:, None] * vh
    return _normalize(jnp.stack([alpha * nh[:, 0], alpha * nh[:, 1], jnp.maximum(nh[:, 2], 0.0)], -1))


def _ggx_pdf_local(alpha: Array, wi: Array, wo: Array) -> Array:
    """Density of ``wo = reflect(wi, h)``, h ~ D_wi, over the WHOLE sphere (local, wi.z > 0 assumed):
    ``D_wi(h) / (4 |wo.h|) = G1(wi) D(h) / (4 wi.z)`` with ``h = normalize(wi + wo)``."""
    h = _normalize(wi + wo)
    ok = dot3(wi, h) > 0.0
    return jnp.where(ok, 0.25 * _g1_over_cos(alpha, wi) * ggx_d(alpha, h), 0.0)


def ggx_reflected_pdf(alpha: Array, n: Array, wi: Array, wo: Array) -> Array:
    """Solid-angle density (L,) of the GGX sampler's reflected direction over the whole sphere,
    INCLUDING directions below the surface (which :func:`bsdf_sample` produces with weight 0 and
    :func:`bsdf_pdf` reports as 0). Integrates to 1 over the sphere for ``wi`` on the front side;
    0 for ``wi`` on the back side. World-space ``n``, ``wi``, ``wo`` (L, 3), ``alpha`` (L,)."""
    alpha = _clean_alpha(alpha)
    wi_l, wo_l = _to_local(wi, n), _to_local(wo, n)
    return jnp.where(wi_l[:, 2] > 0.0, _ggx_pdf_local(alpha, wi_l, wo_l), 0.0)


def _ggx_eval(albedo: Array, alpha: Array, n: Array, wi: Array, wo: Array) -> Array:
    alpha = _clean_alpha(alpha)
    wi_l, wo_l = _to_local(wi, n), _to_local(wo, n)
    ok = (wi_l[:, 2] > 0.0) & (wo_l[:, 2] > 0.0)
    h = _normalize(wi_l + wo_l)
    # f cos(wo) = D G1(wi) G1(wo) / (4 cos wi), with G1(wi) / cos(wi) in its bounded form
    val = 0.25 * ggx_d(alpha, h) * _g1_over_cos(alpha, wi_l) * ggx_g1(alpha, wo_l, h)
    return albedo * jnp.where(ok, val, 0.0)[:, None]


def _ggx_pdf(alpha: Array, n: Array, wi: Array, wo: Array) -> Array:
    alpha = _clean_alpha(alpha)
    wi_l, wo_l = _to_local(wi, n), _to_local(wo, n)
    ok = (wi_l[:, 2] > 0.0) & (wo_l[:, 2] > 0.0)
    return jnp.where(ok, _ggx_pdf_local(alpha, wi_l, wo_l), 0.0)


def _ggx_sample(albedo: Array, alpha: Array, n: Array, wi: Array, u: Array) -> tuple[Array, Array, Array]:
    alpha = _clean_alpha(alpha)
    s, t = orthonormal_basis(n)
    wi_l = jnp.stack([dot3(wi, s), dot3(wi, t), dot3(wi, n)], axis=-1)
    front = wi_l[:, 2] > 0.0
    wi_up = wi_l * jnp.where(front, 1.0, -1.0)[:, None]  # keep the math finite on back-side lanes
    # the sampled half vector and direction carry no gradient: a derivative w.r.t. alpha is that of
    # f cos / pdf at the fixed direction, with the pdf held fixed (path replay's convention), i.e.
    # weight x d log(D(h) G1(wi) G1(wo)); pdf / stop_gradient(pdf) is exactly 1 in value
    h = jax.lax.stop_gradient(_ggx_sample_visible_normal(alpha, wi_up, u[:, :2]))
    wo_l = _reflect(wi_up, h)
    ok = front & (wo_l[:, 2] > 0.0)
    pdf = jnp.where(ok, 0.25 * _g1_over_cos(alpha, wi_up) * ggx_d(alpha, h), 0.0)
    fixed = jax.lax.stop_gradient(pdf)
    moved = jnp.where(fixed > 0.0, pdf / jnp.where(fixed > 0.0, fixed, 1.0), 1.0)
    g1o = jnp.where(ok, ggx_g1(alpha, wo_l, h), 0.0) * moved
    wo = _normalize(wo_l[:, :1] * s + wo_l[:, 1:2] * t + wo_l[:, 2:3] * n)
    return wo, albedo * g1o[:, None], fixed


# ---------------------------------------------------------------------------------------------------
# smooth dielectric
# ---------------------------------------------------------------------------------------------------


def fresnel_dielectric(cos_i: Array, ior: Array) -> tuple[Array, Array, Array]:
    """Unpolarised Fresnel reflectance of a smooth interface (inside IOR / outside IOR = ``ior``).

    ``cos_i`` (L,) is ``n.wi`` (signed: > 0 on the front/outside, < 0 inside; 0 counts as outside).
    Returns ``(F, cos_t, eta)``: reflectance in [0, 1] (1 under total internal reflection), the
    unsigned cosine of the refracted direction (0 under TIR) and the relative IOR along the path
    ``eta = eta_transmitted / eta_incident`` (``ior`` from the front, ``1 / ior`` from the back).
    """
    ior = _clean_ior(ior)
    eta = jnp.where(cos_i >= 0.0, ior, 1.0 / ior)
    c = jnp.clip(jnp.abs(cos_i), 0.0, 1.0)
    # cos_t^2 = 1 - (1 - c^2) / eta^2 = (c^2 + eta^2 - 1) / eta^2, without the cancellation at grazing c
    cos2_t_eta2 = c * c + (eta * eta - 1.0)
    tir = cos2_t_eta2 <= 0.0
    cos_t = jnp.where(tir, 0.0, _sqrt0(cos2_t_eta2) / eta)
    r_s = safe_div(c - eta * cos_t, c + eta * cos_t)
    r_p = safe_div(eta * c - cos_t, eta * c + cos_t)
    f = jnp.where(tir, 1.0, jnp.clip(0.5 * (r_s * r_s + r_p * r_p), 0.0, 1.0))
    return f, cos_t, eta


def _dielectric_sample(albedo: Array, ior: Array, n: Array, wi: Array, u: Array) -> tuple[Array, Array]:
    cos_i = dot3(n, wi)
    f, cos_t, eta = fresnel_dielectric(cos_i, ior)
    reflect = u[:, 0] < f
    side = jnp.where(cos_i >= 0.0, 1.0, -1.0)
    # refraction: tangential part -(wi - cos_i n) / eta, normal part -side cos_t n
    wt = -wi / eta[:, None] + (cos_i / eta - side * cos_t)[:, None] * n
    wo = _normalize(jnp.where(reflect[:, None], _reflect(wi, n), wt))
    factor = jnp.where(reflect, 1.0, 1.0 / (eta * eta))
    return wo, albedo * factor[:, None]


# ---------------------------------------------------------------------------------------------------
# the batched, per-lane-typed interface
# ---------------------------------------------------------------------------------------------------


def _check_types(types: tuple[int, ...]) -> tuple[int, ...]:
    out = tuple(dict.fromkeys(int(t) for t in types))
    bad = [t for t in out if not 0 <= t < N_TYPES]
    if bad:
        raise ValueError(f"unknown material type(s) {bad}; known: 0..{N_TYPES - 1}")
    return out


def bsdf_sample(types: tuple[int, ...], mtype: Array, albedo: Array, alpha: Array, ior: Array,
                n: Array, wi: Array, u: Array) -> BSDFSample:
    """Sample ``wo`` per lane from the BSDF of type ``mtype`` (see the module docstring).

    ``types``: static tuple of the types that may occur; ``mtype`` (L,) int32; ``albedo`` (L, 3);
    ``alpha`` (L,) GGX roughness; ``ior`` (L,) inside / outside IOR; ``n`` (L, 3) unit geometric
    normal; ``wi`` (L, 3) unit, away from the surface; ``u`` (L, 3) uniforms in [0, 1).
    """
    types = _check_types(types)
    albedo = jnp.asarray(albedo, jnp.float32)
    zero = jnp.zeros(albedo.shape[:1], jnp.float32)
    wo, weight, pdf = n, jnp.zeros_like(albedo), zero
    is_delta = jnp.zeros(albedo.shape[:1], bool)

    def put(t: int, b_wo: Array, b_weight: Array, b_pdf: Array) -> None:
        nonlocal wo, weight, pdf, is_delta
        m = mtype == t
        wo = jnp.where(m[:, None], b_wo, wo)
        weight = jnp.where(m[:, None], b_weight, weight)
        pdf = jnp.where(m, b_pdf, pdf)
        is_delta = jnp.where(m, DELTA[t], is_delta)

    for t in types:
        if t == LAMBERTIAN:
            put(t, *lambertian_sample(albedo, n, wi, u[:, :2]))
        elif t == MIRROR:
            front = dot3(n, wi) > 0.0
            put(t, _reflect(wi, n), jnp.where(front[:, None], albedo, 0.0), zero)
        elif t == DIELECTRIC:
            put(t, *_dielectric_sample(albedo, ior, n, wi, u), zero)
        elif t == NULL:
            put(t, -wi, jnp.ones_like(albedo), zero)
        else:  # GGX
            put(t, *_ggx_sample(albedo, alpha, n, wi, u))
    return BSDFSample(wo=wo, weight=weight, pdf=pdf, is_delta=is_delta)


def bsdf_eval(types: tuple[int, ...], mtype: Array, albedo: Array, alpha: Array, ior: Array,
              n: Array, wi: Array, wo: Array) -> Array:
    """``f(wi, wo) |cos(n, wo)|`` per lane, (L, 3) in 1/sr; 0 for the delta types (mirror,
    dielectric). Arguments as for :func:`bsdf_sample`, with ``wo`` (L, 3) unit."""
    types = _check_types(types)
    albedo = jnp.asarray(albedo, jnp.float32)
    out = jnp.zeros_like(albedo)
    for t in types:
        if t == LAMBERTIAN:
            out = jnp.where((mtype == t)[:, None], lambertian_eval(albedo, n, wi, wo), out)
        elif t == GGX:
            out = jnp.where((mtype == t)[:, None], _ggx_eval(albedo, alpha, n, wi, wo), out)
    return out


def bsdf_pdf(types: tuple[int, ...], mtype: Array, albedo: Array, alpha: Array, ior: Array,
             n: Array, wi: Array, wo: Array) -> Array:
    """Solid-angle density (L,) in 1/sr of :func:`bsdf_sample` producing ``wo``; 0 for the delta types
    and for GGX directions below the surface. Arguments as for :func:`bsdf_eval`."""
    types = _check_types(types)
    out = jnp.zeros(jnp.shape(n)[:1], jnp.float32)
    for t in types:
        if t == LAMBERTIAN:
            out = jnp.where(mtype == t, lambertian_pdf(n, wi, wo), out)
        elif t == GGX:
            out = jnp.where(mtype == t, _ggx_pdf(alpha, n, wi, wo), out)
    return out
