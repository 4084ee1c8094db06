"""HOST: specs -> a :class:`jaxpt.scene.model.Scene`: triangles, materials and textures packed into
device tables, the light table, media and the ray-query structure; the whole-scene checks run here.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxpt.camera import Camera, make_camera
from jaxpt.delta_lights import DeltaLightSpec, build_delta_lights, parse_lights
from jaxpt.diagnostics import warn
from jaxpt.environment import EnvironmentSpec, build_environment, emits, parse_environment
from jaxpt.errors import SceneError
from jaxpt.materials import MATERIAL_TYPES
from jaxpt.media import is_closed, parse_medium, point_inside
from jaxpt.options import RenderOptions, SPPMOptions
from jaxpt.scene.checks import SPPM_MEDIA, black_image_causes, check_delta_integrator
from jaxpt.scene.fields import checked_options, format_vector, read_vector
from jaxpt.scene.model import Scene, build_lights, ray_queries
from jaxpt.scene.parse import parse_material
from jaxpt.scene.specs import CameraSpec, MeshSpec
from jaxpt.textures import (
    WRAP_MODES,
    Texture,
    TextureSlot,
    VertexColors,
    pack_textures,
    parse_texture,
)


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
    """Build a :class:`Scene` from in-memory meshes (host side; validates like :func:`jaxpt.scene.load.load_scene`).

    ``materials`` maps name -> albedo (3 numbers in [0, 1], Lambertian, or an ``(H, W, 3)`` texture
    array), a :class:`jaxpt.scene.specs.Material` or a material object as in the JSON file (texture files relative to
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
            em = read_vector(list(m.emission), 3, src, f"meshes[{i}].emission", lo=0.0)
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
            raise SceneError(f"{src}: the camera at {format_vector(cam.eye)} is inside medium {name!r}; a camera in a "
                             "medium is not supported (move it outside the mesh)")
    null_tris = int(np.count_nonzero(np.array([mm.type == "null" for mm in mats])[mat]))
    if integrator == "sppm" and (tri_interior.max(initial=-1) >= 0 or null_tris):
        raise SceneError(SPPM_MEDIA.format(src=src))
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
    accel = ray_queries(tris.astype(np.float32), options.accel, src)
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
