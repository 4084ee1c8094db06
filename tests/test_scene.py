"""Scene loading: the Cornell box as documented, and clear errors for every kind of bad input."""

from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import pytest

import jaxpt
from jaxpt import SceneError

from .conftest import CORNELL


def test_cornell_loads_as_documented(cornell):
    assert cornell.num_triangles == 36
    assert cornell.material_names == ("white", "green", "red")
    np.testing.assert_allclose(np.asarray(cornell.albedo[2]), [0.570068, 0.0430135, 0.0443706], rtol=1e-6)
    normals = np.asarray(cornell.normals)
    emission = np.asarray(cornell.emission)
    light = emission.sum(1) > 0
    assert light.sum() == 2  # the light rectangle
    np.testing.assert_allclose(normals[light], [[0, -1, 0]] * 2, atol=1e-6)
    np.testing.assert_allclose(emission[light][0], [18.387, 13.9873, 6.75357], rtol=1e-6)
    cam = cornell.camera
    assert (cam.width, cam.height) == (64, 64)
    np.testing.assert_allclose(np.asarray(cam.forward), [0, 0, -1], atol=1e-7)
    np.testing.assert_allclose(np.asarray(cam.right), [1, 0, 0], atol=1e-7)
    np.testing.assert_allclose(cam.tan_x, np.tan(np.radians(39.3077) / 2), rtol=1e-6)


def _write_scene(tmp_path, mutate, *, copy_meshes=True):
    data = json.loads((CORNELL / "scene.json").read_text())
    mutate(data)
    if copy_meshes:
        for obj in CORNELL.glob("*.obj"):
            shutil.copy(obj, tmp_path / obj.name)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


BAD = {
    "unknown top-level key": (lambda d: d.update(lamps=[]), "unknown key"),
    "unknown camera key": (lambda d: d["camera"].update(zoom=2), "camera: unknown key"),
    "missing camera field": (lambda d: d["camera"].pop("fov"), "missing required key 'fov'"),
    "short eye vector": (lambda d: d["camera"].update(eye=[0, 0]), "camera.eye: expected a list of 3"),
    "nan in albedo": (lambda d: d["materials"]["red"].update(albedo=[float("nan"), 0, 0]),
                      "materials.red.albedo[0]: must be finite"),
    "negative albedo": (lambda d: d["materials"]["red"].update(albedo=[-0.1, 0, 0]), "must be >= 0"),
    "albedo above one": (lambda d: d["materials"]["red"].update(albedo=[1.2, 0, 0]), "must be <= 1"),
    "negative emission": (lambda d: d["meshes"][0].update(emission=[-1, 0, 0]), "meshes[0].emission[0]"),
    "infinite emission": (lambda d: d["meshes"][0].update(emission=[float("inf"), 0, 0]), "must be finite"),
    "unknown material name": (lambda d: d["meshes"][1].update(material="gold"), "unknown material 'gold'"),
    "unknown material type": (lambda d: d["materials"]["red"].update(type="velvet"),
                              "unknown material type 'velvet'"),
    "empty scene": (lambda d: d.update(meshes=[]), "empty"),
    "missing mesh file": (lambda d: d["meshes"][1].update(file="nope.obj"), "mesh file not found"),
    "eye equals target": (lambda d: d["camera"].update(eye=[0, 0, 0]), "eye == target"),
    "up parallel to view": (lambda d: d["camera"].update(up=[0, 0, 1]), "parallel"),
    "bad fov": (lambda d: d["camera"].update(fov=180), "camera.fov"),
    "bad fov axis": (lambda d: d["camera"].update(fov_axis="z"), "fov_axis"),
    "zero width": (lambda d: d["camera"].update(width=0), "width"),
    "fractional height": (lambda d: d["camera"].update(height=10.5), "camera.height"),
    "bad max depth": (lambda d: d.update(integrator={"max_depth": -2}), "max_depth"),
    "unknown integrator": (lambda d: d.update(integrator={"type": "bdpt"}), "unknown integrator"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scene_gives_clear_error(tmp_path, case):
    mutate, message = BAD[case]
    path = _write_scene(tmp_path, mutate)
    with pytest.raises(SceneError) as err:
        jaxpt.load_scene(path)
    assert message in str(err.value)
    assert str(path) in str(err.value)  # names the file


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(SceneError, match="scene file not found"):
        jaxpt.load_scene(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"camera": {"eye": [0, 0, 1],}')
    with pytest.raises(SceneError, match="malformed JSON.*line 1"):
        jaxpt.load_scene(bad)
    notmesh = tmp_path / "garbage.obj"
    notmesh.write_text("this is not a mesh\n")
    path = _write_scene(tmp_path, lambda d: d["meshes"][1].update(file="garbage.obj"))
    with pytest.raises(SceneError, match="garbage.obj"):
        jaxpt.load_scene(path)


def test_zero_area_triangles_are_dropped_with_warning(tmp_path):
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n")

    def mutate(d):
        d["meshes"] = [{"file": "tri.obj", "material": "white"}]

    path = _write_scene(tmp_path, mutate, copy_meshes=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene = jaxpt.load_scene(path)
    assert scene.num_triangles == 1
    assert any("zero-area" in str(w.message) for w in caught)

    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    path = _write_scene(tmp_path, lambda d: d.update(meshes=[{"file": "flat.obj", "material": "white"}]),
                        copy_meshes=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(SceneError, match="empty"):
            jaxpt.load_scene(path)


def test_other_mesh_formats_load_through_trimesh(tmp_path):
    import trimesh

    box = trimesh.creation.box()
    box.export(tmp_path / "box.ply")
    box.export(tmp_path / "box.stl")
    data = {"camera": {"eye": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 40,
                       "width": 8, "height": 8},
            "materials": {"m": {"albedo": [0.5, 0.5, 0.5]}},
            "meshes": [{"file": "box.ply", "material": "m", "emission": [1, 1, 1]},
                       {"file": "box.stl", "material": "m"}]}
    (tmp_path / "s.json").write_text(json.dumps(data))
    scene = jaxpt.load_scene(tmp_path / "s.json")
    assert scene.num_triangles == 24
    # winding kept as given: trimesh's box is outward-facing
    tris = np.asarray(box.triangles)
    np.testing.assert_allclose(np.asarray(scene.normals[:12]), box.face_normals, atol=1e-6)
    assert tris.shape == (12, 3, 3)


def test_overrides(cornell):
    s = cornell.with_settings(width=32, height=16, max_depth=3, rr_depth=2)
    assert (s.camera.width, s.camera.height, s.max_depth, s.rr_depth) == (32, 16, 3, 2)
    assert s.camera.tan_x == pytest.approx(cornell.camera.tan_x)
    assert s.camera.tan_y == pytest.approx(cornell.camera.tan_x * 16 / 32)
    with pytest.raises(SceneError):
        cornell.with_settings(max_depth=-3)
