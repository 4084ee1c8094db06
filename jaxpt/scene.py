"""Scene loading: JSON + trimesh meshes -> a validated :class:`Scene` pytree.

Host side (numpy): parsing, validation, mesh loading and the acceleration-structure build.
The resulting :class:`Scene` holds device arrays only; its differentiable parameters (albedos
and their texels, emission, GGX roughness, media, the environment's radiance) are named by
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
:class:`SPPMOptions`, see :mod:`jaxpt.rendering_sppm`). ``integrator.sampler``: ``"stratified"`` (default) or
``"independent"`` (see :mod:`jaxpt.sampling`). ``accel``: the ray-query backend, ``"auto"`` (default),
``"bruteforce"``, ``"grid"`` or ``"embree"`` (:mod:`jaxpt.accel`; the loaders' ``accel_kind``
overrides it).

A mesh is a ``file`` or a built-in ``shape`` (``rectangle``, ``cube``, ``disk`` with ``segments``,
``sphere`` with ``subdivisions``; Mitsuba's canonical extents, see :mod:`jaxpt.shapes`), optionally
placed by ``to_world`` (a 4x4 matrix or translate/rotate/scale/matrix/lookat steps in Mitsuba's
order, see :mod:`jaxpt.transforms`); a file may be instanced several times. Meshes are read by :func:`jaxpt.mesh_io.read_mesh` (trimesh, plus PLY triangle strips); a bad mesh
file raises :class:`SceneError` saying what is wrong with it. Valid but suspicious scenes warn with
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

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, no_type_check

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from jaxpt.accel import Accel, build_accel
from jaxpt.camera import Camera, make_camera
from jaxpt.delta_lights import DeltaLights, DeltaLightSpec, build_delta_lights, parse_lights
from jaxpt.diagnostics import warn
from jaxpt.environment import Environment, EnvironmentSpec, build_environment, emits, parse_environment
from jaxpt.errors import RenderSettingsError, SceneError, check_keys
from jaxpt.materials import MATERIAL_TYPES
from jaxpt.materials import REGISTRY as BSDF_REGISTRY
from jaxpt.media import is_closed, parse_medium, point_inside
from jaxpt.options import DEFAULT_INTEGRATOR, RenderOptions, SPPMOptions
from jaxpt.pixel_filters import BOX, PixelFilter, parse_filter
from jaxpt.scene_defaults import SceneOverrides, apply_overrides
from jaxpt.shapes import SHAPES, make_shape, shape_uv
from jaxpt.textures import (
    VERTEX,
    WRAP_MODES,
    Texture,
    TextureSlot,
    VertexColors,
    is_texture_value,
    pack_textures,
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
#: The parameters of each medium, ``"<medium>.albedo"`` and ``"<medium>.sigma_t"``, both ``(3,)``.
MEDIUM_PARAMS = ("albedo", "sigma_t")
#: The parameter name of the environment's radiance (see :meth:`Scene.params`).
ENVIRONMENT_PARAM = "environment.radiance"


class Lights(eqx.Module):
    """Emissive triangles for light sampling (K >= 1 entries; a scene without emitters has one
    entry of zero weight).

      tri       (K,) int32 triangle index of each emitter
      v0, e1, e2 (K, 3) float32 its vertex 0 and edges v1 - v0, v2 - v0
      cdf       (K,) float32 cumulative selection probability (area x mean emission), cdf[-1] = 1
      pdf_area  (N,) float32 per triangle: selection probability / area (0 if not emissive), i.e.
                the area density of a light sample landing on it
      slot      (N,) int32 per triangle: its entry in ``tri`` (-1 if not emissive); the rows of the
                adjoint's emission gradients
    """

    tri: jax.Array
    v0: jax.Array
    e1: jax.Array
    e2: jax.Array
    cdf: jax.Array
    pdf_area: jax.Array
    slot: jax.Array
    count: int = eqx.field(static=True)


def build_lights(tris: np.ndarray, emission: np.ndarray) -> Lights:
    """HOST: the light-sampling table of triangles ``(N, 3, 3)`` with ``emission`` ``(N, 3)``."""
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    weight = area * emission.mean(axis=1)
    idx = np.flatnonzero(weight > 0)
    pdf_area = np.zeros(len(tris), np.float64)
    if idx.size == 0:
        idx = np.array([0])
        cdf = np.array([1.0])
    else:
        p = weight[idx] / weight[idx].sum()
        cdf = np.cumsum(p)
        cdf[-1] = 1.0
        pdf_area[idx] = p / area[idx]
    t = tris[idx]
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    count = int(idx.size if weight.max(initial=0) > 0 else 0)
    slot = np.full(len(tris), -1, np.int32)
    if count:
        slot[idx] = np.arange(count, dtype=np.int32)
    return Lights(jnp.asarray(idx, jnp.int32), f32(t[:, 0]), f32(t[:, 1] - t[:, 0]), f32(t[:, 2] - t[:, 0]),
                  f32(cdf), f32(pdf_area), jnp.asarray(slot), count)


class Scene(eqx.Module):
    """A render-ready scene (device pytree).

    Fields (N triangles, M materials):
      albedo        (M, 3) float32, linear RGB reflectance in [0, 1] -- differentiable; for a
                    textured material the mean of its texture (not rendered)
      texels        (T, 3) float32, the texels of all albedo textures -- differentiable
                    (one dummy row when no material is textured; see :mod:`jaxpt.textures`)
      mat_texture   (M, 4) int32 ``(offset, width, height, wrap)`` of each material's albedo
      tri_uv        (N, 3, 2) float32 surface uv of each triangle's corners ((1, 3, 2) zeros
                    when no material is textured)
      tri_corners   (N, 3) int32 rows of each triangle's corners among its material's vertex
                    colours (zeros for other materials; (1, 3) when none has vertex colours)
      tri_material  (N,) int32 material index per triangle
      emission      (N, 3) float32 emitted radiance of each triangle's front side (an emission
                    texture's mean for its triangles: their light-sampling weight, not rendered)
      emit_texels   (E, 3) float32 the texels of all emission textures -- differentiable (one
                    dummy row without emission textures)
      tri_emit      (N, 4) int32 ``(offset, width, height, wrap)`` of each triangle's emission in
                    the joint table ``[emission (N, 3); emit_texels (E, 3)]`` ((1, 4) without
                    emission textures)
      triangles     (N, 3, 3) float32 world-space vertices ``[tri, vertex, xyz]``: the scene's
                    geometry, in the order every triangle index refers to
      normals       (N, 3) float32 unit geometric normals (front side)
      accel         ray-query structure over ``triangles`` (see :mod:`jaxpt.accel`; the backend
                    is ``options.accel``)
      camera        :class:`jaxpt.camera.Camera`
      lights        :class:`Lights`, the emissive triangles for next-event estimation
      environment   :class:`jaxpt.environment.Environment`, light from rays that leave the scene
      delta_lights  :class:`jaxpt.delta_lights.DeltaLights`, point, spot and directional lights
      mat_type      (M,) int32 BSDF type id (index into ``MATERIAL_TYPES``); ``mat_alpha`` (M,) GGX
                    roughness, ``mat_ior`` (M,) dielectric IOR, ``mat_two_sided`` (M,) bool (the back
                    side shades like the front); static ``material_types``: ids present
      med_sigma_t   (K, 3) float32 extinction of each medium (1/world unit, scale applied) --
                    differentiable; ``med_albedo`` (K, 3) its single-scattering albedo --
                    differentiable; ``med_g`` (K,) its Henyey-Greenstein ``g`` (one dummy row each
                    without media)
      tri_interior  (N,) int32 the medium inside each triangle's mesh (-1: none; (1,) without media)
    Static: ``material_names``, ``options`` (the scene file's :class:`jaxpt.RenderOptions`:
    integrator, depths, sampler, photon mapping; read also as ``max_depth``, ``rr_depth``,
    ``integrator``, ``sampler``, ``sppm``), ``ray_epsilon`` and ``extent`` (the bounding-box diagonal;
    world units), ``source`` (file or description), ``digest`` (content hash), ``textures`` (per
    material, the :class:`jaxpt.textures.TextureSlot` of its albedo texture or ``None``),
    ``emitters`` (``(name, first, end)`` per emissive mesh: its triangles ``first:end``; the name
    is the mesh file's stem or the shape, made unique with ``_1``, ``_2`` ...), ``rough`` (the
    indices of the GGX materials, whose ``alpha`` is a parameter), ``emitter_textures`` (per
    emitter, the :class:`jaxpt.textures.TextureSlot` of its emission texture in ``emit_texels``,
    or ``None``), ``media`` (the media's names, in ``med_*`` row order), ``null_triangles`` (how many
    triangles have a ``null`` material: the bound of a shadow ray's null crossings).
    """

    albedo: jax.Array
    texels: jax.Array
    mat_texture: jax.Array
    tri_uv: jax.Array
    tri_corners: jax.Array
    emit_texels: jax.Array
    tri_emit: jax.Array
    tri_material: jax.Array
    emission: jax.Array
    triangles: jax.Array
    normals: jax.Array
    accel: Accel
    camera: Camera
    lights: Lights
    environment: Environment
    delta_lights: DeltaLights
    mat_type: jax.Array
    mat_alpha: jax.Array
    mat_ior: jax.Array
    mat_two_sided: jax.Array
    med_sigma_t: jax.Array
    med_albedo: jax.Array
    med_g: jax.Array
    tri_interior: jax.Array
    material_types: tuple[int, ...] = eqx.field(static=True)
    material_names: tuple[str, ...] = eqx.field(static=True)
    options: RenderOptions = eqx.field(static=True, default=RenderOptions())
    ray_epsilon: float = eqx.field(static=True, default=1e-5)
    extent: float = eqx.field(static=True, default=1.0)
    source: str = eqx.field(static=True, default="<arrays>")
    digest: str = eqx.field(static=True, default="")
    textures: tuple[TextureSlot | None, ...] = eqx.field(static=True, default=())
    emitters: tuple[tuple[str, int, int], ...] = eqx.field(static=True, default=())
    rough: tuple[int, ...] = eqx.field(static=True, default=())
    emitter_textures: tuple[TextureSlot | None, ...] = eqx.field(static=True, default=())
    media: tuple[str, ...] = eqx.field(static=True, default=())
    null_triangles: int = eqx.field(static=True, default=0)
    null_materials: tuple[int, ...] = eqx.field(static=True, default=())  # the `null` materials: no parameters

    # the scene file's render options, read directly: ``scene.max_depth`` is ``scene.options.max_depth``
    max_depth = property(lambda self: self.options.max_depth, doc="Most path segments (-1: unbounded).")
    rr_depth = property(lambda self: self.options.rr_depth, doc="The segment at which roulette starts.")
    integrator = property(lambda self: self.options.integrator, doc="``mis``, ``nee``, ``path`` or ``sppm``.")
    sampler = property(lambda self: self.options.sampler, doc="``stratified`` or ``independent``.")
    sppm = property(lambda self: self.options.sppm, doc="The photon-mapping settings (:class:`SPPMOptions`).")

    @property
    def has_media(self) -> bool:
        """Whether the scene has media or null surfaces (the path integrators then track the
        medium each ray travels in, see :mod:`jaxpt.media`)."""
        return bool(self.media) or self.null_triangles > 0

    @property
    def num_triangles(self) -> int:
        return int(self.tri_material.shape[0])

    @property
    def textured(self) -> bool:
        """Whether some material's albedo is a texture or per-vertex colours (the renderer then
        reads texture coordinates and barycentrics)."""
        return any(t is not None for t in self.textures)

    @property
    def emission_textured(self) -> bool:
        """Whether some emitter's radiance is a texture."""
        return any(t is not None for t in self.emitter_textures)

    @property
    def vertex_colored(self) -> bool:
        """Whether some material's albedo is per-vertex colours."""
        return any(t is not None and t.wrap == VERTEX for t in self.textures)

    def params(self) -> dict[str, jax.Array]:
        """The differentiable parameters by name: ``"<material>.albedo"`` -> ``(3,)`` for a constant
        albedo, ``(H, W, 3)`` for a texture (row 0 = top), ``(V, 3)`` for per-vertex colours (the
        vertices of the material's meshes, in mesh order); ``"<emitter>.emission"`` -> ``(3,)``
        the front-side radiance of each emissive mesh (:attr:`emitters`), ``(H, W, 3)`` for an
        emission texture; ``"environment.radiance"``
        -> ``(3,)`` for a constant environment, ``(H, W, 3)`` for an envmap (its texels, scale
        applied); ``"<material>.alpha"`` -> ``()`` the roughness of a GGX material; ``"<medium>.albedo"``
        and ``"<medium>.sigma_t"`` -> ``(3,)`` a medium's single-scattering albedo and extinction.
        Pass (a subset of) it, changed, to :meth:`with_params`; ``jax.grad``/``jax.jvp`` w.r.t. it
        reach the renderer (the path-replay adjoint differentiates all but the environment's
        radiance, which differentiates in ``grad_mode="forward"`` and ``"naive"``:
        :func:`jaxpt.rendering.adjoint_param_names`)."""
        out = {}
        for m, name in enumerate(self.material_names):
            if m in self.null_materials:
                continue
            slot = self.texture_slot(m)
            if slot is None:
                out[f"{name}.albedo"] = self.albedo[m]
            else:
                rows = self.texels[slot.start:slot.start + slot.size]
                out[f"{name}.albedo"] = rows if slot.wrap == VERTEX else rows.reshape(slot.height, slot.width, 3)
        for (name, first, _), slot in zip(self.emitters, self._emitter_slots()):
            if slot is None:
                out[f"{name}.emission"] = self.emission[first]
            else:
                out[f"{name}.emission"] = self.emit_texels[slot.start:slot.start + slot.size].reshape(
                    slot.height, slot.width, 3)
        for m in self.rough:
            out[f"{self.material_names[m]}.alpha"] = self.mat_alpha[m]
        if self.environment.kind == "constant":
            out[ENVIRONMENT_PARAM] = self.environment.radiance
        elif self.environment.kind == "envmap":
            out[ENVIRONMENT_PARAM] = self.environment.texels
        for k, name in enumerate(self.media):
            out[f"{name}.albedo"] = self.med_albedo[k]
            out[f"{name}.sigma_t"] = self.med_sigma_t[k]
        return out

    def _emitter_slots(self) -> tuple[TextureSlot | None, ...]:
        return self.emitter_textures or tuple(None for _ in self.emitters)

    def texture_slot(self, m: int) -> TextureSlot | None:
        """The :class:`jaxpt.textures.TextureSlot` of material ``m``'s albedo texture, or ``None``."""
        return self.textures[m] if self.textures else None

    def param_tables(self, params: dict[str, jax.Array]) -> tuple[jax.Array, ...]:
        """The tables the path-replay adjoint differentiates, ``(albedo (M, 3), texels (T, 3),
        emission (N, 3), mat_alpha (M,), emit_texels (E, 3), med_albedo (K, 3), med_sigma_t (K, 3))``,
        with the named parameters replaced (:meth:`with_params`); its ``jax.vjp`` maps gradients
        w.r.t. the tables back to the parameters."""
        scene = self.with_params(params)
        return (scene.albedo, scene.texels, scene.emission, scene.mat_alpha, scene.emit_texels, scene.med_albedo,
                scene.med_sigma_t)

    def param_names(self) -> tuple[str, ...]:
        null = self.null_materials
        names = tuple(f"{n}.albedo" for m, n in enumerate(self.material_names) if m not in null)
        names += tuple(f"{name}.emission" for name, _, _ in self.emitters)
        names += tuple(f"{self.material_names[m]}.alpha" for m in self.rough)
        names += (ENVIRONMENT_PARAM,) if self.environment.kind != "none" else ()
        return names + tuple(f"{n}.{p}" for n in self.media for p in MEDIUM_PARAMS)

    def check_param_names(self, names) -> None:
        """Raise :class:`SceneError` for a name that is not a parameter, listing the known ones."""
        known = self.param_names()
        for name in names:
            if name not in known:
                raise SceneError(f"{self.source}: unknown parameter {name!r}; known: {', '.join(known)}")

    def with_params(self, params: dict[str, ArrayLike]) -> Scene:
        """The scene with the named parameters (:meth:`params`) replaced; differentiable. A texture
        or an envmap must keep its shape; the light-sampling distributions stay those of the scene
        as built (still unbiased with ``mis`` and ``path``; with ``nee``, an emitter that was black
        when built is never light-sampled)."""
        self.check_param_names(params)
        current = self.params()
        albedo, texels, emission, alpha, scene = self.albedo, self.texels, self.emission, self.mat_alpha, self
        emit_texels, med = self.emit_texels, {"albedo": self.med_albedo, "sigma_t": self.med_sigma_t}
        emitters = {f"{n}.emission": (first, end, slot)
                    for (n, first, end), slot in zip(self.emitters, self._emitter_slots())}
        for name, value in params.items():
            value = jnp.asarray(value, jnp.float32)
            if value.shape != current[name].shape:
                raise SceneError(f"{self.source}: parameter {name!r}: expected shape {tuple(current[name].shape)}, "
                                 f"got {tuple(value.shape)}")
            if name == ENVIRONMENT_PARAM:
                field = "radiance" if self.environment.kind == "constant" else "texels"
                scene = eqx.tree_at(lambda s, f=field: getattr(s.environment, f), scene, value)
                continue
            if name in emitters:
                first, end, slot = emitters[name]
                if slot is None:
                    emission = jax.lax.dynamic_update_slice(emission, jnp.broadcast_to(value, (end - first, 3)),
                                                            (first, 0))
                else:
                    emit_texels = jax.lax.dynamic_update_slice(emit_texels, value.reshape(-1, 3), (slot.start, 0))
                continue
            base, _, kind = name.rpartition(".")
            if base in self.media:
                med[kind] = med[kind].at[self.media.index(base)].set(value)
                continue
            if name.endswith(".alpha"):
                alpha = alpha.at[self.material_names.index(name[: -len(".alpha")])].set(value)
                continue
            m = self.material_names.index(name[: -len(".albedo")])
            slot = self.texture_slot(m)
            if slot is None:
                albedo = albedo.at[m].set(value)
            else:
                texels = jax.lax.dynamic_update_slice(texels, value.reshape(-1, 3), (slot.start, 0))
        if emission is not self.emission:
            scene = eqx.tree_at(lambda s: s.emission, scene, emission)
        if alpha is not self.mat_alpha:
            scene = eqx.tree_at(lambda s: s.mat_alpha, scene, alpha)
        if emit_texels is not self.emit_texels:
            scene = eqx.tree_at(lambda s: s.emit_texels, scene, emit_texels)
        if med["albedo"] is not self.med_albedo or med["sigma_t"] is not self.med_sigma_t:
            scene = eqx.tree_at(lambda s: (s.med_albedo, s.med_sigma_t), scene, (med["albedo"], med["sigma_t"]))
        return scene.with_albedo(albedo).with_texels(texels)

    def with_texels(self, texels: ArrayLike) -> Scene:
        """The same scene with another ``(T, 3)`` texel table (differentiable)."""
        return eqx.tree_at(lambda s: s.texels, self, jnp.asarray(texels, jnp.float32))

    def material_index(self, name: str) -> int:
        """Index of material ``name``; raises :class:`SceneError` listing the known names."""
        try:
            return self.material_names.index(name)
        except ValueError:
            raise SceneError(f"{self.source}: unknown material {name!r}; "
                             f"known: {', '.join(self.material_names)}") from None

    def with_albedo(self, albedo: ArrayLike) -> Scene:
        """The same scene with another ``(M, 3)`` albedo table (differentiable)."""
        return eqx.tree_at(lambda s: s.albedo, self, jnp.asarray(albedo, jnp.float32))

    def with_camera(self, camera: Camera) -> Scene:
        return eqx.tree_at(lambda s: s.camera, self, camera)

    @no_type_check  # checks ``options`` itself, with the message users see
    def with_options(self, options: RenderOptions) -> Scene:
        """The same scene with other :class:`jaxpt.RenderOptions` (e.g. ``scene.options.replace(
        lanes=4096)``); raises :class:`SceneError` for photon mapping in a scene with media."""
        if not isinstance(options, RenderOptions):
            raise SceneError(f"{self.source}: options must be a jaxpt.RenderOptions, got {type(options).__name__}")
        if options.integrator == "sppm" and self.has_media:
            raise SceneError(_SPPM_MEDIA.format(src=self.source))
        check_delta_integrator(options.integrator, self.delta_lights.count, self.source)
        if options == self.options:
            return self
        if options.accel != self.options.accel:  # another backend: rebuild the structure (host)
            return _replace_static(self, options=options, accel=_build_accel(np.asarray(self.triangles),
                                                                             options.accel, self.source))
        return _replace_static(self, options=options)

    def with_settings(self, *, width: int | None = None, height: int | None = None,
                      max_depth: int | None = None, rr_depth: int | None = None,
                      integrator: str | None = None, sampler: str | None = None, accel: str | None = None) -> Scene:
        """Override resolution (keeping the horizontal field of view), depth, integrator, sampler
        and the ray-query backend."""
        scene = self
        if width is not None or height is not None:
            for name, n in (("width", width), ("height", height)):
                if n is not None and (isinstance(n, bool) or int(n) != n or n < 1):
                    raise SceneError(f"{self.source}: {name} must be a positive integer, got {n}")
            w = self.camera.width if width is None else int(width)
            h = self.camera.height if height is None else int(height)
            scene = scene.with_camera(self.camera.with_resolution(w, h))
        options = checked_options(self.source, lambda: self.options.replace(
            max_depth=max_depth, rr_depth=rr_depth, integrator=integrator, sampler=sampler, accel=accel))
        if max_depth is not None and options.max_depth == 0:
            warn(_DEPTH_ZERO.format(src=self.source))
        return scene.with_options(options)

    def albedo_dict(self) -> dict[str, list[float]]:
        """``{material: [r, g, b]}``; a textured material gives its texture's mean."""
        params = self.params()
        return {n: np.asarray(params[f"{n}.albedo"]).reshape(-1, 3).mean(axis=0).tolist()
                for n in self.material_names if f"{n}.albedo" in params}


def _build_accel(triangles: np.ndarray, kind: str, src: str) -> Accel:
    """HOST: the ray-query structure of ``kind`` (:func:`jaxpt.accel.build_accel`); a backend that
    cannot run here raises :class:`SceneError` naming it and why."""
    try:
        return build_accel(triangles, kind=kind)
    except ValueError as exc:
        raise SceneError(f"{src}: {exc}") from None


def _replace_static(scene: Scene, **kw: Any) -> Scene:
    fields = {f: getattr(scene, f) for f in scene.__dataclass_fields__}
    fields.update(kw)
    return Scene(**fields)


@dataclass(frozen=True, eq=False)
class MeshSpec:
    """One mesh of a scene built from arrays: ``vertices`` (V, 3), ``faces`` (F, 3) int, optional
    surface texture coordinates ``uv`` (V, 2) per vertex (:mod:`jaxpt.textures`' convention;
    needed by a textured material), optional linear RGB ``colors`` (V, 3) in [0, 1] per vertex
    (needed by a material whose albedo is ``"vertex_colors"``). ``emission``: 3 numbers (the
    front side's radiance) or an emission texture (:class:`jaxpt.Texture`, an ``(H, W, 3)``
    array >= 0, or ``{"texture": file, "wrap", "raw", "scale"}``; needs ``uv``). ``interior``:
    the name of the medium that fills the (closed) mesh (:mod:`jaxpt.media`), or ``None``."""

    vertices: np.ndarray
    faces: np.ndarray
    material: str
    emission: tuple[float, float, float] | Texture | np.ndarray | dict = (0.0, 0.0, 0.0)
    name: str = "mesh"
    uv: np.ndarray | None = None
    colors: np.ndarray | None = None
    interior: str | None = None


@dataclass(frozen=True)
class CameraSpec:
    """Look-at camera parameters (see :func:`jaxpt.camera.make_camera`)."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov: float = 40.0
    width: int = 64
    height: int = 64
    fov_axis: str = "x"
    aperture_radius: float = 0.0
    focus_distance: float | None = None
    shutter_motion: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pixel_filter: PixelFilter = BOX


def checked_options(src: str, make: Callable[[], RenderOptions]) -> RenderOptions:
    """``make()``, a :class:`RenderOptions` (validated when made), with its
    :class:`RenderSettingsError` raised as :class:`SceneError` naming ``src`` and the
    ``integrator`` key of the scene format, e.g. ``scene.json: integrator.max_depth: ...``."""
    try:
        return make()
    except RenderSettingsError as exc:
        msg = str(exc)
        if msg.startswith("accel:"):  # the scene file's top-level "accel"
            raise SceneError(f"{src}: {msg}") from None
        key = "type" + msg[len("integrator"):] if msg.startswith("integrator:") else msg
        raise SceneError(f"{src}: integrator.{key}") from None


@dataclass
class _Settings:
    options: RenderOptions = field(default_factory=RenderOptions)
    environment: EnvironmentSpec | None = None
    lights: list[DeltaLightSpec] = field(default_factory=list)
    media: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------
# validation helpers


def _where(src: str, path: str) -> str:
    return f"{src}: {path}"


def _vec(value: Any, n: int, src: str, path: str, *, lo: float | None = None,
         hi: float | None = None) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise SceneError(f"{_where(src, path)}: expected a list of {n} numbers, got {value!r}")
    out = []
    for i, x in enumerate(value):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise SceneError(f"{_where(src, path)}[{i}]: expected a number, got {x!r}")
        x = float(x)
        if not math.isfinite(x):
            raise SceneError(f"{_where(src, path)}[{i}]: must be finite, got {x}")
        if lo is not None and x < lo:
            raise SceneError(f"{_where(src, path)}[{i}]: must be >= {lo}, got {x}")
        if hi is not None and x > hi:
            raise SceneError(f"{_where(src, path)}[{i}]: must be <= {hi}, got {x}")
        out.append(x)
    return out


def _number(value: Any, src: str, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{_where(src, path)}: expected a finite number, got {value!r}")
    return float(value)


def _integer(value: Any, src: str, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
        raise SceneError(f"{_where(src, path)}: expected an integer, got {value!r}")
    return int(value)


def _check_keys(obj: Any, allowed: set[str], src: str, path: str, required: tuple[str, ...] = ()) -> None:
    check_keys(obj, allowed, _where(src, path), required)


@dataclass(frozen=True)
class Material:
    """One material: ``type`` (a name of :data:`MATERIAL_TYPES`), linear-RGB ``albedo`` in [0, 1],
    GGX roughness ``alpha`` (Mitsuba's alpha, used as is), ``ior`` (inside over outside) for glass,
    ``two_sided``: an opaque material whose back side shades like its front (Mitsuba's ``twosided``;
    dielectrics are two-sided by nature). ``texture``: a bitmap albedo (:class:`jaxpt.Texture`),
    then ``albedo`` is its mean (for display; the texels are what is rendered), or per-vertex
    colours (:class:`jaxpt.textures.VertexColors`; ``albedo`` becomes their mean)."""

    type: str = "lambertian"
    albedo: tuple[float, float, float] = (0.5, 0.5, 0.5)
    alpha: float = 0.2
    ior: float = 1.5
    two_sided: bool = False
    texture: Texture | VertexColors | None = None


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
    _check_keys(m, _MATERIAL_KEYS[mtype], src, where, required=BSDF_REGISTRY[MATERIAL_TYPES.index(mtype)].required)
    texture = None
    if is_texture_value(m.get("albedo")):
        texture = parse_albedo_map(m["albedo"], Path(".") if base_dir is None else base_dir, f"{src}: {where}.albedo")
        albedo = ([0.5, 0.5, 0.5] if isinstance(texture, VertexColors)
                  else texture.image.reshape(-1, 3).mean(axis=0).astype(np.float64).tolist())
    else:
        albedo = _vec(m.get("albedo", [1.0, 1.0, 1.0]), 3, src, f"{where}.albedo", lo=0.0, hi=1.0)
    alpha, ior = 0.2, 1.5
    if mtype == "ggx":
        alpha = _number(m.get("alpha", 0.2), src, f"{where}.alpha")
        if not 1e-4 <= alpha <= 4.0:
            raise SceneError(f"{src}: {where}.alpha: must be in [1e-4, 4], got {alpha}")
    if mtype == "dielectric":
        ior = _number(m.get("ior", 1.5), src, f"{where}.ior")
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

    vertices, faces, uv = _read_mesh_file(path, src, where)
    return vertices[faces], None if uv is None else uv[faces]


def _read_mesh_file(path: Path, src: str, where: str, shape_index: int = 0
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
        index = _integer(m.get("shape_index", 0), src, f"{where}.shape_index")
        if index < 0:
            raise SceneError(f"{src}: {where}.shape_index: must be >= 0, got {index}")
        key = path if index == 0 else (path, index)  # the meshes of a .serialized file: (path, index)
        if key not in loaded:
            loaded[key] = _read_mesh_file(base_dir / m["file"], src, f"{where}.file", index)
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
        kw["segments"] = _integer(m["segments"], src, f"{where}.segments")
        if kw["segments"] < 3:
            raise SceneError(f"{src}: {where}.segments: must be >= 3, got {kw['segments']}")
    if "subdivisions" in m:
        kw["subdivisions"] = _integer(m["subdivisions"], src, f"{where}.subdivisions")
        if not 0 <= kw["subdivisions"] <= 7:
            raise SceneError(f"{src}: {where}.subdivisions: must be in [0, 7], got {kw['subdivisions']}")
    vertices, faces = make_shape(kind, **kw)
    return vertices, faces, kind, shape_uv(kind, vertices), None


def parse_scene_dict(data: Any, base_dir: Path, src: str, loaded: dict[Path, tuple] | None = None
                     ) -> tuple[list[MeshSpec], dict, CameraSpec, _Settings]:
    """Validate a scene dictionary; returns meshes (with loaded triangles), materials, camera, settings.
    ``loaded``: mesh files already read (resolved path -> :func:`_read_mesh_file`'s result)."""
    _check_keys(data, _TOP_KEYS, src, "<top level>", required=("camera", "materials", "meshes"))
    cam = data["camera"]
    _check_keys(cam, _CAMERA_KEYS, src, "camera", required=("eye", "target", "up", "fov", "width", "height"))
    fov_axis = cam.get("fov_axis", "x")
    if fov_axis not in ("x", "y"):
        raise SceneError(f"{src}: camera.fov_axis: must be 'x' or 'y', got {fov_axis!r}")
    camera = CameraSpec(
        eye=tuple(_vec(cam["eye"], 3, src, "camera.eye")),
        target=tuple(_vec(cam["target"], 3, src, "camera.target")),
        up=tuple(_vec(cam["up"], 3, src, "camera.up")),
        fov=_number(cam["fov"], src, "camera.fov"),
        width=_integer(cam["width"], src, "camera.width"),
        height=_integer(cam["height"], src, "camera.height"),
        fov_axis=fov_axis,
        aperture_radius=_number(cam.get("aperture_radius", 0.0), src, "camera.aperture_radius"),
        focus_distance=(None if cam.get("focus_distance") is None
                        else _number(cam["focus_distance"], src, "camera.focus_distance")),
        shutter_motion=tuple(_vec(cam.get("shutter_motion", [0.0, 0.0, 0.0]), 3, src, "camera.shutter_motion")),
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
        _check_keys(m, _MESH_KEYS, src, where, required=("material",))
        if m["material"] not in materials:
            raise SceneError(f"{src}: {where}.material: unknown material {m['material']!r}; "
                             f"defined: {', '.join(materials)}")
        if isinstance(m.get("emission"), dict):
            emission = parse_texture(m["emission"], base_dir, f"{src}: {where}.emission", radiance=True)
        else:
            emission = tuple(_vec(m.get("emission", [0.0, 0.0, 0.0]), 3, src, f"{where}.emission", lo=0.0))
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

    settings = _Settings(media=media)
    if "environment" in data:
        settings.environment = parse_environment(data["environment"], base_dir, src)
    if "lights" in data:
        settings.lights = parse_lights(data["lights"], src)
    if "integrator" in data:
        integ = data["integrator"]
        if not isinstance(integ, dict):
            _check_keys(integ, _INTEGRATOR_KEYS, src, "integrator")  # raises: not an object
        kind = checked_options(src, lambda: RenderOptions(integrator=integ.get("type", DEFAULT_INTEGRATOR))).integrator
        sppm_keys = _SPPM_KEYS if kind == "sppm" else set()
        _check_keys(integ, _INTEGRATOR_KEYS | sppm_keys, src, "integrator")
        given = {k: integ[k] for k in ("max_depth", "rr_depth", "sampler", "hide_emitters") if k in integ}
        settings.options = checked_options(src, lambda: RenderOptions(
            integrator=kind, sppm=SPPMOptions(**{k: integ[k] for k in sppm_keys if k in integ}), **given))
    if "accel" in data:
        settings.options = checked_options(src, lambda: settings.options.replace(accel=data["accel"]))
    return meshes, materials, camera, settings


SCENE_FORMATS = {".json": "jaxpt JSON", ".xml": "Mitsuba 3 XML", ".gltf": "glTF 2.0", ".glb": "glTF 2.0 (binary)",
                 ".obj": "a mesh alone", ".ply": "a mesh alone", ".stl": "a mesh alone"}
#: Suffixes of the mesh files that :func:`load_scene` takes as a scene of their own.
MESH_SCENE_SUFFIXES = (".obj", ".ply", ".stl")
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
    mesh = _read_mesh_file(path, src, "the mesh")
    camera = framing_camera([mesh[0]], width, height)
    data = {"camera": camera, "materials": {"model": {"albedo": [MESH_SCENE_ALBEDO] * 3}},
            "meshes": [{"file": path.name, "material": "model"}], "environment": DEFAULT_ENVIRONMENT}
    added = [f"diffuse {MESH_SCENE_ALBEDO:g}"]
    if overrides.look_at is None:
        added.append(f"a camera that frames it (eye {_fmt_vec(camera['eye'])}, target {_fmt_vec(camera['target'])}; "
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
    suffix = path.suffix.lower()
    if suffix not in SCENE_FORMATS:
        raise SceneError(f"{src}: unknown scene format {path.suffix!r}; supported: "
                         + ", ".join(f"{k} ({v})" for k, v in SCENE_FORMATS.items()))
    if (params or lenient) and suffix != ".xml":
        raise SceneError(f"{src}: parameters (-D) and --lenient apply to Mitsuba XML scenes only")
    if suffix == ".xml":
        from jaxpt.formats.mitsuba_xml import load_mitsuba_xml

        return load_mitsuba_xml(path, params=params, lenient=lenient, accel_kind=accel_kind, overrides=overrides)
    if suffix in (".gltf", ".glb"):
        from jaxpt.formats.gltf import load_gltf

        return load_gltf(path, accel_kind=accel_kind, summary=summary, overrides=overrides)
    if suffix in MESH_SCENE_SUFFIXES:
        data, notes, loaded = mesh_scene_dict(path, src, overrides)
        for note in notes:
            warn(note)
        return scene_from_dict(data, path.parent, src, accel_kind=accel_kind, loaded=loaded)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SceneError(f"{src}: cannot read scene file: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(f"{src}: malformed JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from exc
    return scene_from_dict(apply_overrides(data, overrides) if isinstance(data, dict) else data, path.parent, src,
                           accel_kind=accel_kind)


def scene_from_dict(data: Any, base_dir: str | Path, src: str, *, accel_kind: str | None = None,
                    loaded: dict[Path, tuple] | None = None) -> Scene:
    """A scene from a dictionary in the JSON scene format (what :func:`load_scene` reads, and
    what the importers of other formats produce); mesh files are relative to ``base_dir``, and
    errors name ``src``."""
    meshes, materials, camera, settings = parse_scene_dict(data, Path(base_dir), src, loaded)
    return build_scene(meshes, materials, camera, options=settings.options, source=src, accel_kind=accel_kind,
                       environment=settings.environment, lights=settings.lights, media=settings.media)


_SPPM_MEDIA = "{src}: the 'sppm' integrator does not render media or null surfaces; use 'mis', 'nee' or 'path'"


def check_delta_integrator(integrator: str, delta_lights: int, src: str) -> None:
    """Refuse the integrators that cannot see delta lights (:mod:`jaxpt.delta_lights`)."""
    if delta_lights and integrator in ("path", "sppm"):
        why = ("samples BSDFs only" if integrator == "path" else "emits photons from area and environment lights only")
        raise SceneError(f"{src}: the scene has point, spot or directional lights, which only next-event "
                         f"estimation reaches, and integrator {integrator!r} {why}; use 'mis' or 'nee'")
_DEPTH_ZERO = ("{src}: max_depth 0 traces no path segment: the image will be black "
               "(1 = emitters seen directly, 2 = direct lighting, -1 = unbounded)")


def black_image_causes(tris: np.ndarray, normals: np.ndarray, emission: np.ndarray, mesh_of: np.ndarray,
                       mesh_names: list[str], two_sided: np.ndarray, camera: Camera, max_depth: int,
                       src: str, environment: bool = False, delta_lights: bool = False) -> list[str]:
    """HOST: reasons why a scene renders black, or shows a mesh too small to see, as warning
    messages. Checked:

    * ``max_depth`` 0;
    * no emitters: no triangle has a positive emission, no environment emits and there is no
      point, spot or directional light;
    * the camera sees no geometry: every triangle lies entirely behind the camera's image plane or
      entirely outside one of the four sides of its view pyramid (widened by the lens aperture and
      the shutter motion), i.e. the camera's rays can hit nothing;
    * the camera sees only back sides: every triangle that may be in view faces away from the
      camera (and is not a dielectric); surfaces and emitters are one-sided, so this is black too
      (typically a camera inside a mesh left at its file's scale, or an inverted winding);
    * the camera is shut in: it is inside a closed, outward-wound, one-sided opaque mesh with no
      emitter inside (see :func:`_enclosing_mesh`); this one also sees occlusion, which the view
      tests ignore (a camera inside a cube that sits in a lit room);
    * a mesh in view that covers less than a pixel: its bounding box, seen from the camera, spans
      less than one pixel (a mesh left at its file's scale or position, far from the camera);
      emitters are not reported (small lights are common).

    The view tests are per triangle against planes, so they are conservative: they can miss a
    scene that renders black (a triangle near a corner of the view pyramid counts as in view;
    occlusion is ignored) but never call black a scene that is not. They use the camera given to
    :func:`build_scene` (a later ``with_camera`` is not checked).
    ``tris`` (N, 3, 3), ``normals`` (N, 3), ``emission`` (N, 3), ``mesh_of`` (N,) the index into
    ``mesh_names`` of each triangle, ``two_sided`` (N,) bool (dielectric, null or two-sided);
    ``environment``: an environment emits (rays that see no geometry see it); ``delta_lights``:
    the scene has point, spot or directional lights (they light surfaces, but a ray that misses
    or meets a back side still sees nothing)."""
    out = []
    if max_depth == 0:
        out.append(_DEPTH_ZERO.format(src=src))
    if not np.any(emission > 0) and not environment and not delta_lights:
        out.append(f"{src}: no emitters (no mesh has a positive emission, no environment, no point, spot or "
                   "directional light): the image will be black")
    eye = np.asarray(camera.eye, np.float64)
    basis = np.stack([np.asarray(v, np.float64) for v in (camera.right, camera.up, camera.forward)])
    motion = float(np.linalg.norm(camera.shutter_motion))
    lens = float(camera.aperture_radius)
    spread = lens / float(camera.focus_distance) if lens > 0 else 0.0
    tx, ty = camera.tan_x + spread, camera.tan_y + spread
    local = (tris - eye) @ basis.T  # (N, 3 vertices, [right, up, forward])
    a, b, c = local[..., 0], local[..., 1], local[..., 2]
    outside = (np.all(c < -motion, axis=1)
               | np.all(a - c * tx > lens + motion * (1 + tx), axis=1)
               | np.all(-a - c * tx > lens + motion * (1 + tx), axis=1)
               | np.all(b - c * ty > lens + motion * (1 + ty), axis=1)
               | np.all(-b - c * ty > lens + motion * (1 + ty), axis=1))
    in_view = ~outside
    lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
    where = (f"camera at {_fmt_vec(eye)} looking along {_fmt_vec(basis[2])}; the scene's bounding box "
             f"is {_fmt_vec(lo)} .. {_fmt_vec(hi)}")
    if not in_view.any() and not environment:  # misses see the environment
        out.append(f"{src}: the camera sees no geometry: every triangle is behind the camera or outside "
                   f"its field of view ({where}): the image will be black")
        return out
    facing = np.einsum("ij,ij->i", normals, eye - tris[:, 0]) > -(lens + motion)
    enclosure = _enclosing_mesh(eye, tris, emission, mesh_of, two_sided, lens + motion)
    if enclosure is not None:
        out.append(f"{src}: the camera is inside the closed mesh meshes[{enclosure}] ({mesh_names[enclosure]}), "
                   f"whose normals face outwards: it sees only that mesh's back sides, which reflect and emit "
                   f"nothing, and no emitter is inside it ({where}): the image will be black")
    elif not np.any(in_view & (facing | two_sided)) and not environment:
        out.append(f"{src}: the camera sees only the back sides of surfaces, which reflect and emit "
                   f"nothing ({where}; is the camera inside a mesh, or is its winding inverted?): "
                   "the image will be black")
    pixel = 2.0 * camera.tan_x / camera.width  # tangent of one pixel at the image centre
    for i, name in enumerate(mesh_names):
        sel = mesh_of == i
        if not np.any(sel & in_view) or np.any(emission[sel] > 0):
            continue
        pts = tris[sel].reshape(-1, 3)
        mlo, mhi = pts.min(0), pts.max(0)
        dist = float(np.linalg.norm(np.maximum(np.maximum(mlo - eye, eye - mhi), 0.0)))
        size = float(np.linalg.norm(mhi - mlo))
        if dist > 0 and size < pixel * dist:
            out.append(f"{src}: meshes[{i}] ({name}) covers less than a pixel: size {size:.3g} at distance "
                       f"{dist:.3g} from the camera (is it at its file's scale and position?)")
    return out


def _enclosing_mesh(eye: np.ndarray, tris: np.ndarray, emission: np.ndarray, mesh_of: np.ndarray,
                    two_sided: np.ndarray, margin: float) -> int | None:
    """HOST: the index of a mesh that shuts the camera in the dark, else ``None``: a closed mesh of
    one-sided opaque triangles (none ``two_sided``), wound with outward normals (positive signed
    volume), whose inside holds the camera (``eye`` and every lens/shutter offset up to ``margin``)
    and no emitting triangle of another mesh. Every camera ray then first meets that mesh from
    inside, i.e. a back side (a ray leaving a solid crosses its boundary outwards), and light from
    outside cannot pass it. Only meshes whose bounding box holds the camera are tested."""
    for i in np.unique(mesh_of):
        sel = mesh_of == i
        t = tris[sel].astype(np.float64)
        lo, hi = t.reshape(-1, 3).min(0), t.reshape(-1, 3).max(0)
        if np.any(eye - margin < lo) or np.any(eye + margin > hi) or np.any(two_sided[sel]):
            continue
        volume = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0
        if volume <= 0 or not is_closed(t.reshape(-1, 3), np.arange(3 * len(t)).reshape(-1, 3)):
            continue
        probes = [eye] + ([eye + margin * d for d in np.concatenate([np.eye(3), -np.eye(3)])] if margin > 0 else [])
        if not all(point_inside(p, t) for p in probes):
            continue  # outside, or the lens or the shutter motion reaches outside
        lights = (~sel) & np.any(emission > 0, axis=1)
        if any(point_inside(c, t) for c in tris[lights].mean(axis=1)[:64]):
            continue
        return int(i)
    return None


def _fmt_vec(v) -> str:
    return "[" + ", ".join(f"{float(x):.4g}" for x in v) + "]"


def _emission_texture(value: Any, src: str, where: str) -> Texture | None:
    """A mesh's emission as a texture (:func:`jaxpt.textures.parse_texture` with ``radiance``), or
    ``None`` for a constant (3 numbers)."""
    if isinstance(value, (Texture, dict)) or (isinstance(value, (np.ndarray, jax.Array)) and np.ndim(value) >= 2):
        return parse_texture(value, Path("."), f"{src}: {where}", radiance=True)
    return None


def pack_emission_textures(num_tris: int, ranges: list[tuple[int, int]], textures: list[Texture | None]
                           ) -> tuple[np.ndarray, np.ndarray, tuple[TextureSlot | None, ...]]:
    """HOST: ``(emit_texels (E, 3), tri_emit (N, 4), slots)`` for emitters with triangle ``ranges``
    and emission ``textures`` (``None``: constant). A constant triangle ``t`` reads row ``t`` of the
    joint table ``[emission (N, 3); emit_texels]`` (a 1x1 texture); a textured emitter's triangles
    read its texels from row ``N + start`` (as :func:`jaxpt.textures.pack_textures` does for albedos)."""
    if all(t is None for t in textures):
        return np.zeros((1, 3), np.float32), np.zeros((1, 4), np.int32), tuple(None for _ in textures)
    info = np.stack([np.arange(num_tris), np.ones(num_tris), np.ones(num_tris), np.zeros(num_tris)], 1).astype(np.int32)
    rows, slots, start = [], [], 0
    for (first, end), tex in zip(ranges, textures):
        if tex is None:
            slots.append(None)
            continue
        h, w = tex.shape
        rows.append(tex.image.reshape(-1, 3))
        info[first:end] = (num_tris + start, w, h, WRAP_MODES.index(tex.wrap))
        slots.append(TextureSlot(start, h, w, tex.wrap, tex.source))
        start += h * w
    return np.concatenate(rows).astype(np.float32), info, tuple(slots)


def build_scene(
    meshes: list[MeshSpec], materials: dict[str, Any], camera: CameraSpec | Camera, *,
    max_depth: int | None = None, rr_depth: int | None = None, integrator: str | None = None,
    source: str = "<arrays>", accel_kind: str | None = None, sampler: str | None = None, sppm: SPPMOptions | None = None,
    environment: EnvironmentSpec | None = None, media: dict[str, Any] | None = None,
    options: RenderOptions | None = None, lights: list[DeltaLightSpec] | list[dict] | None = None,
) -> Scene:
    """Build a :class:`Scene` from in-memory meshes (host side; validates like :func:`load_scene`).

    ``materials`` maps name -> albedo (3 numbers in [0, 1], Lambertian, or an ``(H, W, 3)`` texture
    array), a :class:`Material` or a material object as in the JSON file (texture files relative to
    the working directory); a textured material's meshes need ``uv``; ``camera`` a :class:`CameraSpec`; ``environment`` an
    :class:`jaxpt.environment.EnvironmentSpec` (or the JSON file's ``"environment"`` object);
    ``lights`` :class:`jaxpt.delta_lights.DeltaLightSpec` (or the JSON file's ``"lights"`` list);
    ``media`` maps name -> :class:`jaxpt.media.Medium` (or the JSON file's medium object), filling
    the meshes whose ``interior`` names them (:mod:`jaxpt.media`). ``options``: the scene's
    :class:`jaxpt.RenderOptions` (default: the defaults), which ``max_depth``, ``rr_depth``,
    ``integrator``, ``sampler``, ``sppm`` and ``accel_kind`` (its ``accel``) override when given (an invalid value raises
    :class:`SceneError`; an invalid :class:`SPPMOptions` raises when it is made). Zero-area
    triangles are dropped with a :class:`jaxpt.JaxptWarning`; a scene that can only render black
    warns too (see :func:`black_image_causes`).
    """
    src = source
    if not meshes:
        raise SceneError(f"{src}: the scene is empty (no meshes)")
    names = list(materials)
    if not names:
        raise SceneError(f"{src}: no materials defined")
    mats = [parse_material(n, materials[n], src) for n in names]
    meds = {n: parse_medium(n, v, src) for n, v in (media or {}).items()}
    med_names = list(meds)
    clash = sorted(set(med_names) & set(names))
    if clash:
        raise SceneError(f"{src}: media and materials share the name(s) {', '.join(map(repr, clash))}; "
                         "parameter names ('<name>.albedo') must say which one is meant")
    albedo = np.array([m.albedo for m in mats], np.float32)
    textured = [m.texture is not None for m in mats]
    bitmap = [isinstance(m.texture, Texture) for m in mats]
    by_vertex = [isinstance(m.texture, VertexColors) for m in mats]
    colors: dict[int, list[np.ndarray]] = {k: [] for k, v in enumerate(by_vertex) if v}
    etex = [_emission_texture(m.emission, src, f"meshes[{i}].emission") for i, m in enumerate(meshes)]
    need_uv = any(textured) or any(t is not None for t in etex)
    tris_all, mat_all, em_all, mesh_all, uv_all, corner_all, interior_all = [], [], [], [], [], [], []
    for i, m in enumerate(meshes):
        if m.material not in materials:
            raise SceneError(f"{src}: meshes[{i}].material: unknown material {m.material!r}; "
                             f"defined: {', '.join(names)}")
        mat_type = mats[names.index(m.material)].type
        if m.interior is not None:
            if m.interior not in meds:
                raise SceneError(f"{src}: meshes[{i}] ({m.name}).interior: unknown medium {m.interior!r}; "
                                 f"defined: {', '.join(med_names) if med_names else 'none'}")
            if mat_type not in ("dielectric", "null"):
                raise SceneError(f"{src}: meshes[{i}] ({m.name}) bounds medium {m.interior!r} but its material "
                                 f"{m.material!r} is {mat_type!r}; a medium's boundary is a 'dielectric' or "
                                 "'null' material (light must be able to enter it)")
        if mat_type == "null" and (isinstance(m.emission, Texture) or np.any(np.asarray(m.emission) != 0)):
            raise SceneError(f"{src}: meshes[{i}] ({m.name}): a 'null' (invisible) surface cannot emit")
        if etex[i] is None:
            em = _vec(list(m.emission), 3, src, f"meshes[{i}].emission", lo=0.0)
        else:  # the light-sampling weight and display value: the texture's mean
            em = etex[i].image.reshape(-1, 3).mean(axis=0).astype(np.float64).tolist()
        v = np.asarray(m.vertices, np.float64)
        f = np.asarray(m.faces)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise SceneError(f"{src}: meshes[{i}]: vertices must be (V, 3) and faces (F, 3)")
        if f.size == 0:
            raise SceneError(f"{src}: meshes[{i}] ({m.name}): no triangles")
        if f.min() < 0 or f.max() >= len(v):
            raise SceneError(f"{src}: meshes[{i}] ({m.name}): face index out of range")
        tris = v[f]
        if not np.all(np.isfinite(tris)):
            raise SceneError(f"{src}: meshes[{i}] ({m.name}): non-finite vertex coordinates")
        k = names.index(m.material)
        if by_vertex[k]:
            rgb = None if m.colors is None else np.asarray(m.colors, np.float64)
            if rgb is None:
                raise SceneError(f"{src}: meshes[{i}] ({m.name}) has no vertex colours, but its material "
                                 f"{m.material!r} takes its albedo from them (PLY red/green/blue vertex "
                                 "properties, or MeshSpec.colors)")
            if rgb.shape != (len(v), 3) or not np.all(np.isfinite(rgb)):
                raise SceneError(f"{src}: meshes[{i}] ({m.name}): vertex colours must be ({len(v)}, 3) finite "
                                 f"numbers, got shape {rgb.shape}")
            if rgb.min() < 0.0 or rgb.max() > 1.0:
                raise SceneError(f"{src}: meshes[{i}] ({m.name}): vertex colours (albedos) must lie in [0, 1], "
                                 f"found [{rgb.min():.4g}, {rgb.max():.4g}]")
            corner_all.append(f + sum(len(c) for c in colors[k]))
            colors[k].append(rgb)
        elif any(by_vertex):
            corner_all.append(np.zeros((len(f), 3), np.int64))
        if bitmap[k] or etex[i] is not None:
            if m.uv is None:
                what = (f"its material {m.material!r} has an albedo texture" if bitmap[k]
                        else "its emission is a texture")
                raise SceneError(f"{src}: meshes[{i}] ({m.name}) has no texture coordinates, but {what} "
                                 "(add uv to the mesh: OBJ vt, PLY s/t, glTF TEXCOORD_0, or use a constant)")
            uv = np.asarray(m.uv, np.float64)
            if uv.shape != (len(v), 2) or not np.all(np.isfinite(uv)):
                raise SceneError(f"{src}: meshes[{i}] ({m.name}): uv must be ({len(v)}, 2) finite numbers, "
                                 f"got shape {uv.shape}")
            uv_all.append(uv[f])
        elif need_uv:
            uv_all.append(np.zeros((len(f), 3, 2)))
        tris_all.append(tris)
        interior_all.append(np.full(len(tris), -1 if m.interior is None else med_names.index(m.interior), np.int32))
        if m.interior is not None and not is_closed(v, f):
            warn(f"{src}: meshes[{i}] ({m.name}) is not closed (some edge is not shared by exactly two faces), "
                 f"but it bounds medium {m.interior!r}: light may enter or leave it through the holes")
        mat_all.append(np.full(len(tris), names.index(m.material), np.int32))
        em_all.append(np.broadcast_to(np.asarray(em, np.float32), (len(tris), 3)))
        mesh_all.append(np.full(len(tris), i, np.int32))
    tris = np.concatenate(tris_all)
    mat = np.concatenate(mat_all)
    em = np.concatenate(em_all)
    mesh_of = np.concatenate(mesh_all)
    tri_interior = np.concatenate(interior_all)
    tri_uv = np.concatenate(uv_all) if need_uv else np.zeros((1, 3, 2))  # a dummy when untextured
    tri_corners = np.concatenate(corner_all) if any(by_vertex) else np.zeros((1, 3), np.int64)
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(cross, axis=1)
    extent = float(np.linalg.norm(tris.reshape(-1, 3).max(0) - tris.reshape(-1, 3).min(0)))
    # zero area relative to the scene size (area below ~1e-12 of the bounding box's squared diagonal)
    degenerate = ~(length > 1e-12 * max(extent, 1e-30) ** 2)
    if degenerate.any():
        warn(f"{src}: dropped {int(degenerate.sum())} zero-area triangle(s)")
        keep = ~degenerate
        tris, mat, em, cross, length = tris[keep], mat[keep], em[keep], cross[keep], length[keep]
        mesh_of, tri_interior = mesh_of[keep], tri_interior[keep]
        if need_uv:
            tri_uv = tri_uv[keep]
        if any(by_vertex):
            tri_corners = tri_corners[keep]
    if len(tris) == 0:
        raise SceneError(f"{src}: the scene is empty (no triangles with non-zero area)")
    normals = cross / length[:, None]
    if isinstance(camera, Camera):
        cam = camera
    else:
        cam = make_camera(camera.eye, camera.target, camera.up, camera.fov, camera.width, camera.height,
                          fov_axis=camera.fov_axis, aperture_radius=camera.aperture_radius,
                          shutter_motion=camera.shutter_motion, pixel_filter=camera.pixel_filter,
                          focus_distance=camera.focus_distance, where=f"{src}: camera")
    options = checked_options(src, lambda: (RenderOptions() if options is None else options).replace(
        integrator=integrator, max_depth=max_depth, rr_depth=rr_depth, sampler=sampler, sppm=sppm, accel=accel_kind))
    max_depth, integrator = options.max_depth, options.integrator
    for k, name in enumerate(med_names):
        inside = tri_interior == k
        if inside.any() and point_inside(np.asarray(cam.eye, np.float64), tris[inside]):
            raise SceneError(f"{src}: the camera at {_fmt_vec(cam.eye)} is inside medium {name!r}; a camera in a "
                             "medium is not supported (move it outside the mesh)")
    null_tris = int(np.count_nonzero(np.array([mm.type == "null" for mm in mats])[mat]))
    if integrator == "sppm" and (tri_interior.max(initial=-1) >= 0 or null_tris):
        raise SceneError(_SPPM_MEDIA.format(src=src))
    if isinstance(environment, dict):
        environment = parse_environment(environment, Path("."), src)
    if isinstance(lights, list) and any(isinstance(x, dict) for x in lights):
        lights = parse_lights(lights, src)
    lights = list(lights or [])
    check_delta_integrator(integrator, len(lights), src)
    for message in black_image_causes(tris, normals, em, mesh_of, [m.name for m in meshes],
                                      np.array([m.type in ("dielectric", "null") or m.two_sided for m in mats])[mat], cam,
                                      max_depth, src, environment=emits(environment), delta_lights=bool(lights)):
        warn(message)
    accel = _build_accel(tris.astype(np.float32), options.accel, src)
    scale = max(extent, float(np.abs(tris).max()))
    digest = hashlib.sha256()
    lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
    env = build_environment(environment, bool(np.any(em > 0)), (lo, hi))
    delta = build_delta_lights(lights, bool(np.any(em > 0)) or env.kind != "none", 0.5 * float(np.linalg.norm(hi - lo)))
    vertex_rgb = {k: np.concatenate(c) for k, c in colors.items() if c}
    for k, rgb in vertex_rgb.items():  # the material's display albedo: the mean of its colours
        albedo[k] = rgb.mean(axis=0)
    texels, mat_texture, slots = pack_textures([m.texture if not by_vertex[k] or k in vertex_rgb else None
                                                for k, m in enumerate(mats)], vertex_rgb)
    # each mesh's triangles are one run of mesh_of (meshes are concatenated in order)
    firsts = np.searchsorted(mesh_of, np.arange(len(meshes)), side="left")
    ends = np.searchsorted(mesh_of, np.arange(len(meshes)), side="right")
    emitters, used, emitter_tex = [], set(), []
    for j, (m, first, end) in enumerate(zip(meshes, firsts, ends)):
        if first == end or not np.any(em[first] > 0):
            continue
        emitter_tex.append(etex[j])
        base = Path(m.name).stem or "mesh"
        name, k = base, 1
        while name in used:
            name, k = f"{base}_{k}", k + 1
        used.add(name)
        emitters.append((name, int(first), int(end)))
    tri_uv = tri_uv.astype(np.float32)
    emit_texels, tri_emit, emit_slots = pack_emission_textures(len(tris), [(first, end) for _, first, end in emitters],
                                                               emitter_tex)
    extra = [tri_corners] if any(by_vertex) else []
    extra += [emit_texels, tri_emit] if any(t is not None for t in emit_slots) else []
    med_sigma = np.array([md.sigma_t for md in meds.values()] or [[0.0] * 3], np.float32)
    med_albedo = np.array([md.albedo for md in meds.values()] or [[0.0] * 3], np.float32)
    med_g = np.array([md.g for md in meds.values()] or [0.0], np.float32)
    if med_names:
        extra += [med_sigma, med_albedo, med_g, tri_interior]
    if lights:
        extra += [np.asarray(a) for a in (delta.position, delta.axis, delta.value, delta.kind, delta.cutoff, delta.beam,
                                          delta.smooth)]
    for arr in (tris.astype(np.float32), mat, em.astype(np.float32), albedo, env.texels, env.radiance, env.to_world,
                texels, mat_texture, tri_uv, *extra):
        digest.update(np.ascontiguousarray(arr).tobytes())
    return Scene(
        albedo=jnp.asarray(albedo),
        texels=jnp.asarray(texels),
        mat_texture=jnp.asarray(mat_texture),
        tri_uv=jnp.asarray(tri_uv),
        tri_corners=jnp.asarray(tri_corners, jnp.int32),
        emit_texels=jnp.asarray(emit_texels),
        tri_emit=jnp.asarray(tri_emit),
        tri_material=jnp.asarray(mat),
        emission=jnp.asarray(em, jnp.float32),
        triangles=jnp.asarray(tris, jnp.float32),
        normals=jnp.asarray(normals, jnp.float32),
        accel=accel,
        camera=cam,
        lights=build_lights(tris, em.astype(np.float64)),
        environment=env,
        delta_lights=delta,
        mat_type=jnp.asarray([MATERIAL_TYPES.index(m.type) for m in mats], jnp.int32),
        mat_alpha=jnp.asarray([m.alpha for m in mats], jnp.float32),
        mat_ior=jnp.asarray([m.ior for m in mats], jnp.float32),
        mat_two_sided=jnp.asarray([m.two_sided for m in mats], bool),
        med_sigma_t=jnp.asarray(med_sigma),
        med_albedo=jnp.asarray(med_albedo),
        med_g=jnp.asarray(med_g),
        tri_interior=jnp.asarray(tri_interior if med_names or null_tris else np.full(1, -1), jnp.int32),
        material_types=tuple(sorted({MATERIAL_TYPES.index(m.type) for m in mats})),
        material_names=tuple(names),
        options=options,
        ray_epsilon=1e-5 * scale,
        extent=extent,
        source=src,
        digest=digest.hexdigest()[:16],
        textures=slots,
        emitters=tuple(emitters),
        emitter_textures=emit_slots,
        rough=tuple(m for m, mat in enumerate(mats) if mat.type == "ggx"),
        media=tuple(med_names),
        null_triangles=null_tris,
        null_materials=tuple(k for k, mm in enumerate(mats) if mm.type == "null"),
    )
