"""Random streams and sample warps (device side, batched over a leading axis).

Every sample has a ``jax.random`` key derived by ``fold_in``: per batch, per pixel and per sample
(:func:`sample_key`). Inside a sample, stream ``k`` (0 = camera, k >= 1 = the k-th path vertex) gives
its numbers by counter-based hashing of (key, stream, index) (:func:`stream_uniforms`): two rounds of
the murmur3 finaliser per stream and one per number, about 5x cheaper on XLA:CPU than a threefry
``fold_in`` + ``uniform`` per vertex, which dominated the cost of a bounce. A path's random numbers
depend only on (seed, batch, pixel, sample, vertex) -- never on how the work is scheduled.
Uniforms have 24 random bits, in [0, 1).

Stratified sampling (``sampler="stratified"``, the default): within a batch of ``n`` samples per
pixel, sample ``j`` jitters its film position inside stratum ``j`` of an ``nx x ny = n`` grid over the
pixel (``nx`` the largest power of two that divides ``n`` and is at most ``sqrt(n)``: square for
``n = 4^k``, ``nx x 2 nx`` for ``n = 2 4^k``), and its first bounce direction inside stratum ``pi(j)`` of the BSDF sample square, where
``pi`` is a pseudo-random permutation of ``[0, n)`` drawn per pixel and batch
(:func:`permute_index`). Each sample is still uniformly distributed, so every batch mean stays
unbiased and batches stay independent: the batch standard errors remain valid and simply get
smaller. (A cyclic shift ``j + c`` in place of ``pi`` ties film rows to bounce rows: for a pixel on
a silhouette edge the batch spread then grew with ``n``, to 6x that of independent samples at
1024 spp.) ``sampler="independent"`` uses plain uniforms.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int, UInt32

# stream numbers inside one sample's key: 0 = camera, k >= 1 = k-th path vertex
CAMERA_STREAM = 0


def seed_key(seed: int | Int[Array, ""]) -> UInt32[Array, " 2"]:
    """The root key of a render with integer ``seed``."""
    return jax.random.PRNGKey(seed)


def batch_keys(root: UInt32[Array, " 2"], batches: Int[Array, " G"]) -> UInt32[Array, "G 2"]:
    """Keys (G, 2) of batches ``batches`` (G,) int32: ``fold_in(root, batch)``."""
    return jax.vmap(lambda b: jax.random.fold_in(root, b))(batches)


def sample_key_in_batch(keys_of_batch: UInt32[Array, "R 2"], pixel: Int[Array, " R"], sample: Int[Array, " R"]
                        ) -> UInt32[Array, "R 2"]:
    """Keys (R, 2) of samples ``sample`` of pixels ``pixel`` given their batches' keys (R, 2)."""
    return jax.vmap(lambda k, p, s: jax.random.fold_in(jax.random.fold_in(k, p), s))(keys_of_batch, pixel, sample)


def sample_keys_and_strata(keys_of_batch: UInt32[Array, "R 2"], pixel: Int[Array, " R"], sample: Int[Array, " R"],
                           n: Int[Array, ""] | int) -> tuple[UInt32[Array, "R 2"], Int[Array, " R"]]:
    """Sample keys (R, 2) as :func:`sample_key_in_batch`, and the first-bounce stratum of each
    sample, ``pi(sample)`` (R,) int32 in [0, n), where ``pi`` is the :func:`permute_index`
    permutation keyed by the pixel's key (the same for all samples of a pixel in a batch); ``n``
    may be traced."""
    def one(k, p, s):
        kp = jax.random.fold_in(k, p)
        return jax.random.fold_in(kp, s), kp[1]

    keys, pixel_word = jax.vmap(one)(keys_of_batch, pixel, sample)
    return keys, permute_index(sample, n, pixel_word)


def _permute_round(x: jax.Array, seed: jax.Array, bits: jax.Array | int) -> jax.Array:
    """One keyed bijection of ``[0, 2**bits)`` (uint32): xor, odd multiply, xorshift, add, odd
    multiply, xorshift, all modulo ``2**bits`` (each step is invertible there). ``bits`` may be
    traced."""
    bits = jnp.asarray(bits, jnp.uint32)
    mask = (jnp.uint32(1) << bits) - jnp.uint32(1)
    m1 = _fmix32(seed ^ jnp.uint32(0x68E31DA4)) | jnp.uint32(1)
    m2 = _fmix32(seed ^ jnp.uint32(0xB5297A4D)) | jnp.uint32(1)
    a = _fmix32(seed ^ jnp.uint32(0x1B56C4E9))
    x = (x ^ (seed & mask)) & mask
    x = (x * m1) & mask
    x = x ^ (x >> jnp.maximum(jnp.uint32(1), bits // 2))
    x = (x + a) & mask
    x = (x * m2) & mask
    return x ^ (x >> jnp.maximum(jnp.uint32(1), (bits + 2) // 3))


def permute_index(i: jax.Array, n: jax.Array | int, seed: jax.Array) -> jax.Array:
    """``pi_seed(i)`` (R,) int32: a pseudo-random permutation of ``[0, n)`` chosen by ``seed`` (R,)
    uint32, applied to ``i`` (R,) in [0, n). A keyed bijection of the next power of two
    (:func:`_permute_round`), restricted to ``[0, n)`` by cycle walking (applied again while the
    result is ``>= n``: fewer than 2 rounds on average), so it is exactly a permutation. ``n``
    may be traced (a () int32; ``n <= 1`` gives zeros)."""
    i = jnp.asarray(i)
    if isinstance(n, int) and n <= 1:
        return jnp.zeros(i.shape, jnp.int32)
    n = jnp.maximum(jnp.asarray(n, jnp.int32), 1)  # n = 1: zero bits, x stays 0
    bits = jnp.uint32(32) - jax.lax.clz((n - 1).astype(jnp.uint32))  # (n - 1).bit_length()
    seed = jnp.asarray(seed, jnp.uint32)
    limit = n.astype(jnp.uint32)
    x = _permute_round(i.astype(jnp.uint32), seed, bits)
    x = jax.lax.while_loop(lambda x: jnp.any(x >= limit),
                           lambda x: jnp.where(x >= limit, _permute_round(x, seed, bits), x), x)
    return x.astype(jnp.int32)


def strata_grid(n: int) -> tuple[int, int]:
    """The (nx, ny) grid of ``n`` strata in the unit square: nx the largest power of two that
    divides n and is <= sqrt(n) (a power of two, so that a traced stratum index splits into its
    column and row by a mask and a shift; for odd n a 1 x n grid of rows)."""
    nx = 1
    while n % (2 * nx) == 0 and (2 * nx) ** 2 <= n:
        nx *= 2
    return nx, n // nx


class Strata(NamedTuple):
    """The strata of a batch of ``n`` samples per pixel (module docs): an ``nx x (n // nx)``
    grid (:func:`strata_grid`), ``nx = 2**shift``. The fields are Python ints, or () int32
    arrays where the spp is traced (one compiled program for every spp)."""

    n: jax.Array | int
    nx: jax.Array | int
    shift: jax.Array | int

    @staticmethod
    def of(n: int) -> Strata:
        """The strata of ``n`` (a Python int >= 1) samples per pixel."""
        nx = strata_grid(int(n))[0]
        return Strata(int(n), nx, nx.bit_length() - 1)

    def traced(self) -> Strata:
        """The same strata as () int32 arrays (a jit argument that does not recompile per spp)."""
        return Strata(jnp.int32(self.n), jnp.int32(self.nx), jnp.int32(self.shift))


def stratified_2d(stratum: jax.Array, strata: Strata, u: jax.Array) -> jax.Array:
    """Jitter ``u`` (R, 2) into stratum ``stratum`` (R,) of the grid of ``strata`` (one stratum:
    ``u`` unchanged). Column and row by mask and shift: an integer division by a traced count
    per lane and bounce cost 10-15 % of a Cornell box render on XLA:CPU
    (``experiments/bench_render.py``)."""
    nx, ny = strata.nx, strata.n >> strata.shift
    sx = (stratum & (nx - 1)).astype(jnp.float32)
    sy = (stratum >> strata.shift).astype(jnp.float32)
    x = (sx + u[:, 0]) / jnp.float32(nx)
    y = (sy + u[:, 1]) / jnp.float32(ny)
    # keep strictly below 1 after rounding
    one = jnp.float32(1.0 - 2.0**-24)
    return jnp.stack([jnp.minimum(x, one), jnp.minimum(y, one)], axis=-1)


def sample_key(root: jax.Array, batch: jax.Array, pixel: jax.Array, sample: jax.Array) -> jax.Array:
    """Keys (R, 2) of samples ``sample`` of pixels ``pixel`` in batch ``batch`` (each (R,) int32):
    ``fold_in(fold_in(fold_in(root, batch), pixel), sample)``."""
    return sample_key_in_batch(batch_keys(root, batch), pixel, sample)


def _fmix32(x: jax.Array) -> jax.Array:
    """murmur3's 32-bit finaliser: a bijection with full avalanche."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x85EBCA6B)
    x = x ^ (x >> 13)
    x = x * jnp.uint32(0xC2B2AE35)
    return x ^ (x >> 16)


def stream_uniforms(keys: UInt32[Array, "R 2"], stream: Int[Array, " R"] | Int[ArrayLike, ""] | int, n: int) -> Float[Array, "R n"]:
    """(R, n) uniforms in [0, 1) from stream ``stream`` of each sample key in ``keys`` (R, 2)."""
    keys = jnp.asarray(keys, jnp.uint32)
    stream = jnp.broadcast_to(jnp.asarray(stream, jnp.uint32), keys.shape[:1])
    h = _fmix32(keys[:, 0] ^ _fmix32(keys[:, 1] ^ (stream * jnp.uint32(0x9E3779B9) + jnp.uint32(0x7F4A7C15))))
    counters = (jnp.arange(1, n + 1, dtype=jnp.uint32) * jnp.uint32(0x632BE5AB))[None, :]
    bits = _fmix32(h[:, None] + counters)
    return (bits >> 8).astype(jnp.float32) * jnp.float32(2.0**-24)


def orthonormal_basis(n: Float[Array, "R 3"]) -> tuple[Float[Array, "R 3"], Float[Array, "R 3"]]:
    """Tangent frames (s, t) for unit normals ``n`` (R, 3), continuous except at one pole
    (Duff et al. 2017 construction)."""
    sign = jnp.where(n[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    s = jnp.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=-1)
    t = jnp.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=-1)
    return s, t


def square_to_cosine_hemisphere(u: Float[Array, "R 2"]) -> Float[Array, "R 3"]:
    """Local directions (R, 3), z up, with density cos(theta)/pi per steradian; ``u`` (R, 2)."""
    r = jnp.sqrt(u[:, 0])
    phi = 2.0 * jnp.pi * u[:, 1]
    z = jnp.sqrt(jnp.maximum(0.0, 1.0 - u[:, 0]))
    return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)


def cosine_hemisphere_pdf(local: Float[Array, "R 3"]) -> Float[Array, " R"]:
    """Solid-angle density of :func:`square_to_cosine_hemisphere` at local directions (R, 3)."""
    return jnp.maximum(local[:, 2], 0.0) / jnp.pi


def to_world(local: Float[Array, "R 3"], n: Float[Array, "R 3"]) -> Float[Array, "R 3"]:
    """Rotate local directions (R, 3) (z = normal) into the frame of unit normals ``n`` (R, 3)."""
    s, t = orthonormal_basis(n)
    return local[:, :1] * s + local[:, 1:2] * t + local[:, 2:3] * n
