"""Unidirectional path tracing with BSDF sampling and Russian roulette: one bounce at a time.

The integrator is written as a state machine over a batch of independent paths (``L`` lanes):
:func:`start_paths` creates camera paths, :func:`bounce` traces one segment and scatters. The
schedulers in :mod:`jaxpt.integrators.schedule` drive it (primal, forward-mode and adjoint), and
:mod:`jaxpt.integrators.naive` unrolls it with ``lax.scan`` for plain reverse-mode autodiff.

Depth convention (Mitsuba's ``max_depth``): the number of path segments, camera ray = 1; 1 = emitters
seen directly, 2 = direct lighting, -1 = unbounded. Unbounded paths stop at the latest after
:data:`UNBOUNDED_SEGMENT_CAP` segments (see :mod:`jaxpt.integrators`).

Russian roulette (Mitsuba's ``path`` convention): after the vertex that ends segment ``k >= rr_depth``
the path continues with probability ``q = min(max-channel(throughput), 0.95)``, computed from a
``stop_gradient`` throughput (after multiplying by the BSDF weight), and the throughput is divided by
``q``. Paths whose throughput is exactly 0 in all channels stop.

Self-intersection: a continuation ray starts at the hit point offset by ``scene.ray_epsilon`` (1e-5 x
the scene's size) along the geometric normal on the side it leaves, and ignores the triangle it
leaves from.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.accel import closest_hit
from jaxpt.camera import generate_rays
from jaxpt.materials import lambertian_sample
from jaxpt.sampling import CAMERA_STREAM, stream_uniforms

UNBOUNDED_SEGMENT_CAP = 1024
RR_MAX_PROBABILITY = 0.95


class PathState(NamedTuple):
    """Per-lane state; every field has leading axis ``L``."""

    origin: jax.Array      # (L, 3) ray origin
    direction: jax.Array   # (L, 3) unit ray direction
    throughput: jax.Array  # (L, 3) path weight so far (camera weight 1)
    radiance: jax.Array    # (L, 3) radiance gathered so far
    depth: jax.Array       # (L,) int32 segments traced so far
    skip: jax.Array        # (L,) int32 triangle the ray leaves from (-1: none)
    alive: jax.Array       # (L,) bool the ray is still to be traced
    key: jax.Array         # (L, 2) uint32 the sample's key


class Vertex(NamedTuple):
    """What one bounce did, for the adjoint: per lane."""

    emission: jax.Array    # (L, 3) emitted radiance seen at this vertex (0 on back faces / misses)
    emitted: jax.Array     # (L, 3) radiance added at this vertex (throughput x emission)
    material: jax.Array    # (L,) int32 material of the vertex
    albedo: jax.Array      # (L, 3) that material's albedo
    scattered: jax.Array   # (L,) bool the path continues from this vertex
    inv_q: jax.Array       # (L,) 1/q of the roulette at this vertex (1 without roulette)
    throughput_in: jax.Array  # (L, 3) throughput arriving at the vertex


def segment_limit(max_depth: int) -> int:
    """The largest number of segments a path may have."""
    return UNBOUNDED_SEGMENT_CAP if max_depth < 0 else max_depth


def start_paths(scene, keys: jax.Array, pixel: jax.Array, alive: jax.Array) -> PathState:
    """Camera paths for sample keys (L, 2) at flat pixel indices (L,); ``alive`` (L,) bool."""
    xi = stream_uniforms(keys, CAMERA_STREAM, 4)
    origin, direction = generate_rays(scene.camera, pixel, xi)
    n = pixel.shape[0]
    return PathState(
        origin=origin, direction=direction,
        throughput=jnp.ones((n, 3), jnp.float32), radiance=jnp.zeros((n, 3), jnp.float32),
        depth=jnp.zeros((n,), jnp.int32), skip=jnp.full((n,), -1, jnp.int32),
        alive=alive, key=keys,
    )


def bounce(scene, st: PathState, max_depth: int, rr_depth: int) -> tuple[PathState, Vertex]:
    """Trace one segment for every alive lane, add emission, then sample the next direction."""
    limit = segment_limit(max_depth)
    hit = closest_hit(scene.accel, st.origin, st.direction,
                      jnp.full(st.depth.shape, jnp.inf, jnp.float32), st.skip)
    tri = jnp.maximum(hit.tri, 0)
    n = scene.normals[tri]
    cos_in = -jnp.sum(st.direction * n, axis=-1)
    front = st.alive & (hit.tri >= 0) & (cos_in > 0.0)
    depth = st.depth + st.alive.astype(jnp.int32)
    emission = jnp.where(front[:, None], scene.emission[tri], 0.0)
    emitted = st.throughput * emission
    radiance = st.radiance + emitted

    material = scene.tri_material[tri]
    albedo = scene.albedo[material]
    u = stream_uniforms(st.key, depth, 3)
    wi = -st.direction
    wo, weight, _ = lambertian_sample(albedo, n, wi, u[:, :2])
    throughput = st.throughput * weight
    roulette = depth >= rr_depth
    q = jnp.minimum(jnp.max(jax.lax.stop_gradient(throughput), axis=-1), RR_MAX_PROBABILITY)
    survive = jnp.where(roulette, u[:, 2] < q, True)
    inv_q = jnp.where(roulette & (q > 0.0), 1.0 / jnp.where(q > 0.0, q, 1.0), 1.0)
    throughput = throughput * inv_q[:, None]
    nonzero = jnp.max(jax.lax.stop_gradient(throughput), axis=-1) > 0.0
    scattered = front & (depth < limit) & survive & nonzero

    position = st.origin + hit.t[:, None] * st.direction
    origin = position + scene.ray_epsilon * n
    new = PathState(
        origin=jnp.where(scattered[:, None], origin, st.origin),
        direction=jnp.where(scattered[:, None], wo, st.direction),
        throughput=jnp.where(scattered[:, None], throughput, st.throughput),
        radiance=radiance, depth=depth, skip=jnp.where(scattered, hit.tri, st.skip),
        alive=scattered, key=st.key,
    )
    return new, Vertex(emission, emitted, material, albedo, scattered, inv_q, st.throughput)
