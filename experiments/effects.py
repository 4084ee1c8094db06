"""A scene that shows depth of field, motion blur, a mirror, glass and a glossy (GGX) conductor.

    python experiments/effects.py [--spp 256] [--width 160] [-o effects.png]

Left to right: a glass sphere (ior 1.5), a rough GGX gold sphere (alpha 0.15), a diffuse sphere
in the focal plane, and a mirror panel behind them; the camera has a thin lens focused on the diffuse
sphere and moves slightly to the right during the shutter. Saves the PNG (sRGB preview) and an .npy.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh

import jaxpt
from jaxpt.io import save_image
from jaxpt.scene import Material


def build(width: int, height: int) -> jaxpt.Scene:
    room = trimesh.creation.box(extents=(8.0, 4.0, 8.0))
    rv, rf = np.asarray(room.vertices) + [0, 1.0, 0], np.asarray(room.faces)[:, ::-1]  # inward
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.45)
    sv, sf = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    mirror = np.array([[-1.8, -0.95, -2.0], [1.8, -0.95, -2.0], [1.8, 1.4, -2.0], [-1.8, 1.4, -2.0]])
    light = trimesh.creation.box(extents=(1.6, 0.02, 1.0))
    meshes = [
        jaxpt.MeshSpec(rv, rf, "walls", name="room"),
        jaxpt.MeshSpec(sv + [-1.1, -0.55, 0.6], sf, "glass", name="glass sphere"),
        jaxpt.MeshSpec(sv + [0.0, -0.55, -0.3], sf, "gold", name="ggx sphere"),
        jaxpt.MeshSpec(sv + [1.1, -0.55, 0.4], sf, "diffuse", name="diffuse sphere"),
        jaxpt.MeshSpec(mirror, np.array([[0, 1, 2], [0, 2, 3]]), "mirror", name="mirror"),
        jaxpt.MeshSpec(np.asarray(light.vertices) + [0, 2.95, 0.5], light.faces, "walls", (12.0, 11.0, 9.0),
                       name="light"),
    ]
    materials = {"walls": [0.75, 0.72, 0.68], "diffuse": [0.2, 0.45, 0.8],
                 "glass": Material("dielectric", (1.0, 1.0, 1.0), ior=1.5),
                 "gold": Material("ggx", (0.95, 0.75, 0.35), alpha=0.15),
                 "mirror": Material("mirror", (0.9, 0.9, 0.9))}
    eye, target = np.array([0.0, 0.3, 3.6]), np.array([0.0, -0.4, 0.0])
    focus = float(np.linalg.norm(np.array([1.1, -0.55, 0.4]) - eye))
    cam = jaxpt.CameraSpec(eye=tuple(eye), target=tuple(target), fov=50.0, width=width, height=height,
                           aperture_radius=0.06, focus_distance=focus, shutter_motion=(0.05, 0.0, 0.0))
    return jaxpt.build_scene(meshes, materials, cam, source="<effects>")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("-o", "--output", default="effects.png")
    args = ap.parse_args()
    scene = build(args.width, args.width * 3 // 4)
    t0 = time.perf_counter()
    res = jaxpt.render(scene, args.spp, 0, return_stderr=True, progress=True)
    print(f"{scene.num_triangles} triangles ({scene.accel.describe()}), {args.spp} spp in {time.perf_counter() - t0:.1f} s; "
          f"mean stderr {float(np.mean(np.asarray(res.stderr))):.4f}")
    save_image(args.output, np.asarray(res.image))
    np.save(args.output.rsplit(".", 1)[0] + ".npy", np.asarray(res.image))
    print(f"-> {args.output}")


if __name__ == "__main__":
    main()
