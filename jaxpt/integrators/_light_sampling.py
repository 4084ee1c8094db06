"""Next-event estimation: sampling a light (emissive triangles, the environment, delta lights) from
a shading point, its solid-angle density for MIS (the power heuristic), and the shadow ray.

A light sample picks the delta lights with probability ``scene.delta_lights.select``, then the
environment with ``scene.environment.select``, else an emissive triangle by area x mean
emission and a uniform point on it (:func:`sample_light`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpt.accel import Rays, any_hit
from jaxpt.delta_lights import sample as sample_delta
from jaxpt.environment import direction_pdf as env_direction_pdf
from jaxpt.environment import radiance_at as env_radiance
from jaxpt.environment import sample_direction as env_sample_direction
from jaxpt.vector import dot3

#: The "triangle" of a light sample from delta light 0; light ``j`` is ``DELTA_TRI - j`` (-1 is
#: the environment, >= 0 an emissive triangle).
DELTA_TRI = -2


def power_heuristic(a: jax.Array, b: jax.Array) -> jax.Array:
    a2, b2 = a * a, b * b
    return jnp.where(a2 + b2 > 0.0, a2 / jnp.where(a2 + b2 > 0.0, a2 + b2, 1.0), 0.0)


def light_pdf(scene, tri: jax.Array, dist: jax.Array, cos_light: jax.Array) -> jax.Array:
    """Solid-angle density of :func:`sample_light` choosing the point at ``dist`` on ``tri``."""
    pa = scene.lights.pdf_area[tri]
    ok = (cos_light > 0.0) & (pa > 0.0)
    p = jnp.where(ok, pa * dist * dist / jnp.where(ok, cos_light, 1.0), 0.0)
    p = p if scene.environment.kind == "none" else p * (1.0 - scene.environment.select)
    return p * not_delta(scene)


def environment_light_pdf(scene, direction: jax.Array) -> jax.Array:
    """Solid-angle density (L,) of :func:`sample_light` choosing the environment along ``direction``."""
    return scene.environment.select * env_direction_pdf(scene.environment, direction) * not_delta(scene)


def not_delta(scene) -> jax.Array | float:
    """The probability that a light sample does not pick a delta light (:mod:`jaxpt.delta_lights`)."""
    return 1.0 - scene.delta_lights.select if scene.delta_lights.count else 1.0


def is_delta_sample(scene, light_tri: jax.Array) -> jax.Array | bool:
    """Which light samples (``light_tri`` (L,) from :func:`sample_light`) came from a delta light."""
    return light_tri <= DELTA_TRI if scene.delta_lights.count else False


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
            jnp.where(pick_env, s * pdf_env * not_delta(scene), pdf),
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
    origin, wl, _, pdf_l, le, light_tri, cast, tmax, skip = light_sample_ray(scene, position, n, tri, u, gate)
    blocked, exceeded = any_hit(scene.accel, Rays(origin, wl, tmax, skip, cast), return_exceeded=True)
    return wl, pdf_l, le, cast, cast & ~blocked, exceeded, light_tri


def light_sample_ray(scene, position: jax.Array, n: jax.Array, tri: jax.Array, u: jax.Array, gate: jax.Array,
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

