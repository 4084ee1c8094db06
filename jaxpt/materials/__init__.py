"""The closed set of BSDFs: one module per type, one registry, and the dispatch of eval / sample /
pdf over lanes with a per-lane material type.

Adding a BSDF means one module (``sample``; ``eval_cos`` and ``pdf`` unless it is a delta type)
and one :class:`BSDFType` line in :data:`REGISTRY`: the scene parser (the names and keys of
:data:`MATERIAL_TYPES`) and the dispatcher read it, and a type's id is its index there.

Conventions (all functions, device side, float32):

- Everything is batched over a leading lane axis of size L. Directions are unit world-space vectors
  (L, 3). ``wi`` points AWAY from the surface towards the previous path vertex (``-ray.direction``);
  ``wo`` points away from the surface towards the next vertex. ``n`` is the unit GEOMETRIC normal;
  its direction is the front side.
- ``types`` is a static tuple of the material type ids present (indices into :data:`REGISTRY`);
  only those branches are traced and they are combined per
  lane with ``jnp.where(mtype == T, ...)``. Lanes whose ``mtype`` is not in ``types`` get weight 0,
  pdf 0, eval 0, ``wo = n``. The parameters of a lane that its type does not use may hold anything.
- ``bsdf_eval`` returns ``f(wi, wo) * |cos(n, wo)|`` (L, 3), unit 1/sr; ``bsdf_pdf`` the solid-angle
  density (1/sr) of ``bsdf_sample`` producing ``wo`` (L,); both are 0 for the delta types (mirror,
  dielectric). ``bsdf_sample`` returns a :class:`BSDFSample` whose ``weight = f |cos wo| / pdf`` is
  ``albedo`` times a factor that does not depend on ``albedo`` (so albedo gradients are exact).
- Radiance transport throughout (``wi`` is on the camera side).

The types follow Mitsuba 3 so that scenes can be checked against it; each module states its model:
:mod:`~jaxpt.materials.lambertian` (``diffuse``), :mod:`~jaxpt.materials.mirror` (``conductor``),
:mod:`~jaxpt.materials.dielectric` (smooth ``dielectric``), :mod:`~jaxpt.materials.ggx`
(``roughconductor``, GGX) and :mod:`~jaxpt.materials.null` (``null``). Each takes
``(albedo, alpha, ior, n, wi, u | wo)`` per lane and uses what its model needs.

``u[:, 2]`` is currently unused (reserved for lobe selection of future multi-lobe types).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxpt.materials import dielectric, ggx, lambertian, mirror, null
from jaxpt.materials._common import ALPHA_MIN, BSDFSample
from jaxpt.materials.dielectric import fresnel_dielectric
from jaxpt.materials.ggx import ggx_d, ggx_g1, ggx_reflected_pdf


class BSDFType(NamedTuple):
    """One entry of the registry: the scene file's ``type`` name, the material keys it takes
    (besides ``type``) and those it requires, whether it is two-sided and delta (no density:
    next-event estimation and MIS skip it), and its functions (``eval_cos``/``pdf`` None for a
    delta type: both are 0)."""

    name: str
    keys: frozenset[str]
    required: tuple[str, ...]
    two_sided: bool
    delta: bool
    sample: Callable[..., tuple[Array, Array, Array]]
    eval_cos: Callable[..., Array] | None = None
    pdf: Callable[..., Array] | None = None


#: The BSDF types; a type's id is its index (``Scene.mat_type``).
REGISTRY: tuple[BSDFType, ...] = (
    BSDFType("lambertian", frozenset({"albedo", "two_sided"}), ("albedo",), False, False, lambertian.sample,
             lambertian.eval_cos, lambertian.pdf),
    BSDFType("mirror", frozenset({"albedo", "two_sided"}), ("albedo",), False, True, mirror.sample),
    BSDFType("dielectric", frozenset({"albedo", "ior"}), (), True, True, dielectric.sample),
    BSDFType("ggx", frozenset({"albedo", "alpha", "two_sided"}), ("albedo",), False, False, ggx.sample,
             ggx.eval_cos, ggx.pdf),
    BSDFType("null", frozenset(), (), True, True, null.sample),
)

MATERIAL_TYPES = tuple(b.name for b in REGISTRY)
TWO_SIDED = tuple(b.two_sided for b in REGISTRY)  # indexed by type id
DELTA = tuple(b.delta for b in REGISTRY)  # indexed by type id
N_TYPES = len(REGISTRY)
LAMBERTIAN, MIRROR, DIELECTRIC, GGX, NULL = (MATERIAL_TYPES.index(n) for n in
                                             ("lambertian", "mirror", "dielectric", "ggx", "null"))

__all__ = [
    "ALPHA_MIN",
    "DELTA",
    "DIELECTRIC",
    "GGX",
    "LAMBERTIAN",
    "MATERIAL_TYPES",
    "MIRROR",
    "NULL",
    "N_TYPES",
    "REGISTRY",
    "TWO_SIDED",
    "BSDFSample",
    "BSDFType",
    "bsdf_eval",
    "bsdf_pdf",
    "bsdf_sample",
    "fresnel_dielectric",
    "ggx_d",
    "ggx_g1",
    "ggx_reflected_pdf",
]


def _check_types(types: tuple[int, ...]) -> tuple[int, ...]:
    out = tuple(dict.fromkeys(int(t) for t in types))
    bad = [t for t in out if not 0 <= t < N_TYPES]
    if bad:
        raise ValueError(f"unknown material type(s) {bad}; known: 0..{N_TYPES - 1}")
    return out


def bsdf_sample(types: tuple[int, ...], mtype: Int[Array, " L"], albedo: Float[Array, "L 3"],
                alpha: Float[Array, " L"], ior: Float[Array, " L"], n: Float[Array, "L 3"],
                wi: Float[Array, "L 3"], u: Float[Array, "L 3"]) -> BSDFSample:
    """Sample ``wo`` per lane from the BSDF of type ``mtype`` (see the module docstring).

    ``types``: static tuple of the types that may occur; ``mtype`` (L,) int32; ``albedo`` (L, 3);
    ``alpha`` (L,) GGX roughness; ``ior`` (L,) inside / outside IOR; ``n`` (L, 3) unit geometric
    normal; ``wi`` (L, 3) unit, away from the surface; ``u`` (L, 3) uniforms in [0, 1).
    """
    types = _check_types(types)
    albedo = jnp.asarray(albedo, jnp.float32)
    wo, weight, pdf = n, jnp.zeros_like(albedo), jnp.zeros(albedo.shape[:1], jnp.float32)
    is_delta = jnp.zeros(albedo.shape[:1], bool)
    for t in types:
        b = REGISTRY[t]
        b_wo, b_weight, b_pdf = b.sample(albedo, alpha, ior, n, wi, u)
        m = mtype == t
        wo = jnp.where(m[:, None], b_wo, wo)
        weight = jnp.where(m[:, None], b_weight, weight)
        pdf = jnp.where(m, b_pdf, pdf)
        is_delta = jnp.where(m, b.delta, is_delta)
    return BSDFSample(wo=wo, weight=weight, pdf=pdf, is_delta=is_delta)


def bsdf_eval(types: tuple[int, ...], mtype: Int[Array, " L"], albedo: Float[Array, "L 3"],
              alpha: Float[Array, " L"], ior: Float[Array, " L"], n: Float[Array, "L 3"],
              wi: Float[Array, "L 3"], wo: Float[Array, "L 3"]) -> Float[Array, "L 3"]:
    """``f(wi, wo) |cos(n, wo)|`` per lane, (L, 3) in 1/sr; 0 for the delta types (mirror,
    dielectric, null). Arguments as for :func:`bsdf_sample`, with ``wo`` (L, 3) unit."""
    types = _check_types(types)
    albedo = jnp.asarray(albedo, jnp.float32)
    out = jnp.zeros_like(albedo)
    for t in types:
        if REGISTRY[t].eval_cos is not None:
            out = jnp.where((mtype == t)[:, None], REGISTRY[t].eval_cos(albedo, alpha, ior, n, wi, wo), out)
    return out


def bsdf_pdf(types: tuple[int, ...], mtype: Int[Array, " L"], albedo: Float[Array, "L 3"],
             alpha: Float[Array, " L"], ior: Float[Array, " L"], n: Float[Array, "L 3"],
             wi: Float[Array, "L 3"], wo: Float[Array, "L 3"]) -> Float[Array, " L"]:
    """Solid-angle density (L,) in 1/sr of :func:`bsdf_sample` producing ``wo``; 0 for the delta types
    and for GGX directions below the surface. Arguments as for :func:`bsdf_eval`."""
    types = _check_types(types)
    out = jnp.zeros(jnp.shape(n)[:1], jnp.float32)
    for t in types:
        if REGISTRY[t].pdf is not None:
            out = jnp.where(mtype == t, REGISTRY[t].pdf(albedo, alpha, ior, n, wi, wo), out)
    return out
