"""``load_scene`` dispatches on the suffix (JSON, Mitsuba 3 XML, glTF 2.0) and the CLI passes
``-D``/``--lenient`` and prints the glTF import summary."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import jaxpt
from jaxpt.cli import main
from jaxpt.errors import SceneError

from .test_gltf import _export, _trimesh_scene

CORNELL = Path(__file__).resolve().parents[1] / "data" / "cornell"


def test_xml_and_json_cornell_are_the_same_scene():
    with pytest.warns(jaxpt.JaxptWarning):  # the XML's sampler and sample_count notes
        xml = jaxpt.load_scene(CORNELL / "cornell.xml")
    ref = jaxpt.load_scene(CORNELL / "scene.json")
    assert xml.digest == ref.digest
    np.testing.assert_array_equal(np.asarray(xml.normals), np.asarray(ref.normals))


def test_glb_dispatch_with_summary(tmp_path):
    path = _export(_trimesh_scene()[0], tmp_path, "glb")
    lines = []
    with pytest.warns(jaxpt.JaxptWarning, match="specular layer"):
        scene = jaxpt.load_scene(path, summary=lines.append)
    assert scene.num_triangles == 26 and "mapped" in lines[0]


def test_unknown_suffix_and_misplaced_options(tmp_path):
    bad = tmp_path / "scene.yaml"
    bad.write_text("camera: {}")
    with pytest.raises(SceneError, match=r"unknown scene format '\.yaml'; supported: \.json"):
        jaxpt.load_scene(bad)
    with pytest.raises(SceneError, match="apply to Mitsuba 3 XML scenes only"):
        jaxpt.load_scene(CORNELL / "scene.json", lenient=True)


def test_cli_define_and_lenient(tmp_path, capsys):
    xml = tmp_path / "s.xml"
    text = (CORNELL / "cornell.xml").read_text()  # its sample_count is $spp (a <default>)
    text = text.replace("</scene>", '    <emitter type="projector"/>\n</scene>')
    for f in CORNELL.glob("*.obj"):
        (tmp_path / f.name).write_bytes(f.read_bytes())
    xml.write_text(text)
    out = tmp_path / "x.npy"
    common = ["render", str(xml), "--spp", "1", "--width", "8", "--height", "8", "--no-progress", "-o", str(out)]
    assert main(common) == 2  # the projector is unsupported without --lenient
    assert "projector" in capsys.readouterr().err
    assert main([*common, "--lenient", "-D", "spp=8"]) == 0
    err = capsys.readouterr().err
    assert "use --spp 8" in err and "projector" in err
    assert np.load(out).shape == (8, 8, 3)
    assert main([*common, "-D", "novalue"]) == 2
    assert "expected NAME=VALUE" in capsys.readouterr().err


def _planes(scene) -> list:
    """The set of (normal, offset, material, emission) of a scene's triangles, rounded: the same
    surfaces whatever their triangulation."""
    tris = np.asarray(scene.triangles, np.float64)
    n = np.asarray(scene.normals, np.float64)
    keys = {(tuple(np.round(n[i], 4) + 0.0), round(float(n[i] @ tris[i].mean(0)), 4) + 0.0,
             int(scene.tri_material[i]), tuple(np.round(np.asarray(scene.emission[i]), 4))) for i in range(len(n))}
    return sorted(keys)


def test_mitsubas_own_cornell_box_dictionary_loads_as_the_bundled_box():
    # cornell_box_mitsuba.xml is mi.cornell_box() (Mitsuba 3.9.1's dictionary) written with its
    # built-in rectangles and cubes, their float32 to_world matrices and its camera (fov_axis
    # "smaller", a mirrored-x camera frame): independent of the OBJ files the refdata was made from
    from jaxpt.formats.mitsuba_xml import mitsuba_xml_to_dict
    from jaxpt.scene import parse_scene_dict

    data, notes = mitsuba_xml_to_dict(CORNELL / "cornell_box_mitsuba.xml")
    assert any("near_clip is ignored" in n for n in notes)
    meshes, materials, camera, _ = parse_scene_dict(data, CORNELL, "xml")
    ref_meshes, ref_materials, ref_camera, _ = parse_scene_dict(
        __import__("json").loads((CORNELL / "scene.json").read_text()), CORNELL, "json")
    for m, r in zip(meshes, ref_meshes, strict=True):  # same extents, mesh by mesh
        a, b = m.vertices[m.faces].reshape(-1, 3), r.vertices[r.faces].reshape(-1, 3)
        np.testing.assert_allclose([a.min(0), a.max(0)], [b.min(0), b.max(0)], atol=2e-6)
        assert m.emission == r.emission
    assert {k: v.albedo for k, v in materials.items()} == {k: v.albedo for k, v in ref_materials.items()}
    np.testing.assert_allclose([camera.eye, np.subtract(camera.target, camera.eye)],
                               [ref_camera.eye, np.subtract(ref_camera.target, ref_camera.eye) / 3.9], atol=1e-6)
    assert (camera.fov, camera.fov_axis) == (ref_camera.fov, "x")
    with pytest.warns(jaxpt.JaxptWarning):
        xml = jaxpt.load_scene(CORNELL / "cornell_box_mitsuba.xml")
    ref = jaxpt.load_scene(CORNELL / "scene.json")
    assert _planes(xml) == _planes(ref)  # the same surfaces, fronts, materials and emission
    assert xml.max_depth == -1 and xml.rr_depth == 5 and xml.sampler == "independent"
