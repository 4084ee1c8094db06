"""HOST: the jaxpt JSON scene format, validated field by field into specs (see :mod:`jaxpt.scene`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jaxpt.delta_lights import DeltaLightSpec, parse_lights
from jaxpt.environment import EnvironmentSpec, parse_environment
from jaxpt.errors import SceneError
from jaxpt.materials import MATERIAL_TYPES
from jaxpt.materials import REGISTRY as BSDF_REGISTRY
from jaxpt.media import parse_medium
from jaxpt.options import DEFAULT_INTEGRATOR, RenderOptions, SPPMOptions
from jaxpt.pixel_filters import BOX, parse_filter
from jaxpt.scene.fields import check_fields, checked_options, read_integer, read_number, read_vector
from jaxpt.scene.specs import CameraSpec, Material, MeshSpec
from jaxpt.shapes import SHAPES, make_shape, shape_uv
from jaxpt.textures import (
    Texture,
    VertexColors,
    is_texture_value,
    parse_albedo_map,
    parse_texture,
)
from jaxpt.transforms import apply as apply_transform
from jaxpt.transforms import parse_to_world

_TOP_KEYS = {"camera", "materials", "meshes", "integrator", "environment", "lights", "media", "accel"}
_CAMERA_KEYS = {"eye", "target", "up", "fov", "fov_axis", "width", "height",
                "aperture_radius", "focus_distance", "shutter_motion", "filter"}
_MATERIAL_KEYS = {b.name: {"type", *b.keys} for b in BSDF_REGISTRY}  # from the one registry
_MESH_KEYS = {"file", "shape_index", "shape", "segments", "subdivisions", "material", "emission", "to_world", "flip_normals",
              "flip_tex_coords", "interior"}
_SHAPE_KEYS = {"disk": {"segments"}, "sphere": {"subdivisions"}}  # shape parameters
_INTEGRATOR_KEYS = {"type", "max_depth", "rr_depth", "sampler", "hide_emitters"}
_SPPM_KEYS = {"iterations", "photons", "radius", "alpha", "direct"}



@dataclass
class ParsedSettings:
    options: RenderOptions = field(default_factory=RenderOptions)
    environment: EnvironmentSpec | None = None
    lights: list[DeltaLightSpec] = field(default_factory=list)
    media: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)




def parse_material(name: str, m: Any, src: str, base_dir: Path | None = None) -> Material:
    """Validate a material: an albedo list (Lambertian) or an object with ``type`` and its parameters:
    ``lambertian``/``mirror``: ``albedo``; ``dielectric``: ``ior`` (default 1.5), optional ``albedo``
    (default 1); ``ggx``: ``albedo``, ``alpha`` (default 0.2); ``null``: nothing (an invisible,
    index-matched medium boundary, see :mod:`jaxpt.media`). Opaque types take ``two_sided``
    (default false). Any ``albedo`` may be a texture: ``{"texture": file, "wrap", "raw"}`` (the
    file relative to ``base_dir``), a :class:`jaxpt.Texture` or an ``(H, W, 3)`` array (see
    :mod:`jaxpt.textures`), or per-vertex colours: ``"vertex_colors"`` or ``{"vertex_colors": true,
    "raw": false}`` (read from the meshes' PLY files)."""
    where = f"materials.{name}"
    if isinstance(m, Material):
        m = {"type": m.type, "albedo": m.texture if m.texture is not None else list(m.albedo), "alpha": m.alpha,
             "ior": m.ior, "two_sided": m.two_sided}
        m = {k: v for k, v in m.items() if k in _MATERIAL_KEYS[m["type"]] or (k == "two_sided" and v)}
    if isinstance(m, (list, tuple)):
        m = {"albedo": list(m)}
    if isinstance(m, Texture) or (is_texture_value(m) and not isinstance(m, dict)):
        m = {"albedo": m}
    if not isinstance(m, dict):
        raise SceneError(f"{src}: {where}: expected an object, got {type(m).__name__}")
    mtype = m.get("type", "lambertian")
    if mtype not in MATERIAL_TYPES:
        raise SceneError(f"{src}: {where}.type: unknown material type {mtype!r}; "
                         f"supported: {', '.join(MATERIAL_TYPES)}")
    if mtype == "dielectric" and "two_sided" in m:
        raise SceneError(f"{src}: {where}.two_sided: a dielectric is two-sided by nature; remove the key")
    check_fields(m, _MATERIAL_KEYS[mtype], src, where, required=BSDF_REGISTRY[MATERIAL_TYPES.index(mtype)].required)
    texture = None
    if is_texture_value(m.get("albedo")):
        texture = parse_albedo_map(m["albedo"], Path(".") if base_dir is None else base_dir, f"{src}: {where}.albedo")
        albedo = ([0.5, 0.5, 0.5] if isinstance(texture, VertexColors)
                  else texture.image.reshape(-1, 3).mean(axis=0).astype(np.float64).tolist())
    else:
        albedo = read_vector(m.get("albedo", [1.0, 1.0, 1.0]), 3, src, f"{where}.albedo", lo=0.0, hi=1.0)
    alpha, ior = 0.2, 1.5
    if mtype == "ggx":
        alpha = read_number(m.get("alpha", 0.2), src, f"{where}.alpha")
        if not 1e-4 <= alpha <= 4.0:
            raise SceneError(f"{src}: {where}.alpha: must be in [1e-4, 4], got {alpha}")
    if mtype == "dielectric":
        ior = read_number(m.get("ior", 1.5), src, f"{where}.ior")
        if not 1.0 / 4.0 <= ior <= 4.0 or ior == 1.0:
            raise SceneError(f"{src}: {where}.ior: must be in [0.25, 4] and not 1, got {ior}")
    two_sided = m.get("two_sided", False)
    if not isinstance(two_sided, bool):
        raise SceneError(f"{src}: {where}.two_sided: expected true or false, got {two_sided!r}")
    return Material(mtype, tuple(albedo), float(alpha), float(ior), two_sided, texture)


# ----------------------------------------------------------------------------------------------
# loading


def load_mesh_triangles(path: Path, src: str, where: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Load a mesh file as given (no processing; see :func:`jaxpt.mesh_io.read_mesh_uv`) ->
    ``(F, 3, 3)`` float64 triangles and their corners' surface uv ``(F, 3, 2)`` (``None`` if the
    file has none); raises :class:`SceneError` saying what is wrong with the file."""

    vertices, faces, uv = read_mesh_file(path, src, where)
    return vertices[faces], None if uv is None else uv[faces]


def read_mesh_file(path: Path, src: str, where: str, shape_index: int = 0
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(vertices (V, 3), faces (F, 3), uv (V, 2) or None)`` of a mesh file (mesh ``shape_index``
    of a ``.serialized`` one), as given."""
    from jaxpt.mesh_io import MeshFileError, read_mesh_uv

    if not path.is_file():
        raise SceneError(f"{src}: {where}: mesh file not found: {path}")
    try:
        return read_mesh_uv(path, shape_index)
    except MeshFileError as exc:
        raise SceneError(f"{src}: {where}: cannot read mesh {path}: {exc}") from None


def _mesh_geometry(m: dict, base_dir: Path, src: str, where: str, loaded: dict[Path, tuple],
                   colors: VertexColors | None = None
                   ) -> tuple[np.ndarray, np.ndarray, str, np.ndarray | None, np.ndarray | None]:
    """The object-space ``(vertices, faces, name, uv, colors)`` of a mesh entry: a ``file`` or a
    built-in ``shape`` (:mod:`jaxpt.shapes`) with its parameters; ``uv`` (V, 2) or ``None``;
    ``colors`` (V, 3), read when the material asks for vertex colours (``None`` if the file has
    none)."""
    if ("file" in m) == ("shape" in m):
        raise SceneError(f"{src}: {where}: give either 'file' (a mesh file) or 'shape' "
                         f"({', '.join(SHAPES)}), not {'both' if 'file' in m else 'neither'}")
    if "file" in m:
        from jaxpt.mesh_io import flips_tex_coords

        extra = sorted({"segments", "subdivisions"} & set(m))
        if extra:
            raise SceneError(f"{src}: {where}: unknown key(s) {', '.join(map(repr, extra))} for a mesh file")
        if not isinstance(m["file"], str):
            raise SceneError(f"{src}: {where}.file: expected a path string, got {m['file']!r}")
        path = (base_dir / m["file"]).resolve()
        index = read_integer(m.get("shape_index", 0), src, f"{where}.shape_index")
        if index < 0:
            raise SceneError(f"{src}: {where}.shape_index: must be >= 0, got {index}")
        key = path if index == 0 else (path, index)  # the meshes of a .serialized file: (path, index)
        if key not in loaded:
            loaded[key] = read_mesh_file(base_dir / m["file"], src, f"{where}.file", index)
        vertices, faces, uv = loaded[key]
        flip_tex = m.get("flip_tex_coords", flips_tex_coords(path))
        if not isinstance(flip_tex, bool):
            raise SceneError(f"{src}: {where}.flip_tex_coords: expected true or false, got {flip_tex!r}")
        if uv is not None and flip_tex != flips_tex_coords(path):  # undo the format's default
            uv = np.stack([uv[..., 0], 1.0 - uv[..., 1]], axis=-1)
        rgb = None
        if colors is not None:
            from jaxpt.mesh_io import MeshFileError, read_vertex_colors

            try:
                rgb = read_vertex_colors(path, raw=colors.raw)
            except MeshFileError as exc:
                raise SceneError(f"{src}: {where}.file: {exc}") from None
        return vertices, faces, m["file"], uv, rgb
    kind = m["shape"]
    for key in ("flip_tex_coords", "shape_index"):
        if key in m:
            raise SceneError(f"{src}: {where}.{key}: applies to mesh files only")
    if kind not in SHAPES:
        raise SceneError(f"{src}: {where}.shape: unknown shape {kind!r}; built-in shapes: {', '.join(SHAPES)}")
    extra = sorted(({"segments", "subdivisions"} & set(m)) - _SHAPE_KEYS.get(kind, set()))
    if extra:
        raise SceneError(f"{src}: {where}: unknown key(s) {', '.join(map(repr, extra))} for shape {kind!r}")
    kw = {}
    if "segments" in m:
        kw["segments"] = read_integer(m["segments"], src, f"{where}.segments")
        if kw["segments"] < 3:
            raise SceneError(f"{src}: {where}.segments: must be >= 3, got {kw['segments']}")
    if "subdivisions" in m:
        kw["subdivisions"] = read_integer(m["subdivisions"], src, f"{where}.subdivisions")
        if not 0 <= kw["subdivisions"] <= 7:
            raise SceneError(f"{src}: {where}.subdivisions: must be in [0, 7], got {kw['subdivisions']}")
    vertices, faces = make_shape(kind, **kw)
    return vertices, faces, kind, shape_uv(kind, vertices), None


def parse_scene_dict(data: Any, base_dir: Path, src: str, loaded: dict[Path, tuple] | None = None
                     ) -> tuple[list[MeshSpec], dict, CameraSpec, ParsedSettings]:
    """Validate a scene dictionary; returns meshes (with loaded triangles), materials, camera, settings.
    ``loaded``: mesh files already read (resolved path -> :func:`read_mesh_file`'s result)."""
    check_fields(data, _TOP_KEYS, src, "<top level>", required=("camera", "materials", "meshes"))
    cam = data["camera"]
    check_fields(cam, _CAMERA_KEYS, src, "camera", required=("eye", "target", "up", "fov", "width", "height"))
    fov_axis = cam.get("fov_axis", "x")
    if fov_axis not in ("x", "y"):
        raise SceneError(f"{src}: camera.fov_axis: must be 'x' or 'y', got {fov_axis!r}")
    camera = CameraSpec(
        eye=tuple(read_vector(cam["eye"], 3, src, "camera.eye")),
        target=tuple(read_vector(cam["target"], 3, src, "camera.target")),
        up=tuple(read_vector(cam["up"], 3, src, "camera.up")),
        fov=read_number(cam["fov"], src, "camera.fov"),
        width=read_integer(cam["width"], src, "camera.width"),
        height=read_integer(cam["height"], src, "camera.height"),
        fov_axis=fov_axis,
        aperture_radius=read_number(cam.get("aperture_radius", 0.0), src, "camera.aperture_radius"),
        focus_distance=(None if cam.get("focus_distance") is None
                        else read_number(cam["focus_distance"], src, "camera.focus_distance")),
        shutter_motion=tuple(read_vector(cam.get("shutter_motion", [0.0, 0.0, 0.0]), 3, src, "camera.shutter_motion")),
        pixel_filter=parse_filter(cam["filter"], f"{src}: camera.filter") if "filter" in cam else BOX,
    )

    mats = data["materials"]
    if not isinstance(mats, dict) or not mats:
        raise SceneError(f"{src}: materials: expected a non-empty object of name -> material")
    materials = {name: parse_material(name, m, src, base_dir) for name, m in mats.items()}

    media_in = data.get("media", {})
    if not isinstance(media_in, dict):
        raise SceneError(f"{src}: media: expected an object of name -> medium")
    media = {name: parse_medium(name, value, src) for name, value in media_in.items()}

    meshes_in = data["meshes"]
    if not isinstance(meshes_in, list):
        raise SceneError(f"{src}: meshes: expected a list")
    if not meshes_in:
        raise SceneError(f"{src}: meshes: the scene is empty (no meshes)")
    meshes: list[MeshSpec] = []
    loaded = {} if loaded is None else dict(loaded)  # a file instanced several times is read once
    for i, m in enumerate(meshes_in):
        where = f"meshes[{i}]"
        check_fields(m, _MESH_KEYS, src, where, required=("material",))
        if m["material"] not in materials:
            raise SceneError(f"{src}: {where}.material: unknown material {m['material']!r}; "
                             f"defined: {', '.join(materials)}")
        if isinstance(m.get("emission"), dict):
            emission = parse_texture(m["emission"], base_dir, f"{src}: {where}.emission", radiance=True)
        else:
            emission = tuple(read_vector(m.get("emission", [0.0, 0.0, 0.0]), 3, src, f"{where}.emission", lo=0.0))
        tex = materials[m["material"]].texture
        vertices, faces, name, uv, colors = _mesh_geometry(m, base_dir, src, where, loaded,
                                                           tex if isinstance(tex, VertexColors) else None)
        if "to_world" in m:
            matrix = parse_to_world(m["to_world"], f"{src}: {where}.to_world")
            vertices, faces = apply_transform(matrix, vertices, faces)
        flip = m.get("flip_normals", False)
        if not isinstance(flip, bool):
            raise SceneError(f"{src}: {where}.flip_normals: expected true or false, got {flip!r}")
        if flip:  # the other side becomes the front: swap the winding
            faces = faces[:, [0, 2, 1]]
        interior = m.get("interior")
        if interior is not None and interior not in media:
            known = ", ".join(media) if media else "none (add a 'media' object)"
            raise SceneError(f"{src}: {where}.interior: unknown medium {interior!r}; defined: {known}")
        meshes.append(MeshSpec(vertices=vertices, faces=faces, material=m["material"],
                               emission=emission, name=name, uv=uv, colors=colors, interior=interior))

    settings = ParsedSettings(media=media)
    if "environment" in data:
        settings.environment = parse_environment(data["environment"], base_dir, src)
    if "lights" in data:
        settings.lights = parse_lights(data["lights"], src)
    if "integrator" in data:
        integ = data["integrator"]
        if not isinstance(integ, dict):
            check_fields(integ, _INTEGRATOR_KEYS, src, "integrator")  # raises: not an object
        kind = checked_options(src, lambda: RenderOptions(integrator=integ.get("type", DEFAULT_INTEGRATOR))).integrator
        sppm_keys = _SPPM_KEYS if kind == "sppm" else set()
        check_fields(integ, _INTEGRATOR_KEYS | sppm_keys, src, "integrator")
        given = {k: integ[k] for k in ("max_depth", "rr_depth", "sampler", "hide_emitters") if k in integ}
        settings.options = checked_options(src, lambda: RenderOptions(
            integrator=kind, sppm=SPPMOptions(**{k: integ[k] for k in sppm_keys if k in integ}), **given))
    if "accel" in data:
        settings.options = checked_options(src, lambda: settings.options.replace(accel=data["accel"]))
    return meshes, materials, camera, settings

