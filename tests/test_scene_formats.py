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
    with pytest.raises(SceneError, match="apply to Mitsuba XML scenes only"):
        jaxpt.load_scene(CORNELL / "scene.json", lenient=True)


def test_cli_define_and_lenient(tmp_path, capsys):
    xml = tmp_path / "s.xml"
    text = (CORNELL / "cornell.xml").read_text()  # its sample_count is $spp (a <default>)
    text = text.replace("</scene>", '    <emitter type="point"><point name="position" value="0, 0, 0"/></emitter>\n</scene>')
    for f in CORNELL.glob("*.obj"):
        (tmp_path / f.name).write_bytes(f.read_bytes())
    xml.write_text(text)
    out = tmp_path / "x.npy"
    common = ["render", str(xml), "--spp", "1", "--width", "8", "--height", "8", "--no-progress", "-o", str(out)]
    assert main(common) == 2  # the point light is unsupported without --lenient
    assert "point" in capsys.readouterr().err
    assert main([*common, "--lenient", "-D", "spp=8"]) == 0
    err = capsys.readouterr().err
    assert "use --spp 8" in err and "point" in err
    assert np.load(out).shape == (8, 8, 3)
    assert main([*common, "-D", "novalue"]) == 2
    assert "expected NAME=VALUE" in capsys.readouterr().err
