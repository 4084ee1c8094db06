"""One scattering vertex of a path, shared by the surface path (:mod:`jaxpt.integrators._path`), the
volume path (:mod:`jaxpt.integrators._volume_path`) and photon mapping (:mod:`jaxpt.integrators._sppm`):
what a ray hit (:class:`SurfaceHit`) and whether it scatters there (:func:`scatters_at`), the
parameters it reads, the spawned ray's origin (:func:`continuation_origin`) and Russian roulette.

Self-intersection: a continuation ray starts at the hit point offset by ``scene.ray_epsilon`` (1e-5 x
the scene's size) along the geometric normal on the side it leaves, and ignores the triangle it
leaves from.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.materials import DELTA, TWO_SIDED
from jaxpt.textures import TexelReads, hit_uv, lookup, texel_reads
from jaxpt.vector import dot3, max3

UNBOUNDED_SEGMENT_CAP = 1024


RR_MAX_PROBABILITY = 0.95


def segment_limit(max_depth: int) -> int:
    """The largest number of segments a path may have."""
    return UNBOUNDED_SEGMENT_CAP if max_depth < 0 else max_depth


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


def scatters_at(hit_tri: jax.Array, surf: SurfaceHit) -> jax.Array:
    """Which hits (L,) can scatter: a triangle was hit (``hit_tri >= 0``) on its front, or on the
    back of a two-sided surface (glass, ``two_sided`` materials). The one test of a valid vertex
    that the path tracer, the volume path and both of SPPM's passes share (each adds its depth
    bound)."""
    return (hit_tri >= 0) & ((surf.cos_in > 0.0) | surf.two_sided)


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

