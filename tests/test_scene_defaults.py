"""A model with nothing around it (jaxpt.scene_defaults): a glTF model without a camera or light,
or a mesh file alone, gets a camera that frames it and a white sky, each announced in one line;
``--look-at``, ``--fov`` and ``--env`` replace a scene's camera and environment in every format.

The sky is checked against a closed form: a convex diffuse model of albedo rho under a uniform sky
of radiance 1 reflects exactly rho (it sees only the sky), and the sky itself shows as 1."""

from __future__ import annotations

import base64
import json
import warnings

import numpy as np
import pytest

import jaxpt
from jaxpt import JaxptWarning, SceneError
from jaxpt.formats.gltf import gltf_to_dict
from jaxpt.scene_defaults import (
    SceneOverrides,
    framing_camera,
    parse_environment_spec,
    parse_look_at,
)
from jaxpt.testing import mean_test_from_stats

from .conftest import CORNELL

CUBE_OBJ = """v -1 -1 -1
v 1 -1 -1
v 1 1 -1
v -1 1 -1
v -1 -1 1
v 1 -1 1
v 1 1 1
v -1 1 1
f 1 4 3 2
f 5 6 7 8
f 1 2 6 5
f 3 4 8 7
f 2 3 7 6
f 1 5 8 4
"""


def _triangle_gltf(path, *, camera: bool):
    """A one-triangle glTF file (z = -3, facing +z), with a perspective camera at the origin or none."""
    positions = np.array([[-1, -1, -3], [1, -1, -3], [0, 1, -3]], np.float32).tobytes()
    header = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1] if camera else [0]}],
        "nodes": [{"mesh": 0}, {"camera": 0}], "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8,
                                                                                                "znear": 0.1}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [-1, -1, -3], "max": [1, 1, -3]}],
        "bufferViews": [{"buffer": 0, "byteLength": len(positions)}],
        "buffers": [{"byteLength": len(positions),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(positions).decode()}],
    }
    path.write_text(json.dumps(header))
    return path


def _project(camera, points: np.ndarray) -> np.ndarray:
    """Film coordinates (u, v) in [0, 1]^2 of world ``points`` for a jaxpt camera."""
    d = points - np.asarray(camera.eye)
    z = d @ np.asarray(camera.forward)
    x = d @ np.asarray(camera.right) / z / camera.tan_x
    y = d @ np.asarray(camera.up) / z / camera.tan_y
    return np.stack([(x + 1) / 2, (1 - y) / 2], axis=1)


@pytest.mark.parametrize("width, height", [(384, 256), (100, 300)])
def test_the_framing_camera_sees_the_whole_model(width, height):
    rng = np.random.default_rng(0)
    vertices = rng.normal(size=(500, 3)) * [3.0, 1.0, 0.5] + [10.0, -2.0, 4.0]
    cam = framing_camera([vertices], width, height)
    camera = jaxpt.make_camera(cam["eye"], cam["target"], cam["up"], cam["fov"], width, height,
                               fov_axis=cam["fov_axis"])
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    corners = np.array([[(lo, hi)[(k >> i) & 1][i] for i in range(3)] for k in range(8)])
    uv = _project(camera, corners)
    assert np.all((uv > 0) & (uv < 1)), uv  # the whole bounding box is in view
    # and not from afar: the box spans at least half of the image's smaller side
    span = (uv.max(axis=0) - uv.min(axis=0)) * [width, height] / min(width, height)
    assert span.max() > 0.5, span


def _load_quietly(path, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene = jaxpt.load_scene(path, **kw)
    return scene, [str(w.message) for w in caught if issubclass(w.category, JaxptWarning)]


def _sky_test(scene, albedo: float, sky: float):
    """The render of a convex diffuse model under a uniform sky: the model's pixels show
    albedo * sky, the others sky; returns the pixels of each kind as (model, sky) counts."""
    res = jaxpt.render(scene, spp=1024, seed=2, batches=16, return_stderr=True, progress=False)
    img, se = np.asarray(res.image, np.float64), np.asarray(res.stderr, np.float64)
    background = np.all(np.abs(img - sky) < 1e-5, axis=-1)
    model = np.all(np.abs(img - albedo * sky) < 0.35 * sky, axis=-1) & ~background
    # pixels wholly on the model: the model's, with all eight neighbours the model's too
    padded = np.pad(model, 1)
    inside = np.all([padded[1 + dy:padded.shape[0] - 1 + dy, 1 + dx:padded.shape[1] - 1 + dx]
                     for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    assert inside.sum() >= 4, inside.sum()
    test = mean_test_from_stats(img[inside].ravel(), se[inside].ravel(), np.full(3 * inside.sum(), albedo * sky),
                                alpha=1e-3, dof=15)
    assert test.consistent, str(test)
    # their mean, pooled, sharp enough that a 1 % brighter albedo would lie outside 4 standard errors
    mean, mean_se = img[inside].mean(), np.sqrt(np.sum(se[inside] ** 2)) / se[inside].size
    assert abs(mean - albedo * sky) < 4 * mean_se < 0.01 * albedo * sky, (mean, mean_se)  # 1 % is > 4 se
    return int(model.sum()), int(background.sum())


def test_a_mesh_file_alone_renders_under_a_white_sky(tmp_path):
    (tmp_path / "cube.obj").write_text(CUBE_OBJ)
    scene, notes = _load_quietly(tmp_path / "cube.obj")
    assert len(notes) == 1 and "a mesh alone: diffuse 0.5, a camera that frames it" in notes[0]
    assert "uniform white sky of radiance 1" in notes[0]
    model, background = _sky_test(scene.with_settings(width=24, height=16), 0.5, 1.0)
    assert model > 40 and background > 40  # the cube in the middle of the sky


def test_the_environment_and_camera_overrides(tmp_path):
    (tmp_path / "cube.obj").write_text(CUBE_OBJ)
    over = SceneOverrides(look_at=parse_look_at(["0,0,6", "0,0,0"]), fov=30.0,
                          environment=parse_environment_spec("0.25"))
    scene, notes = _load_quietly(tmp_path / "cube.obj", overrides=over)
    assert notes == [f"{tmp_path / 'cube.obj'}: a mesh alone: diffuse 0.5"]
    np.testing.assert_allclose(np.asarray(scene.camera.eye), [0, 0, 6], atol=1e-6)
    np.testing.assert_allclose(scene.camera.tan_y, np.tan(np.radians(15)), rtol=1e-6)
    model, background = _sky_test(scene.with_settings(width=16, height=16), 0.5, 0.25)
    assert model > 20 and background > 20
    # the same overrides on a JSON scene and a Mitsuba XML scene
    for path in (CORNELL / "scene.json", CORNELL / "cornell.xml"):
        s, _ = _load_quietly(path, overrides=over)
        np.testing.assert_allclose(np.asarray(s.camera.eye), [0, 0, 6], atol=1e-6)
        assert s.environment.kind == "constant"
        np.testing.assert_allclose(np.asarray(s.environment.radiance), [0.25] * 3)


def test_a_gltf_model_without_camera_or_light_gets_both(tmp_path):
    path = _triangle_gltf(tmp_path / "bare.gltf", camera=False)
    data, notes, _ = gltf_to_dict(path, width=32, height=24)
    added = [n for n in notes if n.startswith("added: ")]
    assert len(added) == 2 and added[0].startswith("added: camera: the file has none")
    assert added[1].startswith("added: light: the file has no emitter")
    assert data["environment"] == {"type": "constant", "radiance": [1.0, 1.0, 1.0]}
    assert (data["camera"]["width"], data["camera"]["height"]) == (32, 24)
    # overridden: no additions announced
    over = SceneOverrides(look_at=parse_look_at(["0,0,1", "0,0,-3"]), environment=parse_environment_spec("1,0.5,0.25"))
    data, notes, _ = gltf_to_dict(path, overrides=over)
    assert not [n for n in notes if n.startswith("added: ")]
    assert data["camera"]["eye"] == [0.0, 0.0, 1.0] and data["environment"]["radiance"] == [1.0, 0.5, 0.25]
    # a file with its own camera keeps it
    data, notes, _ = gltf_to_dict(_triangle_gltf(tmp_path / "cam.gltf", camera=True))
    assert [n for n in notes if n.startswith("added: ")] == [n for n in notes if n.startswith("added: light")]


@pytest.mark.parametrize("args, message", [
    (["--look-at", "0,0,1"], "--look-at: expected EYE TARGET [UP]"),
    (["--look-at", "0,0", "0,0,1"], "--look-at EYE: expected three numbers"),
    (["--env", "-1"], "--env: expected one radiance"),
    (["--env", "missing.exr"], "--env: missing.exr: no such image file"),
    (["--fov", "200"], "--fov: must be in (0, 180) degrees"),
])
def test_bad_overrides_are_one_line(tmp_path, capsys, args, message):
    from jaxpt.cli import main

    assert main(["render", str(CORNELL / "scene.json"), *args, "--spp", "1", "-o", str(tmp_path / "x.png")]) != 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "x.png").exists()


def test_bad_specs_raise_scene_errors():
    with pytest.raises(SceneError, match="expected three numbers"):
        parse_look_at(["1,2,3", "a,b,c"])
    with pytest.raises(SceneError, match=r"expected one radiance, three \(r,g,b\)"):
        parse_environment_spec("1,2")
