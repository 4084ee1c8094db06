"""Analytic scenes with closed-form answers, as scene builders (host side).

Each builder returns ``(scene, expected)`` where ``expected`` holds the exact radiance of the pixels
it names and, where it exists, its derivative w.r.t. the albedo of the material ``"surface"``.
All radiance values are per RGB channel (arrays of shape (3,)). :func:`caustic_scene` and
:func:`glass_cornell_scene` have no closed form: they are the heavy-tailed cases (caustics that
only BSDF-sampled paths find), for the comparison tools and the photon mapper.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from jaxpt.scene import CameraSpec, Material, MeshSpec, Scene, build_scene, scene_from_dict


@dataclass(frozen=True)
class Expected:
    """Exact pixel radiance ``radiance`` (3,), ``d radiance / d albedo`` (3,) (per channel, for the
    material ``"surface"``) and the pixels it holds for: ``"all"`` or a boolean (H, W) ``mask``."""

    radiance: np.ndarray
    d_albedo: np.ndarray | None
    mask: np.ndarray | None = None


def _rgb(x) -> np.ndarray:
    return np.broadcast_to(np.asarray(x, np.float64), (3,)).copy()


def furnace_series(albedo, emission, max_depth: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """White-furnace radiance and its albedo derivative for ``max_depth`` segments (-1: unbounded).

    Unbounded: ``L = Le / (1 - rho)``, ``dL/drho = Le / (1 - rho)^2``. Depth D: ``L = Le sum_{k<D} rho^k``.
    """
    rho, le = _rgb(albedo), _rgb(emission)
    if max_depth < 0:
        if np.any(rho >= 1.0):
            raise ValueError("the unbounded furnace needs albedo < 1")
        return le / (1.0 - rho), le / (1.0 - rho) ** 2
    k = np.arange(max_depth)[:, None]
    value = le * np.sum(rho[None, :] ** k, axis=0)
    deriv = le * np.sum(np.where(k > 0, k * rho[None, :] ** np.maximum(k - 1, 0), 0.0), axis=0)
    return value, deriv


def _quads(quads) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of rectangles ``(p0, p1, p2, p3, normal)``, wound so their normal is ``normal``."""
    verts, faces = [], []
    for q in quads:
        p = np.asarray(q[:4], np.float64)
        tri = [[0, 1, 2], [0, 2, 3]]
        if np.dot(np.cross(p[1] - p[0], p[2] - p[0]), np.asarray(q[4], np.float64)) < 0:
            tri = [[0, 2, 1], [0, 3, 2]]
        base = len(verts) * 4
        verts.append(p)
        faces.extend([[base + i for i in t] for t in tri])
    return np.concatenate(verts), np.asarray(faces)


def _inward(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of ``mesh`` with the winding flipped (outward -> inward normals)."""
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces)[:, ::-1].copy()


def furnace_box(albedo=0.5, emission=1.0, *, resolution: int = 8, max_depth: int = -1,
                rr_depth: int = 5) -> tuple[Scene, Expected]:
    """Closed cube [-1, 1]^3 with inward normals, every face emitting ``emission`` with albedo
    ``albedo``; camera at the centre (90 degree fov). Every pixel sees ``L = Le / (1 - rho)``."""
    v, f = _inward(trimesh.creation.box(extents=(2.0, 2.0, 2.0)))
    return _furnace(v, f, albedo, emission, resolution, max_depth, rr_depth, "furnace-box")


def furnace_sphere(albedo=0.5, emission=1.0, *, resolution: int = 8, max_depth: int = -1,
                   rr_depth: int = 5, subdivisions: int = 2) -> tuple[Scene, Expected]:
    """Closed unit icosphere with inward normals (see :func:`furnace_box`)."""
    v, f = _inward(trimesh.creation.icosphere(subdivisions=subdivisions))
    return _furnace(v, f, albedo, emission, resolution, max_depth, rr_depth, "furnace-sphere")


def _furnace(v, f, albedo, emission, resolution, max_depth, rr_depth, name):
    le = _rgb(emission)
    mesh = MeshSpec(v, f, "surface", tuple(le.tolist()), name)
    cam = CameraSpec(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), fov=90.0,
                     width=resolution, height=resolution)
    scene = build_scene([mesh], {"surface": _rgb(albedo).tolist()}, cam, max_depth=max_depth,
                        rr_depth=rr_depth, source=f"<{name}>")
    value, deriv = furnace_series(albedo, emission, max_depth)
    return scene, Expected(value, deriv)


def dome_plane(albedo=0.5, emission=1.0, *, resolution: int = 8, radius: float = 2.0,
               disk_radius: float = 1.0, sections: int = 64) -> tuple[Scene, Expected]:
    """A Lambertian disk (material ``"surface"``) at y = 0 inside a closed box [-R, R]^3 whose part
    above y = 0 emits ``emission`` and which reflects nothing: the disk sees a uniform dome, so ``L = rho Le`` on it
    (``dL/drho = Le``), for any ``max_depth >= 2``. The camera looks straight down at the disk's
    centre from inside the dome with a narrow field of view, so every pixel sees the disk. The disk is a
    ``sections``-gon (its shape does not enter the answer; fewer triangles render faster)."""
    r = radius
    upper = [  # inward-facing: top, then the four side walls above y = 0
        ([-r, r, -r], [r, r, -r], [r, r, r], [-r, r, r], [0, -1, 0]),
        ([-r, 0, -r], [-r, r, -r], [-r, r, r], [-r, 0, r], [1, 0, 0]),
        ([r, 0, -r], [r, r, -r], [r, r, r], [r, 0, r], [-1, 0, 0]),
        ([-r, 0, -r], [r, 0, -r], [r, r, -r], [-r, r, -r], [0, 0, 1]),
        ([-r, 0, r], [r, 0, r], [r, r, r], [-r, r, r], [0, 0, -1]),
    ]
    lower = [(tuple([a[0], -a[1], a[2]] for a in q[:4])) + ([q[4][0], -q[4][1], q[4][2]],) for q in upper]
    uv, uf = _quads(upper)
    lv, lf = _quads(lower)
    disk = trimesh.creation.cylinder(radius=disk_radius, height=1e-3, sections=sections)
    dv = np.asarray(disk.vertices)
    # keep the top cap of the cylinder (faces whose normal is +z), rotate it to face +y at y = 0
    normals = np.asarray(disk.face_normals)
    cap = np.asarray(disk.faces)[normals[:, 2] > 0.99]
    rot = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # +z -> +y
    dv = (dv - np.array([0.0, 0.0, 5e-4])) @ rot.T
    le = _rgb(emission)
    meshes = [
        MeshSpec(uv, uf, "dome", tuple(le.tolist()), "dome-upper"),
        MeshSpec(lv, lf, "dome", (0.0, 0.0, 0.0), "dome-lower"),
        MeshSpec(dv, cap, "surface", (0.0, 0.0, 0.0), "disk"),
    ]
    cam = CameraSpec(eye=(0.0, 0.5, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, -1.0), fov=30.0,
                     width=resolution, height=resolution)
    scene = build_scene(meshes, {"surface": _rgb(albedo).tolist(), "dome": [0.0, 0.0, 0.0]}, cam,
                        max_depth=-1, source="<dome-plane>")
    rho = _rgb(albedo)
    return scene, Expected(rho * le, le.copy())


def disk_light_plane(albedo=0.5, emission=1.0, *, light_radius: float = 0.3, height: float = 1.0,
                     resolution: int = 4, sections: int = 256) -> tuple[Scene, Expected]:
    """A Lambertian floor (``"surface"``, a square of half-width ``1 + light_radius``) at y = 0 under a
    downward-facing disk light of radius ``light_radius`` at ``height``; nothing else. The camera looks at the point below the light's
    centre with a 0.2 degree field of view (footprint ~3e-3, radiance varies ~1e-5 over it), where
    the irradiance is ``pi Le r^2 / (r^2 + h^2)`` (disk form factor), so with ``max_depth = 2``
    ``L = rho Le r^2 / (r^2 + h^2)``. Deeper paths add light bounced floor -> light -> floor
    (the light also reflects with albedo 0 here, so there is none): exact for any depth >= 2.
    The light is a regular ``sections``-gon with circumradius ``light_radius``; the expected value
    is that polygon's exact on-axis form factor (the disk's in the limit of many sections).
    The renderer shades at the hit point offset by ``scene.ray_epsilon`` (1e-5 x the scene size)
    along the normal, i.e. at height ``eps`` (a relative change of ``~2 h eps / (r^2 + h^2)``, 7e-5
    here): the expected value is taken there, at ``height - eps`` from the light. The floor is kept
    small so that eps stays small; its size does not enter the answer."""
    half = 1.0 + light_radius
    floor = trimesh.creation.box(extents=(2.0 * half, 1.0, 2.0 * half))
    fv = np.asarray(floor.vertices) - np.array([0.0, 0.5, 0.0])
    ff = np.asarray(floor.faces)[np.asarray(floor.face_normals)[:, 1] > 0.99]  # top face, normal +y
    disk = trimesh.creation.cylinder(radius=light_radius, height=1e-3, sections=sections)
    normals = np.asarray(disk.face_normals)
    cap = np.asarray(disk.faces)[normals[:, 2] < -0.99]  # bottom cap, normal -z
    rot = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # -z -> -y
    dv = (np.asarray(disk.vertices) + np.array([0.0, 0.0, 5e-4])) @ rot.T + np.array([0.0, height, 0.0])
    le = _rgb(emission)
    meshes = [MeshSpec(fv, ff, "surface", (0.0, 0.0, 0.0), "floor"),
              MeshSpec(dv, cap, "light", tuple(le.tolist()), "disk-light")]
    cam = CameraSpec(eye=(0.0, 0.5 * height, 0.8), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov=0.2,
                     width=resolution, height=resolution)
    scene = build_scene(meshes, {"surface": _rgb(albedo).tolist(), "light": [0.0, 0.0, 0.0]}, cam,
                        max_depth=-1, source="<disk-light-plane>")
    factor = _polygon_form_factor(light_radius, height - scene.ray_epsilon, sections)
    rho = _rgb(albedo)
    return scene, Expected(rho * le * factor, le * factor)


def _polygon_form_factor(radius: float, height: float, n: int) -> float:
    """``E / (pi Le)`` below the centre of a regular n-gon (circumradius ``radius``) at ``height``.

    ``(1 / 2 pi) int R(phi)^2 / (R(phi)^2 + h^2) dphi`` with the polygon's radial function
    ``R = a / cos(psi)`` (apothem ``a``), in closed form; ``r^2 / (r^2 + h^2)`` as ``n -> inf``.
    """
    a = radius * np.cos(np.pi / n)
    s = np.hypot(a, height)
    return float(n * a / (np.pi * s) * np.arctan(a * np.tan(np.pi / n) / s))


def caustic_scene(size: int, light_size: float = 0.1) -> Scene:
    """A diffuse floor (albedo 0.8) under a small square light (side ``light_size``, facing down,
    height 2) and a smooth glass sphere (ior 1.5, radius 0.5) resting on the floor under it, seen
    obliquely at ``size`` x ``size`` pixels; the light's radiance keeps its power fixed
    (Le = 2.4 / side^2). The caustic under the sphere is found only by BSDF-sampled paths that hit
    the light: heavy-tailed pixels."""
    floor_v = np.array([[-3, 0, -3], [3, 0, -3], [3, 0, 3], [-3, 0, 3]], float)
    floor_f = np.array([[0, 2, 1], [0, 3, 2]])  # normal +y
    s = light_size / 2
    le = 2.4 / light_size**2
    light_v = np.array([[-s, 2, -s], [s, 2, -s], [s, 2, s], [-s, 2, s]], float)
    light_f = np.array([[0, 1, 2], [0, 2, 3]])  # normal -y
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    meshes = [MeshSpec(floor_v, floor_f, "floor", name="floor"),
              MeshSpec(light_v, light_f, "black", (le, le, le), name="light"),
              MeshSpec(np.asarray(ball.vertices) + [0.0, 0.5, 0.0], np.asarray(ball.faces), "glass", name="sphere")]
    materials = {"floor": [0.8, 0.8, 0.8], "black": [0.0, 0.0, 0.0],
                 "glass": Material("dielectric", (1.0, 1.0, 1.0), ior=1.5)}
    cam = CameraSpec(eye=(0.0, 2.2, 3.2), target=(0.0, 0.35, 0.0), fov=40.0, width=size, height=size)
    return build_scene(meshes, materials, cam, source="<caustics>")


def glass_cornell_scene(size: int) -> Scene:
    """The bundled Cornell box (``data/cornell/scene.json``) at ``size`` x ``size`` pixels with
    its small box of smooth glass (ior 1.5), its large box a mirror (albedo 0.9), a GGX floor
    (alpha 0.2, the white albedo) and a thin lens (aperture radius 0.05, focused on the small
    box): caustics on the floor and walls, the light seen through glass and in the mirror, found
    only by BSDF-sampled paths; heavy-tailed over much of the image."""
    folder = Path(__file__).resolve().parents[2] / "data" / "cornell"
    spec = json.loads((folder / "scene.json").read_text())
    spec["materials"].update(glass={"type": "dielectric", "ior": 1.5},
                             mirror={"type": "mirror", "albedo": [0.9, 0.9, 0.9]},
                             glossy={"type": "ggx", "albedo": spec["materials"]["white"]["albedo"], "alpha": 0.2})
    for mesh in spec["meshes"]:
        name = Path(mesh["file"]).name
        mesh["material"] = {"small-box.obj": "glass", "large-box.obj": "mirror",
                            "floor.obj": "glossy"}.get(name, mesh["material"])
    spec["camera"].update(width=size, height=size, aperture_radius=0.05, focus_distance=3.6)
    return scene_from_dict(spec, folder, "glass_cornell")


def delta_light_plane(light: dict, *, resolution: int = 16, albedo=(0.6, 0.5, 0.4), integrator: str = "mis",
                      quadrature: int = 32, slab: tuple[float, float, tuple] | None = None
                      ) -> tuple[Scene, np.ndarray, np.ndarray]:
    """A diffuse plane ``y = 0`` (20 x 20, normal +y, ``albedo``) lit by one delta light ``light``
    (an entry of the scene file's ``"lights"``, :mod:`jaxpt.delta_lights`), seen from above by a
    60 degree camera at ``(0, 5, 0)``; ``max_depth`` 2 (a plane cannot light itself).
    ``slab = (y0, y1, sigma_t)``: a purely absorbing homogeneous medium (albedo 0, extinction
    ``sigma_t`` (3,) per world unit) fills ``y0 < y < y1`` over the plane (a 40 x 40 box behind
    ``null`` surfaces; ``0 < y0 < y1`` below the light), which every camera ray and every light
    path crosses whole: the closed form gains ``exp(-sigma_t (y1 - y0) (1/|d_y| + 1/|w_y|))``,
    ``d`` and ``w`` the unit camera and light directions.

    Returns ``(scene, expected (H, W, 3), error (H, W, 3))``: each pixel's exact radiance, the
    box-filtered mean over the pixel of ``albedo / pi * E(x)`` (``E`` the irradiance the light's
    closed form gives at the point ``x`` seen), by the midpoint rule on ``quadrature`` squared
    film positions per pixel, and the rule's error estimate (its difference from the rule on half
    as many positions per side)."""
    import jax.numpy as jnp

    from jaxpt.camera import generate_rays
    from jaxpt.delta_lights import parse_lights

    data = {"camera": {"eye": [0.0, 5.0, 0.0], "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, -1.0], "fov": 60.0,
                       "width": resolution, "height": resolution},
            "materials": {"surface": {"albedo": list(albedo)}},
            "meshes": [{"shape": "rectangle", "material": "surface",
                        "to_world": [[10, 0, 0, 0], [0, 0, 10, 0], [0, -10, 0, 0], [0, 0, 0, 1]]}],
            "lights": [light], "integrator": {"type": integrator, "max_depth": 2}}
    if slab is not None:
        y0, y1, sigma = slab
        data["materials"]["boundary"] = {"type": "null"}
        data["media"] = {"ink": {"type": "homogeneous", "albedo": [0.0] * 3, "sigma_t": list(sigma)}}
        data["meshes"].append({"shape": "cube", "material": "boundary", "interior": "ink", "to_world": [
            [20, 0, 0, 0], [0, (y1 - y0) / 2, 0, (y0 + y1) / 2], [0, 0, 20, 0], [0, 0, 0, 1]]})
    scene = scene_from_dict(data, ".", f"delta-light-plane-{light['type']}")
    spec = parse_lights([light], "light")[0]

    def irradiance(x: np.ndarray) -> np.ndarray:
        """(R, 3) irradiance at points ``x`` (R, 3) on the plane (normal +y)."""
        value = np.asarray(spec.value, np.float64)
        if spec.type == "directional":
            return np.broadcast_to(max(0.0, -spec.direction[1]) * value, x.shape)
        d = np.asarray(spec.position) - x
        r = np.linalg.norm(d, axis=1)
        cos_x = np.maximum(d[:, 1] / r, 0.0)
        falloff = np.ones_like(r)
        if spec.type == "spot":
            cos_t = -(d / r[:, None]) @ np.asarray(spec.direction)
            angle = np.arccos(np.clip(cos_t, -1.0, 1.0))
            if spec.falloff == "linear":
                prof = np.where(angle <= spec.beam, 1.0, (spec.cutoff - angle) / (spec.cutoff - spec.beam))
            else:
                cc, cb = np.cos(spec.cutoff), np.cos(spec.beam)
                prof = np.clip((cos_t - cc) / (cb - cc), 0.0, 1.0) ** 2
            falloff = np.where(angle < spec.cutoff, np.clip(prof, 0.0, 1.0), 0.0)
        return (falloff * cos_x / (r * r))[:, None] * value

    def pixel_means(n: int) -> np.ndarray:
        h = w = resolution
        grid = (np.arange(n) + 0.5) / n
        xi = np.zeros((n * n, 5), np.float32)
        xi[:, 0], xi[:, 1] = np.repeat(grid, n), np.tile(grid, n)
        pix = np.repeat(np.arange(h * w), n * n)
        o, d = generate_rays(scene.camera, jnp.asarray(pix, jnp.int32), jnp.asarray(np.tile(xi, (h * w, 1))))
        o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
        x = o - (o[:, 1] / d[:, 1])[:, None] * d  # every ray meets the plane (the camera looks down)
        radiance = np.asarray(albedo, np.float64) / np.pi * irradiance(x)
        if slab is not None:
            to_light = (-np.broadcast_to(spec.direction, x.shape) if spec.type == "directional"
                        else np.asarray(spec.position) - x)
            w_y = np.abs(to_light[:, 1]) / np.linalg.norm(to_light, axis=1)
            path = (slab[1] - slab[0]) * (1.0 / np.abs(d[:, 1]) + 1.0 / w_y)
            radiance = radiance * np.exp(-path[:, None] * np.asarray(slab[2], np.float64))
        return radiance.reshape(h, w, n * n, 3).mean(axis=2)

    fine, coarse = pixel_means(quadrature), pixel_means(quadrature // 2)
    return scene, fine, np.abs(fine - coarse)
