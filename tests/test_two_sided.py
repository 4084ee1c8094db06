"""Two-sided opaque materials (``"two_sided": true``, Mitsuba's ``twosided``): the back side of a
two-sided surface shades exactly like the front side of the same surface with its winding swapped.

The scene: a camera at z = 3 looks at a quad in z = 0; an emitter at z = 1 faces the quad (away from
the camera, off the optical axis, so the camera sees the quad lit by it). The quad faces AWAY from the
camera (its back is lit and seen) and is two-sided, or it faces the camera and is one-sided. With the
same random numbers the two renders agree to float rounding (only the ray-triangle test sees the
swapped vertex order), for every estimator and for SPPM; the one-sided back view is black. These fail
if the back side is not shaded, is shaded with the wrong normal (NEE or BSDF sampling on the wrong
side) or emits.
"""

from __future__ import annotations

import numpy as np
import pytest

import jaxpt
from jaxpt.errors import SceneError
from jaxpt.scene import Material, parse_material

LE = (6.0, 4.0, 2.0)


def _quad(z: float, half: float, facing: float, cx: float = 0.0, cy: float = 0.0):
    v = np.array([[cx - half, cy - half, z], [cx + half, cy - half, z], [cx + half, cy + half, z],
                  [cx - half, cy + half, z]], float)
    return v, (np.array([[0, 1, 2], [0, 2, 3]]) if facing > 0 else np.array([[0, 2, 1], [0, 3, 2]]))


def _scene(material: Material, quad_facing: float, integrator: str = "mis"):
    qv, qf = _quad(0.0, 1.0, quad_facing)
    lv, lf = _quad(1.0, 0.3, -1.0, cx=0.0, cy=1.2)  # facing -z, above the view
    meshes = [jaxpt.MeshSpec(qv, qf, "surface"), jaxpt.MeshSpec(lv, lf, "light", LE)]
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov=30.0, width=8, height=8)
    return jaxpt.build_scene(meshes, {"surface": material, "light": [0.0, 0.0, 0.0]}, cam,
                             integrator=integrator, max_depth=3)


MATERIALS = {"lambertian": Material("lambertian", (0.8, 0.5, 0.3)),
             "ggx": Material("ggx", (0.9, 0.7, 0.5), alpha=0.3)}


@pytest.mark.parametrize(("kind", "integrator"), [("lambertian", "path"), ("lambertian", "mis"), ("ggx", "mis")])
def test_back_of_two_sided_equals_front_of_flipped(kind, integrator):
    # "mis" covers next-event estimation (shadow rays from the back side) and MIS-weighted BSDF hits
    m = MATERIALS[kind]
    two = Material(m.type, m.albedo, m.alpha, m.ior, two_sided=True)
    back = np.asarray(jaxpt.render(_scene(two, -1.0, integrator), 16, 3, progress=False))
    front = np.asarray(jaxpt.render(_scene(m, +1.0, integrator), 16, 3, progress=False))
    assert front.mean() > 0.01  # the lit quad is visible
    np.testing.assert_allclose(back, front, rtol=1e-4, atol=1e-6)


def test_one_sided_back_is_black():
    with pytest.warns(jaxpt.JaxptWarning, match="only the back sides"):
        scene = _scene(MATERIALS["lambertian"], -1.0)
    assert np.all(np.asarray(jaxpt.render(scene, 16, 3, progress=False)) == 0.0)


def test_two_sided_sppm_matches_flipped():
    from jaxpt.rendering.sppm import sppm_image

    m = MATERIALS["lambertian"]
    two = Material(m.type, m.albedo, two_sided=True)
    kw = {"photons": 4096, "radius": 0.05, "direct": "photons"}
    back = np.asarray(sppm_image(_scene(two, -1.0, "sppm"), 4, 1, **kw))
    front = np.asarray(sppm_image(_scene(m, +1.0, "sppm"), 4, 1, **kw))
    assert front.mean() > 0.01
    np.testing.assert_allclose(back, front, rtol=1e-3, atol=1e-5)


def test_two_sided_emitter_still_emits_on_its_front_only():
    # a two-sided emitter seen from its back shows its reflection of nothing: black, as Mitsuba's area
    lv, lf = _quad(0.0, 1.0, -1.0)  # faces away from the camera
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov=30.0, width=4, height=4)
    scene = jaxpt.build_scene([jaxpt.MeshSpec(lv, lf, "l", LE)],
                              {"l": Material("lambertian", (0.5, 0.5, 0.5), two_sided=True)}, cam)
    assert np.all(np.asarray(jaxpt.render(scene, 4, 0, progress=False)) == 0.0)


def test_two_sided_bad_input():
    with pytest.raises(SceneError, match="two_sided: expected true or false"):
        parse_material("m", {"type": "lambertian", "albedo": [0.5] * 3, "two_sided": "yes"}, "s.json")
    with pytest.raises(SceneError, match="dielectric is two-sided by nature"):
        parse_material("g", {"type": "dielectric", "two_sided": True}, "s.json")
    assert parse_material("m", {"albedo": [0.5] * 3, "two_sided": True}, "s.json").two_sided


def test_flip_normals_swaps_the_front_side(tmp_path):
    from jaxpt.scene import scene_from_dict

    def normal_z(flip):
        data = {"camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 30, "width": 4,
                           "height": 4},
                "materials": {"m": [0.5, 0.5, 0.5]},
                "meshes": [{"shape": "rectangle", "material": "m", "emission": [1, 1, 1], "flip_normals": flip}]}
        return np.asarray(scene_from_dict(data, tmp_path, "s.json").normals)[:, 2]

    np.testing.assert_array_equal(normal_z(False), [1.0, 1.0])
    with pytest.warns(jaxpt.JaxptWarning, match="only the back sides"):
        np.testing.assert_array_equal(normal_z(True), [-1.0, -1.0])
    with pytest.raises(SceneError, match=r"meshes\[0\].flip_normals: expected true or false"):
        normal_z("yes")
