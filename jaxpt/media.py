"""Homogeneous participating media: parsing (host) and the free-flight and phase-function kernels
(device).

A medium fills the inside of a closed mesh (``"interior": name`` on the mesh), whose material is
a smooth ``dielectric`` (a refracting boundary) or ``null`` (an index-matched, invisible one).
The meaning is Mitsuba 3's ``homogeneous`` medium:

- ``sigma_t`` (1/world unit, per RGB channel, times ``scale``): the extinction coefficient; the
  transmittance over a distance ``t`` is ``exp(-sigma_t t)`` (Beer-Lambert).
- ``albedo`` in [0, 1]: the single-scattering albedo ``sigma_s / sigma_t``.
- ``phase``: ``isotropic`` (``1 / 4 pi``) or Henyey-Greenstein ``hg`` with ``g`` in (-1, 1),
  ``g > 0`` scattering forward. With ``wi`` pointing back along the ray (towards the previous
  vertex, the BSDFs' convention), ``p(wi, wo) = (1 - g^2) / (4 pi (1 + g^2 + 2 g wi.wo)^1.5)``.

Limits (said, not silent): one medium per closed mesh, no nested media (a medium's mesh must not
contain another medium's mesh or a dielectric object), and the camera outside every medium (a
camera inside one is an error).

Free-flight sampling (:func:`sample_distance`): each path picks one RGB channel uniformly at the
camera, its hero channel, and samples every free flight exponentially with that channel's
``sigma_t``. The estimator is one-sample spectral MIS over the whole path (balance heuristic, as in
pbrt-v4's ``volpath``): a path of value ``f`` has weight ``f / mean_k p_k``, ``p_k`` the density of
its free flights had they been sampled with channel ``k``. The path carries the ratios
``p_k / p_hero``, so each flight's factor is local (:func:`flight_value` x the normaliser of
:func:`spectral_mis`).
It is unbiased for a chromatic ``sigma_t``, the weight of each channel is at most 3x that of
sampling with its own ``sigma_t``, and it reduces to plain exponential sampling when ``sigma_t`` is
grey. (A mixture per flight instead of per path was measured to be heavy-tailed: in a dense
chromatic medium its per-channel weights multiply over tens of scattering events.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxpt.errors import SceneError, check_keys
from jaxpt.sampling import orthonormal_basis
from jaxpt.vector import dot3

MEDIUM_TYPES = ("homogeneous",)
PHASE_TYPES = ("isotropic", "hg")
_MEDIUM_KEYS = {"type", "albedo", "sigma_t", "scale", "phase"}
#: Lengths are clamped here so that ``length x sigma_t`` stays a number (no ``inf x 0``).
LENGTH_CAP = 1e30


@dataclass(frozen=True)
class Medium:
    """A validated homogeneous medium: ``sigma_t`` (3,) in 1/world unit (``scale`` applied),
    ``albedo`` (3,) in [0, 1], Henyey-Greenstein ``g`` in (-1, 1) (0: isotropic)."""

    sigma_t: tuple[float, float, float]
    albedo: tuple[float, float, float]
    g: float = 0.0


# ----------------------------------------------------------------------------------------------
# HOST: parsing and checks


def _rgb(value: Any, where: str, *, hi: float | None = None) -> tuple[float, float, float]:
    """A scalar or 3 numbers, finite and >= 0 (and <= ``hi``), as an RGB triple."""
    vals = [value] * 3 if not isinstance(value, (list, tuple)) else list(value)
    if len(vals) != 3:
        raise SceneError(f"{where}: expected a number or a list of 3 numbers, got {value!r}")
    out = []
    for x in vals:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise SceneError(f"{where}: expected a number, got {x!r}")
        if not math.isfinite(x) or x < 0:
            raise SceneError(f"{where}: must be finite and >= 0, got {x}")
        if hi is not None and x > hi:
            raise SceneError(f"{where}: must be <= {hi}, got {x}")
        out.append(float(x))
    return (out[0], out[1], out[2])


def parse_medium(name: str, value: Any, src: str) -> Medium:
    """Validate one entry of a scene file's ``"media"`` object (or pass a :class:`Medium` through):
    ``{"type": "homogeneous", "albedo": rgb or scalar in [0, 1], "sigma_t": rgb or scalar >= 0,
    "scale": > 0 (default 1), "phase": {"type": "isotropic"} or {"type": "hg", "g": (-1, 1)}}``."""
    if isinstance(value, Medium):
        return value
    where = f"{src}: media.{name}"
    check_keys(value, _MEDIUM_KEYS, where, ("albedo", "sigma_t"))
    kind = value.get("type", "homogeneous")
    if kind not in MEDIUM_TYPES:
        raise SceneError(f"{where}.type: unknown medium type {kind!r}; supported: {', '.join(MEDIUM_TYPES)}")
    scale = value.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale <= 0:
        raise SceneError(f"{where}.scale: must be a finite number > 0, got {scale!r}")
    sigma = _rgb(value["sigma_t"], f"{where}.sigma_t")
    albedo = _rgb(value["albedo"], f"{where}.albedo", hi=1.0)
    phase = value.get("phase", {"type": "isotropic"})
    check_keys(phase, {"type", "g"}, f"{where}.phase", ("type",))
    if phase["type"] not in PHASE_TYPES:
        raise SceneError(f"{where}.phase.type: unknown phase function {phase['type']!r}; "
                         f"supported: {', '.join(PHASE_TYPES)}")
    g = 0.0
    if phase["type"] == "hg":
        g = phase.get("g", 0.8)
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not math.isfinite(g) or not -1.0 < g < 1.0:
            raise SceneError(f"{where}.phase.g: must be a number with |g| < 1, got {g!r}")
    elif "g" in phase:
        raise SceneError(f"{where}.phase.g: the isotropic phase function takes no 'g' (use type 'hg')")
    return Medium(tuple(float(scale) * s for s in sigma), albedo, float(g))


def is_closed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """HOST: whether a mesh is closed: after merging coincident vertices every edge is shared by
    exactly two faces (what a medium's boundary must be for "inside" to mean something)."""
    v = np.asarray(vertices, np.float64)
    scale = max(float(np.abs(v).max(initial=0.0)), 1e-30)
    _, inverse = np.unique(np.round(v / (1e-7 * scale)).astype(np.int64), axis=0, return_inverse=True)
    f = inverse.reshape(-1)[np.asarray(faces)]
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def point_inside(point: np.ndarray, tris: np.ndarray) -> bool:
    """HOST: whether ``point`` (3,) lies inside the closed triangle mesh ``tris`` (F, 3, 3), by the
    parity of a ray's crossings (three skew directions, majority vote)."""
    votes = 0
    for d in ((0.5773, 0.5774, 0.5775), (-0.2672, 0.5345, 0.8018), (0.7071, -0.0011, -0.7071)):
        d = np.asarray(d) / np.linalg.norm(d)
        e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-14
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = point - tris[:, 0]
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        votes += int(np.count_nonzero(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)) % 2)
    return votes >= 2


# ----------------------------------------------------------------------------------------------
# DEVICE: free flight and phase functions, batched over lanes L


def sample_distance(sigma_t: jax.Array, hero: jax.Array, u: jax.Array) -> jax.Array:
    """A free-flight distance (L,) for extinction ``sigma_t`` (L, 3) (no gradient), sampled with
    the path's hero channel ``hero`` (L,) int32: ``-log(1 - u) / sigma_t[hero]`` (``inf`` where
    that channel's ``sigma_t`` is 0)."""
    s = jnp.take_along_axis(jax.lax.stop_gradient(sigma_t), hero[:, None], axis=1)[:, 0]
    return jnp.where(s > 0.0, -jnp.log1p(-u) / jnp.where(s > 0.0, s, 1.0), jnp.inf)


def flight_value(sigma_t: jax.Array, t: jax.Array, scattered: jax.Array) -> jax.Array:
    """Per channel (L, 3), ``exp(-sigma_t t) sigma_t`` where the flight of length ``t`` (L,)
    ``scattered`` in the medium (the caller applies the albedo: ``Tr sigma_s``), else
    ``exp(-sigma_t t)`` (it reached the surface): the flight's value, differentiable in
    ``sigma_t``, and also its density had channel ``k`` sampled it. 1 in a vacuum (``sigma_t`` 0)."""
    t = jnp.minimum(t, LENGTH_CAP)[:, None]
    tr = jnp.exp(-sigma_t * t)
    return jnp.where(scattered[:, None], tr * sigma_t, tr)


def spectral_mis(density: jax.Array, ratio: jax.Array, hero: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One-sample spectral MIS of a flight sampled by :func:`sample_distance` (module docs), from
    its per-channel ``density`` (L, 3) (:func:`flight_value` of the detached ``sigma_t``: no
    gradient) and the path's ``ratio`` (L, 3) so far (``ratio_k``: the path's free-flight density
    had channel ``k`` sampled it, over the hero's; 1 at the camera). Returns ``(norm (L,),
    ratio_next (L, 3))``: the flight's factor is ``flight_value x norm`` with ``norm = mean_k
    ratio_k / mean_k(ratio_k density_k)``, and ``ratio_next = ratio x density / density_hero``."""
    den = jnp.mean(ratio * density, axis=1)
    norm = jnp.where(den > 0.0, jnp.mean(ratio, axis=1) / jnp.where(den > 0.0, den, 1.0), 0.0)
    pc = jnp.take_along_axis(density, hero[:, None], axis=1)
    return norm, jnp.where(pc > 0.0, ratio * density / jnp.where(pc > 0.0, pc, 1.0), ratio)


def phase_hg(g: jax.Array, wi: jax.Array, wo: jax.Array) -> jax.Array:
    """Henyey-Greenstein phase function value (L,) in 1/sr for ``wi`` (L, 3) pointing back along
    the ray and ``wo`` (L, 3) onward (module docs); ``g`` (L,), 0 = isotropic ``1 / 4 pi``."""
    denom = 1.0 + g * g + 2.0 * g * dot3(wi, wo)
    return (1.0 - g * g) / (4.0 * jnp.pi * denom * jnp.sqrt(jnp.maximum(denom, 1e-30)))


#: Below this |g| the lobe is sampled as isotropic (the inversion of the HG cdf cancels badly).
G_ISOTROPIC = 1e-3


def phase_pdf(g: jax.Array, wi: jax.Array, wo: jax.Array) -> jax.Array:
    """The solid-angle density (L,) of :func:`sample_hg` producing ``wo``: :func:`phase_hg`, or
    ``1 / 4 pi`` where ``|g| <`` :data:`G_ISOTROPIC`."""
    return jnp.where(jnp.abs(g) < G_ISOTROPIC, 1.0 / (4.0 * jnp.pi), phase_hg(g, wi, wo))


def sample_hg(g: jax.Array, wi: jax.Array, u: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Sample ``wo`` (L, 3) from the Henyey-Greenstein lobe of ``g`` (L,) around the ray's
    direction ``-wi`` with uniforms ``u`` (L, 2) (uniformly on the sphere where ``|g| <``
    :data:`G_ISOTROPIC`); returns ``(wo, weight (L,) = phase / pdf, pdf (L,))``: the weight is 1
    up to rounding, and ``1 + O(g)`` for the nearly isotropic lobes sampled uniformly."""
    small = jnp.abs(g) < G_ISOTROPIC
    gs = jnp.where(small, 0.5, g)
    sq = (1.0 - gs * gs) / (1.0 + gs - 2.0 * gs * u[:, 0])
    cos_fwd = jnp.where(small, 1.0 - 2.0 * u[:, 0], (1.0 + gs * gs - sq * sq) / (2.0 * gs))
    cos_fwd = jnp.clip(cos_fwd, -1.0, 1.0)
    sin_fwd = jnp.sqrt(jnp.maximum(0.0, 1.0 - cos_fwd * cos_fwd))
    phi = 2.0 * jnp.pi * u[:, 1]
    d = -wi
    s, t = orthonormal_basis(d)
    wo = (sin_fwd * jnp.cos(phi))[:, None] * s + (sin_fwd * jnp.sin(phi))[:, None] * t + cos_fwd[:, None] * d
    wo = wo / jnp.linalg.norm(wo, axis=1, keepdims=True)
    pdf = phase_pdf(g, wi, wo)
    return wo, phase_hg(g, wi, wo) / pdf, pdf
