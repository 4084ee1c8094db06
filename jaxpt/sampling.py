"""Random streams and sample warps (device side, batched over a leading axis).

Random numbers come from ``jax.random`` keys derived by ``fold_in``: per batch, per pixel and per
sample (:func:`sample_key`), then per path vertex (:func:`vertex_uniforms`), so a path's random
numbers depend only on (seed, batch, pixel, sample, vertex) -- never on how the work is scheduled.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# stream numbers inside one sample's key: 0 = camera, k >= 1 = k-th path vertex
CAMERA_STREAM = 0


def seed_key(seed: int) -> jax.Array:
    """The root key of a render with integer ``seed``."""
    return jax.random.PRNGKey(seed)


def sample_key(root: jax.Array, batch: jax.Array, pixel: jax.Array, sample: jax.Array) -> jax.Array:
    """Keys (R, 2) of samples ``sample`` of pixels ``pixel`` in batch ``batch`` (each (R,) int32)."""
    def one(b, p, s):
        return jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(root, b), p), s)

    return jax.vmap(one)(batch, pixel, sample)


def stream_uniforms(keys: jax.Array, stream: jax.Array | int, n: int) -> jax.Array:
    """(R, n) uniforms in [0, 1) from stream ``stream`` of each sample key in ``keys`` (R, 2)."""
    stream = jnp.broadcast_to(jnp.asarray(stream, jnp.uint32), keys.shape[:1])
    return jax.vmap(lambda k, s: jax.random.uniform(jax.random.fold_in(k, s), (n,)))(keys, stream)


def orthonormal_basis(n: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Tangent frames (s, t) for unit normals ``n`` (R, 3), continuous except at one pole
    (Duff et al. 2017 construction)."""
    sign = jnp.where(n[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    s = jnp.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=-1)
    t = jnp.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=-1)
    return s, t


def square_to_cosine_hemisphere(u: jax.Array) -> jax.Array:
    """Local directions (R, 3), z up, with density cos(theta)/pi per steradian; ``u`` (R, 2)."""
    r = jnp.sqrt(u[:, 0])
    phi = 2.0 * jnp.pi * u[:, 1]
    z = jnp.sqrt(jnp.maximum(0.0, 1.0 - u[:, 0]))
    return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)


def cosine_hemisphere_pdf(local: jax.Array) -> jax.Array:
    """Solid-angle density of :func:`square_to_cosine_hemisphere` at local directions (R, 3)."""
    return jnp.maximum(local[:, 2], 0.0) / jnp.pi


def to_world(local: jax.Array, n: jax.Array) -> jax.Array:
    """Rotate local directions (R, 3) (z = normal) into the frame of unit normals ``n`` (R, 3)."""
    s, t = orthonormal_basis(n)
    return local[:, :1] * s + local[:, 1:2] * t + local[:, 2:3] * n
