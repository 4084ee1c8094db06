"""Scenes: files and arrays -> a validated, render-ready :class:`Scene` pytree.

The package runs one way, host side (numpy) until the last step:

* :mod:`~jaxpt.scene.load` reads a file by its suffix (a registry: :func:`register_format`; the
  importers of other formats live in :mod:`jaxpt.formats` and register themselves);
* :mod:`~jaxpt.scene.parse` validates jaxpt's JSON format field by field (:mod:`~jaxpt.scene.fields`)
  into specs (:mod:`~jaxpt.scene.specs`: meshes as arrays, camera, materials);
* :mod:`~jaxpt.scene.build` packs the specs into device tables and runs the whole-scene checks
  (:mod:`~jaxpt.scene.checks`);
* :mod:`~jaxpt.scene.model` is the result, :class:`Scene` (equinox module).

The resulting :class:`Scene` holds device arrays only; its differentiable parameters (albedos
and their texels, emission, GGX roughness, media, the environment's radiance, the delta lights'
intensities) are named by
:meth:`Scene.params`. Geometry and camera are not differentiated.

Scene file (paths relative to the file)::

    {"camera": {"eye": [0, 0, 3.9], "target": [0, 0, 0], "up": [0, 1, 0],
                "fov": 39.3077, "fov_axis": "x", "width": 64, "height": 64},
     "materials": {"white": {"albedo": [0.885809, 0.698859, 0.666422]},
                   "wood": {"albedo": {"texture": "wood.png", "wrap": "repeat"}}},
     "meshes": [{"file": "light.obj", "material": "white", "emission": [18.387, 13.9873, 6.75357]},
                {"shape": "sphere", "subdivisions": 3, "material": "white",
                 "to_world": [{"scale": 0.3}, {"translate": [0, -0.7, 0]}]}],
     "integrator": {"type": "mis", "max_depth": -1, "rr_depth": 5},
     "accel": "auto"}

``integrator.type``: ``"mis"`` (default: light and BSDF sampling combined by the power heuristic),
``"nee"`` (light sampling at every vertex, BSDF-sampled rays count emitters only from the camera),
``"path"`` (BSDF sampling only), ``"sppm"`` (stochastic progressive photon mapping, consistent but
not unbiased; its keys ``iterations``, ``photons``, ``radius``, ``alpha``, ``direct`` are those of
:class:`jaxpt.options.SPPMOptions`, see :mod:`jaxpt.rendering.sppm`). ``integrator.sampler``: ``"stratified"`` (default) or
``"independent"`` (see :mod:`jaxpt.sampling`). ``accel``: the ray-query backend, ``"auto"`` (default),
``"bruteforce"``, ``"grid"`` or ``"embree"`` (:mod:`jaxpt.accel`; the loaders' ``accel_kind``
overrides it).

A mesh is a ``file`` or a built-in ``shape`` (``rectangle``, ``cube``, ``disk`` with ``segments``,
``sphere`` with ``subdivisions``; Mitsuba's canonical extents, see :mod:`jaxpt.shapes`), optionally
placed by ``to_world`` (a 4x4 matrix or translate/rotate/scale/matrix/lookat steps in Mitsuba's
order, see :mod:`jaxpt.transforms`); a file may be instanced several times. Meshes are read by :func:`jaxpt.mesh_io.read_mesh` (trimesh, plus PLY triangle strips); a bad mesh
file raises :class:`jaxpt.errors.SceneError` saying what is wrong with it. Valid but suspicious scenes warn with
:class:`jaxpt.diagnostics.JaxptWarning`: dropped zero-area triangles, and the causes of a black image
that :func:`black_image_causes` checks (no emitter, ``max_depth`` 0, nothing in view ...).

An ``albedo`` may be a bitmap texture, ``{"texture": file, "wrap": "repeat" | "clamp", "raw":
false}`` (PNG/JPEG sRGB-decoded unless ``raw``, EXR/.npy linear; see :mod:`jaxpt.textures` for the
uv and filtering conventions, which are Mitsuba's). The meshes using it need texture
coordinates: OBJ ``vt``, PLY ``s, t``/``u, v``, glTF ``TEXCOORD_0``, the built-in ``rectangle``
(a mesh file's ``"flip_tex_coords"``, as Mitsuba's: default true for OBJ and glTF, false for PLY).

``"media"`` (name -> ``{"type": "homogeneous", "albedo", "sigma_t", "scale", "phase"}``) fill the
closed meshes whose ``"interior"`` names them; their material is a ``dielectric`` or ``null``
(:mod:`jaxpt.media`).

Conventions: triangles are used as given (no merging, no re-orientation); the front side of a face is
the side of its geometric normal ``normalize(cross(v1 - v0, v2 - v0))``; surfaces are one-sided
Lambertian reflectors; emission is radiance (linear RGB) leaving the front side only.
"""


from jaxpt.scene.build import build_scene, pack_emission_textures
from jaxpt.scene.checks import black_image_causes, check_delta_integrator
from jaxpt.scene.fields import checked_options
from jaxpt.scene.load import SCENE_FORMATS, load_scene, mesh_scene_dict, register_format, scene_from_dict
from jaxpt.scene.model import ENVIRONMENT_PARAM, MEDIUM_PARAMS, Lights, Scene, build_lights
from jaxpt.scene.parse import parse_material, parse_scene_dict
from jaxpt.scene.specs import CameraSpec, Material, MeshSpec

__all__ = ["ENVIRONMENT_PARAM", "MEDIUM_PARAMS", "SCENE_FORMATS", "CameraSpec", "Lights", "Material", "MeshSpec", "Scene",
           "black_image_causes", "build_lights", "build_scene", "check_delta_integrator", "checked_options",
           "load_scene", "mesh_scene_dict", "pack_emission_textures", "parse_material", "parse_scene_dict",
           "register_format", "scene_from_dict"]
