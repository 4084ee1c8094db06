"""Reading mesh files into triangles, with an error that says what is wrong with a bad file.

:func:`read_mesh` reads any format trimesh reads (``.obj``, ``.ply``, ``.stl``, ``.off``, ``.glb`` ...)
as given (no merging, no re-orientation). PLY files whose surface is stored as triangle strips
(an element ``tristrips`` with a ``vertex_indices`` list, ``-1`` = restart, as in the Stanford
and Cyberware scans) are read here, because trimesh reads only ``face`` elements; strips are
converted to triangles with the alternating winding of strips (see :func:`strips_to_triangles`).

Every failure raises :class:`MeshFileError` with a one-line reason (empty file, not a mesh of that
format, truncated binary STL, faces that refer to missing vertices, vertices but no faces ...);
the caller prefixes the scene file and field.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

__all__ = ["MeshFileError", "flips_tex_coords", "read_mesh", "read_mesh_uv", "read_vertex_colors", "strips_to_triangles"]


class MeshFileError(ValueError):
    """A mesh file cannot be used; the message is the reason (without the file name)."""


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def strips_to_triangles(strips) -> np.ndarray:
    """Triangles ``(T, 3)`` of triangle strips: a sequence of index arrays, each of which may hold
    several strips separated by negative indices (restarts). Triangle ``k`` of a strip ``s`` is
    ``(s[k], s[k+1], s[k+2])`` for even ``k`` and ``(s[k+1], s[k], s[k+2])`` for odd ``k``, so all
    triangles of a strip have the winding of the first. Triangles with a repeated index (the
    zero-area stitches that join strips) are dropped."""
    parts = [np.asarray(s, np.int64).ravel() for s in strips]
    seq = np.concatenate([np.append(p, -1) for p in parts]) if parts else np.zeros(0, np.int64)
    if seq.size < 3:
        return np.zeros((0, 3), np.int64)
    idx = np.arange(seq.size)
    start = np.maximum.accumulate(np.where(seq < 0, idx + 1, 0))  # first index of each one's strip
    a, b, c = seq[:-2], seq[1:-1], seq[2:]
    odd = (idx[:-2] - start[:-2]) % 2 == 1
    tris = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)
    valid = (a >= 0) & (b >= 0) & (c >= 0) & (a != b) & (b != c) & (a != c)
    return tris[valid]


def _ply_header(data: bytes):
    """(format, [(element, count, [(property, dtype or ("list", count dtype, item dtype))])],
    offset of the body) of a PLY file, or None if ``data`` is not one."""
    if not data.startswith(b"ply"):
        return None
    end = data.find(b"end_header")
    if end < 0:
        raise MeshFileError("PLY header has no end_header line")
    body = data.find(b"\n", end) + 1
    fmt, elements = None, []
    for raw in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            try:
                if words[1] == "list" and len(words) == 5:
                    prop = (words[4], ("list", _PLY_TYPES[words[2]], _PLY_TYPES[words[3]]))
                elif len(words) == 3:
                    prop = (words[2], _PLY_TYPES[words[1]])
                else:
                    raise KeyError(words[1])
            except KeyError:
                raise MeshFileError(f"PLY header: bad property line {raw.strip()!r}") from None
            elements[-1][2].append(prop)
        else:
            raise MeshFileError(f"PLY header: unexpected line {raw.strip()!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshFileError(f"PLY header: unknown format {fmt!r}")
    return fmt, elements, body


def _read_ply_elements(data: bytes, fmt: str, elements, body: int) -> dict[str, dict[str, list | np.ndarray]]:
    """All elements of a PLY body: name -> property -> array (scalars) or list of arrays (lists)."""
    out: dict[str, dict] = {}
    truncated = MeshFileError("PLY body ends before the elements its header announces")
    if fmt == "ascii":
        tokens = data[body:].split()
        pos = 0
        for name, count, props in elements:
            cols: dict = {p: [] for p, _ in props}
            if all(not isinstance(t, tuple) for _, t in props):  # fixed rows: one block of numbers
                n = count * len(props)
                if pos + n > len(tokens):
                    raise truncated
                block = np.array(tokens[pos:pos + n], np.float64).reshape(count, len(props))
                pos += n
                out[name] = {p: block[:, i] for i, (p, _) in enumerate(props)}
                continue
            for _ in range(count):
                for p, t in props:
                    if isinstance(t, tuple):
                        k = int(tokens[pos])
                        cols[p].append(np.array(tokens[pos + 1:pos + 1 + k], np.int64))
                        pos += 1 + k
                    else:
                        cols[p].append(float(tokens[pos]))
                        pos += 1
                    if pos > len(tokens):
                        raise truncated
            out[name] = cols
        return out
    order = "<" if fmt == "binary_little_endian" else ">"
    pos = body
    for name, count, props in elements:
        if all(not isinstance(t, tuple) for _, t in props):
            dtype = np.dtype([(p, order + t) for p, t in props])
            if pos + count * dtype.itemsize > len(data):
                raise truncated
            rows = np.frombuffer(data, dtype, count, pos)
            pos += count * dtype.itemsize
            out[name] = {p: rows[p] for p, _ in props}
            continue
        cols = {p: [] for p, _ in props}
        for _ in range(count):
            for p, t in props:
                if isinstance(t, tuple):
                    ct, it = np.dtype(order + t[1]), np.dtype(order + t[2])
                    if pos + ct.itemsize > len(data):
                        raise truncated
                    k = int(np.frombuffer(data, ct, 1, pos)[0])
                    pos += ct.itemsize
                    if k < 0 or pos + k * it.itemsize > len(data):
                        raise truncated
                    cols[p].append(np.frombuffer(data, it, k, pos).astype(np.int64))
                    pos += k * it.itemsize
                else:
                    dt = np.dtype(order + t)
                    if pos + dt.itemsize > len(data):
                        raise truncated
                    cols[p].append(float(np.frombuffer(data, dt, 1, pos)[0]))
                    pos += dt.itemsize
        out[name] = cols
    return out


def _read_ply_strips(data: bytes, header) -> tuple[np.ndarray, np.ndarray]:
    fmt, elements, body = header
    try:
        el = _read_ply_elements(data, fmt, elements, body)
    except (ValueError, IndexError) as exc:
        if isinstance(exc, MeshFileError):
            raise
        raise MeshFileError(f"PLY body does not match its header ({exc})") from None
    vert = el.get("vertex", {})
    if not all(k in vert for k in "xyz"):
        raise MeshFileError("PLY element 'vertex' lacks x, y or z")
    vertices = np.stack([np.asarray(vert[k], np.float64).ravel() for k in "xyz"], axis=1)
    strips = el["tristrips"]
    key = next((k for k in ("vertex_indices", "vertex_index") if k in strips), None)
    if key is None or not isinstance(strips[key], list):
        raise MeshFileError("PLY element 'tristrips' has no vertex_indices list")
    return vertices, strips_to_triangles(strips[key])


def _describe_empty(path: Path, data: bytes, nv: int) -> str:
    """Why a file that trimesh read gave no triangles."""
    ext = path.suffix.lower()
    if not nv and ext == ".obj":  # trimesh drops the vertices of an OBJ without faces
        nv = len(re.findall(rb"^[ \t]*v[ \t]", data, flags=re.MULTILINE))
    if nv:
        return f"has {nv} {'vertex' if nv == 1 else 'vertices'} but no faces"
    if ext == ".stl" and not data.lstrip().startswith(b"solid"):
        if len(data) < 84:
            return f"not an STL file: {len(data)} bytes, a binary STL has at least 84"
        count = int(np.frombuffer(data, "<u4", 1, 80)[0])
        need = 84 + 50 * count
        if len(data) != need:
            return (f"not a valid binary STL: its header announces {count} triangles ({need} bytes), "
                    f"the file has {len(data)} bytes (truncated or not an STL)")
    return f"no vertices or faces found: not a {ext or 'mesh'} file?"


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh file -> ``(vertices (V, 3) float64, faces (F, 3) int64)`` with ``F >= 1`` and
    every face index valid; raises :class:`MeshFileError` (the reason, without the file name)."""
    vertices, faces, _ = read_mesh_uv(path)
    return vertices, faces


#: Formats whose stored texture v runs up the image (OpenGL): the surface v is ``1 - v`` (Mitsuba's
#: OBJ loader flips it; trimesh returns an OBJ's ``vt`` as stored and a glTF's ``TEXCOORD_0`` as
#: ``1 - v``, which the same flip turns back into glTF's own v, Mitsuba's surface v).
_FLIP_V_FORMATS = (".obj", ".gltf", ".glb")


def flips_tex_coords(path: str | Path) -> bool:
    """Whether :func:`read_mesh_uv` flips the stored v of this file's format (Mitsuba's default
    ``flip_tex_coords``: true for OBJ, and glTF's own convention; false for PLY)."""
    return Path(path).suffix.lower() in _FLIP_V_FORMATS


def read_mesh_uv(path: str | Path, shape_index: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`read_mesh` and the vertices' surface texture coordinates ``(V, 2)`` float64 (``None``
    if the file has none), in :mod:`jaxpt.textures`' convention (Mitsuba's: ``v`` down the
    image): OBJ ``vt`` and glTF ``TEXCOORD_0`` as ``(u, 1 - v)``, PLY ``s, t`` / ``u, v`` /
    ``texture_u, texture_v`` and Mitsuba ``.serialized`` as stored (Mitsuba's loaders do not flip
    them). ``shape_index``: which mesh of a ``.serialized`` file (:mod:`jaxpt.serialized_meshes`);
    other formats hold one mesh (index 0)."""
    import trimesh

    path = Path(path)
    if path.suffix.lower() == ".serialized":
        from jaxpt.serialized_meshes import read_serialized

        return read_serialized(path, shape_index)
    if shape_index != 0:
        raise MeshFileError(f"shape_index {shape_index}: only a .serialized file holds several meshes")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MeshFileError(f"cannot read the file ({exc.strerror or exc})") from None
    if not data.strip():
        raise MeshFileError("the file is empty")
    ext = path.suffix.lower()
    if ext[1:] not in trimesh.available_formats():
        raise MeshFileError(f"unknown mesh format {ext or '(no extension)'!r}; "
                            "use e.g. .obj, .ply, .stl, .off or .glb")
    header = _ply_header(data) if ext == ".ply" else None
    if header is not None:
        names = {n: c for n, c, _ in header[1]}
        if not names.get("face") and not names.get("tristrips"):
            listing = ", ".join(f"{n} ({c})" for n, c in names.items()) or "none"
            raise MeshFileError(f"has no faces (PLY elements: {listing}; triangles must be in an element "
                                "'face' or 'tristrips')")
        if "tristrips" in names and not names.get("face"):
            vertices, faces = _read_ply_strips(data, header)
            if len(faces) == 0:
                raise MeshFileError(f"its {names['tristrips']} triangle strip(s) hold no triangles")
            return (*_checked(vertices, faces), None)
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except ImportError as exc:  # trimesh imports optional packages for some files
        raise MeshFileError(f"reading it needs the Python package {exc.name or exc} "
                            f"(pip install {(exc.name or '').replace('_', '-') or 'it'})") from None
    except IndexError as exc:
        raise MeshFileError(f"a face refers to a vertex the file does not define ({exc})") from None
    except UnicodeDecodeError:
        raise MeshFileError(f"not a text {ext} file (cannot decode it)") from None
    except Exception as exc:  # trimesh raises many types for malformed files
        msg = str(exc).strip().rstrip(".!") or type(exc).__name__
        raise MeshFileError(f"not a valid {ext} file ({type(exc).__name__}: {msg})") from exc
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), np.float64).reshape(-1, 3)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))))
    if faces.size == 0 or faces.ndim != 2:
        raise MeshFileError(_describe_empty(path, data, len(vertices)))
    if faces.shape[1] != 3:
        raise MeshFileError(f"faces have {faces.shape[1]} corners, expected triangles")
    vertices, faces = _checked(vertices, faces.astype(np.int64))
    return vertices, faces, _surface_uv(mesh, len(vertices), ext)


def _surface_uv(mesh, num_vertices: int, ext: str) -> np.ndarray | None:
    """The surface uv (V, 2) of a trimesh mesh (see :func:`read_mesh_uv`), ``None`` without uv."""
    uv = getattr(getattr(mesh, "visual", None), "uv", None)
    if uv is None:
        return None
    uv = np.asarray(uv, np.float64)
    if uv.shape != (num_vertices, 2):
        raise MeshFileError(f"texture coordinates of shape {uv.shape} for {num_vertices} vertices")
    if not np.all(np.isfinite(uv)):
        raise MeshFileError("non-finite texture coordinates")
    if ext in _FLIP_V_FORMATS:
        uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
    return uv


def _checked(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if faces.min() < 0 or faces.max() >= len(vertices):
        bad = faces[(faces < 0) | (faces >= len(vertices))]
        raise MeshFileError(f"a face refers to vertex {int(bad[0])} (0-based), the file defines "
                            f"{len(vertices)} vertices")
    if not np.all(np.isfinite(vertices[faces])):
        raise MeshFileError("non-finite vertex coordinates")
    return vertices, faces


_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


def read_vertex_colors(path: str | Path, *, raw: bool = False) -> np.ndarray | None:
    """The per-vertex colours ``(V, 3)`` float64 linear RGB of a PLY file, in the vertex order of
    :func:`read_mesh_uv` (``None`` if it has none, or is not a PLY). Integer properties (``uchar``,
    ``ushort``) are divided by their maximum and sRGB-decoded unless ``raw``; float properties are
    taken as linear, as stored. (Mitsuba 3.9.1's PLY loader keeps integer colours as stored, 0-255,
    and warns: it expects floats in [0, 1].)"""
    import trimesh

    path = Path(path)
    if path.suffix.lower() != ".ply":
        return None
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 -- read_mesh_uv has already said what is wrong
        raise MeshFileError(f"cannot read vertex colours ({type(exc).__name__}: {exc})") from None
    element = (getattr(mesh, "metadata", {}) or {}).get("_ply_raw", {}).get("vertex", {})
    data = element.get("data", {})
    for names in _COLOR_NAMES:
        if all(n in data for n in names):
            cols = [np.asarray(data[n]).reshape(-1) for n in names]
            break
    else:
        return None
    dtype = cols[0].dtype
    rgb = np.stack(cols, axis=1).astype(np.float64)
    if np.issubdtype(dtype, np.integer):
        rgb = rgb / float(np.iinfo(dtype).max)
        if not raw:
            from jaxpt.io import srgb_decode

            rgb = np.asarray(srgb_decode(rgb), np.float64)
    return rgb
