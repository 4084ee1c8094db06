"""HOST: checks of a whole scene that a single field cannot see: integrators that cannot see the
scene's lights or media, and the causes of an all-black image (warned, not raised).
"""

from __future__ import annotations

import numpy as np

from jaxpt.camera import Camera
from jaxpt.errors import SceneError
from jaxpt.media import is_closed, point_inside
from jaxpt.scene.fields import format_vector

SPPM_MEDIA = "{src}: the 'sppm' integrator does not render media or null surfaces; use 'mis', 'nee' or 'path'"


def check_delta_integrator(integrator: str, delta_lights: int, src: str) -> None:
    """Refuse the integrators that cannot see delta lights (:mod:`jaxpt.delta_lights`)."""
    if delta_lights and integrator in ("path", "sppm"):
        why = ("samples BSDFs only" if integrator == "path" else "emits photons from area and environment lights only")
        raise SceneError(f"{src}: the scene has point, spot or directional lights, which only next-event "
                         f"estimation reaches, and integrator {integrator!r} {why}; use 'mis' or 'nee'")
DEPTH_ZERO = ("{src}: max_depth 0 traces no path segment: the image will be black "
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
    :func:`jaxpt.scene.build.build_scene` (a later ``with_camera`` is not checked).
    ``tris`` (N, 3, 3), ``normals`` (N, 3), ``emission`` (N, 3), ``mesh_of`` (N,) the index into
    ``mesh_names`` of each triangle, ``two_sided`` (N,) bool (dielectric, null or two-sided);
    ``environment``: an environment emits (rays that see no geometry see it); ``delta_lights``:
    the scene has point, spot or directional lights (they light surfaces, but a ray that misses
    or meets a back side still sees nothing)."""
    out = []
    if max_depth == 0:
        out.append(DEPTH_ZERO.format(src=src))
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
    where = (f"camera at {format_vector(eye)} looking along {format_vector(basis[2])}; the scene's bounding box "
             f"is {format_vector(lo)} .. {format_vector(hi)}")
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


