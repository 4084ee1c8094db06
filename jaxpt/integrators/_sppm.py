"""Stochastic progressive photon mapping (Hachisuka & Jensen 2009), one iteration at a time (device).

Each iteration (:func:`sppm_iteration`):

1. **Visible points.** One camera path per pixel is traced through delta vertices (mirror, glass)
   to its first non-delta vertex, the visible point: position, normal, direction to the camera,
   material, the path weight ``beta`` and the segments ``k`` so far. Emission met on the way (and
   at the visible point) is added to the pixel's direct sum with weight 1, and, with
   ``direct="nee"``, so is one next-event estimate at the visible point (one light sample and a
   shadow ray, weight 1: no BSDF-sampled ray leaves the visible point).
2. **Photons.** ``photons`` photons leave the emitters: a triangle chosen by power (area x mean
   emission, the light-sampling table), a uniform point on it, a cosine-distributed direction on
   its front side; flux ``Le pi / p_area`` (so the flux of all photons averages the emitted power
   ``sum pi A Le``). With an environment emitter, photons come from it as light samples do
   (:func:`emit_photons`), and camera paths that leave the scene see it. They bounce with the path tracer's BSDF sampling in importance transport (a
   refraction's radiance scaling ``1 / eta^2`` is not applied) and continue with probability
   ``min(1, max-channel(new flux) / max-channel(old flux))``, dividing by it (unbiased). A photon is
   deposited where it meets a non-delta surface at segment ``m`` (``m >= 2`` with
   ``direct="nee"``: ``m = 1`` is the direct light NEE already counted); from segment ``rr_depth``
   on the survival probability is capped at 0.95, as for camera paths. Photons run in a lane pool
   of ``lanes`` lanes (its tail in a pool of ``lanes / 16``); deposits fill a buffer of ``buffer`` slots that is gathered and emptied
   whenever the next step might overflow it, so memory is bounded by lanes + buffer, never by
   photons.
3. **Gather** (:mod:`jaxpt.integrators._photon_map`). Each visible point sums
   ``f(wi, wp) flux_p`` (``f`` without the cosine) over the deposits within its radius ``R`` whose
   path would have at most ``max_depth`` segments (``k + m <= max_depth``), and counts them (``M``).
4. **Update** (where ``M > 0``): ``N' = N + alpha M``, ``R' = R sqrt(N' / (N + M))``,
   ``tau' = (tau + beta Phi) R'^2 / R^2``.

After ``n`` iterations of ``P`` photons the pixel estimate is ``direct / n + tau / (n P pi R^2)``.
It is consistent (bias and variance vanish as ``n`` grows) but biased at every finite ``n``: there
is no unbiased standard error; the spread of independent runs measures the noise only.

Differentiation: forward mode only (``jax.jvp``/``jax.jacfwd`` w.r.t. ``scene.albedo``; the photon
and camera loops are while loops). Roulette probabilities are ``stop_gradient``-ed, photon
counts and radii carry none, so the tangent is the derivative of the estimate for fixed random
decisions.

Depth convention as the path tracer (:mod:`jaxpt.integrators._path`): a path of camera segments
``k`` joined to a photon of segments ``m`` has ``k + m`` segments, so a bounded ``max_depth`` gives
the same set of paths as the path tracer. Unbounded depth stops at ``UNBOUNDED_SEGMENT_CAP``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.accel import Rays, closest_hit
from jaxpt.camera import Film, generate_rays
from jaxpt.environment import radiance_at as env_radiance
from jaxpt.environment import sample_direction as env_sample_direction
from jaxpt.integrators._light_sampling import emitter_point, light_sample_unblocked, pick_branch
from jaxpt.integrators._photon_map import DEFAULT_CHUNK, build_photon_grid, gather, table_size
from jaxpt.integrators._vertex import (
    RR_MAX_PROBABILITY,
    continuation_origin,
    roulette,
    scatters_at,
    segment_limit,
    select_lanes,
    surface_albedo,
    surface_at,
)
from jaxpt.materials import DIELECTRIC, bsdf_eval, bsdf_sample
from jaxpt.sampling import (
    CAMERA_STREAM,
    orthonormal_basis,
    sample_key,
    square_to_cosine_hemisphere,
    stream_uniforms,
    to_world,
)
from jaxpt.vector import dot3, max3

Array = jax.Array
#: The photon tail runs on lanes / TAIL_FRACTION lanes (see `photon_pass`).
TAIL_FRACTION = 16


@dataclass(frozen=True)
class SPPMWork:
    """Static settings of an SPPM iteration (hashable: a jit static argument). The photon count
    and ``alpha`` are traced arguments of :func:`sppm_iteration`: changing them does not compile."""

    lanes: int       # photon lanes in flight
    buffer: int      # deposit slots gathered at a time (>= lanes)
    direct: str      # "nee" or "photons"
    max_depth: int
    rr_depth: int
    chunk: int = DEFAULT_CHUNK


class VisiblePoints(NamedTuple):
    """One camera path's first non-delta vertex per pixel (Q pixels)."""

    position: Array   # (Q, 3)
    normal: Array     # (Q, 3) geometric normal (front side)
    wi: Array         # (Q, 3) unit direction towards the camera side
    material: Array   # (Q,) int32
    albedo: Array     # (Q, 3) the albedo there (its material's, or its texture's lookup)
    beta: Array       # (Q, 3) camera path weight up to the vertex
    segments: Array   # (Q,) int32 camera segments k
    valid: Array      # (Q,) bool there is a visible point that can gather (k < max_depth)


class SPPMState(NamedTuple):
    """Per-pixel SPPM statistics after some iterations (Q pixels)."""

    radius: Array     # (Q,) float32 current gather radius R (world units)
    count: Array      # (Q,) float32 accumulated photon count N
    tau: Array        # (Q, 3) float32 accumulated, radius-scaled flux
    direct: Array     # (Q, 3) float32 sum over iterations of the direct estimates
    exceeded: Array   # () int32 rays stopped by the traversal bound so far (a bug if > 0)


def initial_state(num_pixels: int, radius: float | Array, capacity: int | None = None) -> SPPMState:
    """The state before the first iteration: radius ``radius`` for each of the ``num_pixels``
    pixels. ``capacity`` >= num_pixels rows (default: num_pixels): the rows past the pixels are a
    pool's unused slots, with radius 0 (they never gather; :func:`sppm_iteration`)."""
    q = num_pixels if capacity is None else capacity
    r = jnp.where(jnp.arange(q) < num_pixels, jnp.float32(radius), 0.0)
    return SPPMState(r, jnp.zeros((q,), jnp.float32), jnp.zeros((q, 3), jnp.float32),
                     jnp.zeros((q, 3), jnp.float32), jnp.int32(0))


def estimate(state: SPPMState, iterations: int, photons: int | Array) -> Array:
    """The (Q, 3) pixel estimates after ``iterations`` iterations of ``photons`` photons."""
    n = jnp.float32(max(iterations, 1))
    area = jnp.pi * state.radius * state.radius
    emitted = n * jnp.asarray(photons, jnp.float32)
    return state.direct / n + state.tau / (emitted * area)[:, None]


def _exceeded(scene, hit) -> Array:
    return hit.exceeded if scene.accel.bounded else jnp.zeros(hit.tri.shape, bool)


def visible_points(scene, keys: Array, pixel: Array, work: SPPMWork, film: Film | None = None,
                   alive: Array | None = None) -> tuple[VisiblePoints, Array, Array]:
    """Trace camera paths (sample keys (Q, 2) at flat pixels (Q,) of ``film``, default the
    camera's) to their visible points, for the ``alive`` (Q,) lanes (default: all).
    Returns ``(points, direct (Q, 3), exceeded (Q,) bool)``."""
    limit = segment_limit(work.max_depth)
    types = scene.material_types
    q = pixel.shape[0]
    origin, direction = generate_rays(scene.camera, pixel, stream_uniforms(keys, CAMERA_STREAM, 5), film)
    zeros3 = jnp.zeros((q, 3), jnp.float32)
    vp0 = VisiblePoints(zeros3, zeros3, zeros3, jnp.zeros((q,), jnp.int32), zeros3, zeros3,
                        jnp.zeros((q,), jnp.int32), jnp.zeros((q,), bool))
    alive = jnp.ones((q,), bool) if alive is None else alive
    init = (origin, direction, jnp.ones((q, 3), jnp.float32), jnp.full((q,), -1, jnp.int32),
            jnp.zeros((q,), jnp.int32), alive, vp0, zeros3, jnp.zeros((q,), bool))

    def step(c):
        origin, direction, beta, skip, depth, alive, vp, direct, exceeded = c
        hit = closest_hit(scene.accel, Rays(origin, direction, jnp.full((q,), jnp.inf, jnp.float32), skip, alive))
        tri = jnp.maximum(hit.tri, 0)
        surf = surface_at(scene, tri, direction)
        n, material, mtype, delta = surf.normal, surf.material, surf.mtype, surf.delta
        depth = depth + alive.astype(jnp.int32)
        valid = alive & scatters_at(hit.tri, surf) & (depth <= limit)
        front = valid & surf.front
        seen = depth > 1 if scene.options.hide_emitters else True  # hide_emitters: not from the camera
        direct = direct + jnp.where((front & seen)[:, None], beta * scene.emission[tri], 0.0)
        if scene.environment.kind != "none":  # camera paths (through delta vertices) that leave the scene
            escaped = alive & (hit.tri < 0) & ~hit.exceeded & (depth <= limit) & seen
            direct = direct + jnp.where(escaped[:, None], beta * env_radiance(scene.environment, direction), 0.0)
        position = origin + hit.t[:, None] * direction
        wi = -direction
        albedo = surface_albedo(scene, material, tri, hit.u, hit.v)[0]
        alpha, ior = scene.mat_alpha[material], scene.mat_ior[material]
        unit = jnp.ones_like(albedo)
        u = stream_uniforms(keys, depth, 7)
        at_vp = valid & ~delta  # a valid non-delta hit faces the ray: n is its shading side
        gathers = at_vp & (depth < limit)
        bad = alive & _exceeded(scene, hit)
        if work.direct == "nee":
            wl, pdf_l, le, _, ok, shadow_bad, _ = light_sample_unblocked(scene, position, n, hit.tri, u[:, 3:6],
                                                                         gathers)
            f = bsdf_eval(types, mtype, albedo, alpha, ior, n, wi, wl)
            direct = direct + jnp.where(ok[:, None], beta * le * f / jnp.where(ok, pdf_l, 1.0)[:, None], 0.0)
            bad = bad | (alive & shadow_bad)
        here = VisiblePoints(position, n, wi, material, albedo, beta, depth, vp.valid | gathers)
        vp = select_lanes(at_vp, here, vp)  # valid stays vp.valid off the visible points
        # continue through delta vertices only
        bs = bsdf_sample(types, mtype, unit, alpha, ior, n, wi, jnp.concatenate([u[:, :2], u[:, 6:7]], axis=1))
        beta_new = beta * albedo * bs.weight
        survive, inv_q = roulette(beta_new, depth, work.rr_depth, u[:, 2])
        beta_new = beta_new * inv_q[:, None]
        go = valid & delta & (depth < limit) & survive & (max3(beta_new) > 0.0) & ~bad
        origin = jnp.where(go[:, None], continuation_origin(scene, position, n, bs.wo), origin)
        direction = jnp.where(go[:, None], bs.wo, direction)
        beta = jnp.where(go[:, None], beta_new, beta)
        return (origin, direction, beta, jnp.where(go, hit.tri, skip), depth, go, vp, direct, exceeded | bad)

    out = jax.lax.while_loop(lambda c: jnp.any(c[5]), step, init)
    vp, direct, exceeded = out[6], out[7], out[8]
    return vp, jnp.where(exceeded[:, None], jnp.nan, direct), exceeded


class _Photons(NamedTuple):
    origin: Array     # (L, 3)
    direction: Array  # (L, 3)
    flux: Array       # (L, 3)
    skip: Array       # (L,) int32
    segments: Array   # (L,) int32
    alive: Array      # (L,) bool
    key: Array        # (L, 2) uint32


class Deposits(NamedTuple):
    """A buffer of photon deposits (C slots; the first ``fill`` are used)."""

    position: Array   # (C, 3)
    wi: Array         # (C, 3) unit direction towards where the photon came from
    flux: Array       # (C, 3)
    segments: Array   # (C,) int32 photon segments m
    fill: Array       # () int32


def emit_photons(scene, keys: Array) -> tuple[Array, Array, Array, Array]:
    """Photons for keys (L, 2): ``(origin (L, 3), direction (L, 3), flux (L, 3), triangle (L,))``
    with ``flux = Le pi / p_area`` (0 in a scene without emitters).

    With an environment, a photon comes from it with probability ``select`` (as light samples do):
    a direction ``d`` from its sampler (density ``p(d)``), then a uniform point on the disk of the
    scene's bounding sphere's radius ``R`` facing ``d`` outside the sphere, travelling along ``-d``,
    with flux ``Le(d) pi R^2 / (p(d) select)``; triangle photons' flux is divided by
    ``1 - select``. Environment photons have triangle -1."""
    u = stream_uniforms(keys, CAMERA_STREAM, 5)
    env = scene.environment
    if env.kind != "none":
        from_env, u = pick_branch(env.select, u)
    tri, y = emitter_point(scene, u[:, :3])
    n = scene.normals[tri]
    direction = to_world(square_to_cosine_hemisphere(u[:, 3:5]), n)
    pa = scene.lights.pdf_area[tri]
    if env.kind != "none":
        pa = pa * (1.0 - env.select)
    flux = scene.emission[tri] * jnp.where(pa > 0.0, jnp.pi / jnp.where(pa > 0.0, pa, 1.0), 0.0)[:, None]
    origin = y + scene.ray_epsilon * n
    if env.kind == "none":
        return origin, direction, flux, tri
    d, pdf = env_sample_direction(env, u[:, :3])
    e1, e2 = orthonormal_basis(d)
    r, phi = env.radius * jnp.sqrt(u[:, 3]), 2.0 * jnp.pi * u[:, 4]
    start = env.center + env.radius * d + (r * jnp.cos(phi))[:, None] * e1 + (r * jnp.sin(phi))[:, None] * e2
    ok = pdf > 0.0
    scale = jnp.where(ok, jnp.pi * env.radius**2 / jnp.where(ok, pdf * env.select, 1.0), 0.0)
    flux_env = env_radiance(env, d) * scale[:, None]
    pick = from_env[:, None]
    return (jnp.where(pick, start, origin), jnp.where(pick, -d, direction), jnp.where(pick, flux_env, flux),
            jnp.where(from_env, -1, tri))


def _photon_step(scene, ph: _Photons, work: SPPMWork) -> tuple[_Photons, Array, Array, Array]:
    """Trace one segment of every alive photon: (photons, deposit (L,) bool, position (L, 3),
    exceeded (L,) bool); the deposit's wi, flux and segments are ``-direction``, ``flux`` and
    ``segments`` of the input lanes (segments + 1)."""
    limit = segment_limit(work.max_depth)
    types = scene.material_types
    n_lanes = ph.alive.shape[0]
    hit = closest_hit(scene.accel, Rays(ph.origin, ph.direction, jnp.full((n_lanes,), jnp.inf, jnp.float32), ph.skip,
                                        ph.alive))
    tri = jnp.maximum(hit.tri, 0)
    surf = surface_at(scene, tri, ph.direction)
    n, material, mtype, delta = surf.normal, surf.material, surf.mtype, surf.delta
    seg = ph.segments + 1
    valid = ph.alive & scatters_at(hit.tri, surf) & (seg < limit)
    first = 1 if work.direct == "photons" else 2
    deposit = valid & ~delta & (seg >= first)
    position = ph.origin + hit.t[:, None] * ph.direction
    wi = -ph.direction
    albedo = surface_albedo(scene, material, tri, hit.u, hit.v)[0]
    u = stream_uniforms(ph.key, seg, 4)
    bs = bsdf_sample(types, mtype, jnp.ones_like(albedo), scene.mat_alpha[material], scene.mat_ior[material],
                     n, wi, jnp.concatenate([u[:, :2], u[:, 3:4]], axis=1))
    # importance transport: a refraction's weight albedo / eta^2 becomes albedo
    factor = jnp.where((mtype == DIELECTRIC)[:, None], (max3(bs.weight) > 0.0).astype(jnp.float32)[:, None],
                       bs.weight)
    flux_new = ph.flux * albedo * factor
    old = max3(ph.flux)
    # the survival probability never carries gradient (forward mode through the photon loop)
    q = jnp.minimum(jax.lax.stop_gradient(max3(flux_new) / jnp.where(old > 0.0, old, 1.0)), 1.0)
    q = jnp.where(seg >= work.rr_depth, jnp.minimum(q, RR_MAX_PROBABILITY), q)
    survive = u[:, 2] < q
    bad = ph.alive & _exceeded(scene, hit)
    go = valid & (seg + 1 < limit) & survive & (q > 0.0) & ~bad
    new = _Photons(
        origin=jnp.where(go[:, None], continuation_origin(scene, position, n, bs.wo), ph.origin),
        direction=jnp.where(go[:, None], bs.wo, ph.direction),
        flux=jnp.where(go[:, None], flux_new / jnp.where(go, q, 1.0)[:, None], ph.flux),
        skip=jnp.where(go, hit.tri, ph.skip), segments=seg, alive=go, key=ph.key)
    return new, deposit & ~bad, position, bad


def _append(buf: Deposits, take: Array, position: Array, wi: Array, flux: Array, segments: Array) -> Deposits:
    """Append the lanes where ``take`` (L,) into the buffer (room for them is guaranteed)."""
    slot = jnp.where(take, buf.fill + jnp.cumsum(take.astype(jnp.int32)) - 1, buf.position.shape[0])
    put = lambda a, v: a.at[slot].set(v, mode="drop")
    return Deposits(put(buf.position, position), put(buf.wi, wi), put(buf.flux, flux),
                    put(buf.segments, segments), buf.fill + jnp.sum(take.astype(jnp.int32)))


def gather_deposits(scene, vp: VisiblePoints, radius: Array, buf: Deposits, work: SPPMWork) -> tuple[Array, Array]:
    """``(Phi (Q, 3), M (Q,))``: the sums of ``f(wi, wp) flux_p`` and the counts of the buffered
    deposits within each visible point's radius (``k + m <= max_depth``)."""
    limit = segment_limit(work.max_depth)
    types = scene.material_types
    cap = buf.position.shape[0]
    cell = 2.0 * jnp.max(radius)
    grid = build_photon_grid(buf.position, jnp.arange(cap) < buf.fill, cell, table_size(cap))
    mtype = scene.mat_type[vp.material]

    def contribution(qi, p, inside):
        ok = inside & vp.valid[qi] & (vp.segments[qi] + buf.segments[p] <= limit)
        n, wp = vp.normal[qi], buf.wi[p]
        m = vp.material[qi]
        f_cos = bsdf_eval(types, mtype[qi], vp.albedo[qi], scene.mat_alpha[m], scene.mat_ior[m], n,
                          vp.wi[qi], wp)
        cos = dot3(n, wp)
        ok = ok & (cos > 0.0)
        f = f_cos / jnp.where(ok, cos, 1.0)[:, None]
        return jnp.where(ok[:, None], f * buf.flux[p], 0.0), ok.astype(jnp.float32)

    return gather(grid, buf.position, vp.position, radius, contribution, chunk=work.chunk)


def photon_pass(scene, root: Array, stream: Array, vp: VisiblePoints, radius: Array, photons: Array,
                work: SPPMWork) -> tuple[Array, Array, Array]:
    """Emit and trace ``photons`` () int32 photons (keys folded from ``root``, ``stream`` and the photon
    index) and gather them into the visible points: ``(Phi (Q, 3), M (Q,), exceeded ()) int32``."""
    lanes, cap = work.lanes, work.buffer
    q = vp.position.shape[0]
    empty = Deposits(jnp.zeros((cap, 3), jnp.float32), jnp.zeros((cap, 3), jnp.float32),
                     jnp.zeros((cap, 3), jnp.float32), jnp.zeros((cap,), jnp.int32), jnp.int32(0))
    ph0 = _Photons(jnp.zeros((lanes, 3), jnp.float32), jnp.zeros((lanes, 3), jnp.float32),
                   jnp.zeros((lanes, 3), jnp.float32), jnp.full((lanes,), -1, jnp.int32),
                   jnp.zeros((lanes,), jnp.int32), jnp.zeros((lanes,), bool), jnp.zeros((lanes, 2), jnp.uint32))
    total = jnp.asarray(photons, jnp.int32)

    def flush(c):
        buf, phi, m = c
        dphi, dm = gather_deposits(scene, vp, radius, buf, work)
        return empty, phi + dphi, m + dm

    def step(c, n_lanes: int):
        ph, nxt, buf, phi, m, bad = c
        # refill finished lanes with the next photons
        dead = ~ph.alive
        ids = nxt + jnp.cumsum(dead.astype(jnp.int32)) - 1
        fresh = dead & (ids < total)

        def refill(ph):
            keys = sample_key(root, jnp.full((n_lanes,), stream, jnp.int32), jnp.where(fresh, ids, 0),
                              jnp.zeros((n_lanes,), jnp.int32))
            o, d, f, t = emit_photons(scene, keys)
            new = _Photons(o, d, f, t, jnp.zeros_like(ph.segments), jnp.ones_like(ph.alive), keys)
            return select_lanes(fresh, new, ph)

        # the keys (three threefry fold_ins per lane) only when some lane takes a new photon:
        # in the tail of an iteration most steps have none
        ph = jax.lax.cond(jnp.any(fresh), refill, lambda ph: ph, ph)
        nxt = nxt + jnp.sum(fresh.astype(jnp.int32))
        wi, flux = -ph.direction, ph.flux
        ph, take, position, exceeded = _photon_step(scene, ph, work)
        buf = _append(buf, take, position, wi, flux, ph.segments)
        buf, phi, m = jax.lax.cond(buf.fill + n_lanes > cap, flush, lambda c: c, (buf, phi, m))
        return ph, nxt, buf, phi, m, bad + jnp.sum(exceeded.astype(jnp.int32))

    # phase 1: all lanes, until every photon has started and few lanes are left; phase 2: the
    # alive lanes compacted into a pool of lanes / TAIL_FRACTION, so the long tail of paths
    # (glass, high albedo) costs a fraction of a full step each
    small = max(1, lanes // TAIL_FRACTION)
    init = (ph0, jnp.int32(0), empty, jnp.zeros((q, 3), jnp.float32), jnp.zeros((q,), jnp.float32), jnp.int32(0))
    wide = lambda c: (c[1] < total) | (jnp.sum(c[0].alive.astype(jnp.int32)) > small)
    c = jax.lax.while_loop(wide, lambda c: step(c, lanes), init)
    ph = c[0]
    order = jnp.argsort(~ph.alive)[:small]  # alive lanes first (at most `small` of them)
    ph = jax.tree_util.tree_map(lambda a: a[order], ph)
    c = jax.lax.while_loop(lambda c: jnp.any(c[0].alive), lambda c: step(c, small), (ph, *c[1:]))
    _, _, buf, phi, m, bad = c
    _, phi, m = flush((buf, phi, m))
    return phi, m, bad


def sppm_iteration(scene, state: SPPMState, root: Array, iteration: Array, photons: Array, alpha: Array,
                   work: SPPMWork, film: Film | None = None) -> SPPMState:
    """One SPPM iteration (camera pass, ``photons`` () int32 photons, the update with ``alpha`` ()
    float32 in (0, 1]) for all pixels of ``film`` (default: ``scene.camera``'s).
    Iteration ``i`` uses keys folded from ``root`` and ``2 i`` (camera) / ``2 i + 1`` (photons).

    The state's rows are a pixel pool (:func:`initial_state`): row ``p`` is pixel ``p`` for ``p <
    film.num_pixels``; the rows past it trace nothing, gather nothing (radius 0: no candidate
    photons) and stay unchanged, so the pixels get the same bits at any capacity and one
    compiled program (a traced film) serves every image that fits."""
    q = state.radius.shape[0]
    pixel = jnp.arange(q, dtype=jnp.int32)
    used = pixel < (scene.camera.film if film is None else film).num_pixels
    keys = sample_key(root, jnp.full((q,), 2 * iteration, jnp.int32), pixel, jnp.zeros((q,), jnp.int32))
    vp, direct, cam_bad = visible_points(scene, keys, pixel, work, film, used)
    phi, m, photon_bad = photon_pass(scene, root, 2 * iteration + 1, vp, state.radius, photons, work)
    grow = m > 0.0
    n_new = state.count + alpha * m
    ratio = jnp.where(grow, n_new / jnp.where(grow, state.count + m, 1.0), 1.0)
    radius = state.radius * jnp.sqrt(ratio)
    tau = jnp.where(grow[:, None], (state.tau + vp.beta * phi) * ratio[:, None], state.tau)
    return SPPMState(radius, jnp.where(grow, n_new, state.count), tau, state.direct + direct,
                     state.exceeded + jnp.sum(cam_bad.astype(jnp.int32)) + photon_bad)
