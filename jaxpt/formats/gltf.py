"""glTF 2.0 (``.gltf`` / ``.glb``) import: a glTF scene -> jaxpt's scene dictionary and a :class:`Scene`.

:func:`gltf_to_dict` returns ``(data, notes, arrays)``: ``data`` is a scene dictionary in jaxpt's JSON
format (``camera``, ``materials``, ``meshes``), ``notes`` lists what was mapped, approximated or dropped
(each string starts with ``"mapped: "``, ``"approximated: "`` or ``"dropped: "``; see
:func:`describe_gltf_import`), and ``arrays`` maps each mesh entry's ``file`` key (e.g.
``"node3_mesh1_prim0.ply"``) to its ``(vertices (V, 3) float64, faces (F, 3) int, uv (V, 2) | None)`` in WORLD space:
the node transforms are applied, and a mirroring transform (negative determinant) swaps the winding, as
:func:`jaxpt.transforms.apply` does, so the mesh entries carry no ``to_world``. The keys are not files
on disk: :func:`load_gltf` builds the :class:`Scene` from the arrays directly with
:func:`jaxpt.scene.build_scene`; writing each array pair as a PLY file named by its key next to a JSON
file holding ``data`` gives an equivalent jaxpt JSON scene (a bitmap albedo is a :class:`jaxpt.Texture`
in ``data``; save its image next to the JSON file and refer to it).

How the file is read: the glTF JSON (the file itself, or the JSON chunk of a ``.glb``) is read and
checked here (node hierarchy, cameras, materials and their extensions, punctual lights, the byte ranges
of buffers, buffer views and accessors); trimesh (``trimesh.exchange.gltf``) decodes the mesh primitives
(accessors, triangle strips, Draco) and the texture images. Its geometry list follows the order of the
``meshes[i].primitives[j]`` of modes POINTS, LINES, TRIANGLES and TRIANGLE_STRIP; that order and every
vertex count are checked against the JSON.

Mapping rules (units and conventions of glTF: metres, +Y up, linear-RGB factors, sRGB colour textures):

* geometry: every primitive of mode TRIANGLES (4) or TRIANGLE_STRIP (5) of every node of the active
  scene (``scene``, default 0), in world space (node matrix, or T * R * S, composed down the hierarchy);
  a mesh used by several nodes is instanced once per node. Other modes are dropped (noted).
* camera: the first node (in node index order) of the active scene with a perspective camera. glTF
  cameras look down their local -Z with +Y up: eye = world position, target = eye + world(-Z),
  up = world(+Y); ``fov`` = degrees(``yfov``) with ``fov_axis`` "y". Image size: the ``width`` /
  ``height`` arguments; a missing one follows from ``aspectRatio`` (width / height, else square); with
  neither, height 256 and width round(256 * aspectRatio) (256 x 256 without ``aspectRatio``).
* materials (metallic-roughness): base colour = ``baseColorFactor`` RGB (times the mean linear colour of
  ``baseColorTexture``), clipped to [0, 1]; ``metallic`` >= 0.5: "ggx" with alpha = roughness^2
  (roughness^2 < 1e-3: "mirror"), albedo = base colour; else "lambertian" with albedo = base colour
  (the specular layer of glTF's dielectric base is dropped). ``KHR_materials_transmission`` with
  ``transmissionFactor`` > 0.5: smooth "dielectric" with ``ior`` = ``KHR_materials_ior`` (default 1.5)
  and albedo = base colour. ``doubleSided``: ``"two_sided": true`` (not for dielectrics, which are
  two-sided anyway). A primitive without material gets glTF's default material (white, metallic 1,
  roughness 1): "ggx" with alpha 1 and albedo 1, named ``gltf_default``.
* textures: ``baseColorTexture`` on ``TEXCOORD_0`` (without ``KHR_texture_transform``) becomes a
  bitmap albedo (:mod:`jaxpt.textures`): sRGB-decoded, times ``baseColorFactor``, clipped to [0, 1],
  bilinear, wrap = the sampler's ``wrapS`` (REPEAT, CLAMP_TO_EDGE; MIRRORED_REPEAT approximated by
  repeat); ``emissiveTexture`` on ``TEXCOORD_0`` likewise becomes an emission texture (below).
  Other textures, and those two where they cannot be mapped, become their mean over all texels
  (not over the surface), sRGB-decoded for colour and emission, linear for
  ``metallicRoughnessTexture`` (roughness *= mean G, metallic *= mean B). Normal and occlusion
  textures are dropped.
* emission: ``emissiveFactor`` x ``KHR_materials_emissive_strength`` is the radiance of the mesh's
  front side (jaxpt's area emitters are one-sided, also for doubleSided), times the
  ``emissiveTexture``: on ``TEXCOORD_0`` an emission texture (sRGB-decoded, wrap as for the base
  colour), else its mean.
* lights: ``KHR_lights_punctual`` point, spot and directional lights of the scene's nodes become
  the scene format's ``"lights"`` (:mod:`jaxpt.delta_lights`): at the node's world origin, shining
  along its world -Z, ``color`` x ``intensity`` one to one (candela as radiant intensity, lux as
  irradiance, as emission is taken as radiance), spots with glTF's smooth profile between
  ``innerConeAngle`` and ``outerConeAngle``; ``range`` is ignored (noted).
* dropped with a note: ``alphaMode`` MASK / BLEND (rendered opaque), vertex colours, skins and morph
  targets (the rest pose is used), other material or node extensions, cameras after the first
  perspective one.

Errors (:class:`SceneError`, one line naming the file and the glTF element): a missing or unreadable
file, malformed JSON, a truncated or invalid GLB container, bad indices or byte ranges, no perspective
camera, an orthographic camera only, no triangles.
"""

from __future__ import annotations

import base64
import io
import json
import math
import struct
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import unquote

import numpy as np

from jaxpt.delta_lights import DELTA_LIGHT_TYPES
from jaxpt.diagnostics import warn
from jaxpt.errors import SceneError
from jaxpt.io import srgb_decode
from jaxpt.scene import CameraSpec, MeshSpec, Scene, build_scene, register_format
from jaxpt.scene.load import LoadRequest
from jaxpt.scene_defaults import (
    DEFAULT_ENVIRONMENT,
    SceneOverrides,
    apply_overrides,
    emits_light,
    framing_camera,
)
from jaxpt.textures import Texture
from jaxpt.transforms import apply as apply_transform

__all__ = ["describe_gltf_import", "gltf_to_dict", "load_gltf", "pbr_to_material"]

MAPPED, APPROXIMATED, DROPPED, ADDED = "mapped", "approximated", "dropped", "added"
NOTE_KINDS = (MAPPED, APPROXIMATED, DROPPED, ADDED)
DEFAULT_HEIGHT = 256  # image height (pixels) when the caller gives no size
MIRROR_ALPHA = 1e-3  # a metal whose GGX alpha (roughness^2) is below this becomes a mirror
DEFAULT_MATERIAL = "gltf_default"

_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_MODES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES", 5: "TRIANGLE_STRIP",
          6: "TRIANGLE_FAN"}
_TRIANGLE_MODES = (4, 5)
_TRIMESH_MODES = (0, 1, 4, 5)  # modes for which trimesh's glTF loader emits one geometry entry
_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_MATERIAL_EXTENSIONS = ("KHR_materials_transmission", "KHR_materials_ior", "KHR_materials_emissive_strength")
# required extensions this importer copes with (decoded, mapped, or dropped with a note)
_HANDLED_REQUIRED = {"KHR_draco_mesh_compression", "KHR_mesh_quantization", "KHR_texture_transform",
                     "KHR_lights_punctual", "EXT_texture_webp", "KHR_texture_basisu"}


# ----------------------------------------------------------------------------------------------
# notes


def _note(notes: list[str], kind: str, text: str) -> None:
    """Append ``"kind: text"`` once."""
    entry = f"{kind}: {text}"
    if entry not in notes:
        notes.append(entry)


def describe_gltf_import(notes: list[str]) -> str:
    """A readable multi-line summary of the notes of :func:`gltf_to_dict`, grouped into mapped,
    approximated and dropped items."""
    groups: dict[str, list[str]] = {kind: [] for kind in NOTE_KINDS}
    for note in notes:
        kind, _, text = note.partition(": ")
        groups.setdefault(kind, []).append(text)
    counts = ", ".join(f"{len(items)} {kind}" for kind, items in groups.items())
    lines = [f"glTF import: {counts}"]
    for kind, items in groups.items():
        if items:
            lines.append(f"{kind}:")
            lines.extend(f"  - {text}" for text in items)
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# reading the container and checking JSON values


@dataclass
class _Source:
    """A read glTF file: its JSON ``header``, the file's bytes, and the GLB BIN chunk (if any)."""

    path: Path
    src: str
    header: dict
    data: bytes
    is_glb: bool
    bin_chunk: bytes | None


def _decode_json(raw: bytes, src: str, where: str) -> dict:
    """The JSON object in ``raw`` (UTF-8); raises :class:`SceneError` naming ``where``."""
    try:
        value = json.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise SceneError(f"{src}: {where}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise SceneError(f"{src}: {where}: malformed JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
                         ) from None
    if not isinstance(value, dict):
        raise SceneError(f"{src}: {where}: expected a JSON object at the top level, got {type(value).__name__}")
    return value


def _parse_glb(data: bytes, src: str) -> tuple[dict, bytes | None]:
    """The JSON header and BIN chunk of a GLB container (checked against its declared lengths)."""
    cut = "the file was cut off (an interrupted download or export?): re-export it"
    if len(data) < 12:
        raise SceneError(f"{src}: truncated GLB: the 12-byte header is incomplete ({len(data)} bytes); {cut}")
    _, version, length = struct.unpack_from("<III", data, 0)
    if version != 2:
        raise SceneError(f"{src}: GLB header: container version {version}; only glTF 2.0 (version 2) is "
                         "supported: re-export as glTF 2.0")
    if length > len(data):
        raise SceneError(f"{src}: truncated GLB: the header declares {length} bytes but the file has "
                         f"{len(data)}; {cut}")
    chunks: list[tuple[int, bytes]] = []
    offset = 12
    while offset < length:
        if offset + 8 > length:
            raise SceneError(f"{src}: truncated GLB: chunk {len(chunks)} header is incomplete; {cut}")
        size, kind = struct.unpack_from("<II", data, offset)
        if offset + 8 + size > length:
            raise SceneError(f"{src}: truncated GLB: chunk {len(chunks)} declares {size} bytes but only "
                             f"{length - offset - 8} remain; {cut}")
        chunks.append((kind, data[offset + 8:offset + 8 + size]))
        offset += 8 + size
    if not chunks or chunks[0][0] != _CHUNK_JSON:
        raise SceneError(f"{src}: GLB: the first chunk must be the JSON chunk (the file is not a valid GLB)")
    header = _decode_json(chunks[0][1], src, "GLB JSON chunk")
    bins = [payload for kind, payload in chunks[1:] if kind == _CHUNK_BIN]
    return header, (bins[0] if bins else None)


def _read_source(path: Path, src: str) -> _Source:
    """Read ``path`` (GLB recognised by its magic bytes, otherwise glTF JSON) and check the asset version."""
    if not path.is_file():
        raise SceneError(f"{src}: glTF file not found")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SceneError(f"{src}: cannot read glTF file: {exc.strerror}") from None
    if data[:4] == _GLB_MAGIC:
        header, bin_chunk = _parse_glb(data, src)
        is_glb = True
    elif path.suffix.lower() == ".glb":
        raise SceneError(f"{src}: not a GLB file (it does not start with the bytes 'glTF'): "
                         "re-export it as binary glTF 2.0")
    else:
        header, bin_chunk, is_glb = _decode_json(data, src, "glTF JSON"), None, False
    asset = header.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str) or version.split(".")[0] != "2":
        raise SceneError(f"{src}: asset.version: expected glTF '2.0', got {version!r}: re-export as glTF 2.0")
    return _Source(path, src, header, data, is_glb, bin_chunk)


def _items(obj: dict, key: str, src: str, where: str = "") -> list[dict]:
    """``obj[key]`` as a list of objects (``[]`` when absent)."""
    value = obj.get(key, [])
    name = f"{where}.{key}" if where else key
    if not isinstance(value, list):
        raise SceneError(f"{src}: {name}: expected a list, got {type(value).__name__}")
    for i, item in enumerate(value):
        if not isinstance(item, dict):
            raise SceneError(f"{src}: {name}[{i}]: expected an object, got {type(item).__name__}")
    return value


def _object(obj: dict, key: str, src: str, where: str) -> dict:
    """``obj[key]`` as an object (``{}`` when absent)."""
    value = obj.get(key, {})
    if not isinstance(value, dict):
        raise SceneError(f"{src}: {where}.{key}: expected an object, got {type(value).__name__}")
    return value


def _index(value: Any, count: int, target: str, src: str, where: str) -> int:
    """``value`` checked as an index into the ``count`` elements of the list ``target``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < count:
        valid = f"0..{count - 1}" if count else f"none: the file has no {target}"
        raise SceneError(f"{src}: {where}: expected an index into {target} ({valid}), got {value!r}")
    return value


def _ref(obj: dict, key: str, items: list, target: str, src: str, where: str) -> int | None:
    """The index ``obj[key]`` into ``items`` (named ``target``), or ``None`` when absent."""
    if key not in obj:
        return None
    return _index(obj[key], len(items), target, src, f"{where}.{key}")


def _number(obj: dict, key: str, default: float, src: str, where: str) -> float:
    """The finite number ``obj[key]`` (``default`` when absent)."""
    value = obj.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{src}: {where}.{key}: expected a finite number, got {value!r}")
    return float(value)


def _numbers(obj: dict, key: str, default: list[float], src: str, where: str) -> np.ndarray:
    """The list of ``len(default)`` finite numbers ``obj[key]`` (``default`` when absent)."""
    value = obj.get(key, default)
    n = len(default)
    ok = isinstance(value, list) and len(value) == n and all(
        not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) for x in value)
    if not ok:
        raise SceneError(f"{src}: {where}.{key}: expected a list of {n} finite numbers, got {value!r}")
    return np.asarray(value, np.float64)


def _label(obj: dict, where: str) -> str:
    """``where`` followed by the element's glTF name, e.g. ``materials[2] 'Red'``."""
    name = obj.get("name")
    return f"{where} {name!r}" if isinstance(name, str) and name else where


def _check_required_extensions(header: dict, src: str) -> None:
    """Refuse files that require an extension nothing here decodes (their content would be wrong)."""
    required = header.get("extensionsRequired", [])
    if not isinstance(required, list):
        raise SceneError(f"{src}: extensionsRequired: expected a list of names, got {required!r}")
    for name in required:
        handled = isinstance(name, str) and (name in _HANDLED_REQUIRED or name.startswith("KHR_materials_"))
        if not handled:
            raise SceneError(f"{src}: extensionsRequired: the file requires the extension {name!r}, which "
                             "neither jaxpt nor trimesh decodes: re-export without it")
        if name == "KHR_draco_mesh_compression":
            _require_draco(src, "extensionsRequired")


def _require_draco(src: str, where: str) -> None:
    try:
        import DracoPy  # noqa: F401
    except ImportError:
        raise SceneError(f"{src}: {where}: the meshes are Draco-compressed (KHR_draco_mesh_compression): "
                         "install DracoPy (pip install DracoPy) or re-export without compression") from None


# ----------------------------------------------------------------------------------------------
# buffers, buffer views, accessors: byte ranges checked before trimesh decodes them


def _buffer_lengths(source: _Source) -> list[int]:
    """The available byte length of each buffer (GLB BIN chunk, data URI or external file)."""
    src, out = source.src, []
    for i, buf in enumerate(_items(source.header, "buffers", src)):
        where = f"buffers[{i}]"
        declared = buf.get("byteLength")
        if isinstance(declared, bool) or not isinstance(declared, int) or declared < 0:
            raise SceneError(f"{src}: {where}.byteLength: expected a byte count, got {declared!r}")
        uri = buf.get("uri")
        if uri is None:
            if not (source.is_glb and i == 0):
                raise SceneError(f"{src}: {where}: has no 'uri' (only buffer 0 of a .glb may omit it)")
            if source.bin_chunk is None:
                raise SceneError(f"{src}: {where}: the GLB has no BIN chunk for it (truncated file?)")
            available = len(source.bin_chunk)
        elif not isinstance(uri, str):
            raise SceneError(f"{src}: {where}.uri: expected a string, got {uri!r}")
        elif uri.startswith("data:"):
            try:
                available = len(base64.b64decode(uri[uri.index("base64,") + 7:], validate=True))
            except (ValueError, base64.binascii.Error):
                raise SceneError(f"{src}: {where}.uri: not a valid base64 data URI") from None
        else:
            file = source.path.parent / unquote(uri)
            if not file.is_file():
                raise SceneError(f"{src}: {where}.uri: buffer file not found: {file}")
            available = file.stat().st_size
        if available < declared:
            raise SceneError(f"{src}: {where}: byteLength is {declared} but only {available} bytes are "
                             "there (a truncated or missing .bin file?)")
        out.append(declared)
    return out


def _check_byte_ranges(source: _Source) -> None:
    """Check that every buffer view lies inside its buffer and every accessor inside its view."""
    src, header = source.src, source.header
    lengths = _buffer_lengths(source)
    buffers = _items(header, "buffers", src)
    views = _items(header, "bufferViews", src)
    for i, view in enumerate(views):
        where = f"bufferViews[{i}]"
        b = _index(view.get("buffer"), len(buffers), "buffers", src, f"{where}.buffer")
        start, size = view.get("byteOffset", 0), view.get("byteLength")
        for key, value in (("byteOffset", start), ("byteLength", size)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise SceneError(f"{src}: {where}.{key}: expected a byte count, got {value!r}")
        if start + size > lengths[b]:
            raise SceneError(f"{src}: {where}: bytes {start}..{start + size} lie outside buffers[{b}] "
                             f"({lengths[b]} bytes)")
    for i, acc in enumerate(_items(header, "accessors", src)):
        where = f"accessors[{i}]"
        ctype, atype, count = acc.get("componentType"), acc.get("type"), acc.get("count")
        if ctype not in _COMPONENT_BYTES:
            raise SceneError(f"{src}: {where}.componentType: unknown component type {ctype!r}")
        if atype not in _TYPE_COMPONENTS:
            raise SceneError(f"{src}: {where}.type: unknown accessor type {atype!r}")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise SceneError(f"{src}: {where}.count: expected a positive integer, got {count!r}")
        v = _ref(acc, "bufferView", views, "bufferViews", src, where)
        if v is None:
            continue
        element = _COMPONENT_BYTES[ctype] * _TYPE_COMPONENTS[atype]
        stride, offset = views[v].get("byteStride", element), acc.get("byteOffset", 0)
        for key, value in ((f"bufferViews[{v}].byteStride", stride), (f"{where}.byteOffset", offset)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise SceneError(f"{src}: {key}: expected a byte count, got {value!r}")
        end = offset + (count - 1) * stride + element
        if end > int(views[v]["byteLength"]):
            raise SceneError(f"{src}: {where}: {count} elements need {end} bytes but bufferViews[{v}] has "
                             f"{views[v]['byteLength']}")


# ----------------------------------------------------------------------------------------------
# node hierarchy


def _quaternion_matrix(q: np.ndarray, src: str, where: str) -> np.ndarray:
    """The 3x3 rotation of a glTF quaternion ``(x, y, z, w)`` (normalised here)."""
    norm = float(np.linalg.norm(q))
    if norm < 1e-12:
        raise SceneError(f"{src}: {where}.rotation: the quaternion {q.tolist()} has zero length")
    x, y, z, w = q / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _local_matrix(node: dict, src: str, where: str) -> np.ndarray:
    """A node's 4x4 transform relative to its parent: ``matrix`` (column-major) or T * R * S."""
    trs = sorted({"translation", "rotation", "scale"} & set(node))
    if "matrix" in node:
        if trs:
            raise SceneError(f"{src}: {where}: has both 'matrix' and {', '.join(trs)} (glTF allows one "
                             "or the other)")
        return _numbers(node, "matrix", [0.0] * 16, src, where).reshape(4, 4).T
    m = np.eye(4)
    m[:3, :3] = (_quaternion_matrix(_numbers(node, "rotation", [0, 0, 0, 1], src, where), src, where)
                 * _numbers(node, "scale", [1, 1, 1], src, where))
    m[:3, 3] = _numbers(node, "translation", [0, 0, 0], src, where)
    return m


def _parents(nodes: list[dict], src: str) -> dict[int, int]:
    """child -> parent; glTF nodes form disjoint trees (one parent at most, no node its own child)."""
    parent: dict[int, int] = {}
    for i, node in enumerate(nodes):
        children = node.get("children", [])
        if not isinstance(children, list):
            raise SceneError(f"{src}: nodes[{i}].children: expected a list of node indices")
        for k, c in enumerate(children):
            c = _index(c, len(nodes), "nodes", src, f"nodes[{i}].children[{k}]")
            if c in parent or c == i:
                other = "itself" if c == i else f"nodes[{parent[c]}]"
                raise SceneError(f"{src}: nodes[{i}].children[{k}]: nodes[{c}] is already a child of {other} "
                                 "(glTF nodes must form trees)")
            parent[c] = i
    return parent


def _scene_roots(header: dict, nodes: list[dict], parent: dict[int, int], src: str,
                 notes: list[str]) -> list[int]:
    """The root nodes of the active scene (``scene``, default 0; all root nodes without scenes)."""
    scenes = _items(header, "scenes", src)
    if not scenes:
        _note(notes, MAPPED, "the file defines no scene: every root node is used")
        return [i for i in range(len(nodes)) if i not in parent]
    s = _ref(header, "scene", scenes, "scenes", src, "<top level>") or 0
    if len(scenes) > 1:
        scene = _label(scenes[s], f"scenes[{s}]")
        _note(notes, DROPPED, f"only {scene} is imported; the file has {len(scenes)} scenes")
    roots = scenes[s].get("nodes", [])
    if not isinstance(roots, list):
        raise SceneError(f"{src}: scenes[{s}].nodes: expected a list of node indices")
    out = []
    for k, r in enumerate(roots):
        r = _index(r, len(nodes), "nodes", src, f"scenes[{s}].nodes[{k}]")
        if r in parent:
            raise SceneError(f"{src}: scenes[{s}].nodes[{k}]: nodes[{r}] is a child of nodes[{parent[r]}]; "
                             "a scene lists root nodes only")
        if r not in out:
            out.append(r)
    return out


def _world_matrices(header: dict, src: str, notes: list[str]) -> dict[int, np.ndarray]:
    """The world transform of every node of the active scene, by node index (ascending)."""
    nodes = _items(header, "nodes", src)
    parent = _parents(nodes, src)
    world: dict[int, np.ndarray] = {}
    stack = [(r, np.eye(4)) for r in reversed(_scene_roots(header, nodes, parent, src, notes))]
    while stack:  # the trees are acyclic: each node has one parent and the roots have none
        i, above = stack.pop()
        world[i] = above @ _local_matrix(nodes[i], src, f"nodes[{i}]")
        stack.extend((c, world[i]) for c in nodes[i].get("children", []))
    return dict(sorted(world.items()))


# ----------------------------------------------------------------------------------------------
# camera


def _image_size(aspect: float | None, width: int | None, height: int | None, src: str) -> tuple[int, int]:
    """``(width, height)`` in pixels from the caller's values and the camera's aspect ratio (w / h)."""
    for name, n in (("width", width), ("height", height)):
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise SceneError(f"{src}: {name}: must be a positive integer, got {n!r}")
    ratio = 1.0 if aspect is None else aspect
    if width is None and height is None:
        height = DEFAULT_HEIGHT
    if width is None:
        width = max(1, round(height * ratio))
    if height is None:
        height = max(1, round(width / ratio))
    return width, height


def _camera_label(header: dict, n: int, c: int, src: str) -> str:
    """E.g. ``cameras[0] 'Camera' at nodes[3] 'Camera'``."""
    cameras, nodes = _items(header, "cameras", src), _items(header, "nodes", src)
    return f"{_label(cameras[c], f'cameras[{c}]')} at {_label(nodes[n], f'nodes[{n}]')}"


def _camera_node(header: dict, world: dict[int, np.ndarray], src: str,
                 notes: list[str]) -> tuple[int, int] | None:
    """``(node, camera)`` indices of the first perspective camera of the scene (in node order);
    None if the scene has no camera (an orthographic one only: an error)."""
    nodes, cameras = _items(header, "nodes", src), _items(header, "cameras", src)
    found, orthographic = [], []
    for n in world:
        c = _ref(nodes[n], "camera", cameras, "cameras", src, f"nodes[{n}]")
        if c is None:
            continue
        kind = cameras[c].get("type")
        if kind == "perspective":
            found.append((n, c))
        elif kind == "orthographic":
            orthographic.append((n, c))
        else:
            raise SceneError(f"{src}: cameras[{c}].type: expected 'perspective' or 'orthographic', "
                             f"got {kind!r}")
    if not found and orthographic:
        raise SceneError(f"{src}: {_camera_label(header, *orthographic[0], src)}: orthographic cameras are not supported by jaxpt: "
                         "make it a perspective camera (in Blender: Camera properties > Lens > Type) "
                         "and re-export")
    if not found:
        return None
    for n, c in found[1:] + orthographic:
        _note(notes, DROPPED, f"{_camera_label(header, n, c, src)}: ignored (only the first perspective camera is used)")
    return found[0]


def _camera(header: dict, world: dict[int, np.ndarray], width: int | None, height: int | None,
            src: str, notes: list[str]) -> dict | None:
    """The scene dictionary's ``camera`` from the first perspective camera (see the module docs);
    None without one."""
    found = _camera_node(header, world, src, notes)
    if found is None:
        return None
    n, c = found
    cameras = _items(header, "cameras", src)
    where = f"cameras[{c}].perspective"
    persp = _object(cameras[c], "perspective", src, f"cameras[{c}]")
    if "yfov" not in persp:
        raise SceneError(f"{src}: {where}: missing required key 'yfov' (vertical field of view, radians)")
    yfov = _number(persp, "yfov", 0.0, src, where)
    if not 0.0 < yfov < math.pi:
        raise SceneError(f"{src}: {where}.yfov: must be in (0, pi) radians, got {yfov}")
    aspect = _number(persp, "aspectRatio", 1.0, src, where) if "aspectRatio" in persp else None
    if aspect is not None and aspect <= 0:
        raise SceneError(f"{src}: {where}.aspectRatio: must be positive, got {aspect}")
    w, h = _image_size(aspect, width, height, src)
    if aspect is not None and abs(w / h - aspect) > 1e-3 * aspect + 0.5 / h:
        _note(notes, APPROXIMATED, f"image {w}x{h} (aspect {w / h:.4g}) differs from cameras[{c}].aspectRatio "
                                   f"{aspect:.4g}: the vertical field of view is kept")
    m = world[n]
    eye = m[:3, 3]
    forward, up = m[:3, :3] @ [0.0, 0.0, -1.0], m[:3, :3] @ [0.0, 1.0, 0.0]
    if min(np.linalg.norm(forward), np.linalg.norm(up)) < 1e-12:
        raise SceneError(f"{src}: nodes[{n}]: the camera's world transform is singular (zero scale?)")
    forward = forward / np.linalg.norm(forward)
    up = up / np.linalg.norm(up)
    fov = math.degrees(yfov)
    _note(notes, MAPPED, f"camera: {_camera_label(header, n, c, src)} -> eye {_fmt(eye)}, direction "
                         f"{_fmt(forward)}, vertical fov {fov:.4g} deg, {w}x{h}")
    return {"eye": eye.tolist(), "target": (eye + forward).tolist(), "up": up.tolist(), "fov": fov,
            "fov_axis": "y", "width": w, "height": h}


def _fmt(v: Any) -> str:
    return "[" + ", ".join(f"{float(x):.4g}" for x in v) + "]"


# ----------------------------------------------------------------------------------------------
# materials


def pbr_to_material(base_color: Any, metallic: float, roughness: float) -> dict:
    """The jaxpt material of glTF metallic-roughness values (without textures and extensions):
    ``metallic >= 0.5``: "ggx" with alpha = roughness^2, or "mirror" when roughness^2 < 1e-3;
    else "lambertian". The albedo is ``base_color`` (linear RGB) clipped to [0, 1]."""
    albedo = np.clip(np.asarray(base_color, np.float64)[:3], 0.0, 1.0).tolist()
    if metallic < 0.5:
        return {"type": "lambertian", "albedo": albedo}
    alpha = float(np.clip(roughness, 0.0, 1.0)) ** 2
    if alpha < MIRROR_ALPHA:
        return {"type": "mirror", "albedo": albedo}
    return {"type": "ggx", "albedo": albedo, "alpha": min(alpha, 1.0)}


def _mean_texture(image: Any, *, srgb: bool) -> np.ndarray:
    """The mean RGB of a PIL image over its texels, decoded from sRGB to linear first if ``srgb``."""
    rgb = np.asarray(image.convert("RGB"), np.float64).reshape(-1, 3) / 255.0
    return (srgb_decode(rgb) if srgb else rgb).mean(axis=0)


def _texture(pbr: dict, key: str, tmat: Any, label: str, notes: list[str], *, srgb: bool) -> np.ndarray | None:
    """The mean colour of texture ``key`` of a material (``None`` when absent or not decodable)."""
    if key not in pbr:
        return None
    image = getattr(tmat, key, None) if tmat is not None else None
    if image is None:
        _note(notes, DROPPED, f"{label}: {key} could not be decoded (missing image or unsupported format): "
                              "its factor alone is used")
        return None
    mean = _mean_texture(image, srgb=srgb)
    _note(notes, APPROXIMATED, f"{label}: {key} averaged to its mean {'linear ' if srgb else ''}colour "
                               f"{_fmt(mean)} (jaxpt has no textures)")
    return mean


def _clipped(value: float, name: str, label: str, notes: list[str]) -> float:
    """``value`` clipped to [0, 1], with a note when it was outside."""
    if not 0.0 <= value <= 1.0:
        _note(notes, APPROXIMATED, f"{label}: {name} {value:.4g} is outside [0, 1]: clipped")
    return float(np.clip(value, 0.0, 1.0))


def _transmission(ext: dict, src: str, where: str) -> tuple[float, float]:
    """``(transmissionFactor, ior)`` from KHR_materials_transmission / KHR_materials_ior."""
    trans = _object(ext, "KHR_materials_transmission", src, f"{where}.extensions")
    ior = _object(ext, "KHR_materials_ior", src, f"{where}.extensions")
    return (_number(trans, "transmissionFactor", 0.0, src, f"{where}.extensions.KHR_materials_transmission"),
            _number(ior, "ior", 1.5, src, f"{where}.extensions.KHR_materials_ior"))


def _surface(pbr: dict, ext: dict, base: np.ndarray, tmat: Any, label: str, src: str, where: str,
             notes: list[str]) -> dict:
    """The jaxpt material entry of a glTF material's surface (its emission aside)."""
    metallic = _number(pbr, "metallicFactor", 1.0, src, f"{where}.pbrMetallicRoughness")
    roughness = _number(pbr, "roughnessFactor", 1.0, src, f"{where}.pbrMetallicRoughness")
    mr = _texture(pbr, "metallicRoughnessTexture", tmat, label, notes, srgb=False)
    if mr is not None:
        roughness, metallic = roughness * mr[1], metallic * mr[2]
    metallic = _clipped(metallic, "metallic", label, notes)
    roughness = _clipped(roughness, "roughness", label, notes)
    transmission, ior = _transmission(ext, src, where)
    if transmission > 0.5 and 0.25 <= ior <= 4.0 and ior != 1.0:
        _note(notes, APPROXIMATED, f"{label}: transmission {transmission:.4g} -> smooth dielectric, ior "
                                   f"{ior:.4g}, albedo = base colour (roughness and the opaque part dropped)")
        return {"type": "dielectric", "albedo": np.clip(base, 0.0, 1.0).tolist(), "ior": ior}
    if transmission > 0:
        why = "is <= 0.5" if transmission <= 0.5 else f"has an unsupported ior {ior:.4g}"
        _note(notes, DROPPED, f"{label}: KHR_materials_transmission ({transmission:.4g}) {why}: opaque")
    if "KHR_materials_ior" in ext:
        _note(notes, DROPPED, f"{label}: KHR_materials_ior ignored (used only for transmission)")
    entry = pbr_to_material(base, metallic, roughness)
    if 0.0 < metallic < 1.0:
        _note(notes, APPROXIMATED, f"{label}: metallic {metallic:.4g} rounded to {int(metallic >= 0.5)}")
    return entry


#: glTF sampler wrap modes -> jaxpt's (MIRRORED_REPEAT is approximated by repeat, with a note)
_WRAPS = {10497: "repeat", 33071: "clamp", 33648: "repeat"}


def _base_color_bitmap(header: dict, pbr: dict, tmat: Any, factor: np.ndarray, label: str, src: str,
                       where: str, notes: list[str]) -> Texture | None:
    """The base colour texture as a jaxpt bitmap albedo (sRGB-decoded, times ``baseColorFactor``,
    clipped to [0, 1]; wrap from its sampler's ``wrapS``), or ``None`` when the material has none,
    it cannot be decoded, or it uses texture coordinates other than ``TEXCOORD_0`` or a
    ``KHR_texture_transform`` (then its mean is used, with a note)."""
    return _bitmap(header, pbr, "baseColorTexture", tmat, factor, label, src, f"{where}.pbrMetallicRoughness",
                   notes, albedo=True)


def _bitmap(header: dict, owner: dict, key: str, tmat: Any, factor: np.ndarray, label: str, src: str,
            where: str, notes: list[str], *, albedo: bool) -> Texture | None:
    """Texture ``key`` of ``owner`` (a material or its pbrMetallicRoughness) as a jaxpt bitmap:
    sRGB-decoded times ``factor`` (clipped to [0, 1] for an ``albedo``), wrap from its sampler's
    ``wrapS``; ``None`` as described in :func:`_base_color_bitmap`."""
    info = _object(owner, key, src, where)
    image = getattr(tmat, key, None) if tmat is not None else None
    if not info or image is None:
        return None
    if info.get("texCoord", 0) != 0 or "KHR_texture_transform" in _object(info, "extensions", src, where):
        why = "uses TEXCOORD_" + str(info.get("texCoord")) if info.get("texCoord", 0) != 0 else \
            "has a KHR_texture_transform"
        _note(notes, APPROXIMATED, f"{label}: {key} {why} (jaxpt reads TEXCOORD_0 as it is): "
                                   "its mean is used")
        return None
    rgb = srgb_decode(np.asarray(image.convert("RGB"), np.float64) / 255.0) * np.asarray(factor)[:3]
    if albedo and rgb.max() > 1.0:
        _note(notes, APPROXIMATED, f"{label}: {key} x baseColorFactor exceeds 1: clipped to [0, 1]")
    wrap = "repeat"
    textures = _items(header, "textures", src)
    t = info.get("index")
    sampler_index = textures[t].get("sampler") if isinstance(t, int) and 0 <= t < len(textures) else None
    samplers = _items(header, "samplers", src)
    if isinstance(sampler_index, int) and 0 <= sampler_index < len(samplers):
        sampler = samplers[sampler_index]
        ws, wt = sampler.get("wrapS", 10497), sampler.get("wrapT", 10497)
        wrap = _WRAPS.get(ws, "repeat")
        if ws != wt or ws == 33648 or ws not in _WRAPS:
            _note(notes, APPROXIMATED, f"{label}: {key} sampler wrapS {ws} / wrapT {wt}: jaxpt wraps "
                                       f"both axes alike and has no mirrored repeat: {wrap}")
    h, w = rgb.shape[:2]
    what = "albedo" if albedo else "emission"
    _note(notes, MAPPED, f"{label}: {key} -> {w}x{h} bitmap {what} (bilinear, {wrap}, TEXCOORD_0)")
    rgb = np.clip(rgb, 0.0, 1.0) if albedo else np.maximum(rgb, 0.0)
    return Texture(rgb.astype(np.float32), wrap, f"{src}: {label} {key}")


def _material(i: int, mat: dict, tmat: Any, src: str, notes: list[str], header: dict | None = None
              ) -> tuple[dict, np.ndarray | Texture]:
    """``(jaxpt material entry, emission)`` of glTF material ``i`` (see the module docs): the
    emission is (3,), or a :class:`jaxpt.Texture` for an emissive texture on TEXCOORD_0."""
    where, label = f"materials[{i}]", _label(mat, f"materials[{i}]")
    pbr = _object(mat, "pbrMetallicRoughness", src, where)
    ext = _object(mat, "extensions", src, where)
    base = _numbers(pbr, "baseColorFactor", [1.0, 1.0, 1.0, 1.0], src, f"{where}.pbrMetallicRoughness")[:3]
    bitmap = _base_color_bitmap(header, pbr, tmat, base, label, src, where, notes)
    if bitmap is None:
        texture = _texture(pbr, "baseColorTexture", tmat, label, notes, srgb=True)
        if texture is not None:
            base = base * texture
    else:
        base = bitmap.image.reshape(-1, 3).mean(axis=0)
    if np.any((base < 0) | (base > 1)):
        _note(notes, APPROXIMATED, f"{label}: base colour {_fmt(base)} clipped to [0, 1]")
    entry = _surface(pbr, ext, base, tmat, label, src, where, notes)
    if bitmap is not None:
        entry["albedo"] = bitmap
    for key in ("normalTexture", "occlusionTexture"):
        if key in mat:
            _note(notes, DROPPED, f"{label}: {key} ignored")
    alpha_mode = mat.get("alphaMode", "OPAQUE")
    if alpha_mode in ("MASK", "BLEND"):
        _note(notes, DROPPED, f"{label}: alphaMode {alpha_mode} ignored: rendered opaque")
    other = sorted(set(ext) - set(_MATERIAL_EXTENSIONS))
    if other:
        _note(notes, DROPPED, f"{label}: extension(s) {', '.join(other)} ignored")
    emission = _emission(mat, ext, tmat, label, src, where, notes, header)
    emits = isinstance(emission, Texture) or bool(emission.any())
    if mat.get("doubleSided") is True and entry["type"] != "dielectric":
        entry["two_sided"] = True
        if emits:
            _note(notes, APPROXIMATED, f"{label}: doubleSided emitter emits from its front side only")
    kind = entry["type"] + (f" alpha {entry['alpha']:.4g}" if "alpha" in entry else "")
    albedo = "a texture" if isinstance(entry["albedo"], Texture) else _fmt(entry["albedo"])
    shown = "a texture" if isinstance(emission, Texture) else _fmt(emission)
    _note(notes, MAPPED, f"{label} -> {kind}, albedo {albedo}" + (f", emission {shown}" if emits else ""))
    return entry, emission


def _emission(mat: dict, ext: dict, tmat: Any, label: str, src: str, where: str,
              notes: list[str], header: dict | None = None) -> np.ndarray | Texture:
    """Front-side radiance: emissiveFactor x emissive strength, times the emissive texture (an
    emission texture on TEXCOORD_0; its mean where it cannot be mapped)."""
    factor = _numbers(mat, "emissiveFactor", [0.0, 0.0, 0.0], src, where)
    strength_ext = _object(ext, "KHR_materials_emissive_strength", src, f"{where}.extensions")
    strength = _number(strength_ext, "emissiveStrength", 1.0, src,
                       f"{where}.extensions.KHR_materials_emissive_strength")
    if header is not None and np.all(np.asarray(factor) >= 0) and np.any(np.asarray(factor) > 0):
        bitmap = _bitmap(header, mat, "emissiveTexture", tmat, np.asarray(factor) * strength, label, src, where,
                         notes, albedo=False)
        if bitmap is not None:
            return bitmap
    texture = _texture(mat, "emissiveTexture", tmat, label, notes, srgb=True)
    emission = factor * strength * (1.0 if texture is None else texture)
    if np.any(emission < 0):
        _note(notes, APPROXIMATED, f"{label}: negative emission {_fmt(emission)} clipped to 0")
    return np.maximum(emission, 0.0)


class _Materials:
    """The jaxpt materials of the glTF materials used by triangles, converted once each."""

    def __init__(self, header: dict, src: str, notes: list[str]) -> None:
        self.items = _items(header, "materials", src)
        self.src, self.notes, self.header = src, notes, header
        self.entries: dict[str, dict] = {}
        self._done: dict[int | None, tuple[str, np.ndarray]] = {}
        self._lambertian: list[str] = []

    def get(self, index: int | None, tmat: Any) -> tuple[str, np.ndarray | Texture]:
        """``(jaxpt material name, emission)`` of glTF material ``index`` (``None``: the default)."""
        if index not in self._done:
            if index is None:
                entry, emission = pbr_to_material([1.0, 1.0, 1.0], 1.0, 1.0), np.zeros(3)
                _note(self.notes, MAPPED, "primitives without a material use glTF's default material (white, "
                                          f"metallic 1, roughness 1) -> {DEFAULT_MATERIAL!r}: ggx alpha 1, "
                                          "albedo 1")
                name = self._unique(DEFAULT_MATERIAL)
            else:
                entry, emission = _material(index, self.items[index], tmat, self.src, self.notes, self.header)
                if entry["type"] == "lambertian":
                    self._lambertian.append(_label(self.items[index], f"materials[{index}]"))
                name = self.items[index].get("name")
                name = self._unique(name if isinstance(name, str) and name else f"material{index}")
            self.entries[name] = entry
            self._done[index] = (name, emission)
        return self._done[index]

    def note_dropped_specular(self) -> None:
        """One note for all non-metals: their specular layer is dropped."""
        if self._lambertian:
            _note(self.notes, DROPPED, f"the specular layer of glTF's non-metals (F0 0.04) is dropped, "
                                       f"lambertian with albedo = base colour: {', '.join(self._lambertian)}")

    def _unique(self, name: str) -> str:
        out, k = name, 1
        while out in self.entries:
            out, k = f"{name}_{k}", k + 1
        return out


# ----------------------------------------------------------------------------------------------
# geometry


@dataclass
class _Primitive:
    """A decoded triangle primitive: object-space ``vertices`` (V, 3), ``faces`` (F, 3), trimesh material."""

    vertices: np.ndarray
    faces: np.ndarray
    material: Any
    uv: np.ndarray | None = None  # (V, 2) surface uv: TEXCOORD_0 as stored (see jaxpt.textures)


def _resolver(path: Path) -> Any:
    """trimesh's resolver of the files next to ``path``, also for percent-encoded URIs (``a%20b.bin``)."""
    from trimesh.resolvers import FilePathResolver

    class _Resolver(FilePathResolver):
        def get(self, name: str) -> bytes:
            try:
                return super().get(unquote(name))
            except FileNotFoundError:
                return super().get(name)

    return _Resolver(str(path))


def _trimesh_geometry(source: _Source) -> list[dict]:
    """trimesh's decoded geometry entries (constructor keyword dicts), in its order."""
    from trimesh.exchange.gltf import load_glb
    from trimesh.exchange.gltf import load_gltf as trimesh_load_gltf

    loader = load_glb if source.is_glb else trimesh_load_gltf
    try:
        kwargs = loader(io.BytesIO(source.data), resolver=_resolver(source.path))
    except Exception as exc:  # trimesh raises many kinds; the JSON and byte ranges were checked above
        raise SceneError(f"{source.src}: trimesh could not decode the glTF meshes: "
                         f"{type(exc).__name__}: {exc}".replace("\n", " ")) from exc
    return list(kwargs.get("geometry", {}).values())


def _positions(entry: dict, accessor: dict, src: str, where: str) -> np.ndarray:
    """trimesh's vertex array as float64; integer positions (KHR_mesh_quantization) converted, with
    the ``normalized`` flag applied (trimesh ignores it)."""
    v = np.asarray(entry["vertices"])
    if v.ndim != 2 or v.shape[1] != 3 or len(v) != accessor["count"]:
        raise SceneError(f"{src}: {where}: trimesh returned vertices of shape {v.shape} for an accessor of "
                         f"{accessor['count']} VEC3 (an unexpected trimesh version?)")
    if v.dtype.kind in "iu" and accessor.get("normalized") is True:
        top = float(np.iinfo(v.dtype).max)
        return np.maximum(v / top, -1.0)
    return v.astype(np.float64)


def _check_primitive(prim: dict, accessors: list[dict], src: str, where: str) -> int:
    """Check a triangle primitive's POSITION / indices accessors; returns the POSITION accessor."""
    attributes = _object(prim, "attributes", src, where)
    if "POSITION" not in attributes:
        raise SceneError(f"{src}: {where}.attributes: missing POSITION")
    pos = _index(attributes["POSITION"], len(accessors), "accessors", src, f"{where}.attributes.POSITION")
    if accessors[pos].get("type") != "VEC3":
        raise SceneError(f"{src}: accessors[{pos}] ({where} POSITION): expected type VEC3, "
                         f"got {accessors[pos].get('type')!r}")
    idx = _ref(prim, "indices", accessors, "accessors", src, where)
    for a in (pos, idx):
        if a is not None and "sparse" in accessors[a]:
            raise SceneError(f"{src}: accessors[{a}] ({where}): sparse accessors are not supported for "
                             "positions and indices: re-export without sparse accessors")
    if "KHR_draco_mesh_compression" in _object(prim, "extensions", src, where):
        _require_draco(src, where)
    return pos


def _decode_primitives(source: _Source) -> dict[tuple[int, int], _Primitive]:
    """The triangle primitives of every mesh, by ``(mesh, primitive)`` index."""
    src, header = source.src, source.header
    accessors = _items(header, "accessors", src)
    meshes = _items(header, "meshes", src)
    wanted = []  # (mesh, primitive, mode) in trimesh's order
    for m, mesh in enumerate(meshes):
        prims = _items(mesh, "primitives", src, f"meshes[{m}]")
        for p, prim in enumerate(prims):
            mode = prim.get("mode", 4)
            if mode not in _MODES:
                raise SceneError(f"{src}: meshes[{m}].primitives[{p}].mode: unknown mode {mode!r}")
            if mode in _TRIANGLE_MODES:
                _check_primitive(prim, accessors, src, f"meshes[{m}].primitives[{p}]")
            if mode in _TRIMESH_MODES:
                wanted.append((m, p, mode))
    if not any(mode in _TRIANGLE_MODES for _, _, mode in wanted):
        return {}
    geometry = _trimesh_geometry(source)
    if len(geometry) != len(wanted):
        raise SceneError(f"{src}: trimesh decoded {len(geometry)} primitives where the file has {len(wanted)} "
                         "of modes POINTS/LINES/TRIANGLES/TRIANGLE_STRIP (an unexpected trimesh version?)")
    out = {}
    for (m, p, mode), entry in zip(wanted, geometry):
        if mode not in _TRIANGLE_MODES:
            continue
        where = f"meshes[{m}].primitives[{p}]"
        pos = meshes[m]["primitives"][p]["attributes"]["POSITION"]
        vertices = _positions(entry, accessors[pos], src, where)
        faces = np.asarray(entry.get("faces", np.zeros((0, 3))), np.int64).reshape(-1, 3)
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise SceneError(f"{src}: {where}: vertex index {int(faces.max())} out of range "
                             f"({len(vertices)} vertices)")
        visual = entry.get("visual")
        uv = getattr(visual, "uv", None)
        if uv is not None:  # trimesh returns 1 - TEXCOORD_0.v; glTF's own v is Mitsuba's surface v
            uv = np.asarray(uv, np.float64).reshape(-1, 2)
            uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1) if len(uv) == len(vertices) else None
        out[(m, p)] = _Primitive(vertices, faces, getattr(visual, "material", None), uv)
    return out


def _instances(header: dict, world: dict[int, np.ndarray], prims: dict[tuple[int, int], _Primitive],
               src: str, notes: list[str]) -> tuple[dict, list[dict], dict]:
    """``(materials, mesh entries, arrays)``: one world-space mesh per (node, triangle primitive)."""
    nodes, meshes = _items(header, "nodes", src), _items(header, "meshes", src)
    materials = _Materials(header, src, notes)
    entries, arrays = [], {}
    skipped: dict[str, list[str]] = defaultdict(list)
    for n, matrix in world.items():
        m = _ref(nodes[n], "mesh", meshes, "meshes", src, f"nodes[{n}]")
        if m is None:
            continue
        for p, prim in enumerate(meshes[m]["primitives"]):
            where = f"meshes[{m}].primitives[{p}]"
            if "targets" in prim:
                _note(notes, DROPPED, f"{where}: morph targets ignored (the base shape is used)")
            if "COLOR_0" in _object(prim, "attributes", src, where):
                _note(notes, DROPPED, f"{where}: vertex colours (COLOR_0) ignored")
            mode = prim.get("mode", 4)
            if mode not in _TRIANGLE_MODES or len(prims[(m, p)].faces) == 0:
                skipped[_MODES[mode] if mode not in _TRIANGLE_MODES else "empty"].append(where)
                continue
            decoded = prims[(m, p)]
            mat = _ref(prim, "material", materials.items, "materials", src, where)
            name, emission = materials.get(mat, decoded.material)
            key = f"node{n}_mesh{m}_prim{p}.ply"
            arrays[key] = (*apply_transform(matrix, decoded.vertices, decoded.faces), decoded.uv)
            entry = {"file": key, "material": name}
            if isinstance(emission, Texture):
                entry["emission"] = emission
            elif emission.any():
                entry["emission"] = emission.tolist()
            entries.append(entry)
    materials.note_dropped_specular()
    _average_textures_without_uv(materials.entries, entries, arrays, notes)
    for kind, where in skipped.items():
        what = "empty triangle primitives" if kind == "empty" else f"{kind} primitives (jaxpt renders triangles)"
        _note(notes, DROPPED, f"{len(where)} {what}: {', '.join(sorted(set(where)))}")
    if not entries:
        found = "; ".join(f"{len(w)} {k}" for k, w in skipped.items()) or "no mesh primitives"
        raise SceneError(f"{src}: no triangles: the scene's nodes have no TRIANGLES or TRIANGLE_STRIP "
                         f"primitives ({found}); jaxpt renders triangle meshes only")
    count = sum(len(a[1]) for a in arrays.values())
    _note(notes, MAPPED, f"geometry: {len(entries)} triangle primitive instance(s), {count} triangles, in world "
                         "space (node transforms applied; mirroring transforms swap the winding)")
    return materials.entries, entries, arrays


def _average_textures_without_uv(materials: dict, entries: list[dict], arrays: dict, notes: list[str]) -> None:
    """A bitmap albedo or emission used by a primitive without TEXCOORD_0 (which glTF forbids)
    becomes its mean."""
    for e in entries:
        if isinstance(e.get("emission"), Texture) and arrays[e["file"]][2] is None:
            mean = e["emission"].image.reshape(-1, 3).mean(axis=0)
            e["emission"] = mean.astype(np.float64).tolist()
            _note(notes, APPROXIMATED, f"{e['file']}: emissiveTexture averaged to its mean linear colour "
                                       f"{_fmt(mean)}: the primitive has no TEXCOORD_0")
    for name, entry in materials.items():
        if not isinstance(entry.get("albedo"), Texture):
            continue
        missing = [e["file"] for e in entries if e["material"] == name and arrays[e["file"]][2] is None]
        if missing:
            mean = entry["albedo"].image.reshape(-1, 3).mean(axis=0)
            entry["albedo"] = mean.astype(np.float64).tolist()
            _note(notes, APPROXIMATED, f"{name}: baseColorTexture averaged to its mean linear colour {_fmt(mean)}: "
                                       f"primitive(s) {', '.join(missing)} using it have no TEXCOORD_0")


def _node_features(header: dict, world: dict[int, np.ndarray], src: str, notes: list[str]) -> list[dict]:
    """The scene's ``KHR_lights_punctual`` lights as entries of the scene format's ``"lights"``
    (:func:`_punctual_light`), in node order; notes for what the nodes carry that jaxpt drops
    (skins, other extensions)."""
    nodes = _items(header, "nodes", src)
    top = _object(header, "extensions", src, "<top level>")
    lights = _items(_object(top, "KHR_lights_punctual", src, "extensions"), "lights", src,
                    "extensions.KHR_lights_punctual")
    out = []
    for n, matrix in world.items():
        node = _label(nodes[n], f"nodes[{n}]")
        ext = _object(nodes[n], "extensions", src, f"nodes[{n}]")
        if "KHR_lights_punctual" in ext:
            light = _object(ext, "KHR_lights_punctual", src, f"nodes[{n}].extensions")
            k = _ref(light, "light", lights, "extensions.KHR_lights_punctual.lights", src,
                     f"nodes[{n}].extensions.KHR_lights_punctual")
            if k is not None:
                out.append(_punctual_light(lights[k], matrix, f"extensions.KHR_lights_punctual.lights[{k}]",
                                           f"{_label(lights[k], f'lights[{k}]')} at {node}", src, notes))
        for name in sorted(set(ext) - {"KHR_lights_punctual"}):
            _note(notes, DROPPED, f"{node}: extension {name} ignored")
        if "skin" in nodes[n]:
            _note(notes, DROPPED, f"{node}: skin ignored (the rest pose is used)")
    return out


def _punctual_light(light: dict, m: np.ndarray, where: str, label: str, src: str, notes: list[str]) -> dict:
    """The scene format's entry of a ``KHR_lights_punctual`` light placed by its node's world
    matrix ``m``: at the node's origin, shining along its local -Z. glTF's photometric units map
    one to one as its emission does (candela -> radiant intensity, lux -> irradiance, as
    ``emissiveFactor`` x strength is taken as radiance): ``color`` x ``intensity``. A spot's cone
    angles are ``innerConeAngle`` (default 0) and ``outerConeAngle`` (default pi/4) with glTF's
    smooth profile; ``range`` is ignored (the inverse-square law to any distance), with a note."""
    kind = light.get("type")
    if kind not in DELTA_LIGHT_TYPES:
        raise SceneError(f"{src}: {where}.type: expected 'point', 'spot' or 'directional', got {kind!r}")
    color = _numbers(light, "color", [1.0, 1.0, 1.0], src, where)
    intensity = _number(light, "intensity", 1.0, src, where)
    if np.any(color < 0) or intensity < 0:
        raise SceneError(f"{src}: {where}: color and intensity must be >= 0")
    value = (color * intensity).tolist()
    axis = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
    if kind != "point" and not np.linalg.norm(axis) > 0:
        raise SceneError(f"{src}: {label}: the node's matrix flattens the light's direction")
    direction = (axis / max(np.linalg.norm(axis), 1e-300)).tolist()
    if "range" in light:
        _note(notes, APPROXIMATED, f"{label}: range {light['range']!r} ignored (jaxpt's lights follow the "
                                   "inverse-square law to any distance)")
    _note(notes, MAPPED, f"{label}: a {kind} light")
    name = light.get("name") if isinstance(light.get("name"), str) and light.get("name") else label
    if kind == "directional":
        return {"type": "directional", "name": name, "direction": direction, "irradiance": value}
    out = {"type": kind, "name": name, "position": m[:3, 3].tolist(), "intensity": value}
    if kind == "spot":
        cone = _object(light, "spot", src, where)
        inner = _number(cone, "innerConeAngle", 0.0, src, f"{where}.spot")
        outer = _number(cone, "outerConeAngle", math.pi / 4, src, f"{where}.spot")
        if not 0.0 <= inner < outer <= math.pi / 2:
            raise SceneError(f"{src}: {where}.spot: need 0 <= innerConeAngle < outerConeAngle <= pi/2, got "
                             f"{inner:g} and {outer:g}")
        out.update(direction=direction, cutoff_angle=math.degrees(outer), beam_width=math.degrees(inner),
                   falloff="smooth")
    return out


# ----------------------------------------------------------------------------------------------
# public entry points


def gltf_to_dict(path: str | Path, *, width: int | None = None, height: int | None = None,
                 overrides: SceneOverrides | None = None) -> tuple[dict, list[str], dict]:
    """Read a glTF 2.0 file (``.gltf`` or ``.glb``) into ``(data, notes, arrays)``: jaxpt's scene
    dictionary, the notes on what was mapped / approximated / dropped, and the world-space
    ``{file key: (vertices (V, 3) float64, faces (F, 3) int, uv (V, 2) or None)}`` its mesh entries refer to (see the
    module docs). ``width`` / ``height``: the image size in pixels (default: from the camera's aspect
    ratio, height 256). Without a camera the model gets one that frames it, and without an
    emitter a uniform sky (:mod:`jaxpt.scene_defaults`; each an ``"added: "`` note), unless
    ``overrides`` give them. Raises :class:`SceneError` naming the file and the glTF element."""
    path = Path(path)
    src = str(path)
    source = _read_source(path, src)
    header, notes = source.header, []
    _check_required_extensions(header, src)
    _check_byte_ranges(source)
    world = _world_matrices(header, src, notes)
    camera = _camera(header, world, width, height, src, notes)
    prims = _decode_primitives(source)
    materials, meshes, arrays = _instances(header, world, prims, src, notes)
    lights = _node_features(header, world, src, notes)
    data = {"camera": camera, "materials": materials, "meshes": meshes}
    if lights:
        data["lights"] = lights
    overrides = overrides or SceneOverrides()
    if camera is None:
        data["camera"] = camera = framing_camera([a[0] for a in arrays.values()],
                                                 *_image_size(None, width, height, src))
        if overrides.look_at is None:
            _note(notes, ADDED, f"camera: the file has none; one that frames the model: eye {_fmt(camera['eye'])}, "
                                f"target {_fmt(camera['target'])}, vertical fov {camera['fov']:g} deg "
                                "(set one with --look-at EYE TARGET)")
    data = apply_overrides(data, overrides)
    if not emits_light(data):
        data["environment"] = DEFAULT_ENVIRONMENT
        _note(notes, ADDED, "light: the file has no emitter jaxpt renders; a uniform white sky of radiance 1 "
                            "(set another with --env)")
    return data, notes, arrays


def load_gltf(path: str | Path, *, accel_kind: str | None = None, width: int | None = None,
              height: int | None = None, summary: Callable[[str], None] | None = None,
              overrides: SceneOverrides | None = None) -> Scene:
    """Load a glTF 2.0 file as a :class:`jaxpt.scene.Scene` (see :func:`gltf_to_dict` for the mapping).
    Every approximated, dropped or added item is issued as a :class:`jaxpt.JaxptWarning`; ``summary``, if
    given, receives the full summary (:func:`describe_gltf_import`: mapped, approximated, dropped, added)."""
    from jaxpt.environment import parse_environment

    data, notes, arrays = gltf_to_dict(path, width=width, height=height, overrides=overrides)
    src = str(path)
    if summary is not None:
        summary(describe_gltf_import(notes))
    for note in notes:
        if not note.startswith(MAPPED):
            warn(f"{src}: {note}")
    emission = lambda m: m["emission"] if isinstance(m.get("emission"), Texture) else tuple(m.get("emission", (0, 0, 0)))
    meshes = [MeshSpec(arrays[m["file"]][0], arrays[m["file"]][1], material=m["material"],
                       emission=emission(m), name=m["file"], uv=arrays[m["file"]][2])
              for m in data["meshes"]]
    cam = data["camera"]
    camera = CameraSpec(eye=tuple(cam["eye"]), target=tuple(cam["target"]), up=tuple(cam["up"]),
                        fov=cam["fov"], width=cam["width"], height=cam["height"], fov_axis=cam["fov_axis"])
    environment = parse_environment(data["environment"], Path(path).parent, src) if "environment" in data else None
    return build_scene(meshes, data["materials"], camera, source=src, accel_kind=accel_kind,
                       environment=environment, lights=data.get("lights"))


def _load_requested(path: Path, request: LoadRequest) -> Scene:
    """:func:`load_gltf` as :func:`jaxpt.load_scene` asks for it (:class:`jaxpt.scene.load.LoadRequest`)."""
    return load_gltf(path, accel_kind=request.accel_kind, summary=request.summary, overrides=request.overrides)


register_format((".gltf",), "glTF 2.0", _load_requested)
register_format((".glb",), "glTF 2.0 (binary)", _load_requested)
