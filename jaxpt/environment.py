"""Environment emitters: light arriving from infinitely far away (Mitsuba 3's ``constant`` and
``envmap``), for rays that leave the scene.

Scene file (top level, at most one)::

    "environment": {"type": "constant", "radiance": [r, g, b]}
    "environment": {"type": "envmap", "file": "sky.exr", "scale": 1.0, "to_world": <rotation>}

``envmap`` is an equirectangular (latitude-longitude) image, 2:1, linear RGB (``.exr``, ``.hdr``, ``.npy``;
``.png`` is sRGB-decoded), with Mitsuba 3's orientation and interpolation (checked against
Mitsuba 3.9.1's ``envmap.eval``):

* a world direction ``d`` is taken to the map's frame, ``l = R^T d`` (``R``: the rotation
  ``to_world``; scales and shears are refused, a translation has no effect), then ``u = atan2(l.x, -l.z) / (2 pi)`` (mod 1) and
  ``v = acos(l.y) / pi``: ``+y`` is up (the top row), the image's centre looks along ``+z``, its
  left and right edges along ``-z``, a quarter of the way from the left along ``+x``;
* the texel coordinates are ``x = u W - 1/2`` (columns at their centres, wrapping around) and
  ``y = v (H - 1)`` (the first and last rows sit exactly at the poles);
* radiance is the bilinear interpolation of the texels at ``(x, y)``, times ``scale``.

Sampling (next-event estimation and MIS): the map is cut into the ``(H - 1) W`` cells between
texel centres. A cell is chosen with probability proportional to the mean of its four corners'
channel-mean radiance times the mean of ``sin(theta)`` over it (exact), then ``(x, y)`` uniform in
it, so the solid-angle density is ``P(cell) W (H - 1) / (2 pi^2 sin(theta))``: piecewise constant
in ``(u, v)`` and positive wherever the radiance is. Cell probabilities are the differences of the
float32 cdf itself, and the sampler reports :func:`direction_pdf` of the direction it returns, so
the sampler, its density and the MIS weights of BSDF-sampled rays all agree. ``constant`` samples the uniform
sphere (density ``1 / (4 pi)``).

Light selection: a light sample picks the environment with probability ``select`` (1 without
emissive triangles, else 1/2), the emissive triangles otherwise.

Host side: :func:`parse_environment`, :func:`build_environment` (numpy). Device side:
:func:`radiance_at`, :func:`sample_direction`, :func:`direction_pdf` (jax, batched over (L, 3)).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpt.errors import SceneError
from jaxpt.vector import dot3

ENVIRONMENT_TYPES = ("constant", "envmap")
_KEYS = {"constant": {"type", "radiance"}, "envmap": {"type", "file", "scale", "to_world"}}


@dataclass(frozen=True)
class EnvironmentSpec:
    """A validated environment emitter (host side): ``type`` of :data:`ENVIRONMENT_TYPES`;
    ``radiance`` (3,) for ``constant``; ``texels`` (H, W, 3) float32 linear RGB with ``scale``
    applied and ``rotation`` (3, 3) (map frame to world; ``None``: identity) for ``envmap``."""

    type: str
    radiance: tuple[float, float, float] = (0.0, 0.0, 0.0)
    texels: np.ndarray | None = None
    rotation: np.ndarray | None = None


def _is_rotation(r: np.ndarray) -> bool:
    """``r`` is a (3, 3) proper rotation (orthonormal, determinant +1) to 1e-6."""
    return r.shape == (3, 3) and bool(np.allclose(r @ r.T, np.eye(3), atol=1e-6)) and bool(np.linalg.det(r) > 0)


def _rotation(value: Any, where: str) -> np.ndarray:
    from jaxpt.transforms import parse_to_world

    m = parse_to_world(value, where)
    r = m[:3, :3]  # a translation moves no direction: it has no effect (as in Mitsuba)
    if not _is_rotation(r):
        raise SceneError(f"{where}: an environment's to_world must be a rotation (no scale, shear or mirror; "
                         "a translation is allowed and has no effect: directions only rotate)")
    return r


def envmap_texels(image: np.ndarray, where: str) -> np.ndarray:
    """Validate an equirectangular image ``(H, W, 3)``: 2:1, at least 4 x 2, finite, >= 0."""
    img = np.asarray(image, np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise SceneError(f"{where}: expected an (H, W, 3) RGB image, got shape {img.shape}")
    h, w = img.shape[:2]
    if w != 2 * h or h < 2:
        raise SceneError(f"{where}: an equirectangular envmap must be 2:1 (width = 2 x height) and at least "
                         f"4 x 2 texels, got {w} x {h}")
    if not np.all(np.isfinite(img)) or np.any(img < 0):
        raise SceneError(f"{where}: texels must be finite and >= 0")
    return img


def parse_environment(value: Any, base_dir: Path, src: str) -> EnvironmentSpec:
    """Validate the scene file's ``"environment"`` object (see the module docs)."""
    from jaxpt.io import ImageFileError, load_image
    from jaxpt.scene.fields import check_fields, read_number, read_vector

    where = "environment"
    if not isinstance(value, dict):
        raise SceneError(f"{src}: {where}: expected an object with a 'type' ({', '.join(ENVIRONMENT_TYPES)})")
    kind = value.get("type")
    if kind not in ENVIRONMENT_TYPES:
        raise SceneError(f"{src}: {where}.type: unknown environment emitter {kind!r}; "
                         f"supported: {', '.join(ENVIRONMENT_TYPES)}")
    check_fields(value, _KEYS[kind], src, where, required=("radiance",) if kind == "constant" else ("file",))
    if kind == "constant":
        return EnvironmentSpec("constant", tuple(read_vector(value["radiance"], 3, src, f"{where}.radiance", lo=0.0)))
    if not isinstance(value["file"], str):
        raise SceneError(f"{src}: {where}.file: expected a path string, got {value['file']!r}")
    path = base_dir / value["file"]
    if not path.is_file():
        raise SceneError(f"{src}: {where}.file: envmap not found: {path}")
    try:
        image = load_image(path)
    except (ImageFileError, OSError, ValueError) as exc:  # unreadable or unsupported: say which file and why
        raise SceneError(f"{src}: {where}.file: cannot read the envmap: {exc}") from None
    scale = read_number(value.get("scale", 1.0), src, f"{where}.scale")
    if scale < 0:
        raise SceneError(f"{src}: {where}.scale: must be >= 0, got {scale}")
    texels = envmap_texels(image, f"{src}: {where}.file ({path.name})") * np.float32(scale)
    rotation = _rotation(value["to_world"], f"{src}: {where}.to_world") if "to_world" in value else np.eye(3)
    return EnvironmentSpec("envmap", texels=texels, rotation=rotation)


class Environment(eqx.Module):
    """The environment emitter of a scene (device pytree); ``kind`` (static) is ``"none"``,
    ``"constant"`` or ``"envmap"``.

      radiance   (3,) constant radiance (``constant``)
      texels     (H, W, 3) the map, scale applied (``envmap``; a (2, 4, 3) zero map otherwise)
      to_world   (3, 3) rotation map frame -> world
      cell_prob  (C,) probability of each of the C = (H - 1) W cells; cell_cdf (C,) its cumulative sum
      select     () probability that a light sample picks the environment (0 for ``none``)
      center, radius  (3,), () a sphere around the scene (photons from the environment start on
                 a disk of this radius outside it; world units)
    """

    radiance: jax.Array
    texels: jax.Array
    to_world: jax.Array
    cell_prob: jax.Array
    cell_cdf: jax.Array
    select: jax.Array
    center: jax.Array
    radius: jax.Array
    kind: str = eqx.field(static=True, default="none")


def cell_distribution(texels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """HOST: the float32 ``(cdf, probabilities)`` over the (H - 1) W cells of a map (module docs)."""
    h = texels.shape[0]
    lum = texels.astype(np.float64).mean(axis=2)
    corners = 0.25 * (lum[:-1] + lum[1:] + np.roll(lum[:-1], -1, axis=1) + np.roll(lum[1:], -1, axis=1))
    theta = np.pi * np.arange(h) / (h - 1)
    mean_sin = (np.cos(theta[:-1]) - np.cos(theta[1:]))[:, None]  # x (H - 1) / pi: a common factor
    weight = (corners * mean_sin).reshape(-1)
    total = weight.sum()
    if not total > 0:  # a black map: uniform cells (nothing is emitted, any valid density will do)
        weight = np.ones_like(weight)
        total = weight.sum()
    cdf = np.cumsum(weight / total).astype(np.float32)
    cdf[-1] = 1.0
    prob = np.diff(cdf, prepend=np.float32(0.0))  # what sampling with this cdf actually gives
    return cdf, prob


def build_environment(spec: EnvironmentSpec | None, has_triangle_lights: bool,
                      bounds: tuple[np.ndarray, np.ndarray] | None = None) -> Environment:
    """HOST: the device :class:`Environment` of a spec (``None``: no environment); ``bounds``: the
    scene's bounding box ``(lo (3,), hi (3,))`` (default the unit cube around the origin)."""
    kind = "none" if spec is None else spec.type
    texels = np.zeros((2, 4, 3), np.float32)
    rotation = np.eye(3)
    if kind == "envmap":  # validated again: a spec may come from Python rather than a scene file
        texels = envmap_texels(spec.texels, "environment")
        if spec.rotation is not None:
            rotation = np.asarray(spec.rotation, np.float64)
            if not _is_rotation(rotation):
                raise SceneError("environment: rotation must be a (3, 3) rotation matrix")
    cdf, prob = cell_distribution(texels if kind == "envmap" else np.ones((2, 4, 3), np.float32))
    select = 0.0 if kind == "none" else (0.5 if has_triangle_lights else 1.0)
    radiance = np.asarray(spec.radiance if kind == "constant" else (0.0, 0.0, 0.0), np.float32)
    lo, hi = (np.full(3, -1.0), np.full(3, 1.0)) if bounds is None else (np.asarray(b, np.float64) for b in bounds)
    center = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo)) * 1.001 + 1e-6 * max(1.0, float(np.abs(center).max()))
    return Environment(jnp.asarray(radiance), jnp.asarray(texels), jnp.asarray(rotation, jnp.float32),
                       jnp.asarray(prob), jnp.asarray(cdf), jnp.float32(select),
                       jnp.asarray(center, jnp.float32), jnp.float32(radius), kind)


# ----------------------------------------------------------------------------------------------
# device side


def _map_coords(env: Environment, d: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Continuous texel coordinates ``(x in [0, W), y in [0, H - 1])`` and ``sin(theta)`` of world
    directions ``d`` (L, 3)."""
    h, w = env.texels.shape[:2]
    local = d @ env.to_world  # R^T d for each row
    u = jnp.arctan2(local[:, 0], -local[:, 2]) / (2.0 * jnp.pi)
    sin_t = jnp.sqrt(local[:, 0] ** 2 + local[:, 2] ** 2)  # accurate near the poles, unlike acos
    v = jnp.arctan2(sin_t, local[:, 1]) / jnp.pi
    x = jnp.mod(u * w - 0.5, w)
    return x, v * (h - 1), sin_t


def radiance_at(env: Environment, d: jax.Array) -> jax.Array:
    """Radiance (L, 3) arriving from world directions ``d`` (L, 3) (unit)."""
    n = d.shape[0]
    if env.kind == "none":
        return jnp.zeros((n, 3), jnp.float32)
    if env.kind == "constant":
        return jnp.broadcast_to(env.radiance, (n, 3))
    h, w = env.texels.shape[:2]
    x, y, _ = _map_coords(env, d)
    i0 = jnp.minimum(jnp.floor(x).astype(jnp.int32), w - 1)
    j0 = jnp.minimum(jnp.floor(y).astype(jnp.int32), h - 2)
    fx, fy = (x - i0.astype(jnp.float32))[:, None], (y - j0.astype(jnp.float32))[:, None]
    i1 = (i0 + 1) % w
    t = env.texels
    top = (1.0 - fx) * t[j0, i0] + fx * t[j0, i1]
    bottom = (1.0 - fx) * t[j0 + 1, i0] + fx * t[j0 + 1, i1]
    return (1.0 - fy) * top + fy * bottom


def _cell_density(env: Environment, prob: jax.Array, sin_t: jax.Array) -> jax.Array:
    h, w = env.texels.shape[:2]
    ok = sin_t > 0.0
    return jnp.where(ok, prob * (w * (h - 1)) / (2.0 * jnp.pi**2 * jnp.where(ok, sin_t, 1.0)), 0.0)


def direction_pdf(env: Environment, d: jax.Array) -> jax.Array:
    """Solid-angle density (L,) of :func:`sample_direction` producing world directions ``d``."""
    n = d.shape[0]
    if env.kind == "none":
        return jnp.zeros((n,), jnp.float32)
    if env.kind == "constant":
        return jnp.full((n,), 1.0 / (4.0 * jnp.pi), jnp.float32)
    h, w = env.texels.shape[:2]
    x, y, sin_t = _map_coords(env, d)
    i = jnp.minimum(jnp.floor(x).astype(jnp.int32), w - 1)
    j = jnp.minimum(jnp.floor(y).astype(jnp.int32), h - 2)
    return _cell_density(env, env.cell_prob[j * w + i], sin_t)


def sample_direction(env: Environment, u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World directions (L, 3) from uniforms ``u`` (L, 3) in [0, 1), and their solid-angle
    density (L,)."""
    if env.kind == "constant":
        z = 1.0 - 2.0 * u[:, 0]
        r = jnp.sqrt(jnp.maximum(1.0 - z * z, 0.0))
        phi = 2.0 * jnp.pi * u[:, 1]
        d = jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=1)
        return d, jnp.full(z.shape, 1.0 / (4.0 * jnp.pi), jnp.float32)
    h, w = env.texels.shape[:2]
    cells = env.cell_cdf.shape[0]
    k = jnp.minimum(jnp.searchsorted(env.cell_cdf, u[:, 0], side="right"), cells - 1)
    j, i = k // w, k % w
    x = jnp.mod(i.astype(jnp.float32) + u[:, 1] + 0.5, w)  # the texel-centre column i + u1 as a map coordinate u W
    v = (j.astype(jnp.float32) + u[:, 2]) / (h - 1)
    theta, phi = jnp.pi * v, 2.0 * jnp.pi * x / w
    sin_t = jnp.sin(theta)
    local = jnp.stack([sin_t * jnp.sin(phi), jnp.cos(theta), -sin_t * jnp.cos(phi)], axis=1)
    d = local @ env.to_world.T
    d = d / jnp.sqrt(dot3(d, d))[:, None]
    # the density of the direction returned, by the same function MIS uses for BSDF-sampled rays
    return d, direction_pdf(env, d)


def emits(spec: EnvironmentSpec | None) -> bool:
    """HOST: whether a spec emits anything (a zero constant or black map does not)."""
    if spec is None:
        return False
    values = np.asarray(spec.radiance) if spec.type == "constant" else spec.texels
    return bool(np.any(values > 0))
