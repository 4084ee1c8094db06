"""The volume path: what a path does in homogeneous media and at ``null`` surfaces, beside the
surface path of :mod:`jaxpt.integrators._path` (which calls these only when
:attr:`jaxpt.Scene.has_media`). Concepts and units in :mod:`jaxpt.media`: a ray in a medium
samples a free-flight distance with its hero channel; shorter than the surface hit, the vertex
is a scattering event (phase function instead of BSDF); a ``null`` surface is crossed without a
vertex, changing medium; shadow rays pass ``null`` surfaces and carry the optical depth of the
media they run through.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.accel import Rays, any_hit, closest_hit
from jaxpt.integrators._light_sampling import light_sample_ray
from jaxpt.integrators._vertex import continuation_origin, segment_limit
from jaxpt.materials import NULL
from jaxpt.media import (
    LENGTH_CAP,
    flight_value,
    phase_hg,
    phase_pdf,
    sample_distance,
    sample_hg,
    spectral_mis,
)
from jaxpt.sampling import stream_uniforms
from jaxpt.vector import dot3


def light_sample_in_media(scene, position: jax.Array, n: jax.Array, tri: jax.Array, u: jax.Array,
                          gate: jax.Array, free: jax.Array, medium: jax.Array):
    """:func:`jaxpt.integrators._light_sampling.light_sample_unblocked` for a scene with media: ``free`` (L,) marks points inside a
    medium, not on a surface (no offset, no side test), ``medium`` (L,) the medium the shadow ray
    starts in. The shadow ray passes ``null`` surfaces, changing medium at each (entering through
    a front face, leaving through a back face), and any other surface blocks it. Returns the same
    seven values, then ``lengths`` (L, K): the distance the unblocked shadow ray runs in each of
    the ``K`` media (no gradient; its transmittance is ``exp(-lengths @ sigma_t)``)."""
    origin, wl, dist, pdf_l, le, light_tri, cast, tmax, skip = light_sample_ray(scene, position, n, tri, u, gate, free)
    k = max(len(scene.media), 1)
    if scene.null_triangles:
        blocked, lengths, exceeded = _shadow_through_nulls(scene, origin, wl, tmax, skip, medium)
    else:  # every boundary blocks: an unblocked shadow ray stays in its medium
        blocked, exceeded = any_hit(scene.accel, Rays(origin, wl, tmax, skip, cast), return_exceeded=True)
        lengths = jnp.where(jax.nn.one_hot(medium, k, dtype=bool), jnp.minimum(dist, LENGTH_CAP)[:, None], 0.0)
    visible = cast & ~blocked
    return wl, pdf_l, le, cast, visible, exceeded, light_tri, jnp.where(visible[:, None], lengths, 0.0)


def _shadow_through_nulls(scene, origin: jax.Array, w: jax.Array, tmax: jax.Array, skip: jax.Array,
                          medium: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Walk shadow rays (tmax < 0: none) through ``null`` surfaces: ``(blocked (L,), lengths (L, K)
    in each medium, exceeded (L,))``. A line crosses each triangle at most once, so the walk ends
    after at most ``null_triangles + 1`` queries; a ray still crossing then is flagged
    ``exceeded`` (a bug if it happens; the renderer raises)."""
    k = max(len(scene.media), 1)
    bound = scene.null_triangles + 1

    def cond(c):
        return jnp.any(c[4]) & (c[8] < bound)

    def body(c):
        o, remaining, skip, med, active, blocked, lengths, exceeded, i = c
        hit = closest_hit(scene.accel, Rays(o, w, remaining, skip, active))
        got = active & (hit.tri >= 0)
        t = jnp.minimum(jnp.where(got, hit.t, remaining), LENGTH_CAP)
        lengths = lengths + jnp.where(active[:, None] & jax.nn.one_hot(med, k, dtype=bool), t[:, None], 0.0)
        tri = jnp.maximum(hit.tri, 0)
        through = got & (scene.mat_type[scene.tri_material[tri]] == NULL)
        entering = dot3(w, scene.normals[tri]) < 0.0
        med = jnp.where(through, jnp.where(entering, scene.tri_interior[tri], -1), med)
        # on, then off the surface to the far side (as a continuation ray leaves): a ray through
        # an edge must not find the neighbouring triangle again at t = 0
        point = o + jnp.where(through, hit.t, 0.0)[:, None] * w
        o = jnp.where(through[:, None], continuation_origin(scene, point, scene.normals[tri], w), o)
        remaining = jnp.where(through, remaining - hit.t, remaining)
        return (o, remaining, jnp.where(through, hit.tri, skip), med, through, blocked | (got & ~through),
                lengths, exceeded | (active & hit.exceeded), i + 1)

    n = tmax.shape[0]
    init = (origin, tmax, skip, medium, tmax > 0.0, jnp.zeros((n,), bool), jnp.zeros((n, k), jnp.float32),
            jnp.zeros((n,), bool), jnp.int32(0))
    c = jax.lax.while_loop(cond, body, init)
    return c[5], c[6], c[7] | c[4]



class Flight(NamedTuple):
    """A segment's free flight, per lane (L,): the segment's uniforms ``u`` (L, 8) (its stream is
    the count of segments traced, null crossings included), whether it ends in a scattering
    ``scatter`` event inside a medium or ``passing`` a ``null`` surface, its ``length``, the
    spectral-MIS normaliser ``flight_norm`` and the path's next density ratios ``ratio_next`` (L, 3),
    the path's ``depth`` after it (a null crossing adds none) and the distance ``travel`` since the
    last scattering vertex."""

    u: jax.Array
    scatter: jax.Array
    passing: jax.Array
    length: jax.Array
    flight_norm: jax.Array
    ratio_next: jax.Array
    depth: jax.Array
    travel: jax.Array


def free_flight(scene, st, hit, surf) -> Flight:
    """The free flight of each alive lane of path state ``st`` whose ray met ``hit`` (with
    :class:`jaxpt.integrators._vertex.SurfaceHit` ``surf``): a distance sampled with the hero
    channel's detached extinction (no gradient), against the surface hit."""
    u = stream_uniforms(st.key, st.events + 1, 8)
    med = jnp.maximum(st.medium, 0)
    in_medium = st.alive & (st.medium >= 0)
    sigma = jnp.where(in_medium[:, None], jax.lax.stop_gradient(scene.med_sigma_t[med]), 0.0)
    t_free = sample_distance(sigma, st.hero, u[:, 7])
    scatter = in_medium & (t_free < hit.t)
    passing = st.alive & (hit.tri >= 0) & ~scatter & (surf.mtype == NULL)
    length = jnp.where(scatter, t_free, hit.t)
    flight_norm, ratio_next = spectral_mis(flight_value(sigma, jnp.where(in_medium, length, 0.0), scatter),
                                           st.ratio, st.hero)
    depth = st.depth + (st.alive & ~passing).astype(jnp.int32)
    travel = st.travel + jnp.where(in_medium | (hit.tri >= 0), length, 0.0)
    return Flight(u, scatter, passing, length, flight_norm, ratio_next, depth, travel)


def flight_fields(scene, st, fl: Flight, shadow_len: jax.Array) -> dict[str, jax.Array]:
    """The fields a segment with media carries (:class:`jaxpt.integrators._path.Segment`'s last
    ones), from its flight ``fl`` and its shadow ray's lengths in each medium (L, K)."""
    return {"scatter": fl.scatter, "passing": fl.passing, "length": fl.length, "shadow_len": shadow_len,
            "g": scene.med_g[jnp.maximum(st.medium, 0)], "medium": st.medium, "flight_norm": fl.flight_norm,
            "ratio_next": fl.ratio_next}


def medium_reads(scene, seg, albedo: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The parameters media add to a vertex's reads: ``(albedo (L, 3)``, the medium's at a
    scattering event, the surface's ``albedo`` elsewhere; ``sigma (L, 3)``, the extinction of the
    medium the segment ran in (0: none); ``shadow_tau (L, 3)``, the shadow ray's optical depth)."""
    medium = jnp.maximum(seg.medium, 0)
    sigma = jnp.where((seg.medium >= 0)[:, None], scene.med_sigma_t[medium], 0.0)
    albedo = jnp.where(seg.scatter[:, None], scene.med_albedo[medium], albedo)
    return albedo, sigma, seg.shadow_len @ scene.med_sigma_t


def flight_factor(seg, reads) -> jax.Array:
    """The free flight's factor (L, 3) (:mod:`jaxpt.media`: transmittance, times the extinction at
    a scattering event, over the spectral-MIS density), differentiable in ``reads.sigma``."""
    t = jnp.where(seg.medium >= 0, seg.length, 0.0)
    return flight_value(reads.sigma, t, seg.scatter) * seg.flight_norm[:, None]


def phase_light_pdf(seg, p_bsdf: jax.Array) -> jax.Array:
    """The density (L,) of the light sample's direction had the vertex sampled it (for MIS): the
    phase function's at a scattering event, ``p_bsdf`` elsewhere (no gradient)."""
    return jnp.where(seg.scatter, jax.lax.stop_gradient(phase_pdf(seg.g, seg.wi, seg.wl)), p_bsdf)


def medium_light_value(seg, reads, f_unit: jax.Array, flight: jax.Array) -> jax.Array:
    """The light sample's value per unit albedo (L, 3) with media: the phase function at a
    scattering event in place of the BSDF's ``f_unit``, times the shadow ray's transmittance and the
    flight's factor."""
    f_unit = jnp.where(seg.scatter[:, None], phase_hg(seg.g, seg.wi, seg.wl)[:, None], f_unit)
    return f_unit * jnp.exp(-reads.shadow_tau) * flight


def medium_sample(seg, flight, factor, wo, pdf, is_delta, albedo, depth):
    """The vertex's sampled continuation with media: a scattering event samples its phase function
    in place of the BSDF; a null crossing passes with weight 1 and no roulette (depth -1). Takes
    and returns the BSDF sample's ``(factor (L, 3), wo (L, 3), pdf, is_delta, albedo (L, 3), depth)``,
    the factor times the flight's."""
    wo_p, w_p, pdf_p = sample_hg(seg.g, seg.wi, seg.u_dir[:, :2])
    s3 = seg.scatter[:, None]
    factor = jnp.where(s3, w_p[:, None], factor) * flight
    wo, pdf, is_delta = jnp.where(s3, wo_p, wo), jnp.where(seg.scatter, pdf_p, pdf), is_delta & ~seg.scatter
    albedo = jnp.where(seg.passing[:, None], 1.0, albedo)
    depth = jnp.where(seg.passing, -1, depth)
    return factor, wo, pdf, is_delta, albedo, depth


def advance_in_media(scene, st, seg, sh, max_depth: int, radiance: jax.Array, scattered: jax.Array,
                     nonzero: jax.Array, origin: jax.Array):
    """The path state after a vertex with media (``st`` with its fields replaced): a scattering
    event continues from its point; a null crossing carries the ray on (same direction, same MIS
    state, distance travelled kept); a sample that crosses a surface enters the mesh's medium
    (through its front) or leaves it (through its back). ``scattered`` (L,): the lanes that
    scatter; ``nonzero``: their throughput is not 0; ``origin`` (L, 3): the surface continuation's."""
    passing = seg.passing & (seg.depth < segment_limit(max_depth)) & nonzero & ~seg.exceeded
    alive = scattered | passing
    origin = jnp.where(seg.scatter[:, None], seg.position, origin)
    tri = jnp.maximum(seg.tri, 0)
    n_geo = scene.normals[tri]
    crossed = ~seg.scatter & ((dot3(sh.wo, n_geo) < 0.0) != (dot3(seg.wi, n_geo) < 0.0))
    medium = jnp.where(crossed, jnp.where(dot3(sh.wo, n_geo) < 0.0, scene.tri_interior[tri], -1), st.medium)
    keep = passing & ~scattered
    a3 = alive[:, None]
    return st._replace(
        origin=jnp.where(a3, origin, st.origin), direction=jnp.where(a3, sh.wo, st.direction),
        throughput=jnp.where(a3, sh.throughput, st.throughput), radiance=radiance, depth=seg.depth,
        skip=jnp.where(alive, jnp.where(seg.scatter, -1, seg.tri), st.skip),
        pdf=jnp.where(scattered, sh.pdf, st.pdf), specular=jnp.where(scattered, sh.is_delta, st.specular),
        alive=alive, medium=jnp.where(alive, medium, st.medium), travel=jnp.where(keep, st.travel + seg.length, 0.0),
        events=st.events + st.alive.astype(jnp.int32), ratio=jnp.where(a3, seg.ratio_next, st.ratio),
    )
