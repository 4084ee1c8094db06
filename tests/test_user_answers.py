"""What users are told: unreadable meshes, scenes that can only render black, flag values, output
names, exact comparisons, warnings, --version, help texts, short reprs, PNG channels.

Everything here stops before rendering (or renders nothing at all), so the file runs in seconds.
"""

from __future__ import annotations

import json
import shutil
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

import jaxpt
from jaxpt import SceneError
from jaxpt.cli import build_parser, load_scene_args, main
from jaxpt.diagnostics import JaxptWarning
from jaxpt.mesh_io import read_mesh, strips_to_triangles

from .conftest import CORNELL, ROOT

SCENE = str(CORNELL / "scene.json")
TINY = ["--width", "8", "--height", "8", "--spp", "1", "--no-progress"]


def _scene_with(tmp_path: Path, meshes: list[dict], camera: dict | None = None, **top) -> Path:
    data = json.loads((CORNELL / "scene.json").read_text())
    for obj in CORNELL.glob("*.obj"):
        shutil.copy(obj, tmp_path / obj.name)
    data["meshes"] = meshes
    data["camera"].update(camera or {})
    data.update(top)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


def _cornell_meshes() -> list[dict]:
    return json.loads((CORNELL / "scene.json").read_text())["meshes"]


def _one_line_error(err: str, *needles: str) -> None:
    assert err.count("\n") == 1 and err.endswith("\n"), err  # one line
    assert "Traceback" not in err and ": error: " in err, err
    for n in needles:
        assert n in err, (n, err)


# ----------------------------------------------------------------------------------------------
# unreadable meshes


def _binary_stl(n_tris: int) -> bytes:
    body = b"".join(struct.pack("<12fH", *([0.0] * 3 + [0, 0, 0, 1, 0, 0, 0, 1, 0]), 0) for _ in range(n_tris))
    return b"\0" * 80 + struct.pack("<I", n_tris) + body


GARBAGE = {
    "binary junk.obj": (bytes(range(256)) * 3, "no vertices or faces found"),
    "text junk.obj": (b"this is not a mesh\nat all\n", "no vertices or faces found"),
    "one vertex.obj": (b"v 1\nf 1 2 3\n", "refers to a vertex the file does not define"),
    "missing vertex.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "refers to a vertex the file does not define"),
    "empty.obj": (b"", "the file is empty"),
    "blank.stl": (b"\n  \n", "the file is empty"),
    "truncated.stl": (_binary_stl(12)[:300], "header announces 12 triangles"),
    "binary junk.stl": (bytes(range(200, 256)) * 5, "not a valid binary STL"),
    "text junk.stl": (b"hello\n", "not an STL file"),
    "no faces.ply": (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     + b"property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n", "has no faces"),
    "junk.ply": (bytes(range(256)), "not a valid .ply file"),
    "points.obj": (b"v 0 0 0\nv 1 0 0\n", "has 2 vertices but no faces"),
    "mesh.foo": (b"1 2 3\n", "unknown mesh format"),
}


@pytest.mark.parametrize("name", sorted(GARBAGE))
def test_unreadable_meshes_say_what_is_wrong(tmp_path, name):
    content, reason = GARBAGE[name]
    (tmp_path / name).write_bytes(content)
    path = _scene_with(tmp_path, [{"file": name, "material": "white", "emission": [1, 1, 1]}])
    with pytest.raises(SceneError) as err:
        jaxpt.load_scene(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and f"cannot read mesh {tmp_path / name}" in msg
    assert reason in msg, msg


def test_unreadable_mesh_on_the_command_line(tmp_path, capsys):
    (tmp_path / "garbage.obj").write_bytes(bytes(range(256)))
    path = _scene_with(tmp_path, [{"file": "garbage.obj", "material": "white"}])
    assert main(["render", str(path), *TINY, "-o", str(tmp_path / "x.png")]) == 2
    _one_line_error(capsys.readouterr().err, "jaxpt render: error:", "garbage.obj", "no vertices or faces")
    assert not (tmp_path / "x.png").exists()


def test_a_missing_python_module_is_named(tmp_path, monkeypatch):
    import trimesh

    def load(*args, **kwargs):
        raise ModuleNotFoundError("No module named 'charset_normalizer'", name="charset_normalizer")

    monkeypatch.setattr(trimesh, "load", load)
    (tmp_path / "m.obj").write_text("v 0 0 0\n")
    with pytest.raises(ValueError, match="needs the Python package charset_normalizer "
                                         r"\(pip install charset-normalizer\)"):
        read_mesh(tmp_path / "m.obj")


def test_charset_normalizer_is_a_dependency():
    import charset_normalizer  # noqa: F401  (trimesh decodes text meshes with it)

    text = (ROOT / "pyproject.toml").read_text()
    deps = text[text.index("dependencies = ["):text.index("]", text.index("dependencies = ["))]
    assert '"charset-normalizer' in deps


# ----------------------------------------------------------------------------------------------
# PLY triangle strips

STRIPS_PLY = """ply
format ascii 1.0
comment a 3 x 2 grid of vertices in the z = 0 plane, as two strips
element vertex 6
property float x
property float y
property float z
element tristrips 1
property list int int vertex_indices
end_header
0 0 0
1 0 0
0 1 0
1 1 0
0 2 0
1 2 0
9 0 1 2 3 -1 2 3 4 5
"""


def test_strips_to_triangles_alternates_the_winding():
    np.testing.assert_array_equal(strips_to_triangles([[0, 1, 2, 3, 4]]), [[0, 1, 2], [2, 1, 3], [2, 3, 4]])
    # a restart starts a new strip with even parity; repeated indices (stitches) are dropped
    np.testing.assert_array_equal(strips_to_triangles([[0, 1, 2, -1, 3, 4, 5, 6]]),
                                  [[0, 1, 2], [3, 4, 5], [5, 4, 6]])
    np.testing.assert_array_equal(strips_to_triangles([[0, 1, 2, 2, 3]]), [[0, 1, 2]])
    assert strips_to_triangles([[0, 1]]).shape == (0, 3)


def _check_strip_grid(vertices, faces):
    assert faces.shape == (4, 3)  # 2 triangles per strip
    tris = vertices[faces]
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    np.testing.assert_allclose(normals, [[0, 0, 1]] * 4)  # all wound like the first: +z
    area = 0.5 * np.linalg.norm(normals, axis=1).sum()
    assert area == pytest.approx(2.0)  # the whole 1 x 2 grid is covered


def test_ply_triangle_strips_ascii(tmp_path):
    (tmp_path / "strips.ply").write_text(STRIPS_PLY)
    _check_strip_grid(*read_mesh(tmp_path / "strips.ply"))
    path = _scene_with(tmp_path, [{"file": "strips.ply", "material": "white", "emission": [1, 1, 1]}],
                       {"eye": [0.5, 1.0, 3.0], "target": [0.5, 1.0, 0.0]})
    scene = jaxpt.load_scene(path)
    assert scene.num_triangles == 4


def test_ply_triangle_strips_binary(tmp_path):
    header = STRIPS_PLY.split("end_header")[0].replace("ascii", "binary_big_endian") + "end_header\n"
    verts = [0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0, 0, 2, 0, 1, 2, 0]
    # two strip rows (a restart inside the first), with a uchar list count
    header = header.replace("element tristrips 1", "element tristrips 2").replace("list int int", "list uchar int")
    body = struct.pack(">18f", *verts) + struct.pack(">B4i", 4, 0, 1, 2, 3) + struct.pack(">B4i", 4, 2, 3, 4, 5)
    (tmp_path / "strips.ply").write_bytes(header.encode() + body)
    _check_strip_grid(*read_mesh(tmp_path / "strips.ply"))
    (tmp_path / "short.ply").write_bytes(header.encode() + body[:-6])
    with pytest.raises(ValueError, match="ends before"):
        read_mesh(tmp_path / "short.ply")


# ----------------------------------------------------------------------------------------------
# scenes that can only render black


def _warnings_of(load) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load()
    return [str(w.message) for w in caught if issubclass(w.category, JaxptWarning)]


def test_the_cornell_box_loads_without_warnings(cornell):
    assert _warnings_of(lambda: jaxpt.load_scene(SCENE)) == []
    assert _warnings_of(lambda: jaxpt.load_scene(SCENE).with_settings(width=16, height=8, max_depth=1)) == []
    for mesh_scene in sorted((ROOT / "data" / "meshes").glob("*.json")):
        assert _warnings_of(lambda p=mesh_scene: jaxpt.load_scene(p)) == [], mesh_scene


def test_no_emitter_warns(tmp_path):
    meshes = [{k: v for k, v in m.items() if k != "emission"} for m in _cornell_meshes()]
    msgs = _warnings_of(lambda: jaxpt.load_scene(_scene_with(tmp_path, meshes)))
    assert len(msgs) == 1 and "no emitters" in msgs[0] and "black" in msgs[0] and "scene.json" in msgs[0]


def test_max_depth_zero_warns(tmp_path):
    msgs = _warnings_of(lambda: jaxpt.load_scene(SCENE).with_settings(max_depth=0))
    assert len(msgs) == 1 and "max_depth 0" in msgs[0] and "black" in msgs[0]
    path = _scene_with(tmp_path, _cornell_meshes(), integrator={"max_depth": 0})
    assert any("max_depth 0" in m for m in _warnings_of(lambda: jaxpt.load_scene(path)))


@pytest.mark.parametrize("camera", [{"target": [0, 0, 10]},                      # looks away
                                    {"eye": [0, 50, 3.9], "target": [0, 60, 0]},   # above the box
                                    {"eye": [30, 0, 0], "target": [30, 0, -1]}])    # beside it
def test_camera_that_sees_no_geometry_warns(tmp_path, camera):
    path = _scene_with(tmp_path, _cornell_meshes(), camera)
    msgs = _warnings_of(lambda: jaxpt.load_scene(path))
    assert len(msgs) == 1 and "the camera sees no geometry" in msgs[0], msgs


def test_camera_that_sees_geometry_does_not_warn(tmp_path):
    # only a corner of the box in view, at the edge of a narrow field of view
    path = _scene_with(tmp_path, _cornell_meshes(), {"eye": [3, 3, 3.9], "target": [1.2, 1.2, 0], "fov": 10})
    assert _warnings_of(lambda: jaxpt.load_scene(path)) == []


def test_camera_inside_a_closed_mesh_warns_about_back_sides(tmp_path):
    import trimesh

    trimesh.creation.box(extents=(100, 100, 100)).export(tmp_path / "huge.stl")  # outward normals
    path = _scene_with(tmp_path, [{"file": "huge.stl", "material": "white", "emission": [1, 1, 1]}])
    msgs = _warnings_of(lambda: jaxpt.load_scene(path))
    assert len(msgs) == 1 and "back sides" in msgs[0], msgs


def _cube_around_the_camera(tmp_path, name: str = "cube.stl", invert: bool = False, size: float = 0.5):
    """A closed cube (outward normals; ``invert``: inward) centred on the Cornell camera's eye."""
    import trimesh

    eye = json.loads((CORNELL / "scene.json").read_text())["camera"]["eye"]
    cube = trimesh.creation.box(extents=(size, size, size))
    cube.apply_translation(eye)
    if invert:
        cube.invert()
    cube.export(tmp_path / name)
    return {"file": name, "material": "white"}


def test_camera_inside_a_closed_cube_in_a_lit_room_warns(tmp_path):
    """The view tests ignore occlusion (the lit box beyond the cube is in view and faces the
    camera); the enclosure test sees that every camera ray ends on the cube's back side."""
    path = _scene_with(tmp_path, [*_cornell_meshes(), _cube_around_the_camera(tmp_path)])
    scenes = []
    msgs = _warnings_of(lambda: scenes.append(jaxpt.load_scene(path)))
    assert len(msgs) == 1 and "inside the closed mesh meshes[8] (cube.stl)" in msgs[0], msgs
    image = jaxpt.render(scenes[0].with_settings(width=8, height=8), 4, 0)  # the warning is true
    assert image.shape == (8, 8, 3) and float(np.max(np.asarray(image))) == 0.0


@pytest.mark.parametrize("variant", ["inward", "two_sided", "light_inside", "camera_outside"])
def test_camera_in_a_cube_that_is_not_dark_does_not_warn(tmp_path, variant):
    cube = _cube_around_the_camera(tmp_path, invert=variant == "inward", size=0.05 if variant == "camera_outside" else 0.5)
    if variant == "camera_outside":
        cube["file"] = "far.stl"
        import trimesh

        trimesh.load(tmp_path / "cube.stl").apply_translation([0.0, 0.0, -2.0]).export(tmp_path / "far.stl")
    meshes = [*_cornell_meshes(), cube]
    if variant == "two_sided":
        data = json.loads((CORNELL / "scene.json").read_text())
        meshes[-1]["material"] = "cube"
        materials = {**data["materials"], "cube": {**data["materials"]["white"], "two_sided": True}}
        path = _scene_with(tmp_path, meshes, materials=materials)
    elif variant == "light_inside":
        eye = json.loads((CORNELL / "scene.json").read_text())["camera"]["eye"]
        import trimesh

        bulb = trimesh.creation.icosphere(subdivisions=1, radius=0.02)
        bulb.apply_translation(np.asarray(eye) + [0.0, 0.1, -0.1])
        bulb.export(tmp_path / "bulb.stl")
        path = _scene_with(tmp_path, [*meshes, {"file": "bulb.stl", "material": "white", "emission": [5, 5, 5]}])
    else:
        path = _scene_with(tmp_path, meshes)
    assert _warnings_of(lambda: jaxpt.load_scene(path)) == []


def test_mesh_far_away_at_its_file_scale_warns(tmp_path):
    import trimesh

    trimesh.creation.box(extents=(0.01, 0.01, 0.01)).export(tmp_path / "small.stl")  # "millimetres"
    meshes = [*_cornell_meshes(), {"file": "small.stl", "material": "white"}]
    msgs = _warnings_of(lambda: jaxpt.load_scene(_scene_with(tmp_path, meshes)))
    assert len(msgs) == 1 and "meshes[8] (small.stl) covers less than a pixel" in msgs[0], msgs


def test_black_scene_warnings_on_the_command_line(tmp_path, capsys):
    """One render that triggers two warnings: printed as one line each, no Python source line."""
    meshes = [{k: v for k, v in m.items() if k != "emission"} for m in _cornell_meshes()]
    (tmp_path / "sliver.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n")
    path = _scene_with(tmp_path, [*meshes, {"file": "sliver.obj", "material": "white"}])
    out = tmp_path / "black.npy"
    assert main(["render", str(path), "--width", "4", "--height", "4", "--spp", "1", "--no-progress",
                 "-o", str(out)]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert f"jaxpt render: warning: {path}: dropped 1 zero-area triangle(s)" in lines
    assert any(line.startswith("jaxpt render: warning: ") and "no emitters" in line for line in lines)
    assert "warn(" not in err and ".py:" not in err and "JaxptWarning" not in err
    assert np.all(np.load(out) == 0)


def test_warnings_from_python_point_at_the_caller(tmp_path):
    (tmp_path / "sliver.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n")
    path = _scene_with(tmp_path, [*_cornell_meshes(), {"file": "sliver.obj", "material": "white"}])
    with pytest.warns(JaxptWarning, match="dropped 1 zero-area triangle") as record:
        jaxpt.load_scene(path)
    assert record[0].filename == __file__  # this line, not a line of jaxpt
    with pytest.warns(JaxptWarning) as record:
        jaxpt.load_scene(SCENE).with_settings(max_depth=0)
    assert record[0].filename == __file__


# ----------------------------------------------------------------------------------------------
# flag values name the flag


@pytest.mark.parametrize("argv,flag", [
    (["render", "--width", "0"], "argument --width"),
    (["render", "--height", "-4"], "argument --height"),
    (["render", "--spp", "0"], "argument --spp"),
    (["render", "--lanes", "-1"], "argument --lanes"),
    (["render", "--max-depth", "-2"], "argument --max-depth"),
    (["render", "--rr-depth", "0"], "argument --rr-depth"),
    (["render", "--seed", "-1"], "argument --seed"),
    (["render", "--batches", "0"], "argument --batches"),
    (["grad", "--grad-seed", "x"], "argument --grad-seed"),
    (["fit", "--target", "t.npy", "--materials", "red", "--steps", "0"], "argument --steps"),
    (["fit", "--target", "t.npy", "--materials", "red", "--start", "1.5"], "argument --start"),
    (["fit", "--target", "t.npy", "--materials", "red", "--learning-rate", "0"], "argument --learning-rate"),
    (["reference", "--stderr", "0"], "argument --stderr"),
    (["reference", "--stderr", "0.1", "--batch-spp", "0"], "argument --batch-spp"),
    (["reference", "--stderr", "0.1", "--batches", "0"], "argument --min-batches/--batches"),
])
def test_bad_flag_values_name_the_flag(tmp_path, capsys, argv, flag):
    out = tmp_path / ("x.npz" if argv[0] == "reference" else "x.json" if argv[0] in ("grad", "fit") else "x.npy")
    assert main([*argv, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert flag in err and "Traceback" not in err, err
    assert not out.exists()


def test_compare_alpha_names_the_flag(capsys):
    assert main(["compare", "a.npz", "b.npz", "--alpha", "1.5"]) == 2
    assert "argument --alpha: must be a probability in (0, 1), got 1.5" in capsys.readouterr().err


@pytest.mark.parametrize("argv,needles", [
    (["render", "--spp", "8", "--batches", "3"], ("--batches 3 must divide --spp 8",)),
    (["grad", "--spp", "4", "--batches", "8"], ("--batches 8 must divide --spp 4",)),
    (["reference", "--stderr", "0.1", "--max-spp", "8"], ("--max-spp 8", "--batch-spp 64", "fewer than 2")),
])
def test_flag_combinations_name_the_flags(tmp_path, capsys, argv, needles):
    out = tmp_path / ("x.npz" if argv[0] == "reference" else "x.json" if argv[0] == "grad" else "x.npy")
    assert main([*argv, "--no-progress", "-o", str(out)]) == 2
    _one_line_error(capsys.readouterr().err, *needles)
    assert not out.exists()


def test_with_settings_names_the_parameter(cornell):
    with pytest.raises(SceneError, match="width must be a positive integer, got 0"):
        cornell.with_settings(width=0)
    with pytest.raises(SceneError, match="height must be a positive integer, got -3"):
        cornell.with_settings(height=-3)


# ----------------------------------------------------------------------------------------------
# output names: checked before any work, nothing written


@pytest.mark.parametrize("argv,needles", [
    (["render", "-o", "{d}/x.tiff"], ("-o", "x.tiff", ".png or .exr or .npy")),
    (["render", "-o", "{d}/x.png", "--stderr-output", "{d}/se.png"], ("--stderr-output", ".exr or .npy")),
    (["render", "-o", "{d}/noext"], ("-o", "no extension")),
    (["grad", "-o", "{d}/g.png"], ("-o", ".json")),
    (["fit", "--target", "t.npy", "--materials", "red", "-o", "{d}/fit.png"], ("-o", "fit.png", ".json")),
    (["fit", "--target", "t.npy", "--materials", "red", "-o", "{d}/f.json", "--figure", "{d}/f.xyz"],
     ("--figure", ".png, .pdf, .svg")),
    (["reference", "--stderr", "0.1", "-o", "{d}/r.exr"], ("-o", ".npz")),
    (["compare", SCENE, SCENE, "--figure", "{d}/z.unknown"], ("--figure", "z.unknown")),
])
def test_wrong_output_suffix_is_rejected_before_rendering(tmp_path, capsys, argv, needles):
    d = tmp_path / "out"  # does not exist: must not be created
    argv = [a.format(d=d) for a in argv]
    assert main([*argv, "--no-progress"] if argv[0] != "compare" else argv) == 2
    _one_line_error(capsys.readouterr().err, *needles)
    assert not d.exists()


@pytest.mark.parametrize("command", [["render"], ["grad"], ["reference", "--stderr", "0.1"],
                                     ["fit", "--target", "missing.npy", "--materials", "red"]])
@pytest.mark.parametrize("where", ["under_a_file", "a_folder", "unwritable"])
def test_unwritable_output_is_rejected_before_any_work(tmp_path, capsys, command, where):
    """A folder whose 'parent' is a file, an existing folder, and a folder that refuses new files
    (``/sys/kernel`` refuses even root): one line naming the flag, exit 2, before the scene (which
    does not exist here, so a later check would report the scene instead) is read."""
    suffix = {"render": ".png", "reference": ".npz"}.get(command[0], ".json")
    (tmp_path / "plain").write_text("a file")
    (tmp_path / f"dir{suffix}").mkdir()
    if where == "unwritable":
        kernel = Path("/sys/kernel")
        if not kernel.is_dir() or _takes_files(kernel):
            pytest.skip("no folder here that refuses new files")
        out, needle = kernel / f"x{suffix}", "cannot be written"
    else:
        out, needle = {"under_a_file": (tmp_path / "plain" / "sub" / f"x{suffix}", "is a file, not a folder"),
                       "a_folder": (tmp_path / f"dir{suffix}", "is a folder")}[where]
    argv = [command[0], str(tmp_path / "no_such_scene.json"), *command[1:], "-o", str(out), "--no-progress"]
    assert main(argv) == 2
    _one_line_error(capsys.readouterr().err, "-o", needle)


def _takes_files(folder: Path) -> bool:
    import tempfile

    try:
        tempfile.TemporaryFile(dir=folder).close()
        return True
    except OSError:
        return False


def test_render_accepts_every_image_suffix_case_insensitively(tmp_path):
    args = build_parser().parse_args(["render", "-o", str(tmp_path / "A.PNG"), "--stderr-output",
                                      str(tmp_path / "s.EXR")])
    from jaxpt.cli import IMAGE_SUFFIXES, LINEAR_SUFFIXES, check_output

    check_output(args.output, "-o", "an image", IMAGE_SUFFIXES)
    check_output(args.stderr_output, "--stderr-output", "stderr", LINEAR_SUFFIXES)


# ----------------------------------------------------------------------------------------------
# compare of exact images


def test_compare_identical_exact_images(tmp_path, capsys):
    img = np.random.default_rng(0).random((4, 5, 3)).astype(np.float32)
    np.save(tmp_path / "a.npy", img)
    assert main(["compare", str(tmp_path / "a.npy"), str(tmp_path / "a.npy")]) == 0
    out = capsys.readouterr().out
    assert "VERDICT: IDENTICAL" in out and "nan" not in out.lower() and "CONSISTENT" not in out


def test_compare_different_exact_images(tmp_path, capsys):
    img = np.random.default_rng(0).random((4, 5, 3)).astype(np.float32)
    other = img.copy()
    other[2, 3, 1] += 0.25
    np.save(tmp_path / "a.npy", img)
    np.save(tmp_path / "b.npy", other)
    assert main(["compare", str(tmp_path / "a.npy"), str(tmp_path / "b.npy")]) == 1
    out = capsys.readouterr().out
    assert "VERDICT: INCONSISTENT" in out and "nan" not in out.lower()
    assert "1 of 60 entries differ" in out and "(row 2, col 3, ch 1)" in out and "0.25" in out


# ----------------------------------------------------------------------------------------------
# small things


def test_version(capsys):
    from importlib.metadata import version

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"jaxpt {version('jaxpt')}"


def test_fit_help_shows_the_defaults(capsys):
    assert main(["fit", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "adam learning rate, in albedo units per step (default 0.05)" in text
    assert "(default: the materials' albedos in the scene)" in text


@pytest.mark.parametrize("command", ["render", "grad", "fit", "reference", "compare"])
def test_help_says_missing_folders_are_created(capsys, command):
    assert main([command, "--help"]) == 0
    assert "missing folders are created" in " ".join(capsys.readouterr().out.lower().split())


def test_reference_takes_batches_and_sampler():
    args = build_parser().parse_args(["reference", SCENE, "--stderr", "0.1", "--batches", "12",
                                      "--sampler", "independent", "--width", "4", "-o", "r.npz"])
    assert args.min_batches == 12
    scene = load_scene_args(args)  # the one scene-loading path of all commands
    assert scene.sampler == "independent" and scene.camera.width == 4
    args = build_parser().parse_args(["render", SCENE, "--sampler", "independent", "-o", "r.png"])
    assert load_scene_args(args).sampler == "independent"


def test_fit_and_grad_results_print_short():
    from jaxpt.fitting import FitResult
    from jaxpt.gradients import GradResult

    g = GradResult(12.5, np.full((3, 3), 0.5), np.full((3, 3), 0.01), np.zeros((256, 256, 3)), 8)
    text = repr(g)
    assert len(text) < 400 and str(g) == text
    assert "loss=12.5" in text and "batches=8" in text and "256x256x3" in text

    class Huge:
        def __repr__(self):
            return "x" * 250_000

    f = FitResult(albedo={"white": [0.7, 0.7, 0.7], "red": [0.57, 0.04, 0.05]},
                  albedo_table=np.zeros((2, 3)), loss=1.5e-3, history=[1.0] * 40,
                  trajectory=np.zeros((40, 1, 3)), materials=("red",), status="successful", steps=7,
                  seconds=3.25, solution=Huge())
    text = str(f)
    assert len(text) < 300 and repr(f) == text
    assert "status='successful'" in text and "loss=0.0015" in text and "'red': [0.5700, 0.0400, 0.0500]" in text


def test_png_is_rgb(tmp_path):
    from PIL import Image

    from jaxpt.io import save_image

    save_image(tmp_path / "sub" / "img.png", np.full((3, 4, 3), 0.5, np.float32))
    with Image.open(tmp_path / "sub" / "img.png") as im:
        assert im.mode == "RGB" and im.size == (4, 3)


@pytest.mark.parametrize("argv,needles", [
    (["--width", "100000", "--height", "100000", "--spp", "1"], ("10,000,000,000 pixels", "smaller image")),
    (["--width", "1024", "--height", "1024", "--spp", "4096", "--batches", "1"],
     ("4096 spp x 1,048,576 pixels", "at least 4 batches", "--batches")),
])
@pytest.mark.parametrize("command", ["render", "grad"])
def test_the_batch_size_limit_names_the_limit_and_the_flag_that_helps(tmp_path, capsys, command, argv, needles):
    out = tmp_path / ("x.png" if command == "render" else "g.json")
    assert main([command, *argv, "--no-progress", "-o", str(out)]) == 2
    _one_line_error(capsys.readouterr().err, "2^31", *needles)
    assert not out.exists()
