"""Mitsuba 3 XML scenes -> jaxpt's JSON scene dictionary (host side; standard library and numpy).

:func:`mitsuba_xml_to_dict` reads the subset of Mitsuba 3's scene format that the common public
scenes use and returns the scene dictionary that :func:`jaxpt.scene.scene_from_dict` takes, plus
notes on what was mapped approximately or dropped; :func:`load_mitsuba_xml` builds the
:class:`jaxpt.scene.Scene` and issues the notes as warnings.

Supported (everything else raises :class:`SceneError` naming the file, the line of the element,
the plugin and what to do; with ``lenient=True`` an unsupported plugin or parameter is dropped and
a note says so):

* ``<include filename>`` (the included ``<scene>``'s elements take its place) and ``<path value>``
  (a folder searched for relative filenames before the scene's own folder, as Mitsuba's file
  resolver does); ``<default>`` and ``$name`` substitution in attribute values (``params``
  override the defaults, like ``mitsuba -D name=value``); ``<ref id>`` to any object declared with an ``id``; Mitsuba
  0.6 files (``version`` below 2.0) get their camelCase parameter names upgraded to snake_case,
  as Mitsuba does, and ``<srgb>`` colours are converted to linear RGB. ``<spectrum>`` values
  (wavelength:value pairs, a ``.spd`` file, one value, ``blackbody``) become linear sRGB as
  Mitsuba's RGB variants convert them (:mod:`jaxpt.spectra`).
* shapes ``obj``, ``ply``, ``serialized`` (``shape_index``), ``rectangle``, ``cube``, ``disk``, ``sphere`` (``center``/``radius``
  folded into ``to_world``); a nested ``area`` emitter; a nested or referenced BSDF, or Mitsuba's
  default (diffuse 0.5, or black for an emitter).
* BSDFs ``diffuse``, ``twosided``, ``conductor``/``roughconductor`` (GGX; the metal's Fresnel term
  is dropped with a note), smooth ``dielectric`` (Mitsuba's named IORs), ``null``.
* ``homogeneous`` media as a shape's ``interior`` (nested or referenced; ``albedo``, ``sigma_t``,
  ``scale``, a nested ``isotropic`` or ``hg`` phase function), see :mod:`jaxpt.media`.
* emitters ``area`` (nested in its shape, or declared with an ``id`` and referenced from it;
  ``radiance`` a colour or a ``bitmap``: an emission texture), ``constant``,
  ``envmap`` (at most one environment), and the delta lights ``point``, ``spot`` and
  ``directional`` (:mod:`jaxpt.delta_lights`; a point's ``to_world`` gives its position, a spot's
  and a directional light's local +z their direction, as in Mitsuba); sensors ``perspective``
  and ``thinlens`` with an ``hdrfilm`` and a ``box``, ``tent`` or ``gaussian`` pixel filter
  (:mod:`jaxpt.pixel_filters`; none given: Mitsuba's Gaussian); any sampler; the ``path`` and
  ``volpath`` integrators (both become jaxpt's ``mis``, which renders media as ``volpath`` does;
  ``hide_emitters`` as jaxpt's) and ``direct`` (``mis`` with ``max_depth`` 2).

Conventions: the camera's ``to_world`` maps camera space (x left, y up, z forward) to the world:
eye = M (0, 0, 0), target = eye + M (0, 0, 1), up = M (0, 1, 0) (directions); the field of view
is converted to a full angle along x or y. Transform steps apply in document order (each later
step acts after the earlier ones), as in Mitsuba.
"""

from __future__ import annotations

import math
import re
import xml.parsers.expat
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxpt.errors import SceneError
from jaxpt.io import srgb_decode
from jaxpt.scene import Scene, register_format, scene_from_dict
from jaxpt.transforms import look_at, rotate, scale, translate

if TYPE_CHECKING:
    from jaxpt.scene_defaults import SceneOverrides

__all__ = ["CONDUCTOR_PRESETS", "IOR_TABLE", "load_mitsuba_xml", "mitsuba_xml_to_dict", "snake_case"]

#: Mitsuba 3's named indices of refraction (``int_ior`` / ``ext_ior`` strings, case-insensitive)
IOR_TABLE = {
    "vacuum": 1.0, "helium": 1.000036, "hydrogen": 1.000132, "air": 1.000277, "carbon dioxide": 1.00045,
    "water": 1.3330, "acetone": 1.36, "ethanol": 1.361, "carbon tetrachloride": 1.461, "glycerol": 1.4729,
    "benzene": 1.501, "silicone oil": 1.52045, "bromine": 1.661, "water ice": 1.31, "fused quartz": 1.458,
    "pyrex": 1.470, "acrylic glass": 1.49, "polypropylene": 1.49, "bk7": 1.5046, "sodium chloride": 1.544,
    "amber": 1.55, "pet": 1.5750, "diamond": 2.419,
}

#: Mitsuba 3's conductor ``material`` presets (measured metals; jaxpt drops their Fresnel term)
CONDUCTOR_PRESETS = frozenset((
    "none", "Ag", "Al", "AlAs", "AlAs_palik", "AlSb", "AlSb_palik", "Au", "Be", "Be_palik", "Cr", "CsI",
    "CsI_palik", "Cu", "Cu2O", "Cu2O_palik", "CuO", "CuO_palik", "Cu_palik", "Hg", "HgTe", "HgTe_palik",
    "Hg_palik", "Ir", "Ir_palik", "K", "K_palik", "Li", "Li_palik", "MgO", "MgO_palik", "Mo", "Mo_palik",
    "Na_palik", "Nb", "Nb_palik", "Ni_palik", "Rh", "Rh_palik", "Se-e", "Se-e_palik", "Se", "Se_palik",
    "SiC", "SiC_palik", "SnTe", "SnTe_palik", "Ta", "Ta_palik", "Te-e", "Te-e_palik", "Te", "Te_palik",
    "ThF4", "ThF4_palik", "TiC", "TiC_palik", "TiN", "TiN_palik", "TiO2-e", "TiO2-e_palik", "TiO2",
    "TiO2_palik", "VC", "VC_palik", "VN", "VN_palik", "V_palik", "W", "a-C", "d-C", "d-C_palik",
))

_VALUE_TAGS = ("float", "integer", "boolean", "string", "rgb", "srgb", "spectrum", "point", "vector",
               "transform")
_OBJECT_TAGS = ("bsdf", "shape", "emitter", "sensor", "film", "sampler", "rfilter", "integrator",
                "texture", "medium", "phase", "volume")
_VALUE_ATTRS = {"float": {"name", "value"}, "integer": {"name", "value"}, "boolean": {"name", "value"},
                "string": {"name", "value"}, "rgb": {"name", "value"}, "srgb": {"name", "value"},
                "spectrum": {"name", "value", "filename", "type"}, "point": {"name", "value", "x", "y", "z"},
                "vector": {"name", "value", "x", "y", "z"}, "transform": {"name"}}
_STEP_ATTRS = {"translate": {"value", "x", "y", "z"}, "scale": {"value", "x", "y", "z"},
               "rotate": {"value", "x", "y", "z", "angle"}, "matrix": {"value"},
               "lookat": {"origin", "target", "up"}}
_TRANSFORM = {"to_world"}
_MESH_PARAMS = {"filename", "face_normals", "flip_normals", "flip_tex_coords", *_TRANSFORM}
_SHAPE_PARAMS = {"obj": _MESH_PARAMS, "ply": _MESH_PARAMS, "serialized": _MESH_PARAMS | {"shape_index"},
                 "rectangle": {"flip_normals", *_TRANSFORM},
                 "cube": {"flip_normals", *_TRANSFORM}, "disk": {"flip_normals", *_TRANSFORM},
                 "sphere": {"flip_normals", "center", "radius", *_TRANSFORM}}
_CONDUCTOR = {"material", "eta", "k", "specular_reflectance"}
_BSDF_PARAMS = {"diffuse": {"reflectance"}, "twosided": set(), "conductor": _CONDUCTOR,
                "roughconductor": _CONDUCTOR | {"distribution", "alpha", "alpha_u", "alpha_v",
                                                "sample_visible"},
                "dielectric": {"int_ior", "ext_ior", "specular_reflectance", "specular_transmittance"},
                "null": set()}
_MEDIUM_PARAMS = {"homogeneous": {"albedo", "sigma_t", "scale", "sample_emitters"}}
_PHASE_PARAMS = {"isotropic": set(), "hg": {"g"}}
_EMITTER_PARAMS = {"area": {"radiance"}, "constant": {"radiance"},
                   "envmap": {"filename", "scale", *_TRANSFORM}}
#: Mitsuba's delta lights (jaxpt.delta_lights): a point's ``to_world`` gives its position, a
#: spot's and a directional light's local +z their direction
_DELTA_PARAMS = {"point": {"position", "intensity", *_TRANSFORM},
                 "spot": {"intensity", "cutoff_angle", "beam_width", *_TRANSFORM},
                 "directional": {"direction", "irradiance", *_TRANSFORM}}
_CAMERA = {"fov", "fov_axis", "focal_length", "near_clip", "far_clip", "shutter_open", "shutter_close",
           *_TRANSFORM}
_SENSOR_PARAMS = {"perspective": _CAMERA | {"principal_point_offset_x", "principal_point_offset_y", "focus_distance"},
                  "thinlens": _CAMERA | {"aperture_radius", "focus_distance"}}
_FILM_PARAMS = {"hdrfilm": {"width", "height", "file_format", "pixel_format", "component_format",
                            "crop_offset_x", "crop_offset_y", "crop_width", "crop_height", "sample_border"}}
_INTEGRATOR_PARAMS = {"path": {"max_depth", "rr_depth", "hide_emitters"},
                      "volpath": {"max_depth", "rr_depth", "hide_emitters"},
                      "direct": {"emitter_samples", "bsdf_samples", "shading_samples", "hide_emitters"}}
_BITMAP_PARAMS = {"filename", "wrap_mode", "raw", "filter_type", "to_uv"}
_FOV_AXES = ("x", "y", "diagonal", "smaller", "larger")
_NEAR_CLIP, _FAR_CLIP = 1e-2, 1e4  # Mitsuba's defaults
_FILM_DIAGONAL_MM = math.hypot(36.0, 24.0)  # focal lengths refer to a 35 mm film (Mitsuba)
_LENIENT = " (use --lenient to drop it)"
_DEFAULT_BSDF = "the shape gets Mitsuba's default BSDF (diffuse 0.5; black for an emitter)"
_PARAM_REF = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")


# ----------------------------------------------------------------------------------------------
# the XML tree, with line numbers


#: A note repeated on several elements lists this many of their other lines.
NOTE_LINES_SHOWN = 5


@dataclass(eq=False)
class Node:
    """One XML element: ``tag``, attributes, the 1-based ``line`` of its start tag, children,
    and ``src``, the file it was read from (an ``<include>``d file's elements keep their own)."""

    tag: str
    attrs: dict[str, str]
    line: int
    children: list[Node] = field(default_factory=list)
    src: str = ""

    @property
    def label(self) -> str:
        """The element as written, e.g. ``<bsdf type="plastic">`` (its identifying attributes)."""
        keys = [k for k in ("type", "name", "id") if k in self.attrs]
        return "<" + " ".join([self.tag, *(f'{k}="{self.attrs[k]}"' for k in keys)]) + ">"

    def walk(self) -> Iterator[Node]:
        yield self
        for c in self.children:
            yield from c.walk()


def parse_xml(data: bytes, src: str) -> Node:
    """The element tree of an XML document, each element with its line; malformed XML raises
    :class:`SceneError` naming ``src`` and the line."""
    parser = xml.parsers.expat.ParserCreate()
    stack: list[Node] = []
    roots: list[Node] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        node = Node(tag, dict(attrs), parser.CurrentLineNumber, src=src)
        (stack[-1].children if stack else roots).append(node)
        stack.append(node)

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: stack.pop()
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        reason = xml.parsers.expat.ErrorString(exc.code)
        raise SceneError(f"{src}:{exc.lineno}: malformed XML: {reason} (column {exc.offset + 1}); "
                         "fix the file so that it is well-formed XML") from None
    return roots[0]


# ----------------------------------------------------------------------------------------------
# parameters, versions and names


def snake_case(name: str) -> str:
    """Mitsuba's upgrade of 0.6 parameter names: ``toWorld`` -> ``to_world``, ``intIOR`` -> ``int_ior``
    (an underscore before each run of capitals that follows a lower-case letter; the run lower-cased)."""
    return re.sub(r"(?<=[a-z])[A-Z]+", lambda m: "_" + m.group(0).lower(), name)


def _parse_version(root: Node, src: str) -> tuple[int, int, int]:
    text = root.attrs.get("version")
    if text is None:
        raise SceneError(f"{src}:{root.line}: <scene>: missing attribute version "
                         '(e.g. <scene version="3.0.0">)')
    if not re.fullmatch(r"\d+\.\d+\.\d+", text.strip()):
        raise SceneError(f'{src}:{root.line}: <scene>: version must be like "3.0.0", got {text!r}')
    major, minor, patch = (int(x) for x in text.strip().split("."))
    return major, minor, patch


def _collect_defaults(root: Node, params: dict[str, str], src: str) -> dict[str, str]:
    """The substitution table: the ``<default>`` values of the scene, overridden by ``params``."""
    table: dict[str, str] = {}
    top = {id(c) for c in root.children}
    for node in root.walk():
        if node.tag != "default":
            continue
        where = f"{src}:{node.line}: <default>"
        if id(node) not in top:
            raise SceneError(f"{where}: a <default> must be a direct child of <scene>; "
                             "move it to the top level")
        extra = sorted(set(node.attrs) - {"name", "value"})
        if extra or "name" not in node.attrs or "value" not in node.attrs:
            raise SceneError(f'{where}: expected <default name="..." value="..."/>, got attributes '
                             f"{sorted(node.attrs)}")
        table[node.attrs["name"]] = node.attrs["value"]
    return {**table, **params}


def _substitute(root: Node, table: dict[str, str], src: str) -> set[str]:
    """Replace ``$name`` in every attribute value (not in ``<default>``); returns the names used."""
    used: set[str] = set()
    for node in root.walk():
        if node.tag == "default":
            continue
        for key, value in node.attrs.items():
            def repl(m: re.Match, node: Node = node, key: str = key) -> str:
                name = m.group(1)
                if name not in table:
                    raise SceneError(f"{src}:{node.line}: {node.label}: attribute {key}={m.string!r} uses "
                                     f"undefined parameter ${name}; declare <default name=\"{name}\" "
                                     f"value=\"...\"/> at the top of the scene or pass it (params / -D)")
                used.add(name)
                return table[name]
            node.attrs[key] = _PARAM_REF.sub(repl, value)
    return used


def _check_params(params: Any, src: str) -> dict[str, str]:
    if params is None:
        return {}
    if not isinstance(params, dict):
        raise SceneError(f"{src}: params: expected a dict of name -> value, got {type(params).__name__}")
    out = {}
    for k, v in params.items():
        if not isinstance(k, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", k):
            raise SceneError(f"{src}: params: {k!r} is not a parameter name (letters, digits, _)")
        if isinstance(v, bool) or not isinstance(v, (str, int, float)):
            raise SceneError(f"{src}: params[{k!r}]: expected a string, got {v!r}")
        out[k] = str(v)
    return out


#: How deep ``<include>``s may nest (a file that includes itself is caught sooner, as a cycle).
INCLUDE_DEPTH = 16


def _expand_includes(root: Node, path: Path, search: list[Path], chain: tuple[Path, ...]) -> None:
    """Replace every ``<include filename="..."/>`` under ``root`` (read from ``path``) by the
    children of the included file's ``<scene>``, recursively, and take out every ``<path
    value="..."/>``, prepending its folder (relative to the file that names it) to ``search``, as
    Mitsuba's file resolver does. An included file is looked up beside the including file, then
    in ``search``; its elements keep their own file and line for messages. ``chain``: the files
    being read, the outermost first and ``path`` last (an include of one of them is a cycle)."""
    kept: list[Node] = []
    for child in root.children:
        where = f"{child.src}:{child.line}: {child.label}"
        if child.tag == "path":
            if set(child.attrs) != {"value"}:
                raise SceneError(f'{where}: expected <path value="folder"/>, got attributes {sorted(child.attrs)}')
            folder = (path.parent / child.attrs["value"]).resolve()
            if not folder.is_dir():
                raise SceneError(f"{where}: search folder not found: {folder} (relative to {path.parent})")
            search.insert(0, folder)
            continue
        if child.tag != "include":
            if child.children:
                _expand_includes(child, path, search, chain)
            kept.append(child)
            continue
        if set(child.attrs) != {"filename"}:
            raise SceneError(f'{where}: expected <include filename="..."/>, got attributes {sorted(child.attrs)}')
        name = child.attrs["filename"]
        found = locate(name, [path.parent, *search], where, "included file")
        if found.resolve() in chain:
            raise SceneError(f"{where}: {name} includes itself (through {' -> '.join(p.name for p in chain)})")
        if len(chain) >= INCLUDE_DEPTH:
            raise SceneError(f"{where}: includes nested more than {INCLUDE_DEPTH} deep")
        sub = parse_xml(_read(found, str(found)), str(found))
        if sub.tag != "scene":
            raise SceneError(f"{found}:{sub.line}: {sub.label}: an included file's root must be "
                             '<scene version="...">')
        _parse_version(sub, str(found))
        _expand_includes(sub, found, search, (*chain, found.resolve()))
        kept.extend(sub.children)
    root.children = kept


def locate(name: str, folders: list[Path], where: str, what: str) -> Path:
    """:func:`find_file`, or :class:`SceneError` ``where: WHAT not found: NAME (looked in ...)``."""
    found = find_file(name, folders)
    if found is None:
        raise SceneError(f"{where}: {what} not found: {name} (looked in {', '.join(str(f) for f in folders)})")
    return found


def find_file(name: str, folders: list[Path]) -> Path | None:
    """``name`` itself if it is absolute, else the first of ``folders``/``name`` that is a file."""
    if Path(name).is_absolute():
        return Path(name) if Path(name).is_file() else None
    for folder in folders:
        if (folder / name).is_file():
            return folder / name
    return None


def _register_ids(root: Node, src: str) -> dict[str, Node]:
    ids: dict[str, Node] = {}
    for node in root.walk():
        if node.tag in _OBJECT_TAGS and "id" in node.attrs:
            key = node.attrs["id"]
            if key in ids:
                raise SceneError(f"{src}:{node.line}: {node.label}: duplicate id {key!r} (also declared at "
                                 f"line {ids[key].line}); give each object its own id")
            ids[key] = node
    return ids


def _coordinate_up(d: np.ndarray) -> np.ndarray:
    """The first tangent of Mitsuba's ``coordinate_system(d)``: the up vector of a ``lookat``
    without ``up`` (Duff et al. 2017)."""
    sign = math.copysign(1.0, d[2])
    a = -1.0 / (sign + d[2])
    b = d[0] * d[1] * a
    return np.array([1.0 + sign * d[0] * d[0] * a, sign * b, -sign * d[0]])


# ----------------------------------------------------------------------------------------------
# the importer


@dataclass
class Prop:
    """A parameter of a plugin: ``kind`` (a value tag, or ``"texture"``), its parsed ``value`` and
    the element that gave it (for error lines)."""

    kind: str
    value: Any
    node: Node


@dataclass
class _Result:
    data: dict
    notes: list[str]
    mesh_lines: list[Node]  # meshes[i] came from this <shape>
    material_nodes: dict[str, Node]  # materials[name] came from this <bsdf> (or <shape>)


class _Importer:
    """Converts one parsed scene; keeps the notes, the materials and meshes made so far."""

    def __init__(self, src: str, base_dir: Path, lenient: bool, ids: dict[str, Node],
                 search: list[Path] | None = None):
        self.src, self.base_dir, self.lenient, self.ids = src, base_dir, lenient, ids
        self.search = [base_dir] if search is None else search  # folders for relative filenames
        self._notes: list[tuple[int, str, str]] = []  # (line, file, '<element>: text')
        self._stack: list[str] = []  # ids of the objects being converted (reference cycles)
        self._bsdfs: dict[int, dict | None] = {}  # id(node) -> material (None: dropped)
        self._names: dict[int, str] = {}  # id(node) -> material name
        self.materials: dict[str, tuple[int, dict, Node]] = {}  # name -> (sort key, material, node)
        self.meshes: list[dict] = []
        self.mesh_nodes: list[Node] = []
        self.media: dict[str, dict] = {}  # name -> jaxpt medium
        self._media_names: dict[int, str | None] = {}  # id(node) -> medium name (None: dropped)
        self.environment: tuple[dict, Node] | None = None
        self.lights: list[dict] = []  # point, spot and directional lights (the scene format's "lights")
        self._direct_without_bsdf_samples: Node | None = None
        self.sensors: list[Node] = []
        self.integrators: list[Node] = []

    # messages ----------------------------------------------------------------------------

    def at(self, node: Node) -> str:
        return f"{node.src or self.src}:{node.line}: {node.label}"

    def error(self, node: Node, message: str) -> SceneError:
        return SceneError(f"{self.at(node)}: {message}")

    def note(self, node: Node, message: str) -> None:
        self._notes.append((node.line, node.src or self.src, f"{node.label}: {message}"))

    @property
    def notes(self) -> list[str]:
        """The notes in the order of their lines in the file, each ``file:line: <element>: text``;
        the same note on several elements (the same element as written and the same text) is
        one line, with the count and the other lines (the first :data:`NOTE_LINES_SHOWN`)."""
        groups: dict[str, list[tuple[str, int]]] = {}
        for line, src, text in sorted(self._notes, key=lambda n: (n[1] != self.src, n[1], n[0])):
            groups.setdefault(text, []).append((src, line))
        out = []
        for text, where in groups.items():
            (src, line), rest = where[0], where[1:]
            also = ""
            if rest:
                shown = ", ".join(f"{s}:{ln}" if s != src else str(ln) for s, ln in rest[:NOTE_LINES_SHOWN])
                also = f" ({len(where)} times; also at {shown}{', ...' if len(rest) > NOTE_LINES_SHOWN else ''})"
            out.append(f"{src}:{line}: {text}{also}")
        return out

    def unsupported(self, node: Node, message: str, instead: str = "") -> None:
        """Raise for an unsupported piece, or (lenient) note that it was dropped and what is used
        ``instead``."""
        if not self.lenient:
            raise self.error(node, message + _LENIENT)
        self.note(node, f"{message}: dropped" + (f"; {instead}" if instead else ""))

    # references and parameters -----------------------------------------------------------

    def plugin_type(self, node: Node) -> str:
        if "type" not in node.attrs:
            raise self.error(node, f'missing attribute type (e.g. <{node.tag} type="...">)')
        return node.attrs["type"]

    def resolve(self, node: Node) -> Node:
        """The object a ``<ref>`` names (``node`` itself if it is not a ref)."""
        if node.tag != "ref":
            return node
        extra = sorted(set(node.attrs) - {"id", "name"})
        if extra or "id" not in node.attrs:
            raise self.error(node, f'expected <ref id="..."/> or <ref name="..." id="..."/>, got attributes '
                                   f"{sorted(node.attrs)}")
        key = node.attrs["id"]
        if key in self._stack:
            chain = " -> ".join([*self._stack[self._stack.index(key):], key])
            raise self.error(node, f"reference cycle: {chain}; an object cannot contain itself")
        if key not in self.ids:
            known = ", ".join(sorted(self.ids)) or "none"
            raise self.error(node, f"unknown id {key!r}; declared ids: {known} (declare the object with "
                                   f'id="{key}")')
        return self.ids[key]

    @contextmanager
    def building(self, node: Node) -> Iterator[None]:
        """Mark ``node`` as being converted (so that a reference back to it is a cycle)."""
        key = node.attrs.get("id")
        if key is not None:
            self._stack.append(key)
        try:
            yield
        finally:
            if key is not None:
                self._stack.pop()

    def props(self, node: Node, allowed: set[str]) -> tuple[dict[str, Prop], list[Node]]:
        """The parameters of plugin ``node`` (checked against ``allowed``) and its nested objects
        (references resolved)."""
        props: dict[str, Prop] = {}
        objects: list[Node] = []
        for child in node.children:
            if child.tag == "default":
                raise self.error(child, "a <default> must be a direct child of <scene>")
            if child.tag not in _VALUE_TAGS and child.tag not in _OBJECT_TAGS and child.tag != "ref":
                raise self.error(child, f"unknown element <{child.tag}> in {node.label}")
            target = child if child.tag in _VALUE_TAGS else self.resolve(child)
            if target.tag not in _VALUE_TAGS and target.tag != "texture":
                objects.append(target)
                continue
            name = child.attrs.get("name") or target.attrs.get("name")
            if name is None:
                raise self.error(child, f'missing attribute name (e.g. <{child.tag} name="..." .../>)')
            if name in props:
                raise self.error(child, f"parameter {name!r} given twice "
                                        f"(also at line {props[name].node.line})")
            if name not in allowed:
                self._unknown_param(child, name, node, allowed)
                continue
            prop = self.texture_prop(target) if target.tag == "texture" else \
                self.value(child, emitter=node.tag == "emitter")
            if prop is not None:
                props[name] = prop
        return props, objects

    def _unknown_param(self, child: Node, name: str, plugin: Node, allowed: set[str]) -> None:
        hint = ""
        if snake_case(name) in allowed:
            hint = (f"; Mitsuba 3 spells it {snake_case(name)!r} (a Mitsuba 0.6 file? then declare "
                    '<scene version="0.6.0">)')
        self.unsupported(child, f"unsupported parameter {name!r} of {plugin.label} (line {plugin.line}); "
                                f"supported: {', '.join(sorted(allowed)) or 'none'}{hint}")

    def texture_prop(self, node: Node) -> Prop:
        return Prop("texture", self.plugin_type(node), node)

    # values --------------------------------------------------------------------------------

    def attr(self, node: Node, key: str) -> str:
        if key not in node.attrs:
            raise self.error(node, f"missing attribute {key}")
        return node.attrs[key]

    def number(self, node: Node, text: str, what: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise self.error(node, f"{what}: expected a number, got {text!r}") from None
        if not math.isfinite(x):
            raise self.error(node, f"{what}: must be finite, got {text!r}")
        return x

    def numbers(self, node: Node, text: str, counts: tuple[int, ...], what: str) -> list[float]:
        parts = [p for p in re.split(r"[\s,]+", text.strip()) if p]
        if len(parts) not in counts:
            raise self.error(node, f"{what}: expected {' or '.join(map(str, counts))} numbers, got {text!r}")
        return [self.number(node, p, what) for p in parts]

    def xyz(self, node: Node, default: float, what: str) -> list[float]:
        """A 3-vector from ``value="x, y, z"`` or from the attributes x, y, z (missing: ``default``)."""
        if "value" in node.attrs:
            if any(k in node.attrs for k in "xyz"):
                raise self.error(node, "give either value or x/y/z, not both")
            return self.numbers(node, node.attrs["value"], (3,), what)
        return [self.number(node, node.attrs[k], f"{what}.{k}") if k in node.attrs else default
                for k in "xyz"]

    def value(self, node: Node, emitter: bool = False) -> Prop | None:
        """The parsed value element ``node`` (None: an unsupported value dropped, lenient);
        ``emitter``: it is a parameter of an emitter (spectra convert differently)."""
        allowed = _VALUE_ATTRS[node.tag]
        extra = sorted(set(node.attrs) - allowed)
        if extra:
            raise self.error(node, f"unexpected attribute(s) {', '.join(extra)}; "
                                   f"allowed: {', '.join(sorted(allowed))}")
        tag = node.tag
        if tag == "transform":
            return Prop(tag, self.transform(node), node)
        if tag in ("point", "vector"):
            return Prop(tag, self.xyz(node, 0.0, tag), node)
        if tag == "spectrum":
            return self.spectrum(node, emitter)
        text = self.attr(node, "value")
        if tag == "float":
            return Prop(tag, self.number(node, text, "value"), node)
        if tag == "integer":
            if not re.fullmatch(r"\s*[+-]?\d+\s*", text):
                raise self.error(node, f"value: expected an integer, got {text!r}")
            return Prop(tag, int(text), node)
        if tag == "boolean":
            if text.strip().lower() not in ("true", "false"):
                raise self.error(node, f"value: expected true or false, got {text!r}")
            return Prop(tag, text.strip().lower() == "true", node)
        if tag == "string":
            return Prop(tag, text, node)
        return Prop("rgb", self.rgb(node, text, srgb=tag == "srgb"), node)

    def rgb(self, node: Node, text: str, *, srgb: bool) -> list[float]:
        """``r, g, b`` or one grey value; ``srgb``: also ``#rrggbb``, converted to linear RGB."""
        if srgb and re.fullmatch(r"\s*#[0-9a-fA-F]{6}\s*", text):
            h = text.strip()[1:]
            c = [int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)]
        else:
            c = self.numbers(node, text, (1, 3), "value")
            c = c * 3 if len(c) == 1 else c
        return [float(x) for x in srgb_decode(np.asarray(c))] if srgb else c

    def spectrum(self, node: Node, emitter: bool) -> Prop:
        """A ``<spectrum>`` as linear sRGB, converted as Mitsuba's RGB variants do
        (:mod:`jaxpt.spectra`): ``value="w1:v1, w2:v2, ..."`` (nm, increasing), ``filename`` (a
        ``.spd`` file), ``value="v"`` (grey; for an ``emitter``, ``v`` times the equal-energy white),
        or ``type="blackbody"`` with a ``temperature`` (K)."""
        from jaxpt import spectra

        if "type" in node.attrs:
            return Prop("rgb", self.blackbody(node), node)
        if "filename" in node.attrs:
            if "value" in node.attrs:
                raise self.error(node, "give either value or filename, not both")
            found = locate(node.attrs["filename"], self.search, self.at(node), "spectrum file")
            try:
                wl, v = spectra.read_spd(found.read_text(errors="replace"))
            except ValueError as exc:
                raise self.error(node, f"{found}: {exc}") from None
        else:
            text = self.attr(node, "value")
            if ":" not in text:
                x = self.number(node, text, "value")
                rgb = x * spectra.XYZ_TO_SRGB.sum(axis=1) if emitter else np.full(3, x)
                return Prop("rgb", [float(c) for c in rgb], node)
            pairs = [p for p in re.split(r"\s*,\s*", text.strip()) if p]
            wl, v = np.empty(len(pairs)), np.empty(len(pairs))
            for i, pair in enumerate(pairs):
                parts = pair.split(":")
                if len(parts) != 2:
                    raise self.error(node, f"value: expected wavelength:value pairs separated by commas, got "
                                           f"{pair!r}")
                wl[i], v[i] = (self.number(node, q, "value") for q in parts)
        if len(wl) < 2 or np.any(np.diff(wl) <= 0):
            raise self.error(node, "a spectrum needs at least two wavelengths, in increasing order")
        rgb, clamped = spectra.spectrum_to_rgb(wl, v, emitter=emitter)
        if clamped:
            self.note(node, f"out-of-gamut colour clamped to {np.round(rgb, 6).tolist()}, as Mitsuba does")
        return Prop("rgb", [float(c) for c in rgb], node)

    def blackbody(self, node: Node) -> list[float]:
        """``<spectrum type="blackbody"><float name="temperature" .../></spectrum>``: Planck's law in
        W m^-2 sr^-1 nm^-1 (Mitsuba's spectral variants; its RGB variants have no black body)."""
        from jaxpt import spectra

        if node.attrs["type"] != "blackbody":
            raise self.error(node, f"unknown spectrum type {node.attrs['type']!r}; jaxpt converts blackbody, "
                                   "wavelength:value pairs, a .spd file or one value")
        if set(node.attrs) - {"type", "name"}:
            raise self.error(node, "a blackbody spectrum takes only type and name attributes and a "
                                   "<float name=\"temperature\"> inside")
        props, objects = self.props(node, {"temperature"})
        if objects:
            raise self.error(objects[0], f"{node.label} takes no nested objects")
        if "temperature" not in props:
            raise self.error(node, 'missing <float name="temperature" value="..."/> (kelvin)')
        t = self.get_float(props, "temperature", 0.0)
        if t <= 0:
            raise self.error(props["temperature"].node, f"temperature: must be > 0 K, got {t}")
        return [float(c) for c in spectra.blackbody_rgb(t)]

    # transforms ----------------------------------------------------------------------------

    def transform(self, node: Node) -> np.ndarray:
        """The 4x4 matrix of a ``<transform>``: its steps applied in document order, validated."""
        m = np.eye(4)
        for step in node.children:
            m = self.step(step) @ m
        self.check_matrix(node, m)
        return m

    def step(self, node: Node) -> np.ndarray:
        if node.tag not in _STEP_ATTRS:
            raise self.error(node, f"unknown transform step <{node.tag}>; steps: {', '.join(_STEP_ATTRS)}")
        extra = sorted(set(node.attrs) - _STEP_ATTRS[node.tag])
        if extra:
            raise self.error(node, f"unexpected attribute(s) {', '.join(extra)}; allowed: "
                                   f"{', '.join(sorted(_STEP_ATTRS[node.tag]))}")
        if node.children:
            raise self.error(node.children[0], f"a transform step takes no children "
                                               f"({node.label} at line {node.line})")
        if node.tag == "translate":
            return translate(self.xyz(node, 0.0, "translate"))
        if node.tag == "scale":
            if "value" in node.attrs and len(node.attrs["value"].replace(",", " ").split()) == 1:
                return scale(self.number(node, node.attrs["value"], "value"))
            return scale(self.xyz(node, 1.0, "scale"))
        if node.tag == "rotate":
            return self.rotation(node)
        if node.tag == "matrix":
            v = self.numbers(node, self.attr(node, "value"), (16, 9), "value")
            if len(v) == 16:
                return np.array(v).reshape(4, 4)
            m = np.eye(4)
            m[:3, :3] = np.array(v).reshape(3, 3)
            return m
        return self.lookat(node)

    def rotation(self, node: Node) -> np.ndarray:
        """Mitsuba's ``rotate``: Rodrigues' formula with the axis as given. Mitsuba 3 does not normalise
        the axis, so a non-unit axis also scales and shears; that is kept (with a note)."""
        axis = np.array(self.xyz(node, 0.0, "axis"))
        if not np.any(axis):
            raise self.error(node, 'the rotation axis is zero; give x, y, z or value="x, y, z"')
        degrees = self.number(node, self.attr(node, "angle"), "angle (degrees)")
        length = float(np.linalg.norm(axis))
        if abs(length - 1.0) <= 1e-6:
            return rotate(axis, degrees)
        self.note(node, f"the rotation axis has length {length:.6g}: Mitsuba 3 does not normalise it, so "
                        "this step also scales and shears (kept as Mitsuba renders it); give a unit axis "
                        "for a pure rotation")
        t = math.radians(degrees)
        k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
        m = np.eye(4)
        m[:3, :3] = math.cos(t) * np.eye(3) + math.sin(t) * k + (1.0 - math.cos(t)) * np.outer(axis, axis)
        return m

    def lookat(self, node: Node) -> np.ndarray:
        origin, target = (np.array(self.numbers(node, self.attr(node, k), (3,), k))
                          for k in ("origin", "target"))
        d = target - origin
        if not np.any(d):
            raise self.error(node, "origin and target coincide")
        up = (np.array(self.numbers(node, node.attrs["up"], (3,), "up")) if "up" in node.attrs
              else _coordinate_up(d / np.linalg.norm(d)))
        try:
            return look_at(origin, target, up)
        except ValueError as exc:
            raise self.error(node, f"{exc}; give another up") from None

    def check_matrix(self, node: Node, m: np.ndarray) -> None:
        """The rules of :func:`jaxpt.transforms.parse_to_world`, reported at ``node``."""
        if not np.all(np.isfinite(m)):
            raise self.error(node, "the matrix has non-finite entries")
        if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0]):
            raise self.error(node, "the last row must be 0 0 0 1 (no projective transforms), "
                                   f"got {m[3].tolist()}")
        det = float(np.linalg.det(m[:3, :3]))
        size = float(np.abs(m[:3, :3]).max())
        if not math.isfinite(det) or abs(det) <= 1e-12 * max(size, 1e-300) ** 3:
            raise self.error(node, f"the matrix is singular (determinant {det:.3g}): it flattens the object; "
                                   "check its scale and matrix steps")

    # typed getters ---------------------------------------------------------------------------

    def get(self, props: dict[str, Prop], name: str, kinds: tuple[str, ...], what: str) -> Prop | None:
        p = props.get(name)
        if p is not None and p.kind not in kinds:
            raise self.error(p.node, f"{name}: expected {what}, got <{p.node.tag}>")
        return p

    def get_float(self, props: dict[str, Prop], name: str, default: float) -> float:
        p = props.get(name)
        if p is not None and p.kind == "texture":
            self.unsupported(p.node, f"{name}: textures are not supported yet", f"using {default}")
            return default
        p = self.get(props, name, ("float", "integer"), "a <float>")
        return default if p is None else float(p.value)

    def get_int(self, props: dict[str, Prop], name: str, default: int) -> int:
        p = self.get(props, name, ("integer",), "an <integer>")
        return default if p is None else int(p.value)

    def get_bool(self, props: dict[str, Prop], name: str, default: bool) -> bool:
        p = self.get(props, name, ("boolean",), "a <boolean>")
        return default if p is None else bool(p.value)

    def get_string(self, props: dict[str, Prop], name: str, default: str | None) -> str | None:
        p = self.get(props, name, ("string",), "a <string>")
        return default if p is None else str(p.value)

    def get_color(self, props: dict[str, Prop], name: str, default: float, *,
                  hi: float | None, texture: bool = False) -> list[float] | dict:
        """A colour parameter (``<rgb>``, constant ``<spectrum>`` or ``<float>``), checked to lie in
        ``[0, hi]``; with ``texture``, a ``<texture type="bitmap">`` gives a jaxpt texture object
        (:meth:`bitmap`); other textures are not supported (lenient: the default)."""
        p = props.get(name)
        if p is None:
            return [default] * 3
        if p.kind == "texture":
            if texture and p.value == "bitmap":
                return self.bitmap(p.node, name)
            what = "bitmap textures are supported only for albedos and area radiance" if p.value == "bitmap" else \
                "only 'bitmap' textures are supported"
            self.unsupported(p.node, f"{name}: {p.value!r} texture: {what}; use a constant <rgb>",
                             f"using grey {default}")
            return [default] * 3
        p = self.get(props, name, ("rgb", "float", "integer"), "a colour (<rgb>, <spectrum> or <float>)")
        c = [float(p.value)] * 3 if p.kind in ("float", "integer") else list(p.value)
        if min(c) < 0 or (hi is not None and max(c) > hi):
            bounds = ">= 0" if hi is None else f"in [0, {hi:g}]"
            raise self.error(p.node, f"{name}: must be {bounds}, got {c}")
        return c

    def bitmap(self, node: Node, name: str) -> dict:
        """The jaxpt texture object (see :mod:`jaxpt.textures`) of a ``<texture type="bitmap">``:
        ``filename`` (relative to the XML file), ``wrap_mode`` (repeat, clamp; mirror is not
        supported), ``raw``; ``filter_type`` nearest and ``to_uv`` are not supported."""
        props, objects = self.props(node, _BITMAP_PARAMS)
        if objects:
            raise self.error(objects[0], f"{node.label} (line {node.line}) takes no nested objects")
        wrap = self.get_string(props, "wrap_mode", "repeat")
        if wrap not in ("repeat", "clamp"):
            self.unsupported(props["wrap_mode"].node, f"wrap_mode {wrap!r} is not supported (repeat, clamp)",
                             "using repeat")
            wrap = "repeat"
        if self.get_string(props, "filter_type", "bilinear") != "bilinear":
            self.unsupported(props["filter_type"].node, "filter_type nearest is not supported (jaxpt filters "
                                                        "bilinearly)", "using bilinear")
        if "to_uv" in props:
            self.unsupported(props["to_uv"].node, "a texture transform (to_uv) is not supported",
                             "using the mesh's uv as they are")
        filename = self.file(node, props, f"{name} bitmap texture")
        return {"texture": filename, "wrap": wrap, "raw": self.get_bool(props, "raw", False)}

    def get_matrix(self, props: dict[str, Prop], name: str) -> np.ndarray | None:
        p = self.get(props, name, ("transform",), "a <transform>")
        return None if p is None else p.value

    # BSDFs ---------------------------------------------------------------------------------

    def bsdf(self, node: Node) -> dict | None:
        """The jaxpt material of a ``<bsdf>`` (converted once); None if dropped (lenient)."""
        key = id(node)
        if key not in self._bsdfs:
            with self.building(node):
                self._bsdfs[key] = self._convert_bsdf(node)
        return self._bsdfs[key]

    def _convert_bsdf(self, node: Node) -> dict | None:
        kind = self.plugin_type(node)
        if kind not in _BSDF_PARAMS:
            self.unsupported(node, f"unsupported BSDF {kind!r}; supported: {', '.join(_BSDF_PARAMS)}",
                             _DEFAULT_BSDF)
            return None
        props, objects = self.props(node, _BSDF_PARAMS[kind])
        if kind == "twosided":
            return self._twosided(node, objects)
        if objects:
            raise self.error(objects[0], f"{node.label} (line {node.line}) takes no nested objects")
        if kind == "diffuse":
            return {"type": "lambertian", "albedo": self.get_color(props, "reflectance", 0.5, hi=1.0, texture=True)}
        if kind == "dielectric":
            return self._dielectric(node, props)
        if kind == "null":
            return {"type": "null"}
        return self._conductor(node, props, rough=kind == "roughconductor")

    def _twosided(self, node: Node, objects: list[Node]) -> dict | None:
        inner = [o for o in objects if o.tag == "bsdf"]
        if len(inner) != len(objects) or not 1 <= len(inner) <= 2:
            raise self.error(node, "a twosided BSDF wraps one nested <bsdf> (or a <ref> to one)")
        if len(inner) == 2:
            self.unsupported(inner[1], "different BSDFs on the front and back are not supported",
                             "the first one is used on both sides")
        material = self.bsdf(inner[0])
        if material is None:
            material = {"type": "lambertian", "albedo": [0.5] * 3}
        if material["type"] == "dielectric":
            raise self.error(node, "only BSDFs without transmission can be made two-sided (as in Mitsuba); "
                                   "a dielectric is two-sided already: remove the twosided wrapper")
        return {**material, "two_sided": True}

    def _conductor(self, node: Node, props: dict[str, Prop], *, rough: bool) -> dict | None:
        albedo = self.get_color(props, "specular_reflectance", 1.0, hi=1.0, texture=True)
        preset = self.get_string(props, "material", "none")
        if preset not in CONDUCTOR_PRESETS:
            raise self.error(props["material"].node, f"unknown conductor material {preset!r}; Mitsuba's "
                                                     f"presets: {', '.join(sorted(CONDUCTOR_PRESETS))}")
        fresnel = [n for n in ("eta", "k") if n in props]
        fresnel = fresnel or ([f"material={preset!r}"] if preset != "none" else [])
        if fresnel:
            self.note(node, f"the metal's Fresnel term ({', '.join(fresnel)}) is dropped: jaxpt's conductor "
                            f"reflects specular_reflectance {albedo} at every angle, as material='none'")
        if not rough:
            return {"type": "mirror", "albedo": albedo}
        distribution = self.get_string(props, "distribution", "beckmann")
        if distribution != "ggx":
            where = props["distribution"].node if "distribution" in props else node
            self.unsupported(where, f"microfacet distribution {distribution!r} is not supported (Mitsuba's "
                                    'default is beckmann): add <string name="distribution" value="ggx"/>',
                             "using ggx")
        return {"type": "ggx", "albedo": albedo, "alpha": self._alpha(node, props)}

    def _alpha(self, node: Node, props: dict[str, Prop]) -> float:
        if "alpha" in props and ("alpha_u" in props or "alpha_v" in props):
            raise self.error(node, "give either alpha or alpha_u and alpha_v, not both")
        alpha = self.get_float(props, "alpha", 0.1)
        if "alpha_u" in props or "alpha_v" in props:
            au, av = self.get_float(props, "alpha_u", 0.1), self.get_float(props, "alpha_v", 0.1)
            alpha = math.sqrt(au * av)
            if au != av:
                self.unsupported(node, f"anisotropic roughness (alpha_u {au} != alpha_v {av}) is not "
                                       "supported",
                                 f"using alpha = sqrt(alpha_u alpha_v) = {alpha:.6g}")
        if alpha < 0:
            raise self.error(node, f"alpha must be >= 0, got {alpha}")
        if alpha > 4.0:
            self.unsupported(node, f"alpha {alpha} is above jaxpt's limit 4", "using alpha 4")
            alpha = 4.0
        if alpha < 1e-4:
            self.note(node, f"alpha {alpha} clamped to 1e-4 (as Mitsuba does)")
            alpha = 1e-4
        return alpha

    def _ior(self, props: dict[str, Prop], name: str, default: str) -> float:
        p = self.get(props, name, ("float", "integer", "string"), "a <float> or a named IOR <string>")
        if p is None:
            return IOR_TABLE[default]
        if p.kind == "string":
            key = str(p.value).strip().lower()
            if key not in IOR_TABLE:
                raise self.error(p.node, f"{name}: unknown IOR name {p.value!r}; Mitsuba's names: "
                                         f"{', '.join(IOR_TABLE)} (or give a <float>)")
            return IOR_TABLE[key]
        if float(p.value) <= 0:
            raise self.error(p.node, f"{name}: must be > 0, got {p.value}")
        return float(p.value)

    def _dielectric(self, node: Node, props: dict[str, Prop]) -> dict | None:
        ior = self._ior(props, "int_ior", "bk7") / self._ior(props, "ext_ior", "air")
        if not 0.25 <= ior <= 4.0 or ior == 1.0:
            self.unsupported(node, f"relative IOR int_ior/ext_ior = {ior:.6g}: jaxpt's dielectric needs it "
                                   "in [0.25, 4] and not 1", _DEFAULT_BSDF)
            return None
        reflectance = self.get_color(props, "specular_reflectance", 1.0, hi=1.0)
        transmittance = self.get_color(props, "specular_transmittance", 1.0, hi=1.0)
        if reflectance != transmittance:
            self.unsupported(node, f"specular_reflectance {reflectance} != specular_transmittance "
                                   f"{transmittance}: jaxpt's dielectric has one albedo for both",
                             f"using {transmittance} for both")
        return {"type": "dielectric", "albedo": transmittance, "ior": ior}

    # materials -----------------------------------------------------------------------------

    def material_name(self, bsdf: Node | None, shape: Node, emissive: bool) -> str:
        """The name of the material of a shape whose BSDF is ``bsdf`` (None: Mitsuba's default,
        diffuse 0.5, or black for an emitter); registers the material on first use."""
        material = None if bsdf is None else self.bsdf(bsdf)
        if material is None:
            albedo = 0.0 if emissive else 0.5
            name = "default_emitter" if emissive else "default"
            key, order = (-1 if emissive else -2), 10**9 + (1 if emissive else 0)
            material, owner = {"type": "lambertian", "albedo": [albedo] * 3}, shape
        else:
            key, order, owner = id(bsdf), bsdf.line, bsdf
            name = bsdf.attrs.get("id") or f"{bsdf.attrs['type']}_{bsdf.line}"
        if key not in self._names:
            own = None if bsdf is None else bsdf.attrs.get("id")
            unique, i = name, 2
            while unique in self.materials or (unique in self.ids and unique != own):
                unique, i = f"{name}_{i}", i + 1
            self._names[key] = unique
            self.materials[unique] = (order, material, owner)
        return self._names[key]

    # shapes --------------------------------------------------------------------------------

    def shape(self, node: Node) -> None:
        kind = self.plugin_type(node)
        if kind not in _SHAPE_PARAMS:
            self.unsupported(node, f"unsupported shape {kind!r}; supported: {', '.join(_SHAPE_PARAMS)}")
            return
        with self.building(node):
            props, objects = self.props(node, _SHAPE_PARAMS[kind])
            mesh = self.geometry(node, kind, props)
            bsdfs = [o for o in objects if o.tag == "bsdf"]
            emitters = [o for o in objects if o.tag == "emitter"]
            self._check_shape_objects(node, objects, bsdfs, emitters)
            if emitters:
                mesh["emission"] = self.area_emitter(emitters[0])
            interior = self.shape_medium(node)
            if interior is not None:
                mesh["interior"] = interior
            mesh["material"] = self.material_name(bsdfs[0] if bsdfs else None, node, bool(emitters))
        self.meshes.append(mesh)
        self.mesh_nodes.append(node)

    def _check_shape_objects(self, node: Node, objects: list[Node], bsdfs: list[Node],
                             emitters: list[Node]) -> None:
        for o in objects:
            if o.tag not in ("bsdf", "emitter", "medium"):
                self.unsupported(o, f"<{o.tag}> inside a shape is not supported (jaxpt shapes take a <bsdf> "
                                    "and an area <emitter>)")
        if len(bsdfs) > 1:
            raise self.error(bsdfs[1], f"a shape has at most one BSDF ({node.label} at line {node.line} has "
                                       f"another at line {bsdfs[0].line})")
        if len(emitters) > 1:
            raise self.error(emitters[1], "a shape has at most one area emitter")

    # media -----------------------------------------------------------------------------------

    def shape_medium(self, node: Node) -> str | None:
        """The name of the medium inside a shape (a nested or referenced ``<medium
        name="interior">``), converted on first use; an exterior medium is not supported."""
        interior = None
        for child in node.children:
            target = self.resolve(child) if child.tag == "ref" else child
            if target.tag != "medium":
                continue
            role = child.attrs.get("name") or target.attrs.get("name")
            if role != "interior":
                self.unsupported(child, f"a shape's medium must be name=\"interior\" (got {role!r}): jaxpt "
                                        "has no exterior media (the camera and the scene are in vacuum)")
                continue
            interior = self.medium(target)
        return interior

    def medium(self, node: Node) -> str | None:
        """The name under which a ``<medium>`` is in the scene's ``"media"`` (converted once)."""
        key = id(node)
        if key not in self._media_names:
            kind = self.plugin_type(node)
            if kind not in _MEDIUM_PARAMS:
                self.unsupported(node, f"unsupported medium {kind!r}; supported: {', '.join(_MEDIUM_PARAMS)}",
                                 "the shape gets no medium")
                self._media_names[key] = None
                return None
            with self.building(node):
                props, objects = self.props(node, _MEDIUM_PARAMS[kind])
                entry: dict[str, Any] = {
                    "type": "homogeneous",
                    "albedo": self.get_color(props, "albedo", 0.75, hi=1.0),
                    "sigma_t": self.get_color(props, "sigma_t", 1.0, hi=None),
                    "scale": self.get_float(props, "scale", 1.0),
                }
                phases = [o for o in objects if o.tag == "phase"]
                if len(phases) != len(objects) or len(phases) > 1:
                    raise self.error(node, "a homogeneous medium takes at most one nested <phase>")
                if phases:
                    entry["phase"] = self.phase(phases[0])
            name = node.attrs.get("id") or f"medium_{node.line}"
            self.media[name] = entry
            self._media_names[key] = name
        return self._media_names[key]

    def phase(self, node: Node) -> dict:
        kind = self.plugin_type(node)
        if kind not in _PHASE_PARAMS:
            raise self.error(node, f"unsupported phase function {kind!r}; supported: {', '.join(_PHASE_PARAMS)}")
        props, objects = self.props(node, _PHASE_PARAMS[kind])
        if objects:
            raise self.error(objects[0], "a phase function takes no nested objects")
        return {"type": "hg", "g": self.get_float(props, "g", 0.8)} if kind == "hg" else {"type": "isotropic"}

    def geometry(self, node: Node, kind: str, props: dict[str, Prop]) -> dict:
        """The mesh entry of a shape without material and emission: file or built-in shape,
        ``to_world`` and ``flip_normals``."""
        mesh: dict[str, Any] = {}
        to_world = self.get_matrix(props, "to_world")
        flip = self.get_bool(props, "flip_normals", False)
        if kind in ("obj", "ply", "serialized"):
            mesh["file"] = self.mesh_file(node, props)
            flip ^= self.mirrored_mesh(node, props, to_world)
            if "flip_tex_coords" in props:  # Mitsuba's default: true for OBJ, false for PLY (jaxpt's too)
                mesh["flip_tex_coords"] = self.get_bool(props, "flip_tex_coords", kind == "obj")
            if kind == "serialized":
                index = self.get_int(props, "shape_index", 0)
                if index < 0:
                    raise self.error(props["shape_index"].node, f"shape_index: must be >= 0, got {index}")
                mesh["shape_index"] = index
        else:
            mesh["shape"] = kind
        if kind == "sphere":
            to_world = self.sphere_to_world(node, props, to_world)
        if kind in ("sphere", "disk"):
            what = "an icosphere of 1,280 triangles" if kind == "sphere" else "a 64-sided polygon"
            self.note(node, f"the {kind} is tessellated (jaxpt has only triangles): {what}")
        if to_world is not None:
            mesh["to_world"] = to_world.tolist()
        if flip:
            mesh["flip_normals"] = True
        return mesh

    def mirrored_mesh(self, node: Node, props: dict[str, Prop], to_world: np.ndarray | None) -> bool:
        """Whether a mesh file's front side must be flipped to match Mitsuba: under a mirroring
        ``to_world`` Mitsuba keeps the winding (its face normal is that of the moved triangle) while
        jaxpt keeps the image of the front side. Notes the shading difference of smooth meshes."""
        face_normals = self.get_bool(props, "face_normals", False)
        mirrored = to_world is not None and bool(np.linalg.det(to_world[:3, :3]) < 0)
        if not face_normals:
            self.note(node, "Mitsuba shades this mesh with smooth vertex normals (face_normals is false); "
                            "jaxpt always shades with face normals (add <boolean name=\"face_normals\" "
                            'value="true"/> to make Mitsuba match)'
                            + ("; under this mirroring to_world Mitsuba's front side may also differ from "
                               "jaxpt's (it depends on the file's vertex normals)" if mirrored else ""))
            return False
        if mirrored:
            self.note(node, "the to_world mirrors the mesh: Mitsuba keeps its winding, so its front side is "
                            "the other one than jaxpt's; flip_normals toggled to match Mitsuba")
        return mirrored

    def file(self, node: Node, props: dict[str, Prop], what: str) -> str:
        """The ``filename`` parameter of ``node``, looked up in the ``<path>`` folders and then the
        scene's folder (Mitsuba's file resolver): relative to the scene's folder where it lies
        there, else absolute. Missing: one line naming the folders searched."""
        filename = self.get_string(props, "filename", None)
        if filename is None:
            raise self.error(node, f'missing <string name="filename" value="..."/> (the {what})')
        found = locate(filename, self.search, self.at(props["filename"].node), what)
        return filename if found == self.base_dir / filename else str(found.resolve())

    def mesh_file(self, node: Node, props: dict[str, Prop]) -> str:
        return self.file(node, props, "mesh file")

    def sphere_to_world(self, node: Node, props: dict[str, Prop],
                        to_world: np.ndarray | None) -> np.ndarray | None:
        """Mitsuba's sphere: ``to_world * translate(center) * scale(radius)``; must stay a sphere."""
        if "center" not in props and "radius" not in props and to_world is None:
            return None
        center = self.get(props, "center", ("point", "vector"), "a <point>")
        radius = self.get_float(props, "radius", 1.0)
        if radius <= 0:
            raise self.error(props["radius"].node, f"radius: must be > 0, got {radius}")
        m = (np.eye(4) if to_world is None else to_world) @ translate(center.value if center else [0, 0, 0])
        m = m @ scale(radius)
        self.check_matrix(node, m)
        s = np.linalg.svd(m[:3, :3], compute_uv=False)
        if s.max() - s.min() > 1e-5 * s.max():
            self.unsupported(node, "a sphere's to_world must not scale non-uniformly or shear (Mitsuba keeps "
                                   "it a sphere, jaxpt's tessellated sphere would become an ellipsoid)",
                             "it is rendered as an ellipsoid")
        return m

    def area_emitter(self, node: Node) -> list[float] | dict:
        """The emission of an ``area`` emitter: a colour, or a ``bitmap`` radiance texture (an
        emission texture object, read at the surface uv like an albedo bitmap)."""
        kind = self.plugin_type(node)
        if kind != "area":
            raise self.error(node, f"only an 'area' emitter can be attached to a shape, got {kind!r}")
        props, objects = self.props(node, _EMITTER_PARAMS["area"])
        if objects:
            raise self.error(objects[0], "an area emitter takes no nested objects")
        return self.get_color(props, "radiance", 1.0, hi=None, texture=True)

    # emitters, sensor, integrator -----------------------------------------------------------

    def emitter(self, node: Node) -> None:
        kind = self.plugin_type(node)
        if kind == "area":
            if "id" in node.attrs:
                return  # a declaration: the shape that references it emits
            raise self.error(node, "an area emitter must be nested inside the <shape> that emits (or declared "
                                   'with an id and referenced from it: <ref id="..."/>)')
        if kind in _DELTA_PARAMS:
            self.lights.append(self.delta_light(node, kind))
            return
        if kind not in _EMITTER_PARAMS:
            self.unsupported(node, f"unsupported emitter {kind!r}; supported: area (inside a shape), "
                                   "constant, envmap (one environment), point, spot, directional")
            return
        if self.environment is not None:
            self.unsupported(node, "a second environment emitter (the first is at line "
                                   f"{self.environment[1].line}); jaxpt supports one")
            return
        props, objects = self.props(node, _EMITTER_PARAMS[kind])
        if objects:
            raise self.error(objects[0], f"{node.label} takes no nested objects")
        if kind == "constant":
            env = {"type": "constant", "radiance": self.get_color(props, "radiance", 1.0, hi=None)}
        else:
            env = self.envmap(node, props)
        self.environment = (env, node)

    def delta_light(self, node: Node, kind: str) -> dict:
        """The scene format's entry (:mod:`jaxpt.delta_lights`) of a ``point``, ``spot`` or
        ``directional`` emitter, with Mitsuba's defaults (intensity or irradiance 1, a spot's
        cutoff 20 degrees and beam 3/4 of it, a point at the origin, a direction along +z)."""
        props, objects = self.props(node, _DELTA_PARAMS[kind])
        if objects:
            raise self.error(objects[0], f"{node.label} takes no nested objects")
        to_world = self.get_matrix(props, "to_world")
        m = np.eye(4) if to_world is None else to_world
        name = node.attrs.get("id", f"{kind}_{len(self.lights)}")
        amount = "irradiance" if kind == "directional" else "intensity"
        light: dict[str, Any] = {"type": kind, "name": name, amount: self.get_color(props, amount, 1.0, hi=None)}
        own = "position" if kind == "point" else "direction"
        if own in props and to_world is not None:
            raise self.error(props[own].node, f"{own}: give either {own} or to_world, not both (as Mitsuba)")
        if kind == "point":
            p = self.get(props, "position", ("point", "vector"), "a <point>")
            light["position"] = list(p.value) if p is not None else m[:3, 3].tolist()
            return light
        if kind == "directional" and "direction" in props:
            d = np.asarray(self.get(props, "direction", ("vector", "point"), "a <vector>").value, np.float64)
        else:
            d = m[:3, 2]
        if not np.linalg.norm(d) > 0:
            raise self.error(node, f"{own}: must not be zero")
        light["direction"] = (d / np.linalg.norm(d)).tolist()
        if kind == "spot":
            light["position"] = m[:3, 3].tolist()
            cutoff = self.get_float(props, "cutoff_angle", 20.0)
            beam = self.get_float(props, "beam_width", 0.75 * cutoff)
            if not 0.0 < cutoff < 180.0:
                raise self.error(props["cutoff_angle"].node, f"cutoff_angle: must be in (0, 180) degrees, got {cutoff:g}")
            if not 0.0 <= beam <= cutoff:
                raise self.error(props["beam_width"].node, f"beam_width: must be in [0, cutoff_angle {cutoff:g}] "
                                                            f"degrees, got {beam:g}")
            light.update(cutoff_angle=cutoff, beam_width=beam, falloff="linear")
        return light

    def envmap(self, node: Node, props: dict[str, Prop]) -> dict:
        filename = self.file(node, props, "environment map")
        env: dict[str, Any] = {"type": "envmap", "file": filename,
                               "scale": self.get_float(props, "scale", 1.0)}
        if env["scale"] < 0:
            raise self.error(props["scale"].node, f"scale: must be >= 0, got {env['scale']}")
        to_world = self.get_matrix(props, "to_world")
        if to_world is not None:
            env["to_world"] = to_world.tolist()
        return env

    def camera(self, node: Node) -> tuple[dict, str | None] | None:
        """The camera entry of a ``<sensor>`` and its sampler's jaxpt name (None: no sampler);
        None if the sensor was dropped (lenient)."""
        kind = self.plugin_type(node)
        if kind not in _SENSOR_PARAMS:
            self.unsupported(node, f"unsupported sensor {kind!r}; supported: {', '.join(_SENSOR_PARAMS)}")
            return None
        props, objects = self.props(node, _SENSOR_PARAMS[kind])
        films = [o for o in objects if o.tag == "film"]
        samplers = [o for o in objects if o.tag == "sampler"]
        others = [o for o in objects if o.tag not in ("film", "sampler")] + films[1:] + samplers[1:]
        if others:
            raise self.error(others[0], "a sensor takes at most one <film> and one <sampler> "
                                        f"({node.label} at line {node.line})")
        width, height, pixel_filter = self.film(films[0] if films else None, node)
        fov, axis = self.fov(node, props, width, height)
        cam: dict[str, Any] = {**self.frame(node, props), "fov": fov, "fov_axis": axis,
                               "width": width, "height": height, "filter": pixel_filter}
        self._clip_notes(node, props)
        if kind == "thinlens":
            cam.update(self.lens(node, props))
        elif "focus_distance" in props:  # Mitsuba accepts it on a pinhole, where it changes nothing
            self.get_float(props, "focus_distance", 1.0)
            self.note(props["focus_distance"].node, "focus_distance has no effect on a pinhole (perspective) "
                                                    "camera; accepted and unused, as Mitsuba does")
        for name in ("principal_point_offset_x", "principal_point_offset_y"):
            if self.get_float(props, name, 0.0) != 0.0:
                self.unsupported(props[name].node, f"{name} (an off-centre principal point) is not supported")
        return cam, (self.sampler(samplers[0]) if samplers else None)

    def lens(self, node: Node, props: dict[str, Prop]) -> dict:
        if "aperture_radius" not in props:
            raise self.error(node, 'a thinlens sensor needs <float name="aperture_radius" value="..."/>')
        radius = self.get_float(props, "aperture_radius", 0.0)
        focus = self.get_float(props, "focus_distance", self.get_float(props, "far_clip", _FAR_CLIP))
        if radius < 0:
            raise self.error(props["aperture_radius"].node, f"aperture_radius: must be >= 0, got {radius}")
        if focus <= 0:
            raise self.error(props.get("focus_distance", props["aperture_radius"]).node,
                             f"focus_distance: must be > 0, got {focus}")
        return {"aperture_radius": radius, "focus_distance": focus}

    def _clip_notes(self, node: Node, props: dict[str, Prop]) -> None:
        for name, default in (("near_clip", _NEAR_CLIP), ("far_clip", _FAR_CLIP)):
            if self.get_float(props, name, default) != default:
                self.note(props[name].node, f"{name} is ignored (jaxpt does not clip camera rays)")

    def frame(self, node: Node, props: dict[str, Prop]) -> dict:
        """eye, target, up of a sensor's ``to_world`` (camera x points left, y up, z forward)."""
        m = self.get_matrix(props, "to_world")
        m = np.eye(4) if m is None else m
        r = m[:3, :3]
        where = props["to_world"].node if "to_world" in props else node
        if np.linalg.det(r) < 0:
            raise self.error(where, "the camera's to_world mirrors the image (determinant < 0; Mitsuba's "
                                    "camera x axis points left in the image): jaxpt cannot mirror images; "
                                    "remove the mirroring")
        if not np.allclose(r.T @ r, np.eye(3), atol=1e-4):
            raise self.error(where, "the camera's to_world scales or shears (Mitsuba rejects it too); use "
                                    "only lookat, rotate and translate")
        eye = m[:3, 3]
        return {"eye": eye.tolist(), "target": (eye + r[:, 2]).tolist(), "up": r[:, 1].tolist()}

    def fov(self, node: Node, props: dict[str, Prop], width: int, height: int) -> tuple[float, str]:
        """The full field of view in degrees along x or y, from ``fov``/``fov_axis`` or ``focal_length``."""
        if "fov" in props and "focal_length" in props:
            raise self.error(node, "give either fov or focal_length, not both (as in Mitsuba)")
        aspect = width / height
        if "fov" in props:
            fov = self.get_float(props, "fov", 0.0)
            axis = (self.get_string(props, "fov_axis", "x") or "x").lower()
            if axis not in _FOV_AXES:
                raise self.error(props["fov_axis"].node, f"fov_axis: must be one of {', '.join(_FOV_AXES)}, "
                                                         f"got {axis!r}")
            if not 0.0 < fov < 180.0:
                raise self.error(props["fov"].node, f"fov: must be in (0, 180) degrees, got {fov}")
        else:
            fov, axis = self.focal_length_fov(props), "diagonal"
        if axis == "smaller":
            axis = "y" if aspect > 1 else "x"
        elif axis == "larger":
            axis = "x" if aspect > 1 else "y"
        elif axis == "diagonal":
            tan_x = math.tan(math.radians(fov) / 2) / math.sqrt(1.0 + 1.0 / aspect**2)
            fov, axis = math.degrees(2.0 * math.atan(tan_x)), "x"
        return fov, axis

    def focal_length_fov(self, props: dict[str, Prop]) -> float:
        """The diagonal field of view of a ``focal_length`` (default ``"50mm"``) on 35 mm film."""
        p = self.get(props, "focal_length", ("string",), 'a <string> like "50mm"')
        f = 50.0
        if p is not None:
            m = re.fullmatch(r"\s*(\S+?)\s*(mm)?\s*", p.value)
            f = self.number(p.node, m.group(1) if m else p.value, "focal_length (mm)")
            if f <= 0:
                raise self.error(p.node, 'focal_length: expected a positive length like "50mm", '
                                         f"got {p.value!r}")
        return math.degrees(2.0 * math.atan(_FILM_DIAGONAL_MM / (2.0 * f)))

    def film(self, node: Node | None, sensor: Node) -> tuple[int, int, dict]:
        """Width and height of the film (Mitsuba's default 768 x 576) and its pixel filter (the
        scene format's ``camera.filter``; Mitsuba's default is a Gaussian)."""
        if node is None:
            self.note(sensor, "no <film>: Mitsuba's default hdrfilm 768 x 576 with a gaussian filter")
            return 768, 576, {"type": "gaussian"}
        kind = self.plugin_type(node)
        if kind not in _FILM_PARAMS:
            self.unsupported(node, f"unsupported film {kind!r}; supported: hdrfilm", "using 768 x 576")
            return 768, 576, {"type": "gaussian"}
        props, objects = self.props(node, _FILM_PARAMS[kind])
        width, height = self.get_int(props, "width", 768), self.get_int(props, "height", 576)
        for name, n in (("width", width), ("height", height)):
            if n < 1:
                raise self.error(props[name].node, f"{name}: must be >= 1, got {n}")
        self._check_crop(props, width, height)
        filters = [o for o in objects if o.tag == "rfilter"]
        if len(filters) != len(objects) or len(filters) > 1:
            raise self.error(node, "a film takes at most one nested <rfilter>")
        return width, height, self.rfilter(filters[0] if filters else None)

    def _check_crop(self, props: dict[str, Prop], width: int, height: int) -> None:
        full = {"crop_offset_x": 0, "crop_offset_y": 0, "crop_width": width, "crop_height": height}
        for name, default in full.items():
            if self.get_int(props, name, default) != default:
                self.unsupported(props[name].node, f"{name}: cropped films are not supported", "full frame")

    def rfilter(self, node: Node | None) -> dict:
        """The pixel filter of an ``<rfilter>`` (none: Mitsuba's default, a Gaussian): ``box``
        (``radius``), ``tent`` (``radius``), ``gaussian`` (``stddev``), see :mod:`jaxpt.pixel_filters`."""
        from jaxpt.pixel_filters import FILTERS, filter_parameters, parse_filter

        if node is None:
            return {"type": "gaussian"}
        kind = self.plugin_type(node)
        if kind not in FILTERS:
            self.unsupported(node, f"unsupported reconstruction filter {kind!r}; supported: "
                                   f"{', '.join(FILTERS)} (filters with negative lobes cannot be sampled with "
                                   "weight 1)", "using gaussian, Mitsuba's default")
            return {"type": "gaussian"}
        allowed = set(filter_parameters(kind))
        props, objects = self.props(node, allowed)
        if objects:
            raise self.error(objects[0], "an rfilter takes no nested objects")
        spec: dict[str, Any] = {"type": kind}
        for name in sorted(allowed & set(props)):
            spec[name] = self.get_float(props, name, 0.0)
        parse_filter(spec, self.at(node))  # its limits, with this element named
        return spec

    def sampler(self, node: Node) -> str:
        """jaxpt's sampler for a ``<sampler>``: independent stays, any other becomes stratified."""
        kind = self.plugin_type(node)
        props, objects = self.props(node, {c.attrs.get("name", "") for c in node.children} - {""})
        if objects:
            raise self.error(objects[0], "a sampler takes no nested objects")
        if "sample_count" in props:
            n = self.get_int(props, "sample_count", 0)
            self.note(props["sample_count"].node, f"sample_count {n}: jaxpt takes the sample count when "
                                                  f"rendering (use --spp {n})")
        if kind == "independent":
            return "independent"
        self.note(node, f"Mitsuba's {kind!r} sampler becomes jaxpt's stratified sampler "
                        "(the same expectation)")
        return "stratified"

    def integrator(self, node: Node) -> dict:
        kind = self.plugin_type(node)
        default = {"type": "mis", "max_depth": -1, "rr_depth": 5}
        if kind not in _INTEGRATOR_PARAMS:
            self.unsupported(node, f"unsupported integrator {kind!r}; supported: path, volpath (jaxpt's 'mis'), "
                                   "direct",
                             "using path with max_depth -1, rr_depth 5")
            return default
        props, objects = self.props(node, _INTEGRATOR_PARAMS[kind])
        if objects:
            raise self.error(objects[0], "an integrator takes no nested objects here")
        if kind == "direct":
            return self._direct(node, props)
        max_depth, rr_depth = self.get_int(props, "max_depth", -1), self.get_int(props, "rr_depth", 5)
        if max_depth < -1:
            raise self.error(props["max_depth"].node, "max_depth: must be -1 (unbounded) or >= 0, "
                                                      f"got {max_depth}")
        if rr_depth < 1:
            raise self.error(props["rr_depth"].node, f"rr_depth: must be >= 1, got {rr_depth}")
        out = {"type": "mis", "max_depth": max_depth, "rr_depth": rr_depth}
        if self.get_bool(props, "hide_emitters", False):
            out["hide_emitters"] = True
        return out

    def _direct(self, node: Node, props: dict[str, Prop]) -> dict:
        """Mitsuba's ``direct`` integrator: emitters seen directly plus one bounce of direct light,
        which is jaxpt's ``mis`` with ``max_depth`` 2 (the sample counts change only the noise)."""
        shading = self.get_int(props, "shading_samples", 1)  # both counts' default (Mitsuba)
        counts = {k: self.get_int(props, k, shading) for k in ("emitter_samples", "bsdf_samples")}
        for k, v in {"shading_samples": shading, **counts}.items():
            if v < 0:
                raise self.error(props[k].node, f"{k}: must be >= 0, got {v}")
        self.note(node, "Mitsuba's direct integrator becomes jaxpt's 'mis' with max_depth 2 (the same "
                        "expectation; emitter_samples and bsdf_samples change only the noise)")
        if counts["emitter_samples"] == 0:
            self.note(node, "emitter_samples 0: Mitsuba's image lacks the light of point, spot and directional "
                            "lights; jaxpt's has it")
        if counts["bsdf_samples"] == 0:
            self._direct_without_bsdf_samples = node  # noted in scene() if a smooth mirror or glass is used
        out: dict[str, Any] = {"type": "mis", "max_depth": 2, "rr_depth": 5}
        if self.get_bool(props, "hide_emitters", False):
            out["hide_emitters"] = True
        return out

    # the scene -------------------------------------------------------------------------------

    def scene(self, root: Node) -> dict:
        """Convert the children of ``<scene>`` (in document order) into the scene dictionary."""
        for child in root.children:
            self.top_level(child)
        if not self.meshes:
            raise SceneError(f"{self.src}:{root.line}: <scene>: no shapes (jaxpt needs at least one)")
        sensors = [c for c in (self.camera(s) for s in self.sensors) if c is not None]
        if not sensors:
            raise SceneError(f"{self.src}:{root.line}: <scene>: no usable <sensor>; add a perspective sensor")
        if len(sensors) > 1:
            self.note(self.sensors[1], "only the first sensor is used (as Mitsuba renders sensor 0)")
        camera, sampler = sensors[0]
        if len(self.integrators) > 1:
            raise self.error(self.integrators[1], f"only one integrator per scene (the first is at line "
                                                  f"{self.integrators[0].line})")
        integ = (self.integrator(self.integrators[0]) if self.integrators
                 else {"type": "mis", "max_depth": -1, "rr_depth": 5})
        if sampler is not None:
            integ["sampler"] = sampler
        self._unused_note(root)
        ordered = sorted(self.materials.items(), key=lambda kv: kv[1][0])
        materials = {name: m for name, (_, m, _) in ordered}
        data = {"camera": camera, "materials": materials, "meshes": self.meshes}
        if self.media:
            data["media"] = self.media
            if self.integrators and self.plugin_type(self.integrators[0]) == "path":
                self.note(self.integrators[0], "Mitsuba's path integrator ignores media; jaxpt renders them "
                                               "(as Mitsuba's volpath would)")
        if self.environment is not None:
            data["environment"] = self.environment[0]
        if self.lights:
            data["lights"] = self.lights
        smooth = [m for m in materials.values() if m.get("type") in ("mirror", "dielectric")]
        if self._direct_without_bsdf_samples is not None and smooth:
            self.note(self._direct_without_bsdf_samples, "bsdf_samples 0: Mitsuba's image shows no emitter in "
                                                          "the smooth mirrors and glass; jaxpt's does")
        data["integrator"] = integ
        return data

    def top_level(self, node: Node) -> None:
        tag = node.tag
        if tag == "shape":
            self.shape(node)
        elif tag == "emitter":
            self.emitter(node)
        elif tag == "sensor":
            self.sensors.append(node)
        elif tag == "integrator":
            self.integrators.append(node)
        elif tag in ("bsdf", "texture", "film", "sampler", "rfilter", "default"):
            pass  # declarations, converted where they are used
        elif tag == "medium":
            pass  # a declaration, converted where a shape uses it
        elif tag in ("phase", "volume"):
            self.unsupported(node, f"<{tag}> at the top level is not supported (put the phase function inside "
                                   "its <medium>; heterogeneous volumes are not supported)")
        elif tag in _VALUE_TAGS or tag == "ref":
            raise self.error(node, f"<{tag}> at the top level of the scene: put it inside a plugin")
        else:
            raise self.error(node, f"unknown element <{tag}>")

    def _unused_note(self, root: Node) -> None:
        for node in root.children:
            if node.tag == "bsdf" and id(node) not in self._bsdfs:
                self.note(node, "this BSDF is not used by any shape: dropped")


# ----------------------------------------------------------------------------------------------
# public functions


def _read(path: Path, src: str) -> bytes:
    if not path.is_file():
        raise SceneError(f"{src}: scene file not found")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise SceneError(f"{src}: cannot read scene file: {exc}") from exc


def _convert(path: str | Path, params: dict[str, str] | None, lenient: bool) -> _Result:
    path = Path(path)
    src = str(path)
    params = _check_params(params, src)
    root = parse_xml(_read(path, src), src)
    if root.tag != "scene":
        raise SceneError(f'{src}:{root.line}: {root.label}: the root element must be <scene version="...">')
    version = _parse_version(root, src)
    search: list[Path] = []  # <path> folders, newest first; then the scene's own folder
    _expand_includes(root, path, search, (path.resolve(),))
    search.append(path.parent)
    table = _collect_defaults(root, params, src)
    used = _substitute(root, table, src)
    if version < (2, 0, 0):
        for node in root.walk():
            if "name" in node.attrs and node.tag != "default":
                node.attrs["name"] = snake_case(node.attrs["name"])
    importer = _Importer(src, path.parent, lenient, _register_ids(root, src), search)
    data = importer.scene(root)
    unused = sorted(set(params) - used)
    notes = importer.notes + [f"{src}: parameter {k!r} given but not used by the file" for k in unused]
    material_nodes = {name: node for name, (_, _, node) in importer.materials.items()}
    return _Result(data, notes, importer.mesh_nodes, material_nodes)


def mitsuba_xml_to_dict(path: str | Path, *, params: dict[str, str] | None = None,
                        lenient: bool = False) -> tuple[dict, list[str]]:
    """The jaxpt scene dictionary of a Mitsuba 3 XML file, and notes on what was mapped
    approximately or dropped (each ``file:line: <element>: text``).

    ``params`` override the file's ``<default>`` values (like ``mitsuba -D name=value``). With
    ``lenient=False`` an unsupported plugin or parameter raises :class:`SceneError`; with
    ``lenient=True`` it is dropped and a note says so. Mesh files are checked to exist but not
    read (:func:`jaxpt.scene.scene_from_dict` reads them, relative to the XML file's folder).
    """
    result = _convert(path, params, lenient)
    return result.data, result.notes


def _issue(message: str) -> None:
    import jaxpt.errors

    warn = getattr(jaxpt.errors, "warn", None)
    if warn is None:
        from jaxpt.diagnostics import warn
    warn(message)


def _locate(message: str, result: _Result, src: str) -> str:
    """``message`` (from the scene validation) with the XML element it refers to appended."""
    m = re.search(r"meshes\[(\d+)\]", message)
    node = None
    if m and int(m.group(1)) < len(result.mesh_lines):
        node = result.mesh_lines[int(m.group(1))]
    for name, owner in result.material_nodes.items():
        if node is None and (f"materials.{name}." in message or f"materials.{name}:" in message):
            node = owner
    return message if node is None else f"{message} (from {src}:{node.line}: {node.label})"


def load_mitsuba_xml(path: str | Path, *, params: dict[str, str] | None = None, lenient: bool = False,
                     accel_kind: str | None = None, overrides: SceneOverrides | None = None) -> Scene:
    """Load a Mitsuba 3 XML scene as a :class:`jaxpt.scene.Scene` (see :func:`mitsuba_xml_to_dict`);
    each note is issued as a :class:`jaxpt.JaxptWarning`. ``overrides``: a camera or environment
    in place of the file's (:class:`jaxpt.scene_defaults.SceneOverrides`)."""
    from jaxpt.scene_defaults import apply_overrides

    result = _convert(path, params, lenient)
    for note in result.notes:
        _issue(note)
    try:
        return scene_from_dict(apply_overrides(result.data, overrides), Path(path).parent, str(path),
                               accel_kind=accel_kind)
    except SceneError as exc:
        raise SceneError(_locate(str(exc), result, str(path))) from None


register_format((".xml",), "Mitsuba 3 XML", lambda path, r: load_mitsuba_xml(
    path, params=r.params, lenient=r.lenient, accel_kind=r.accel_kind, overrides=r.overrides), takes_parameters=True)
