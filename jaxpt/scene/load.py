"""Loading scene files by suffix: a registry of formats (:func:`register_format`), jaxpt's JSON
format and a mesh file alone here, the importers of other formats in :mod:`jaxpt.formats`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jaxpt.diagnostics import warn
from jaxpt.errors import SceneError
from jaxpt.scene.build import build_scene
from jaxpt.scene.fields import format_vector
from jaxpt.scene.model import Scene
from jaxpt.scene.parse import parse_scene_dict, read_mesh_file
from jaxpt.scene_defaults import SceneOverrides, apply_overrides

#: Suffixes of the mesh files that :func:`load_scene` takes as a scene of their own.
MESH_SCENE_SUFFIXES = (".obj", ".ply", ".stl")
@dataclass(frozen=True)
class LoadRequest:
    """What the caller of :func:`load_scene` asked for, passed to a format's loader: the ray-query
    backend, Mitsuba ``<default>`` overrides (``params``) and ``lenient`` (formats that
    ``takes_parameters`` only), a receiver of the import ``summary``, camera/environment ``overrides``."""

    accel_kind: str | None = None
    params: dict[str, str] | None = None
    lenient: bool = False
    summary: Callable[[str], None] | None = None
    overrides: SceneOverrides | None = None


@dataclass(frozen=True)
class SceneFormat:
    """One scene file format: its ``description`` (for messages), ``load(path, request) -> Scene``,
    and whether it ``takes_parameters`` (``-D`` values and ``--lenient``)."""

    description: str
    load: Callable[[Path, LoadRequest], Scene]
    takes_parameters: bool = False


#: The scene formats by file suffix (lower case, with the dot), in the order they registered.
SCENE_FORMATS: dict[str, SceneFormat] = {}


def register_format(suffixes: tuple[str, ...], description: str, load: Callable[[Path, LoadRequest], Scene], *,
                    takes_parameters: bool = False) -> None:
    """Make :func:`load_scene` read files with these ``suffixes`` by ``load``. An importer registers
    itself when its module is imported (:mod:`jaxpt.formats` imports them all), so the scene
    package never imports a format."""
    for suffix in suffixes:
        SCENE_FORMATS[suffix.lower()] = SceneFormat(description, load, takes_parameters)


#: The material of a mesh loaded as a scene: Mitsuba's default BSDF (diffuse 0.5).
MESH_SCENE_ALBEDO = 0.5


def mesh_scene_dict(path: Path, src: str, overrides: SceneOverrides | None = None, width: int = 384,
                    height: int = 256) -> tuple[dict, list[str], dict[Path, tuple]]:
    """The scene dictionary of a mesh file on its own (one diffuse 0.5 material, a camera that
    frames it and a uniform sky, :mod:`jaxpt.scene_defaults`, where ``overrides`` give none), the
    line announcing them, and the mesh as read (``loaded`` for :func:`scene_from_dict`, which
    then does not read it again)."""
    from jaxpt.scene_defaults import DEFAULT_ENVIRONMENT, framing_camera

    overrides = overrides or SceneOverrides()
    mesh = read_mesh_file(path, src, "the mesh")
    camera = framing_camera([mesh[0]], width, height)
    data = {"camera": camera, "materials": {"model": {"albedo": [MESH_SCENE_ALBEDO] * 3}},
            "meshes": [{"file": path.name, "material": "model"}], "environment": DEFAULT_ENVIRONMENT}
    added = [f"diffuse {MESH_SCENE_ALBEDO:g}"]
    if overrides.look_at is None:
        added.append(f"a camera that frames it (eye {format_vector(camera['eye'])}, target {format_vector(camera['target'])}; "
                     "set one with --look-at)")
    if overrides.environment is None:
        added.append("a uniform white sky of radiance 1 (set another with --env)")
    return apply_overrides(data, overrides), [f"{src}: a mesh alone: " + ", ".join(added)], {path.resolve(): mesh}


def load_scene(path: str | Path, *, accel_kind: str | None = None, params: dict[str, str] | None = None,
               lenient: bool = False, summary: Callable[[str], None] | None = None,
               overrides: SceneOverrides | None = None) -> Scene:
    """Load and validate a scene file, by its suffix (:data:`SCENE_FORMATS`): jaxpt's JSON format,
    Mitsuba 3 XML (:mod:`jaxpt.formats.mitsuba_xml`: ``params`` override its ``<default>`` values,
    ``lenient`` drops unsupported plugins with a warning instead of an error) or glTF 2.0
    (:mod:`jaxpt.formats.gltf`: ``summary`` receives the import summary), or a mesh file alone
    (``.obj``, ``.ply``, ``.stl``: :func:`mesh_scene_dict`). ``overrides`` replace the camera or the
    environment (:class:`jaxpt.scene_defaults.SceneOverrides`). ``accel_kind``: the
    ray-query backend (:mod:`jaxpt.accel`; default: the file's, else ``"auto"``). Raises
    :class:`SceneError` naming the file and the field or element."""
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise SceneError(f"{src}: scene file not found")
    import jaxpt.formats  # noqa: F401  (the importers of other formats register their suffixes)

    fmt = SCENE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise SceneError(f"{src}: unknown scene format {path.suffix!r}; supported: "
                         + ", ".join(f"{k} ({f.description})" for k, f in SCENE_FORMATS.items()))
    if (params or lenient) and not fmt.takes_parameters:
        takers = ", ".join(f.description for f in dict.fromkeys(f for f in SCENE_FORMATS.values() if f.takes_parameters))
        raise SceneError(f"{src}: parameters (-D) and --lenient apply to {takers} scenes only")
    return fmt.load(path, LoadRequest(accel_kind, params, lenient, summary, overrides))


def _load_mesh_alone(path: Path, request: LoadRequest) -> Scene:
    """A mesh file as a scene of its own (:func:`mesh_scene_dict`); its defaults are announced."""
    data, notes, loaded = mesh_scene_dict(path, str(path), request.overrides)
    for note in notes:
        warn(note)
    return scene_from_dict(data, path.parent, str(path), accel_kind=request.accel_kind, loaded=loaded)


def _load_json(path: Path, request: LoadRequest) -> Scene:
    """jaxpt's JSON scene format (:mod:`jaxpt.scene.parse`)."""
    src = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SceneError(f"{src}: cannot read scene file: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(f"{src}: malformed JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from exc
    return scene_from_dict(apply_overrides(data, request.overrides) if isinstance(data, dict) else data, path.parent,
                           src, accel_kind=request.accel_kind)


def scene_from_dict(data: Any, base_dir: str | Path, src: str, *, accel_kind: str | None = None,
                    loaded: dict[Path, tuple] | None = None) -> Scene:
    """A scene from a dictionary in the JSON scene format (what :func:`load_scene` reads, and
    what the importers of other formats produce); mesh files are relative to ``base_dir``, and
    errors name ``src``."""
    meshes, materials, camera, settings = parse_scene_dict(data, Path(base_dir), src, loaded)
    return build_scene(meshes, materials, camera, options=settings.options, source=src, accel_kind=accel_kind,
                       environment=settings.environment, lights=settings.lights, media=settings.media)


register_format((".json",), "jaxpt JSON", _load_json)
register_format(MESH_SCENE_SUFFIXES, "a mesh alone", _load_mesh_alone)
