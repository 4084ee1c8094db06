"""Albedo textures: bitmaps on meshes with texture coordinates, bilinear lookup, one texel table.

Conventions (Mitsuba 3's ``bitmap`` texture, measured with Mitsuba 3.9.1):

- An image is ``(H, W, 3)`` linear RGB, row 0 = top. PNG/JPEG files are 8-bit sRGB and are decoded
  to linear (Mitsuba's ``raw`` false; ``"raw": true`` keeps the stored values); EXR and ``.npy``
  are linear.
- Texture coordinates ``(u, v)`` are Mitsuba's *surface* uv: ``v`` grows DOWN the image. The texel
  position is ``x = u W - 1/2``, ``y = v H - 1/2`` (texel centres at half-integers), filtered
  bilinearly; ``wrap`` ``"repeat"`` (default) tiles the image, ``"clamp"`` repeats its edge texels.
- Mitsuba's loaders define the surface uv per format, and jaxpt reads them the same way
  (:func:`jaxpt.mesh_io.read_mesh_uv`): OBJ ``vt`` and glTF ``TEXCOORD_0`` put the image's bottom
  row at ``vt`` v = 0 (OpenGL), so ``v = 1 - vt.v``; PLY ``s, t`` / ``u, v`` are used as stored;
  the built-in ``rectangle`` has ``uv = ((x + 1) / 2, (y + 1) / 2)``.

The albedos of a scene are read from one joint table ``[albedo (M, 3); texels (T, 3)]``: a
constant material is a 1x1 texture whose single row is its ``albedo`` row; a textured one owns
``H W`` rows of ``texels`` in row-major order. ``mat_texture`` ``(M, 4)`` int32 holds ``(offset,
width, height, wrap)`` per material (:func:`pack_textures`). Every lookup reads at most 4 rows with
bilinear weights that do not depend on the table (:class:`TexelReads`), so the albedo is linear in
the rows read and the path-replay adjoint scatters ``weight x d/d albedo`` to them: exact gradients
w.r.t. every texel, in memory of one gradient table per batch.

HOST (numpy): :func:`load_texture`, :func:`parse_texture`, :func:`pack_textures`.
DEVICE (jax): :func:`hit_uv`, :func:`texel_reads`, :func:`lookup`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxpt.errors import SceneError, check_keys

WRAP_MODES = ("repeat", "clamp")  # index = the wrap id in ``mat_texture``
TEXTURE_FORMATS = (".png", ".jpg", ".jpeg", ".exr", ".npy")
_TEXTURE_KEYS = {"texture", "wrap", "raw"}


# ----------------------------------------------------------------------------------------------
# HOST: files and validation


@dataclass(frozen=True, eq=False)
class Texture:
    """A bitmap albedo: ``image`` ``(H, W, 3)`` float32 linear RGB in [0, 1] (row 0 = top),
    ``wrap`` one of :data:`WRAP_MODES`, ``source`` the file (or ``"<array>"``)."""

    image: np.ndarray
    wrap: str = "repeat"
    source: str = "<array>"

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.image.shape[0]), int(self.image.shape[1])


@dataclass(frozen=True)
class VertexColors:
    """A per-vertex-colour albedo: each vertex of the material's meshes carries a linear RGB albedo
    (:attr:`jaxpt.MeshSpec.colors`; from PLY ``red, green, blue`` vertex properties), interpolated
    with the hit's barycentrics. ``raw``: 8-bit PLY colours are used as stored / 255 instead of
    sRGB-decoded."""

    raw: bool = False


#: ``mat_texture``'s wrap id of a per-vertex-colour material (after the bitmaps' :data:`WRAP_MODES`).
VERTEX_COLORS_ID = len(WRAP_MODES)


def load_texture(path: str | Path, *, raw: bool = False) -> np.ndarray:
    """Read an image file as a linear ``(H, W, 3)`` float32 array: PNG/JPEG sRGB-decoded (``raw``:
    as stored, divided by 255), EXR and ``.npy`` as stored. Raises ``ValueError`` with the reason."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in TEXTURE_FORMATS:
        raise ValueError(f"unknown texture format {ext or '(no extension)'!r}; use {', '.join(TEXTURE_FORMATS)}")
    if not path.is_file():
        raise ValueError(f"texture file not found: {path}")
    if ext in (".png", ".jpg", ".jpeg"):
        from PIL import Image, UnidentifiedImageError

        from jaxpt.io import srgb_decode

        try:
            with Image.open(path) as im:
                if im.mode not in ("1", "L", "LA", "P", "RGB", "RGBA", "CMYK", "YCbCr"):
                    raise ValueError(f"texture {path}: image mode {im.mode!r} (not 8 bits per channel) is not "
                                     "supported: save it as 8-bit sRGB PNG/JPEG, or as linear EXR / .npy")
                img = np.asarray(im.convert("RGB"), np.float32) / 255.0
        except (UnidentifiedImageError, OSError) as exc:
            raise ValueError(f"cannot read texture {path}: {exc}") from None
        return img if raw else srgb_decode(img).astype(np.float32)
    from jaxpt.io import load_image

    try:
        img = np.asarray(load_image(path), np.float32)
    except Exception as exc:  # noqa: BLE001 -- any reader failure is a bad file
        raise ValueError(f"cannot read texture {path}: {exc}") from None
    return img


def checked_image(image: Any, where: str, radiance: bool = False) -> np.ndarray:
    """Validate a texture image: ``(H, W, 3)`` (or ``(H, W)``: grey), non-empty, finite, in [0, 1]
    (``radiance``: >= 0); returns it as float32. Raises :class:`SceneError` prefixed with ``where``."""
    img = np.asarray(image, np.float32)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise SceneError(f"{where}: a texture must be an (H, W, 3) image, got shape {img.shape}")
    if img.shape[0] == 0 or img.shape[1] == 0:
        raise SceneError(f"{where}: the texture image is empty (size {img.shape[1]}x{img.shape[0]})")
    bad = ~np.isfinite(img)
    if bad.any():
        raise SceneError(f"{where}: {int(bad.any(axis=2).sum())} texel(s) are not finite")
    if radiance and img.min() < 0.0:
        raise SceneError(f"{where}: radiance texels must be >= 0, found {img.min():.4g}")
    if not radiance and (img.min() < 0.0 or img.max() > 1.0):
        raise SceneError(f"{where}: albedo texels must lie in [0, 1], found [{img.min():.4g}, {img.max():.4g}]")
    return np.ascontiguousarray(img)


def check_wrap(wrap: Any, where: str) -> str:
    if wrap not in WRAP_MODES:
        raise SceneError(f"{where}: unknown wrap mode {wrap!r}; supported: {', '.join(WRAP_MODES)}")
    return str(wrap)


def parse_texture(value: Any, base_dir: Path, where: str, radiance: bool = False) -> Texture:
    """A texture from the scene file's ``{"texture": file, "wrap": "repeat"|"clamp", "raw": bool}``,
    a :class:`Texture`, or an image array (``(H, W, 3)``). Raises :class:`SceneError` naming
    ``where`` (``"scene.json: materials.back.albedo"``). ``radiance``: an emission texture, texels
    >= 0, with an optional ``"scale"`` (default 1) multiplying the image."""
    if isinstance(value, Texture):
        return Texture(checked_image(value.image, where, radiance), check_wrap(value.wrap, f"{where}.wrap"),
                       value.source)
    if isinstance(value, (np.ndarray, jax.Array)):
        return Texture(checked_image(np.asarray(value), where, radiance))
    if not isinstance(value, dict):
        raise SceneError(f"{where}: expected 3 numbers or a texture object, got {type(value).__name__}")
    check_keys(value, _TEXTURE_KEYS | ({"scale"} if radiance else set()), where, required=("texture",))
    scale = value.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (np.isfinite(scale) and scale >= 0):
        raise SceneError(f"{where}.scale: expected a finite number >= 0, got {scale!r}")
    if not isinstance(value.get("texture"), str):
        raise SceneError(f"{where}.texture: expected an image file name, got {value.get('texture')!r}")
    raw = value.get("raw", False)
    if not isinstance(raw, bool):
        raise SceneError(f"{where}.raw: expected true or false, got {raw!r}")
    wrap = check_wrap(value.get("wrap", "repeat"), f"{where}.wrap")
    path = base_dir / value["texture"]
    try:
        image = load_texture(path, raw=raw)
    except ValueError as exc:
        raise SceneError(f"{where}.texture: {exc}") from None
    image = checked_image(image, f"{where}.texture ({path})", radiance) * np.float32(scale)
    return Texture(image.astype(np.float32), wrap, str(path))


def is_texture_value(value: Any) -> bool:
    """Whether a material's ``albedo`` value is a texture (object, :class:`Texture` or an image
    array) or per-vertex colours (``"vertex_colors"``, :class:`VertexColors`)."""
    if isinstance(value, (dict, Texture, VertexColors)) or (isinstance(value, str) and value == "vertex_colors"):
        return True
    return isinstance(value, (np.ndarray, jax.Array)) and np.ndim(value) >= 2


def parse_albedo_map(value: Any, base_dir: Path, where: str) -> Texture | VertexColors:
    """A bitmap (:func:`parse_texture`) or per-vertex colours: ``"vertex_colors"``,
    ``{"vertex_colors": true, "raw": false}`` or a :class:`VertexColors`."""
    if isinstance(value, str) and value == "vertex_colors":
        return VertexColors()
    if isinstance(value, VertexColors):
        return value
    if isinstance(value, dict) and "vertex_colors" in value:
        check_keys(value, {"vertex_colors", "raw"}, where)
        if value["vertex_colors"] is not True:
            raise SceneError(f"{where}.vertex_colors: expected true, got {value['vertex_colors']!r}")
        raw = value.get("raw", False)
        if not isinstance(raw, bool):
            raise SceneError(f"{where}.raw: expected true or false, got {raw!r}")
        return VertexColors(raw)
    return parse_texture(value, base_dir, where)


def pack_textures(textures: list[Texture | VertexColors | None], colors: dict[int, np.ndarray] | None = None
                  ) -> tuple[np.ndarray, np.ndarray, tuple[TextureSlot | None, ...]]:
    """HOST: the texel table of ``M`` materials, ``textures[m]`` ``None`` for a constant albedo.

    Returns ``(texels (T, 3) float32, mat_texture (M, 4) int32, slots)``: the textured materials'
    texels in row-major order one after the other (T = 1, a dummy row, when none is textured);
    ``mat_texture[m] = (offset, width, height, wrap id)`` where ``offset`` indexes the joint table
    ``[albedo (M, 3); texels (T, 3)]``: ``m`` itself (a 1x1 texture: the constant row) for a
    constant material, ``M + start`` for a textured one; ``slots[m]`` the :class:`TextureSlot`.
    A :class:`VertexColors` material owns the rows ``colors[m]`` ``(V_m, 3)`` (the vertices of its
    meshes, in mesh order), with width ``V_m``, height 1 and wrap id :data:`VERTEX_COLORS_ID`."""
    num_mat = len(textures)
    rows, info, slots = [], [], []
    start = 0
    for m, tex in enumerate(textures):
        if tex is None:
            info.append((m, 1, 1, 0))
            slots.append(None)
            continue
        if isinstance(tex, VertexColors):
            image = np.asarray((colors or {})[m], np.float32).reshape(1, -1, 3)
            wrap, source = VERTEX, "vertex colours"
        else:
            image, wrap, source = tex.image, tex.wrap, tex.source
        h, w = image.shape[:2]
        rows.append(image.reshape(-1, 3))
        info.append((num_mat + start, w, h, VERTEX_COLORS_ID if wrap == VERTEX else WRAP_MODES.index(wrap)))
        slots.append(TextureSlot(start, h, w, wrap, source))
        start += h * w
    texels = np.concatenate(rows) if rows else np.zeros((1, 3), np.float32)
    return texels.astype(np.float32), np.asarray(info, np.int32).reshape(num_mat, 4), tuple(slots)


#: :attr:`TextureSlot.wrap` of per-vertex colours.
VERTEX = "vertex"


class TextureSlot(NamedTuple):
    """Where a material's texture sits in the texel table: rows ``start .. start + height width``
    (row-major, row 0 = top), its wrap mode and source file (static scene metadata). Per-vertex
    colours: height 1, width the vertex count, wrap :data:`VERTEX`."""

    start: int
    height: int
    width: int
    wrap: str
    source: str

    @property
    def size(self) -> int:
        return self.height * self.width


# ----------------------------------------------------------------------------------------------
# DEVICE: lookups


def hit_uv(tri_uv: jax.Array, tri: jax.Array, b1: jax.Array, b2: jax.Array) -> jax.Array:
    """Surface uv ``(L, 2)`` at barycentrics ``b1, b2`` (of vertices 1 and 2) of triangles ``tri``
    (L,); ``tri_uv`` ``(N, 3, 2)`` holds the uv of each triangle's corners."""
    c = tri_uv[tri]
    return (1.0 - b1 - b2)[:, None] * c[:, 0] + b1[:, None] * c[:, 1] + b2[:, None] * c[:, 2]


class TexelReads(NamedTuple):
    """The rows of the texel table one lookup per lane reads: ``index`` (L, K) int32 and bilinear
    ``weight`` (L, K) float32 (K = 1 without textures in the scene, else 4); the albedo is
    ``sum_k weight_k texels[index_k]``."""

    index: jax.Array
    weight: jax.Array


def _wrap_index(i: jax.Array, n: jax.Array, repeat: jax.Array) -> jax.Array:
    return jnp.where(repeat, jnp.mod(i, n), jnp.clip(i, 0, n - 1))


def texel_reads(mat_texture: jax.Array, material: jax.Array, uv: jax.Array | None,
                corners: jax.Array | None = None, b1: jax.Array | None = None,
                b2: jax.Array | None = None) -> TexelReads:
    """The :class:`TexelReads` of materials ``material`` (L,) at surface ``uv`` (L, 2); ``uv=None``
    when the scene has no textures (one read of weight 1: the constant row). ``corners`` (L, 3)
    int32: for per-vertex-colour materials, the rows of the hit triangle's corners (relative to
    the material's first row), read with the barycentric weights ``(1 - b1 - b2, b1, b2)``."""
    info = mat_texture[material]
    offset = info[:, 0]
    if uv is None:
        return TexelReads(offset[:, None], jnp.ones(offset.shape + (1,), jnp.float32))
    bitmap = _bilinear_reads(info, uv)
    if corners is None:
        return bitmap
    vertex = (info[:, 3] == VERTEX_COLORS_ID)[:, None]
    index = jnp.concatenate([offset[:, None] + corners, offset[:, None]], axis=1)
    weight = jnp.stack([1.0 - b1 - b2, b1, b2, jnp.zeros_like(b1)], axis=1)
    return TexelReads(jnp.where(vertex, index, bitmap.index), jnp.where(vertex, weight, bitmap.weight))


def _bilinear_reads(info: jax.Array, uv: jax.Array) -> TexelReads:
    offset = info[:, 0]
    w, h, repeat = info[:, 1], info[:, 2], info[:, 3] == 0
    u = jnp.where(jnp.isfinite(uv[:, 0]), uv[:, 0], 0.0)
    v = jnp.where(jnp.isfinite(uv[:, 1]), uv[:, 1], 0.0)
    # repeat: the fractional part (keeps the integers small); clamp: any point beyond the edge
    u = jnp.where(repeat, u - jnp.floor(u), jnp.clip(u, -1.0, 2.0))
    v = jnp.where(repeat, v - jnp.floor(v), jnp.clip(v, -1.0, 2.0))
    x = u * w.astype(jnp.float32) - 0.5
    y = v * h.astype(jnp.float32) - 0.5
    x0f, y0f = jnp.floor(x), jnp.floor(y)
    fx, fy = x - x0f, y - y0f
    x0, y0 = x0f.astype(jnp.int32), y0f.astype(jnp.int32)
    xs = [_wrap_index(x0, w, repeat), _wrap_index(x0 + 1, w, repeat)]
    ys = [_wrap_index(y0, h, repeat), _wrap_index(y0 + 1, h, repeat)]
    index = jnp.stack([offset + ys[j] * w + xs[i] for j in (0, 1) for i in (0, 1)], axis=1)
    weight = jnp.stack([(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy], axis=1)
    # a 1x1 texture (a constant) reads its row with weight exactly 1
    single = (w * h == 1)[:, None]
    weight = jnp.where(single, jnp.array([1.0, 0.0, 0.0, 0.0], jnp.float32), weight)
    return TexelReads(index, weight)


def combine(values: jax.Array, weight: jax.Array) -> jax.Array:
    """The albedo ``(L, 3)`` from the rows read, ``values`` ``(L, K, 3)``, and their weights (L, K)."""
    if values.shape[1] == 1:
        return values[:, 0]
    return jnp.sum(weight[:, :, None] * values, axis=1)


def read_rows(albedo: jax.Array, texels: jax.Array, index: jax.Array) -> jax.Array:
    """Rows ``index`` (any shape) of the joint table ``[albedo (M, 3); texels (T, 3)]`` -> ``(..., 3)``."""
    num_mat = albedo.shape[0]
    from_albedo = albedo[jnp.minimum(index, num_mat - 1)]
    from_texels = texels[jnp.clip(index - num_mat, 0, texels.shape[0] - 1)]
    return jnp.where((index < num_mat)[..., None], from_albedo, from_texels)


def lookup(albedo: jax.Array, texels: jax.Array, reads: TexelReads) -> jax.Array:
    """The albedo ``(L, 3)`` the reads give (``albedo`` (M, 3), ``texels`` (T, 3))."""
    return combine(read_rows(albedo, texels, reads.index), reads.weight)


__all__ = [
    "TEXTURE_FORMATS",
    "VERTEX",
    "VERTEX_COLORS_ID",
    "WRAP_MODES",
    "TexelReads",
    "Texture",
    "TextureSlot",
    "VertexColors",
    "check_wrap",
    "checked_image",
    "combine",
    "hit_uv",
    "is_texture_value",
    "load_texture",
    "lookup",
    "pack_textures",
    "parse_albedo_map",
    "parse_texture",
    "read_rows",
    "texel_reads",
]
