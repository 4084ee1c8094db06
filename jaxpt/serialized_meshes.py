"""Mitsuba's ``.serialized`` mesh files (host side; standard library and numpy).

A ``.serialized`` file holds one or more triangle meshes, each a little-endian record:

* ``uint16`` 0x041C (the format's identifier), ``uint16`` version (3 or 4);
* a zlib stream holding ``uint32`` flags, the mesh's name as a NUL-terminated UTF-8 string
  (version 4 only), ``uint64`` vertex count ``V``, ``uint64`` triangle count ``T``, then the
  arrays in this order: positions ``(V, 3)``, normals ``(V, 3)`` (flag 0x0001), texture
  coordinates ``(V, 2)`` (flag 0x0002), colours ``(V, 3)`` (flag 0x0008), each float32 (flag
  0x1000) or float64 (flag 0x2000), and the triangles' vertex indices ``(T, 3)``, uint32
  (uint64 when ``V`` needs more than 32 bits). Flag 0x0010 asks for face normals.

The file ends with a table of where each mesh starts (uint64 per mesh for version 4, uint32 for
version 3) and a ``uint32`` mesh count. :func:`read_serialized` reads mesh ``shape_index`` (the
XML plugin's parameter of that name) by that table, checking every count and size.

Texture coordinates are returned as stored: Mitsuba's serialized loader does not flip them.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from jaxpt.mesh_io import MeshFileError

IDENTIFIER = 0x041C
VERSIONS = (3, 4)
HAS_NORMALS, HAS_UV, HAS_COLORS, FACE_NORMALS, SINGLE, DOUBLE = 0x0001, 0x0002, 0x0008, 0x0010, 0x1000, 0x2000

__all__ = ["read_serialized", "serialized_mesh_count"]


def _offsets(data: bytes) -> list[int]:
    """Where each mesh of the file starts, from the table at its end."""
    if len(data) < 8 or struct.unpack("<HH", data[:4])[0] != IDENTIFIER:
        raise MeshFileError("not a Mitsuba .serialized file (it does not start with the identifier 0x041C)")
    version = struct.unpack("<H", data[2:4])[0]
    if version not in VERSIONS:
        raise MeshFileError(f"unsupported .serialized version {version} (jaxpt reads {VERSIONS[0]} and {VERSIONS[1]})")
    count = struct.unpack("<I", data[-4:])[0]
    width = 8 if version == 4 else 4
    table = len(data) - 4 - width * count
    if count == 0 or table < 4:
        raise MeshFileError(f"its table of meshes is damaged (claims {count} meshes)")
    offsets = list(struct.unpack(f"<{count}{'Q' if width == 8 else 'I'}", data[table:-4]))
    if any(not 0 <= o < table for o in offsets):
        raise MeshFileError(f"its table of meshes points outside the file (meshes: {count})")
    return offsets


def serialized_mesh_count(path: str | Path) -> int:
    """How many meshes the ``.serialized`` file holds."""
    return len(_offsets(Path(path).read_bytes()))


def read_serialized(path: str | Path, shape_index: int = 0
                    ) -> tuple[Float[np.ndarray, "V 3"], Int[np.ndarray, "F 3"], Float[np.ndarray, "V 2"] | None]:
    """Mesh ``shape_index`` of a ``.serialized`` file -> ``(vertices (V, 3) float64, faces (F, 3)
    int64, uv (V, 2) float64 or None)``, as stored; raises :class:`jaxpt.mesh_io.MeshFileError`
    with a one-line reason."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MeshFileError(f"cannot read the file ({exc.strerror or exc})") from None
    offsets = _offsets(data)
    if not 0 <= shape_index < len(offsets):
        raise MeshFileError(f"shape_index {shape_index} is out of range: the file holds {len(offsets)} "
                            f"mesh(es), 0 to {len(offsets) - 1}")
    start = offsets[shape_index]
    identifier, version = struct.unpack("<HH", data[start:start + 4])
    if identifier != IDENTIFIER or version not in VERSIONS:
        raise MeshFileError(f"mesh {shape_index} does not start with a valid header")
    try:
        raw = zlib.decompressobj().decompress(memoryview(data)[start + 4:])  # stops at the stream's end
    except zlib.error as exc:
        raise MeshFileError(f"mesh {shape_index}: its compressed data is damaged ({exc})") from None
    flags = struct.unpack("<I", raw[:4])[0]
    pos = 4
    if version == 4:
        end = raw.find(b"\0", 4)
        if end < 0:
            raise MeshFileError(f"mesh {shape_index}: its name is not terminated")
        pos = end + 1
    nv, nt = struct.unpack("<QQ", raw[pos:pos + 16])
    pos += 16
    if bool(flags & SINGLE) == bool(flags & DOUBLE):
        raise MeshFileError(f"mesh {shape_index}: flags {flags:#x} give neither or both of single and double precision")
    real = np.dtype("<f4") if flags & SINGLE else np.dtype("<f8")
    index = np.dtype("<u8") if nv > 0xFFFFFFFF else np.dtype("<u4")

    def take(count: int, dtype: np.dtype) -> np.ndarray:
        nonlocal pos
        size = count * dtype.itemsize
        if pos + size > len(raw):
            raise MeshFileError(f"mesh {shape_index} is truncated ({nv} vertices, {nt} triangles claimed)")
        out = np.frombuffer(raw, dtype, count, pos)
        pos += size
        return out

    vertices = take(3 * nv, real).reshape(-1, 3).astype(np.float64)
    if flags & HAS_NORMALS:
        take(3 * nv, real)  # jaxpt shades with face normals
    uv = take(2 * nv, real).reshape(-1, 2).astype(np.float64) if flags & HAS_UV else None
    if flags & HAS_COLORS:
        take(3 * nv, real)
    faces = take(3 * nt, index).reshape(-1, 3).astype(np.int64)
    if nt == 0:
        raise MeshFileError(f"mesh {shape_index} has no triangles")
    if faces.max() >= nv:
        raise MeshFileError(f"mesh {shape_index}: a triangle refers to vertex {int(faces.max())} of {nv}")
    return vertices, faces, uv
