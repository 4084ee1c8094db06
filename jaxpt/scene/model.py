"""The render-ready scene: :class:`Scene`, a device pytree (equinox module), and its light table.

Host-side descriptions (:mod:`jaxpt.scene.specs`) become a :class:`Scene` in :mod:`jaxpt.scene.build`;
the scene's differentiable parameters are named by :meth:`Scene.params`.
"""

from __future__ import annotations

from typing import Any, no_type_check

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from jaxpt.accel import Accel, build_accel
from jaxpt.camera import Camera
from jaxpt.delta_lights import DeltaLights
from jaxpt.diagnostics import warn
from jaxpt.environment import Environment
from jaxpt.errors import SceneError
from jaxpt.options import RenderOptions
from jaxpt.scene.checks import DEPTH_ZERO, SPPM_MEDIA, check_delta_integrator
from jaxpt.scene.fields import checked_options
from jaxpt.textures import (
    VERTEX,
    TextureSlot,
)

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
    sppm = property(lambda self: self.options.sppm, doc="The photon-mapping settings (:class:`jaxpt.options.SPPMOptions`).")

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
        and ``"<medium>.sigma_t"`` -> ``(3,)`` a medium's single-scattering albedo and extinction;
        ``"<light>.intensity"`` (point, spot) and ``"<light>.irradiance"`` (directional) -> ``(3,)``
        a delta light's (:mod:`jaxpt.delta_lights`).
        Pass (a subset of) it, changed, to :meth:`with_params`; ``jax.grad``/``jax.jvp`` w.r.t. it
        reach the renderer (the path-replay adjoint differentiates all but the environment's
        radiance and the delta lights', which differentiate in ``grad_mode="forward"`` and ``"naive"``:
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
        for j, name in enumerate(self.delta_lights.param_names()):
            out[name] = self.delta_lights.value[j]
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
        names += tuple(f"{n}.{p}" for n in self.media for p in MEDIUM_PARAMS)
        return names + self.delta_lights.param_names()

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
        delta_rows = {n: j for j, n in enumerate(self.delta_lights.param_names())}
        delta_values = self.delta_lights.value
        for name, value in params.items():
            value = jnp.asarray(value, jnp.float32)
            if value.shape != current[name].shape:
                raise SceneError(f"{self.source}: parameter {name!r}: expected shape {tuple(current[name].shape)}, "
                                 f"got {tuple(value.shape)}")
            if name in delta_rows:
                delta_values = delta_values.at[delta_rows[name]].set(value)
                continue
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
        if delta_values is not self.delta_lights.value:
            scene = eqx.tree_at(lambda s: s.delta_lights.value, scene, delta_values)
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
            raise SceneError(SPPM_MEDIA.format(src=self.source))
        check_delta_integrator(options.integrator, self.delta_lights.count, self.source)
        if options == self.options:
            return self
        if options.accel != self.options.accel:  # another backend: rebuild the structure (host)
            return _replace_static(self, options=options, accel=ray_queries(np.asarray(self.triangles),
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
            warn(DEPTH_ZERO.format(src=self.source))
        return scene.with_options(options)

    def albedo_dict(self) -> dict[str, list[float]]:
        """``{material: [r, g, b]}``; a textured material gives its texture's mean."""
        params = self.params()
        return {n: np.asarray(params[f"{n}.albedo"]).reshape(-1, 3).mean(axis=0).tolist()
                for n in self.material_names if f"{n}.albedo" in params}


def ray_queries(triangles: np.ndarray, kind: str, src: str) -> Accel:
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

