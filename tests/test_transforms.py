"""Mesh transforms (``to_world``) and built-in shapes in scene files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import jaxpt
from jaxpt.errors import SceneError
from jaxpt.shapes import SHAPES, make_shape
from jaxpt.transforms import apply, look_at, parse_to_world, rotate, scale, translate

CORNELL = Path(__file__).resolve().parents[1] / "data" / "cornell"


def _normals(v, f):
    t = v[f]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_steps_compose_in_mitsubas_order():
    """Each step acts after the ones before it: translate then rotate moves the origin to the
    rotated translation; the matrix forms agree; lookat puts +z towards the target."""
    m = parse_to_world([{"translate": [1, 0, 0]}, {"rotate": {"axis": [0, 0, 1], "angle": 90}}], "t")
    np.testing.assert_allclose(m @ [0, 0, 0, 1], [0, 1, 0, 1], atol=1e-12)
    m2 = parse_to_world([{"rotate": {"axis": [0, 0, 1], "angle": 90}}, {"translate": [1, 0, 0]}], "t")
    np.testing.assert_allclose(m2 @ [0, 0, 0, 1], [1, 0, 0, 1], atol=1e-12)
    full = rotate([0, 0, 1], 90) @ translate([1, 0, 0])
    np.testing.assert_allclose(parse_to_world(full.tolist(), "t"), full)
    np.testing.assert_allclose(parse_to_world(full.reshape(-1).tolist(), "t"), full)
    np.testing.assert_allclose(parse_to_world([{"scale": 2}], "t"), scale([2, 2, 2]))
    la = parse_to_world([{"lookat": {"origin": [1, 2, 3], "target": [1, 2, 5], "up": [0, 1, 0]}}], "t")
    np.testing.assert_allclose(la, look_at([1, 2, 3], [1, 2, 5], [0, 1, 0]))
    np.testing.assert_allclose(la[:3, 2], [0, 0, 1])  # object +z -> towards the target
    np.testing.assert_allclose(la[:3, 0], [1, 0, 0])  # left = up x dir (Mitsuba)
    np.testing.assert_allclose(la[:3, 3], [1, 2, 3])


@pytest.mark.parametrize("m", [np.diag([-1.0, 1, 1, 1]), np.diag([2.0, -3, 0.5, 1]),
                               rotate([1, 2, 3], 40) @ np.diag([1.0, 1, -1, 1])])
def test_normals_follow_the_inverse_transpose_also_when_mirrored(m):
    """The front side after a transform is the image of the original front side: the geometric
    normal is normalize(M^-T n), for mirroring (negative determinant) transforms too."""
    v, f = make_shape("sphere", subdivisions=1)
    v2, f2 = apply(m, v, f)
    want = _normals(v, f) @ np.linalg.inv(m[:3, :3])
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    np.testing.assert_allclose(_normals(v2, f2), want, atol=1e-9)


def test_builtin_shapes_have_mitsubas_extents_and_outward_fronts():
    for kind in SHAPES:
        v, f = make_shape(kind)
        n, centre = _normals(v, f), v[f].mean(1)
        if kind in ("cube", "sphere"):
            assert np.all(np.einsum("ij,ij->i", n, centre) > 0), kind
            np.testing.assert_allclose([v.min(0), v.max(0)], [[-1, -1, -1], [1, 1, 1]], atol=1e-9)
        else:
            assert np.all(n[:, 2] > 0.999) and np.all(v[:, 2] == 0), kind
            np.testing.assert_allclose([v[:, :2].min(0), v[:, :2].max(0)], [[-1, -1], [1, 1]], atol=1e-9)
    t = make_shape("rectangle")[0][make_shape("rectangle")[1]]
    assert 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum() == 4.0
    assert len(make_shape("cube")[1]) == 12
    np.testing.assert_allclose(np.linalg.norm(make_shape("sphere")[0], axis=1), 1.0)


def _write_scene(tmp_path: Path, change) -> Path:
    data = json.loads((CORNELL / "scene.json").read_text())
    for m in data["meshes"]:
        (tmp_path / m["file"]).write_bytes((CORNELL / m["file"]).read_bytes())
    change(data)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


def test_to_world_renders_the_pretransformed_scene_bit_for_bit(tmp_path):
    """The large box written in object space (x -> R^T (x - t) / 2, full float64 precision) with
    to_world = [scale 2, a 90-degree rotation (an exact signed permutation), translate t] gives the
    bundled box's float32 triangles exactly, hence the same image bit for bit; and the same file
    instanced twice doubles its triangles."""
    t = np.array([0.25, -0.5, 0.125])
    r = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # 90 degrees about +y
    import trimesh

    big = trimesh.load(CORNELL / "large-box.obj", process=False)
    local = ((np.asarray(big.vertices) - t) @ r) / 2.0  # rows: R^T (x - t) / 2
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in local] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in big.faces]

    def change(data):
        (tmp_path / "large-box-object.obj").write_text("\n".join(lines) + "\n")
        for m in data["meshes"]:
            if m["file"] == "large-box.obj":
                m["file"] = "large-box-object.obj"
                m["to_world"] = [{"scale": 2}, {"matrix": [[*row, 0.0] for row in r.tolist()] + [[0, 0, 0, 1]]},
                                 {"translate": t.tolist()}]

    a = jaxpt.load_scene(CORNELL / "scene.json").with_settings(width=16, height=16)
    b = jaxpt.load_scene(_write_scene(tmp_path, change)).with_settings(width=16, height=16)
    np.testing.assert_array_equal(np.asarray(a.triangles), np.asarray(b.triangles))
    np.testing.assert_array_equal(np.asarray(jaxpt.render(a, 4, progress=False)),
                                  np.asarray(jaxpt.render(b, 4, progress=False)))

    def twice(data):
        data["meshes"].append({"file": "small-box.obj", "material": "white",
                               "to_world": [{"translate": [0.0, 0.0, -5.0]}]})

    c = jaxpt.load_scene(_write_scene(tmp_path, twice))
    assert c.num_triangles == a.num_triangles + 12


def test_shape_entries_in_a_scene_file(tmp_path):
    def change(data):
        data["meshes"].append({"shape": "sphere", "subdivisions": 2, "material": "white",
                               "to_world": [{"scale": 0.2}, {"translate": [0.0, -0.5, 0.3]}]})
        data["meshes"].append({"shape": "disk", "segments": 16, "material": "white",
                               "to_world": [{"rotate": {"axis": [1, 0, 0], "angle": -90}},
                                            {"translate": [0.0, -0.99, 0.5]}]})

    scene = jaxpt.load_scene(_write_scene(tmp_path, change))
    base = jaxpt.load_scene(CORNELL / "scene.json")
    assert scene.num_triangles == base.num_triangles + 320 + 16
    # the disk, rotated -90 degrees about x, faces up (+y), like the floor
    np.testing.assert_allclose(np.asarray(scene.normals)[-16:], np.tile([0.0, 1.0, 0.0], (16, 1)), atol=1e-6)


@pytest.mark.parametrize("entry, match", [
    ({"shape": "cone", "material": "white"}, "unknown shape 'cone'"),
    ({"shape": "sphere", "file": "x.obj", "material": "white"}, "give either 'file'"),
    ({"material": "white"}, "give either 'file'"),
    ({"shape": "disk", "segments": 2, "material": "white"}, "segments"),
    ({"shape": "rectangle", "subdivisions": 2, "material": "white"}, "unknown key"),
    ({"shape": "cube", "material": "white", "to_world": [{"scale": [1, 0, 1]}]}, "singular"),
    ({"shape": "cube", "material": "white", "to_world": [{"shear": 1}]}, r"to_world\[0\]"),
    ({"shape": "cube", "material": "white", "to_world": [[1, 0, 0, 0]] * 3 + [[0, 0, 1, 1]]}, "last row"),
    ({"shape": "cube", "material": "white", "to_world": [{"rotate": {"axis": [0, 0, 0], "angle": 3}}]},
     "axis: must not be zero"),
])
def test_bad_shapes_and_transforms_name_the_entry(tmp_path, entry, match):
    path = _write_scene(tmp_path, lambda d: d["meshes"].append(entry))
    with pytest.raises(SceneError, match=match) as err:
        jaxpt.load_scene(path)
    assert "meshes[8]" in str(err.value) and str(path) in str(err.value)
