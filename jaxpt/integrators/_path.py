"""Unidirectional path tracing (BSDF sampling, next-event estimation, MIS) with Russian roulette,
one bounce at a time.

The integrator is written as a state machine over a batch of independent paths (``L`` lanes):
:func:`start_paths` creates camera paths, :func:`bounce` traces one segment and scatters. The
schedulers in :mod:`jaxpt.integrators._schedule` drive it (primal, forward-mode and adjoint), and
:mod:`jaxpt.integrators._naive` unrolls it with ``lax.scan`` for plain reverse-mode autodiff.

Depth convention (Mitsuba's ``max_depth``): the number of path segments, camera ray = 1; 1 = emitters
seen directly, 2 = direct lighting, -1 = unbounded. Unbounded paths stop at the latest after
:data:`UNBOUNDED_SEGMENT_CAP` segments (see :mod:`jaxpt.integrators`).

Russian roulette (Mitsuba's ``path`` convention): after the vertex that ends segment ``k >= rr_depth``
the path continues with probability ``q = min(max-channel(throughput), 0.95)``, computed from a
``stop_gradient`` throughput (after multiplying by the BSDF weight), and the throughput is divided by
``q``. Paths whose throughput is exactly 0 in all channels stop.

Estimators (``scene.integrator``, static): ``"path"`` counts emission where BSDF-sampled rays hit
it; ``"nee"`` samples a point on an emissive triangle (chosen with probability ~ area x mean
emission, then uniform on it) at every vertex and casts a shadow ray, counting BSDF-hit emission only
for camera rays; ``"mis"`` does both and weights them with the power heuristic. All are unbiased.

Self-intersection: a continuation ray starts at the hit point offset by ``scene.ray_epsilon`` (1e-5 x
the scene's size) along the geometric normal on the side it leaves, and ignores the triangle it
leaves from.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.accel import Rays, any_hit, closest_hit
from jaxpt.camera import Film, generate_rays
from jaxpt.delta_lights import sample as sample_delta
from jaxpt.environment import direction_pdf as env_direction_pdf
from jaxpt.environment import radiance_at as env_radiance
from jaxpt.environment import sample_direction as env_sample_direction
from jaxpt.materials import DELTA, TWO_SIDED, bsdf_eval, bsdf_pdf, bsdf_sample
from jaxpt.sampling import CAMERA_STREAM, Strata, stratified_2d, stream_uniforms
from jaxpt.textures import TexelReads, hit_uv, lookup, texel_reads
from jaxpt.vector import dot3, max3

UNBOUNDED_SEGMENT_CAP = 1024
RR_MAX_PROBABILITY = 0.95
#: The "triangle" of a light sample from delta light 0; light ``j`` is ``DELTA_TRI - j`` (-1 is
#: the environment, >= 0 an emissive triangle).
DELTA_TRI = -2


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


def segment_limit(max_depth: int) -> int:
    """The largest number of segments a path may have."""
    return UNBOUNDED_SEGMENT_CAP if max_depth < 0 else max_depth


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



def _power_heuristic(a: jax.Array, b: jax.Array) -> jax.Array:
    a2, b2 = a * a, b * b
    return jnp.where(a2 + b2 > 0.0, a2 / jnp.where(a2 + b2 > 0.0, a2 + b2, 1.0), 0.0)


def light_pdf(scene, tri: jax.Array, dist: jax.Array, cos_light: jax.Array) -> jax.Array:
    """Solid-angle density of :func:`sample_light` choosing the point at ``dist`` on ``tri``."""
    pa = scene.lights.pdf_area[tri]
    ok = (cos_light > 0.0) & (pa > 0.0)
    p = jnp.where(ok, pa * dist * dist / jnp.where(ok, cos_light, 1.0), 0.0)
    p = p if scene.environment.kind == "none" else p * (1.0 - scene.environment.select)
    return p * _not_delta(scene)


def environment_light_pdf(scene, direction: jax.Array) -> jax.Array:
    """Solid-angle density (L,) of :func:`sample_light` choosing the environment along ``direction``."""
    return scene.environment.select * env_direction_pdf(scene.environment, direction) * _not_delta(scene)


def _not_delta(scene) -> jax.Array | float:
    """The probability that a light sample does not pick a delta light (:mod:`jaxpt.delta_lights`)."""
    return 1.0 - scene.delta_lights.select if scene.delta_lights.count else 1.0


def is_delta_sample(scene, light_tri: jax.Array) -> jax.Array | bool:
    """Which light samples (``light_tri`` (L,) from :func:`sample_light`) came from a delta light."""
    return light_tri <= DELTA_TRI if scene.delta_lights.count else False


def select_lanes(mask: jax.Array, a, b):
    """Per-lane ``where`` over two pytrees with leading axis L: ``a`` where ``mask`` (L,)."""
    def pick(x, y):
        m = mask.reshape(mask.shape + (1,) * (x.ndim - 1))
        return jnp.where(m, x, y)

    return jax.tree_util.tree_map(pick, a, b)


class SurfaceHit(NamedTuple):
    """What a ray hit, per lane (L,): the material and the side it shades.

    ``normal`` (L, 3) is the geometric normal, flipped towards the ray on the back of a two-sided
    opaque material (``"two_sided": true``, Mitsuba's ``twosided``: the back shades like a front);
    ``cos_in`` is the cosine of ``-direction`` with it. ``front``: the geometric front side was hit
    (emitters emit only there). ``two_sided``: the BSDF scatters from either side of ``normal``
    (dielectrics, and flipped two-sided materials)."""

    normal: jax.Array
    cos_in: jax.Array
    front: jax.Array
    material: jax.Array
    mtype: jax.Array
    two_sided: jax.Array
    delta: jax.Array


def surface_at(scene, tri: jax.Array, direction: jax.Array) -> SurfaceHit:
    """The :class:`SurfaceHit` of rays with unit ``direction`` (L, 3) on triangles ``tri`` (L,)."""
    n = scene.normals[tri]
    cos_geo = -dot3(direction, n)
    material = scene.tri_material[tri]
    mtype = scene.mat_type[material]
    flip = scene.mat_two_sided[material] & (cos_geo < 0.0)
    return SurfaceHit(jnp.where(flip[:, None], -n, n), jnp.where(flip, -cos_geo, cos_geo), cos_geo > 0.0,
                      material, mtype, jnp.asarray(TWO_SIDED)[mtype] | scene.mat_two_sided[material],
                      jnp.asarray(DELTA)[mtype])


def surface_albedo(scene, material: jax.Array, tri: jax.Array, b1: jax.Array, b2: jax.Array
                   ) -> tuple[jax.Array, TexelReads]:
    """The albedo ``(L, 3)`` at barycentrics ``b1, b2`` (L,) of triangles ``tri`` of ``material``
    (L,), and the :class:`TexelReads` it came from (one read of the material's row in a scene
    without textures)."""
    reads = surface_reads(scene, material, tri, b1, b2)
    if not scene.textured:
        return scene.albedo[material], reads
    return lookup(scene.albedo, scene.texels, reads), reads


def surface_reads(scene, material: jax.Array, tri: jax.Array, b1: jax.Array, b2: jax.Array) -> TexelReads:
    """The rows of the joint albedo table the albedo at barycentrics ``b1, b2`` (L,) of triangles
    ``tri`` of ``material`` (L,) reads: a bitmap's bilinear texels at the hit's uv, per-vertex
    colours' three corners, or the material's constant row (:mod:`jaxpt.textures`)."""
    if not scene.textured:
        return texel_reads(scene.mat_texture, material, None)
    uv = hit_uv(scene.tri_uv, tri, b1, b2)
    if not scene.vertex_colored:
        return texel_reads(scene.mat_texture, material, uv)
    return texel_reads(scene.mat_texture, material, uv, scene.tri_corners[tri], b1, b2)


def emission_reads(scene, tri: jax.Array, b1: jax.Array, b2: jax.Array) -> TexelReads:
    """The rows of the joint emission table ``[emission (N, 3); emit_texels (E, 3)]`` the radiance
    at barycentrics ``b1, b2`` (L,) of triangles ``tri`` (L,) reads (a scene with emission
    textures; see :func:`jaxpt.scene.pack_emission_textures`)."""
    return texel_reads(scene.tri_emit, tri, hit_uv(scene.tri_uv, tri, b1, b2))


def continuation_origin(scene, position: jax.Array, n: jax.Array, wo: jax.Array) -> jax.Array:
    """The origin (L, 3) of a ray leaving ``position`` along ``wo``: offset by ``ray_epsilon`` along
    the geometric normal ``n`` on the side ``wo`` leaves to."""
    side = jnp.where(dot3(wo, n) >= 0.0, 1.0, -1.0)
    return position + (scene.ray_epsilon * side)[:, None] * n


def roulette(throughput: jax.Array, depth: jax.Array, rr_depth: int, u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Russian roulette (module docs) on the throughput (L, 3) after the vertex ending segment
    ``depth`` (L,), with uniforms ``u`` (L,): ``(survive (L,) bool, 1/q (L,))``; ``q`` carries
    no gradient."""
    active = depth >= rr_depth
    q = jnp.minimum(max3(jax.lax.stop_gradient(throughput)), RR_MAX_PROBABILITY)
    survive = jnp.where(active, u < q, True)
    return survive, jnp.where(active & (q > 0.0), 1.0 / jnp.where(q > 0.0, q, 1.0), 1.0)


def _light_point(lights, u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """An emitter entry (chosen with ``lights.cdf``) and a uniform point on it: ``(entry (L,),
    point (L, 3))`` from uniforms ``u`` (L, 3)."""
    i = jnp.minimum(jnp.searchsorted(lights.cdf, u[:, 0], side="right"), lights.cdf.shape[0] - 1)
    b1, b2 = light_barycentrics(u)
    y = lights.v0[i] + b1[:, None] * lights.e1[i] + b2[:, None] * lights.e2[i]
    return i, y


def light_barycentrics(u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The barycentrics ``(b1, b2)`` (L,) of vertices 1 and 2 of the uniform point
    :func:`sample_light` puts on the chosen emitter triangle, from its uniforms ``u`` (L, 3)."""
    su = jnp.sqrt(u[:, 1])
    return su * (1.0 - u[:, 2]), su * u[:, 2]


def pick_branch(s: jax.Array, u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Choose a branch of probability ``s`` with ``u[:, 0]`` (the environment against the emissive
    triangles with ``s = env.select``, the delta lights against the rest with their ``select``)
    and rescale ``u[:, 0]`` so that it stays uniform in either branch: ``(picked (L,) bool, u (L, K))``."""
    pick = u[:, 0] < s
    u0 = jnp.where(pick, u[:, 0] / s, (u[:, 0] - s) / jnp.where(s < 1.0, 1.0 - s, 1.0))
    return pick, jnp.concatenate([jnp.clip(u0, 0.0, 1.0 - 2.0**-24)[:, None], u[:, 1:]], axis=1)


def sample_light(scene, x: jax.Array, u: jax.Array):
    """Sample a point on an emissive triangle (chosen by area x mean emission, then uniform), or,
    with probability ``scene.environment.select``, a direction of the environment (see
    :mod:`jaxpt.environment`); before both, with probability ``scene.delta_lights.select``, a
    delta light (:mod:`jaxpt.delta_lights`).

    ``x`` (L, 3) shading points, ``u`` (L, 3) uniforms. Returns ``(direction (L,3) unit, distance (L,),
    pdf (L,) w.r.t. solid angle at x, emission (L,3), triangle (L,))``; pdf 0 when the sample sees
    the back of the emitter; distance ``inf`` and triangle -1 for the environment. A delta light
    ``j`` has triangle ``DELTA_TRI - j``, its intensity as the emission and the divisor of
    :func:`jaxpt.delta_lights.sample` (times ``select``) as the pdf: ``emission / pdf`` is its
    estimate as for the other lights.
    """
    delta = scene.delta_lights
    if delta.count:
        pick_delta, u = pick_branch(delta.select, u)
        w, dist, pdf, le, tri = _sample_area_or_environment(scene, x, u)
        w_d, dist_d, div_d, le_d, j = sample_delta(delta, x, u[:, 0])
        p3 = pick_delta[:, None]
        return (jnp.where(p3, w_d, w), jnp.where(pick_delta, dist_d, dist), jnp.where(pick_delta, delta.select * div_d, pdf),
                jnp.where(p3, le_d, le), jnp.where(pick_delta, DELTA_TRI - j, tri))
    return _sample_area_or_environment(scene, x, u)


def _sample_area_or_environment(scene, x: jax.Array, u: jax.Array):
    """:func:`sample_light` among the emissive triangles and the environment (its pdf includes
    the probability of not picking a delta light)."""
    env = scene.environment
    if env.kind != "none":
        pick_env, u = pick_branch(env.select, u)
        s = env.select
    i, y = _light_point(scene.lights, u)
    tri = scene.lights.tri[i]
    dvec = y - x
    dist = jnp.sqrt(dot3(dvec, dvec))
    w = dvec / jnp.maximum(dist, 1e-30)[:, None]
    cos_light = -dot3(scene.normals[tri], w)
    pdf, le = light_pdf(scene, tri, dist, cos_light), scene.emission[tri]
    if env.kind == "none":
        return w, dist, pdf, le, tri
    w_env, pdf_env = env_sample_direction(env, u)
    pick3 = pick_env[:, None]
    return (jnp.where(pick3, w_env, w), jnp.where(pick_env, jnp.inf, dist),
            jnp.where(pick_env, s * pdf_env * _not_delta(scene), pdf),
            jnp.where(pick3, env_radiance(env, w_env), le), jnp.where(pick_env, -1, tri))


def emitter_point(scene, u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A point on an emissive triangle chosen as by :func:`sample_light`: ``(triangle (L,),
    point (L, 3))`` from uniforms ``u`` (L, 3)."""
    i, y = _light_point(scene.lights, u)
    return scene.lights.tri[i], y


def light_sample_unblocked(scene, position: jax.Array, n: jax.Array, tri: jax.Array, u: jax.Array,
                           gate: jax.Array):
    """One next-event light sample from ``position`` (L, 3) on triangle ``tri`` (L,) with front
    normal ``n``, for lanes where ``gate`` (L,): the sample (:func:`sample_light` from the point
    offset to the front) and its shadow ray. Returns ``(direction, pdf, emission, cast (L,) bool: a
    shadow ray was traced, visible (L,) bool, exceeded (L,) bool: the shadow ray hit the
    traversal bound, emitter triangle (L,) int32, -1 for the environment)``."""
    origin, wl, _, pdf_l, le, light_tri, cast, tmax, skip = _light_sample(scene, position, n, tri, u, gate)
    blocked, exceeded = any_hit(scene.accel, Rays(origin, wl, tmax, skip, cast), return_exceeded=True)
    return wl, pdf_l, le, cast, cast & ~blocked, exceeded, light_tri


def _light_sample(scene, position: jax.Array, n: jax.Array, tri: jax.Array, u: jax.Array, gate: jax.Array,
                  free: jax.Array | None = None):
    """The light sample of :func:`light_sample_unblocked` and its shadow ray before it is traced:
    ``(origin, direction, distance, pdf, emission, emitter triangle, cast, tmax, skip)``. The
    origin is offset to the front of ``n``, and only samples in front of it are cast, except for
    the ``free`` (L,) lanes (points in a medium, not on a surface: no offset, any direction, no
    skipped triangle). Lanes without a sample get tmax -1: the grid queues only rays that can hit."""
    front = position + scene.ray_epsilon * n
    origin = front if free is None else jnp.where(free[:, None], position, front)
    wl, dist, pdf_l, le, light_tri = sample_light(scene, origin, u)
    facing = dot3(n, wl) > 0.0
    cast = gate & (pdf_l > 0.0) & (facing if free is None else free | facing)
    tmax = jnp.where(cast, dist - 4.0 * scene.ray_epsilon, -1.0)
    skip = jnp.where(cast if free is None else cast & ~free, tri, -1)
    return origin, wl, dist, pdf_l, le, light_tri, cast, tmax, skip


def light_sample_in_media(scene, position: jax.Array, n: jax.Array, tri: jax.Array, u: jax.Array,
                          gate: jax.Array, free: jax.Array, medium: jax.Array):
    """:func:`light_sample_unblocked` for a scene with media: ``free`` (L,) marks points inside a
    medium, not on a surface (no offset, no side test), ``medium`` (L,) the medium the shadow ray
    starts in. The shadow ray passes ``null`` surfaces, changing medium at each (entering through
    a front face, leaving through a back face), and any other surface blocks it. Returns the same
    seven values, then ``lengths`` (L, K): the distance the unblocked shadow ray runs in each of
    the ``K`` media (no gradient; its transmittance is ``exp(-lengths @ sigma_t)``)."""
    from jaxpt.media import LENGTH_CAP

    origin, wl, dist, pdf_l, le, light_tri, cast, tmax, skip = _light_sample(scene, position, n, tri, u, gate, free)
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
    from jaxpt.materials import NULL
    from jaxpt.media import LENGTH_CAP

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
        from jaxpt.materials import NULL
        from jaxpt.media import flight_value, sample_distance, spectral_mis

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
        surface = ~scatter
        depth = st.depth + (st.alive & ~passing).astype(jnp.int32)
        travel = st.travel + jnp.where(in_medium | (hit.tri >= 0), length, 0.0)
    else:
        depth = st.depth + st.alive.astype(jnp.int32)
        u = stream_uniforms(st.key, depth, 7)
        surface, travel = True, hit.t
    # a hit that can scatter: front faces, and back faces of two-sided surfaces (glass, two_sided)
    valid = st.alive & (hit.tri >= 0) & ((cos_in > 0.0) | surf.two_sided) & (depth <= limit)  # max_depth 0: black
    if media:
        valid = (valid & surface & ~passing) | (scatter & (depth <= limit))
    front = valid & surf.front & surface
    unweighted = (st.depth == 0) | st.specular  # light sampling cannot produce these rays

    # emission found by BSDF sampling (front sides only)
    if integrator == "path":
        w_bsdf = jnp.ones_like(cos_in)
    elif integrator == "nee":
        w_bsdf = unweighted.astype(jnp.float32)
    else:
        p_light = light_pdf(scene, tri, travel, jnp.where(front, cos_in, 0.0))
        w_bsdf = jnp.where(unweighted, 1.0, _power_heuristic(st.pdf, p_light))
    w_hit = jnp.where(front, w_bsdf, 0.0)
    hit_slot = jnp.where(front, scene.lights.slot[tri], -1)
    escaped = jnp.zeros_like(front)
    if scene.environment.kind != "none":  # rays that leave the scene see the environment
        escaped = st.alive & (hit.tri < 0) & ~hit.exceeded & (depth <= limit) & surface
        if integrator == "mis":
            w_bsdf = jnp.where(unweighted, 1.0, _power_heuristic(st.pdf, environment_light_pdf(scene, st.direction)))
        w_hit = jnp.where(escaped, w_bsdf, w_hit)
    if scene.options.hide_emitters:  # the camera's own segment sees no emitter (they still light)
        w_hit = jnp.where(st.depth == 0, 0.0, w_hit)

    t_event = length if media else hit.t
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
    extra = {}
    if media:
        extra = {"scatter": scatter, "passing": passing, "length": length, "shadow_len": shadow_len,
                 "g": scene.med_g[med], "medium": st.medium, "flight_norm": flight_norm,
                 "ratio_next": ratio_next}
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
    # media: the segment's extinction, a scattering event's albedo, the shadow ray's optical depth
    medium = jnp.maximum(seg.medium, 0)
    sigma = jnp.where((seg.medium >= 0)[:, None], scene.med_sigma_t[medium], 0.0)
    albedo = jnp.where(seg.scatter[:, None], scene.med_albedo[medium], albedo)
    return Reads(albedo, scene.mat_alpha[material], le_hit, le_light, sigma, seg.shadow_len @ scene.med_sigma_t)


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
    if media:  # the free flight's factor (module docs of jaxpt.media) scales everything the vertex does
        from jaxpt.media import flight_value, phase_hg, phase_pdf, sample_hg

        t = jnp.where(seg.medium >= 0, seg.length, 0.0)
        flight = flight_value(reads.sigma, t, seg.scatter) * seg.flight_norm[:, None]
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
                p_bsdf = jnp.where(seg.scatter, jax.lax.stop_gradient(phase_pdf(seg.g, wi, seg.wl)), p_bsdf)
            w_light = _power_heuristic(seg.pdf_l, p_bsdf)
            if scene.delta_lights.count:  # no BSDF sample finds a delta light: weight 1
                w_light = jnp.where(is_delta_sample(scene, seg.light_tri), 1.0, w_light)
        if media:  # a scattering event's phase function, the shadow ray's transmittance
            f_unit = jnp.where(seg.scatter[:, None], phase_hg(seg.g, wi, seg.wl)[:, None], f_unit)
            f_unit = f_unit * jnp.exp(-reads.shadow_tau) * flight
        scale = jnp.where(seg.visible, w_light / jnp.where(seg.visible, seg.pdf_l, 1.0), 0.0)
        light = reads.le_light * (f_unit * scale[:, None])
    bs = bsdf_sample(types, mtype, unit, reads.alpha, ior, n, wi, seg.u_dir)
    factor, wo, pdf, is_delta, albedo, depth = bs.weight, bs.wo, bs.pdf, bs.is_delta, reads.albedo, seg.depth
    if media:  # a scattering event samples its phase function; a null crossing passes with weight 1
        wo_p, w_p, pdf_p = sample_hg(seg.g, wi, seg.u_dir[:, :2])
        s3 = seg.scatter[:, None]
        factor = jnp.where(s3, w_p[:, None], factor) * flight
        wo, pdf, is_delta = jnp.where(s3, wo_p, wo), jnp.where(seg.scatter, pdf_p, pdf), is_delta & ~seg.scatter
        albedo = jnp.where(seg.passing[:, None], 1.0, albedo)
        depth = jnp.where(seg.passing, -1, depth)  # no roulette at a null crossing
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
    # media: a scattering event continues from its point; a null crossing carries the ray on
    # (same direction, same MIS state, distance travelled kept); a sample that crosses a surface
    # enters the mesh's medium (through its front) or leaves it (through its back)
    passing = seg.passing & (seg.depth < segment_limit(max_depth)) & nonzero & ~seg.exceeded
    alive = scattered | passing
    origin = jnp.where(seg.scatter[:, None], seg.position, origin)
    tri = jnp.maximum(seg.tri, 0)
    n_geo = scene.normals[tri]
    crossed = ~seg.scatter & ((dot3(sh.wo, n_geo) < 0.0) != (dot3(seg.wi, n_geo) < 0.0))
    medium = jnp.where(crossed, jnp.where(dot3(sh.wo, n_geo) < 0.0, scene.tri_interior[tri], -1), st.medium)
    keep = passing & ~scattered
    a3 = alive[:, None]
    return PathState(
        origin=jnp.where(a3, origin, st.origin), direction=jnp.where(a3, sh.wo, st.direction),
        throughput=jnp.where(a3, sh.throughput, st.throughput), radiance=radiance, depth=seg.depth,
        skip=jnp.where(alive, jnp.where(seg.scatter, -1, seg.tri), st.skip),
        pdf=jnp.where(scattered, sh.pdf, st.pdf), specular=jnp.where(scattered, sh.is_delta, st.specular),
        alive=alive, key=st.key, sample=st.sample, stratum=st.stratum,
        medium=jnp.where(alive, medium, st.medium), travel=jnp.where(keep, st.travel + seg.length, 0.0),
        events=st.events + st.alive.astype(jnp.int32), hero=st.hero,
        ratio=jnp.where(a3, seg.ratio_next, st.ratio),
    )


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
