"""Unidirectional path tracing (BSDF sampling, next-event estimation, MIS) with Russian roulette,
one bounce at a time.

The integrator is written as a state machine over a batch of independent paths (``L`` lanes):
:func:`start_paths` creates camera paths, :func:`bounce` traces one segment and scatters. The
schedulers in :mod:`jaxpt.integrators._schedule` drive it (primal, forward-mode and adjoint), and
:mod:`jaxpt.integrators._naive` unrolls it with ``lax.scan`` for plain reverse-mode autodiff.

Depth convention (Mitsuba's ``max_depth``): the number of path segments, camera ray = 1; 1 = emitters
seen directly, 2 = direct lighting, -1 = unbounded. Unbounded paths stop at the latest after
:data:`jaxpt.integrators._vertex.UNBOUNDED_SEGMENT_CAP` segments (see :mod:`jaxpt.integrators`).

Russian roulette (Mitsuba's ``path`` convention): after the vertex that ends segment ``k >= rr_depth``
the path continues with probability ``q = min(max-channel(throughput), 0.95)``, computed from a
``stop_gradient`` throughput (after multiplying by the BSDF weight), and the throughput is divided by
``q``. Paths whose throughput is exactly 0 in all channels stop.

Estimators (``scene.integrator``, static): ``"path"`` counts emission where BSDF-sampled rays hit
it; ``"nee"`` samples a point on an emissive triangle (chosen with probability ~ area x mean
emission, then uniform on it) at every vertex and casts a shadow ray, counting BSDF-hit emission only
for camera rays; ``"mis"`` does both and weights them with the power heuristic. All are unbiased.

The pieces: one vertex's surface interaction, spawned ray and roulette in
:mod:`jaxpt.integrators._vertex`, light sampling in :mod:`jaxpt.integrators._light_sampling`, and
what media and ``null`` surfaces add in :mod:`jaxpt.integrators._volume_path`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.accel import Rays, closest_hit
from jaxpt.camera import Film, generate_rays
from jaxpt.environment import radiance_at as env_radiance
from jaxpt.integrators._light_sampling import (
    DELTA_TRI,
    environment_light_pdf,
    is_delta_sample,
    light_barycentrics,
    light_pdf,
    light_sample_unblocked,
    power_heuristic,
)
from jaxpt.integrators._vertex import (
    SurfaceHit,
    continuation_origin,
    emission_reads,
    roulette,
    scatters_at,
    segment_limit,
    surface_at,
    surface_reads,
)
from jaxpt.integrators._volume_path import (
    advance_in_media,
    flight_factor,
    flight_fields,
    free_flight,
    light_sample_in_media,
    medium_light_value,
    medium_reads,
    medium_sample,
    phase_light_pdf,
)
from jaxpt.materials import bsdf_eval, bsdf_pdf, bsdf_sample
from jaxpt.sampling import CAMERA_STREAM, Strata, stratified_2d, stream_uniforms
from jaxpt.textures import TexelReads, lookup
from jaxpt.vector import max3


class PathState(NamedTuple):
    """Per-lane state; every field has leading axis ``L``."""

    origin: jax.Array      # (L, 3) ray origin
    direction: jax.Array   # (L, 3) unit ray direction
    throughput: jax.Array  # (L, 3) path weight so far (camera weight 1)
    radiance: jax.Array    # (L, 3) radiance gathered so far
    depth: jax.Array       # (L,) int32 segments traced so far
    skip: jax.Array        # (L,) int32 triangle the ray leaves from (-1: none)
    pdf: jax.Array         # (L,) float32 solid-angle pdf the BSDF sampled the ray with (for MIS)
    specular: jax.Array    # (L,) bool the ray was sampled from a delta lobe (mirror, glass)
    alive: jax.Array       # (L,) bool the ray is still to be traced
    key: jax.Array         # (L, 2) uint32 the sample's key
    sample: jax.Array      # (L,) int32 the sample's index j in its pixel and batch (film stratum)
    stratum: jax.Array     # (L,) int32 stratum of the first bounce direction
    medium: jax.Array      # (L,) int32 the medium the ray travels in (-1: none; see jaxpt.media)
    travel: jax.Array      # (L,) float32 distance from the last scattering vertex to ``origin`` (null crossings)
    events: jax.Array      # (L,) int32 segments traced so far, null crossings included (the random stream)
    hero: jax.Array        # (L,) int32 the RGB channel that samples the path's free flights (jaxpt.media)
    ratio: jax.Array       # (L, 3) the free flights' density had channel k sampled them, over the hero's


def stratifies(strata: Strata | None) -> bool:
    """Whether ``strata`` can jitter anything: not ``None``, and not a static single stratum (a
    traced count always goes through :func:`jaxpt.sampling.stratified_2d`, which leaves one
    stratum's numbers unchanged)."""
    return strata is not None and not (isinstance(strata.n, int) and strata.n <= 1)


def start_paths(scene, keys: jax.Array, pixel: jax.Array, alive: jax.Array, sample: jax.Array | None = None,
                stratum: jax.Array | None = None, strata: Strata | None = None, film: Film | None = None
                ) -> PathState:
    """Camera paths for sample keys (L, 2) at flat pixel indices (L,); ``alive`` (L,) bool.

    With ``strata`` (:class:`jaxpt.sampling.Strata` of ``n`` samples per pixel) the film position
    is jittered inside stratum ``sample`` of ``n`` and the first bounce direction later inside
    stratum ``stratum`` (see :mod:`jaxpt.sampling`). ``film``: the image plane (default: the
    camera's; a traced :class:`jaxpt.camera.Film` serves every image size).
    """
    xi = stream_uniforms(keys, CAMERA_STREAM, 6 if scene.has_media else 5)
    n = pixel.shape[0]
    hero = jnp.zeros((n,), jnp.int32)
    if scene.has_media:
        hero = jnp.minimum((xi[:, 5] * 3.0).astype(jnp.int32), 2)
        xi = xi[:, :5]
    sample = jnp.zeros((n,), jnp.int32) if sample is None else sample
    stratum = jnp.zeros((n,), jnp.int32) if stratum is None else stratum
    if stratifies(strata):
        xi = jnp.concatenate([stratified_2d(sample, strata, xi[:, :2]), xi[:, 2:]], axis=1)
    origin, direction = generate_rays(scene.camera, pixel, xi, film)
    return PathState(
        origin=origin, direction=direction,
        throughput=jnp.ones((n, 3), jnp.float32), radiance=jnp.zeros((n, 3), jnp.float32),
        depth=jnp.zeros((n,), jnp.int32), skip=jnp.full((n,), -1, jnp.int32),
        pdf=jnp.zeros((n,), jnp.float32), specular=jnp.zeros((n,), bool), alive=alive, key=keys,
        sample=sample, stratum=stratum, medium=jnp.full((n,), -1, jnp.int32), travel=jnp.zeros((n,), jnp.float32),
        events=jnp.zeros((n,), jnp.int32), hero=hero, ratio=jnp.ones((n, 3), jnp.float32),
    )


class Segment(NamedTuple):
    """One traced segment and everything about its vertex that no differentiable parameter changes,
    per lane (L,): found by :func:`trace_segment`, read by :func:`read_params`, :func:`shade` and
    :func:`advance`."""

    tri: jax.Array         # (L,) int32 triangle hit (-1: none)
    surf: SurfaceHit
    position: jax.Array    # (L, 3) hit point
    wi: jax.Array          # (L, 3) unit direction back along the ray
    depth: jax.Array       # (L,) int32 segments traced, this one included
    valid: jax.Array       # (L,) bool a hit that can scatter
    can_continue: jax.Array  # (L,) bool valid and below the depth limit
    front: jax.Array       # (L,) bool valid and on the front (emitting) side
    escaped: jax.Array     # (L,) bool the ray left the scene and sees the environment
    w_hit: jax.Array       # (L,) MIS weight of the radiance the ray met (0: not counted)
    hit_slot: jax.Array    # (L,) int32 light slot (Lights.slot) of the emitter hit and counted (-1 none)
    u: jax.Array           # (L, 7) the vertex's uniforms
    u_dir: jax.Array       # (L, 3) the BSDF sample's uniforms (first bounce stratified)
    wl: jax.Array          # (L, 3) next-event direction
    pdf_l: jax.Array       # (L,) its solid-angle pdf
    visible: jax.Array     # (L,) bool a next-event sample was cast and is unblocked
    light_tri: jax.Array   # (L,) int32 its emitter triangle (-1: the environment, <= DELTA_TRI: a delta light)
    nee_slot: jax.Array    # (L,) int32 light slot of the next-event sample (-1 none)
    shadow_ray: jax.Array  # (L,) bool a shadow ray was cast
    exceeded: jax.Array    # (L,) bool a ray of this bounce hit the traversal bound: radiance NaN
    texels: TexelReads     # the rows of the joint albedo table the albedo is read from
    emit_hit: TexelReads | None    # with emission textures: the rows of [emission; emit_texels] the hit reads
    emit_light: TexelReads | None  # ... and those the next-event sample's point reads
    scatter: jax.Array | None = None   # with media: (L,) bool the vertex is a scattering event in a medium
    passing: jax.Array | None = None   # (L,) bool the ray crossed a null surface (no vertex)
    length: jax.Array | None = None    # (L,) float32 the segment's length (to the event or the surface)
    shadow_len: jax.Array | None = None  # (L, K) the unblocked shadow ray's length in each medium
    g: jax.Array | None = None         # (L,) Henyey-Greenstein g of the segment's medium
    medium: jax.Array | None = None    # (L,) int32 the medium the segment ran in (-1: none)
    flight_norm: jax.Array | None = None  # (L,) the flight's spectral MIS normaliser (jaxpt.media.spectral_mis)
    ratio_next: jax.Array | None = None  # (L, 3) the path's spectral density ratios after the flight


class Reads(NamedTuple):
    """The differentiable scene parameters one vertex reads, per lane: what the path-replay adjoint
    differentiates the vertex's local contribution with respect to (:func:`shade`), before
    scattering the result to the rows they came from (:class:`Segment` has the indices)."""

    albedo: jax.Array      # (L, 3) the material's albedo, or its texture's bilinear lookup
    alpha: jax.Array       # (L,) the material's GGX roughness
    le_hit: jax.Array      # (L, 3) radiance the ray met: the front face's emission, or the environment's on escape
    le_light: jax.Array    # (L, 3) radiance of the next-event sample's emitter
    sigma: jax.Array | None = None       # with media: (L, 3) extinction of the medium the segment ran in (0: none)
    shadow_tau: jax.Array | None = None  # (L, 3) optical depth of the next-event shadow ray


class Shaded(NamedTuple):
    """What :func:`shade` computes from the :class:`Reads`, per lane. The radiance the vertex adds
    is ``emitted + nee``; ``throughput`` is the weight the path continues with (after the roulette)."""

    emitted: jax.Array     # (L, 3) throughput_in x emission
    nee: jax.Array         # (L, 3) throughput_in x albedo x light
    throughput: jax.Array  # (L, 3) throughput_in x albedo x factor / q
    emission: jax.Array    # (L, 3) the MIS-weighted radiance met
    light: jax.Array       # (L, 3) next-event estimate per unit albedo (0 if none)
    factor: jax.Array      # (L, 3) BSDF sample weight per unit albedo (weight = albedo x factor)
    inv_q: jax.Array       # (L,) 1/q of the roulette (1 without roulette)
    survive: jax.Array     # (L,) bool the roulette kept the path
    wo: jax.Array          # (L, 3) sampled direction (no gradient)
    pdf: jax.Array         # (L,) its solid-angle pdf (no gradient)
    is_delta: jax.Array    # (L,) bool sampled from a delta lobe


class Vertex(NamedTuple):
    """What one bounce did, for the adjoint and the counters."""

    seg: Segment
    reads: Reads
    shaded: Shaded
    scattered: jax.Array   # (L,) bool the path continues from this vertex
    pull: Callable | None  # with_vjp: the vjp of (emitted, nee, throughput) w.r.t. ``reads``


def trace_segment(scene, st: PathState, max_depth: int, strata: Strata | None = None) -> Segment:
    """Trace one segment for every alive lane, find what it hit, the MIS weight of the radiance it
    met, and cast the next-event shadow ray. Nothing here depends on a differentiable parameter
    (a medium's free-flight distance is sampled from its detached ``sigma_t``).

    With media (:attr:`jaxpt.Scene.has_media`), a ray in a medium first samples a free-flight
    distance; if it is shorter than the surface hit, the vertex is a scattering event there
    (``Segment.scatter``: it counts as a segment, as in Mitsuba's ``volpath``). A ray that hits a
    ``null`` surface passes it (``Segment.passing``): no vertex, no depth, and the MIS state of
    the last vertex carries on."""
    limit = segment_limit(max_depth)
    integrator = scene.integrator
    media = scene.has_media
    hit = closest_hit(scene.accel, Rays(st.origin, st.direction, jnp.full(st.depth.shape, jnp.inf, jnp.float32),
                                        st.skip, st.alive))
    tri = jnp.maximum(hit.tri, 0)
    surf = surface_at(scene, tri, st.direction)
    n, cos_in, material, delta = surf.normal, surf.cos_in, surf.material, surf.delta
    if media:
        fl = free_flight(scene, st, hit, surf)
        u, depth, travel, scatter, surface = fl.u, fl.depth, fl.travel, fl.scatter, ~fl.scatter
    else:
        depth = st.depth + st.alive.astype(jnp.int32)
        u = stream_uniforms(st.key, depth, 7)
        surface, travel = True, hit.t
    # a hit that can scatter: front faces, and back faces of two-sided surfaces (glass, two_sided)
    valid = st.alive & scatters_at(hit.tri, surf) & (depth <= limit)  # max_depth 0: black
    if media:  # scattering events are vertices; null crossings are not
        valid = (valid & surface & ~fl.passing) | (scatter & (depth <= limit))
    front = valid & surf.front & surface
    unweighted = (st.depth == 0) | st.specular  # light sampling cannot produce these rays

    # emission found by BSDF sampling (front sides only)
    if integrator == "path":
        w_bsdf = jnp.ones_like(cos_in)
    elif integrator == "nee":
        w_bsdf = unweighted.astype(jnp.float32)
    else:
        p_light = light_pdf(scene, tri, travel, jnp.where(front, cos_in, 0.0))
        w_bsdf = jnp.where(unweighted, 1.0, power_heuristic(st.pdf, p_light))
    w_hit = jnp.where(front, w_bsdf, 0.0)
    hit_slot = jnp.where(front, scene.lights.slot[tri], -1)
    escaped = jnp.zeros_like(front)
    if scene.environment.kind != "none":  # rays that leave the scene see the environment
        escaped = st.alive & (hit.tri < 0) & ~hit.exceeded & (depth <= limit) & surface
        if integrator == "mis":
            w_bsdf = jnp.where(unweighted, 1.0, power_heuristic(st.pdf, environment_light_pdf(scene, st.direction)))
        w_hit = jnp.where(escaped, w_bsdf, w_hit)
    if scene.options.hide_emitters:  # the camera's own segment sees no emitter (they still light)
        w_hit = jnp.where(st.depth == 0, 0.0, w_hit)

    t_event = fl.length if media else hit.t
    position = st.origin + t_event[:, None] * st.direction
    can_continue = valid & (depth < limit)
    # next-event estimation at non-delta (one-sided, so front-facing) vertices and at scattering
    # events in media: one light sample and its shadow ray
    shadow_len = None
    if integrator == "path":
        wl, pdf_l = jnp.zeros_like(position), jnp.zeros_like(cos_in)
        visible = shadow_ray = shadow_exceeded = jnp.zeros_like(can_continue)
        light_tri = nee_slot = jnp.full_like(hit_slot, -1)
        if media:
            shadow_len = jnp.zeros((position.shape[0], max(len(scene.media), 1)), jnp.float32)
    elif media:
        gate = can_continue & (scatter | (~delta & (cos_in > 0.0)))
        wl, pdf_l, _, shadow_ray, visible, shadow_exceeded, light_tri, shadow_len = light_sample_in_media(
            scene, position, n, jnp.where(scatter, -1, hit.tri), u[:, 3:6], gate, scatter, st.medium)
    else:
        wl, pdf_l, _, shadow_ray, visible, shadow_exceeded, light_tri = light_sample_unblocked(
            scene, position, n, hit.tri, u[:, 3:6], can_continue & ~delta & (cos_in > 0.0))
    if integrator != "path":
        nee_slot = jnp.where(visible & (light_tri >= 0), scene.lights.slot[jnp.maximum(light_tri, 0)], -1)
    # a ray stopped by the traversal bound (`Accel.step_bound`; a bug if it happens) poisons its
    # sample with NaN and ends the path, so no image is silently wrong (the renderer raises).
    # Unbounded backends have no bound: the check is left out of their programs (measured: the
    # extra selects cost the Cornell box ~20 % on XLA:CPU)
    if scene.accel.bounded or scene.null_triangles:
        exceeded = st.alive & (hit.exceeded | shadow_exceeded)
    else:
        exceeded = jnp.zeros_like(st.alive)

    u_dir = u[:, :2]
    if stratifies(strata):
        u_dir = jnp.where((depth == 1)[:, None], stratified_2d(st.stratum, strata, u_dir), u_dir)
    emit_hit = emit_light = None
    if scene.emission_textured:
        emit_hit = emission_reads(scene, tri, hit.u, hit.v)
        if integrator != "path":
            emit_light = emission_reads(scene, jnp.maximum(light_tri, 0), *light_barycentrics(u[:, 3:6]))
    extra = flight_fields(scene, st, fl, shadow_len) if media else {}
    return Segment(hit.tri, surf, position, -st.direction, depth, valid, can_continue, front, escaped, w_hit, hit_slot, u,
                   jnp.concatenate([u_dir, u[:, 6:7]], axis=1), wl, pdf_l, visible, light_tri, nee_slot,
                   shadow_ray, exceeded, surface_reads(scene, material, tri, hit.u, hit.v), emit_hit, emit_light,
                   **extra)


def read_params(scene, seg: Segment, direction: jax.Array) -> Reads:
    """The parameters the vertex of ``seg`` reads (:class:`Reads`); ``direction`` (L, 3) is the
    traced ray's (for the environment seen on escape)."""
    tri = jnp.maximum(seg.tri, 0)
    material = seg.surf.material
    albedo = lookup(scene.albedo, scene.texels, seg.texels) if scene.textured else scene.albedo[material]
    if scene.emission_textured:
        le_hit = jnp.where(seg.front[:, None], lookup(scene.emission, scene.emit_texels, seg.emit_hit), 0.0)
        le_light = (lookup(scene.emission, scene.emit_texels, seg.emit_light) if seg.emit_light is not None
                    else jnp.zeros_like(le_hit))
    else:
        le_hit = jnp.where(seg.front[:, None], scene.emission[tri], 0.0)
        le_light = scene.emission[jnp.maximum(seg.light_tri, 0)]
    env = scene.environment
    if env.kind != "none":
        le_hit = jnp.where(seg.escaped[:, None], env_radiance(env, direction), le_hit)
        if scene.integrator != "path":
            le_light = jnp.where((seg.light_tri == -1)[:, None], env_radiance(env, seg.wl), le_light)
    if scene.delta_lights.count and scene.integrator != "path":
        j = jnp.maximum(DELTA_TRI - seg.light_tri, 0)
        le_light = jnp.where(is_delta_sample(scene, seg.light_tri)[:, None], scene.delta_lights.value[j], le_light)
    if not scene.has_media:
        return Reads(albedo, scene.mat_alpha[material], le_hit, le_light)
    albedo, sigma, shadow_tau = medium_reads(scene, seg, albedo)
    return Reads(albedo, scene.mat_alpha[material], le_hit, le_light, sigma, shadow_tau)


def shade(scene, seg: Segment, reads: Reads, throughput: jax.Array, rr_depth: int) -> Shaded:
    """The vertex's local contribution from the parameters it read: the (MIS-weighted) emission it
    met, its next-event estimate, its BSDF sample and the roulette, for paths arriving with
    ``throughput`` (L, 3). Differentiable in ``reads``, with the sampled direction, its pdf and the
    MIS weights held fixed (so a derivative w.r.t. ``alpha`` is that of the BSDF value at the
    sampled direction, as in path replay; the roulette's ``q`` carries no gradient either)."""
    integrator = scene.integrator
    types = scene.material_types
    surf = seg.surf
    n, mtype, ior = surf.normal, surf.mtype, scene.mat_ior[surf.material]
    wi = seg.wi
    unit = jnp.ones_like(reads.albedo)
    media = scene.has_media
    if media:  # the free flight's factor scales everything the vertex does
        flight = flight_factor(seg, reads)
    emission = reads.le_hit * seg.w_hit[:, None]
    if media:
        emission = emission * flight
    emitted = throughput * emission
    if integrator == "path":
        light = jnp.zeros_like(emission)
    else:
        f_unit = bsdf_eval(types, mtype, unit, reads.alpha, ior, n, wi, seg.wl)
        w_light = 1.0
        if integrator == "mis":
            p_bsdf = jax.lax.stop_gradient(bsdf_pdf(types, mtype, unit, reads.alpha, ior, n, wi, seg.wl))
            if media:
                p_bsdf = phase_light_pdf(seg, p_bsdf)
            w_light = power_heuristic(seg.pdf_l, p_bsdf)
            if scene.delta_lights.count:  # no BSDF sample finds a delta light: weight 1
                w_light = jnp.where(is_delta_sample(scene, seg.light_tri), 1.0, w_light)
        if media:
            f_unit = medium_light_value(seg, reads, f_unit, flight)
        scale = jnp.where(seg.visible, w_light / jnp.where(seg.visible, seg.pdf_l, 1.0), 0.0)
        light = reads.le_light * (f_unit * scale[:, None])
    bs = bsdf_sample(types, mtype, unit, reads.alpha, ior, n, wi, seg.u_dir)
    factor, wo, pdf, is_delta, albedo, depth = bs.weight, bs.wo, bs.pdf, bs.is_delta, reads.albedo, seg.depth
    if media:
        factor, wo, pdf, is_delta, albedo, depth = medium_sample(seg, flight, factor, wo, pdf, is_delta, albedo, depth)
    tp = throughput * albedo * factor  # factor: the sample weight per unit albedo
    survive, inv_q = roulette(tp, depth, rr_depth, seg.u[:, 2])
    return Shaded(emitted, throughput * albedo * light, tp * inv_q[:, None], emission, light, factor, inv_q,
                  survive, jax.lax.stop_gradient(wo), jax.lax.stop_gradient(pdf), is_delta)


def advance(scene, st: PathState, seg: Segment, sh: Shaded, max_depth: int = -1) -> PathState:
    """The path state after the vertex: radiance added, and the continuation ray for the lanes
    that scatter (NaN radiance for a lane stopped by the traversal bound)."""
    radiance = st.radiance + sh.emitted + sh.nee
    if scene.accel.bounded or scene.null_triangles:
        radiance = jnp.where(seg.exceeded[:, None], jnp.nan, radiance)
    nonzero = max3(jax.lax.stop_gradient(sh.throughput)) > 0.0
    scattered = seg.can_continue & sh.survive & nonzero & ~seg.exceeded
    origin = continuation_origin(scene, seg.position, seg.surf.normal, sh.wo)
    if not scene.has_media:
        s3 = scattered[:, None]
        return PathState(
            origin=jnp.where(s3, origin, st.origin), direction=jnp.where(s3, sh.wo, st.direction),
            throughput=jnp.where(s3, sh.throughput, st.throughput), radiance=radiance, depth=seg.depth,
            skip=jnp.where(scattered, seg.tri, st.skip), pdf=jnp.where(scattered, sh.pdf, st.pdf),
            specular=jnp.where(scattered, sh.is_delta, st.specular), alive=scattered, key=st.key, sample=st.sample,
            stratum=st.stratum, medium=st.medium, travel=st.travel, events=st.events, hero=st.hero, ratio=st.ratio,
        )
    return advance_in_media(scene, st, seg, sh, max_depth, radiance, scattered, nonzero, origin)


def bounce(scene, st: PathState, max_depth: int, rr_depth: int, strata: Strata | None = None,
           with_vjp: bool = False) -> tuple[PathState, Vertex]:
    """Trace one segment for every alive lane, add (MIS-weighted) emission and the next-event
    estimate, then sample the next direction and apply the roulette. ``strata``: the first
    bounce direction is stratified (see :func:`start_paths`). The composition
    ``trace_segment -> read_params -> shade -> advance``, for the primal, forward mode (tangents
    flow through ``read_params``) and the path-replay adjoint (``with_vjp``: :func:`shade` runs
    under ``jax.vjp`` w.r.t. the :class:`Reads`, and :attr:`Vertex.pull` maps cotangents of the
    radiance added and of the throughput onward to cotangents of the values read)."""
    seg = trace_segment(scene, st, max_depth, strata)
    reads = read_params(scene, seg, st.direction)
    pull = None
    if with_vjp:
        def local(r: Reads):
            sh = shade(scene, seg, r, st.throughput, rr_depth)
            return (sh.emitted, sh.nee, sh.throughput), sh

        _, pull, sh = jax.vjp(local, reads, has_aux=True)
    else:
        sh = shade(scene, seg, reads, st.throughput, rr_depth)
    new = advance(scene, st, seg, sh, max_depth)
    return new, Vertex(seg, reads, sh, new.alive, pull)
