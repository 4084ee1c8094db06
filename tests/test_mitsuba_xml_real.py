"""Mitsuba 3 XML files as users bring them: ``<include>`` and ``<path>``, spectra, emitters declared
by id, and the Cornell box of Mitsuba's scene repository (data/mitsuba_scenes/cbox), whose
loaded colours are compared with what Mitsuba 3 itself loads from the same files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jaxpt import SceneError
from jaxpt.formats.mitsuba_xml import mitsuba_xml_to_dict

from .conftest import ROOT

CBOX = ROOT / "data" / "mitsuba_scenes" / "cbox"
CBOX_FILES = ["cbox.xml", "cbox-rgb.xml", "cbox-spectral.xml"]
SENSOR = """<sensor type="perspective"><float name="fov" value="40"/>
<film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/><rfilter type="box"/></film>
</sensor>"""
TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
#: Colours loaded against Mitsuba's (as in tests/test_spectra.py: its tables differ in the last digits).
ATOL, RTOL = 1e-3, 3e-3


def _scene(body: str) -> str:
    return f'<scene version="3.0.0">\n{body}\n</scene>\n'


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path / "main.xml"


def test_include_and_path(tmp_path):
    main = _tree(tmp_path, {
        "main.xml": _scene(f'<path value="lib"/>\n{SENSOR}\n<include filename="parts/shapes.xml"/>'),
        # found beside the including file (parts/), the mesh in the <path> folder lib/
        "parts/shapes.xml": _scene('<include filename="bsdfs.xml"/>\n<shape type="obj">'
                                   '<string name="filename" value="tri.obj"/><ref id="red"/></shape>'),
        "parts/bsdfs.xml": _scene('<bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.5, 0.1, 0.1"/>'
                                  "</bsdf>"),
        "lib/tri.obj": TRIANGLE,
    })
    data, _ = mitsuba_xml_to_dict(main)
    assert data["materials"]["red"]["albedo"] == [0.5, 0.1, 0.1]
    assert Path(data["meshes"][0]["file"]) == (tmp_path / "lib" / "tri.obj").resolve()
    # a file in the scene's folder stays relative to it
    (tmp_path / "tri.obj").write_text(TRIANGLE)
    main.write_text(main.read_text().replace('<path value="lib"/>', ""))
    assert mitsuba_xml_to_dict(main)[0]["meshes"][0]["file"] == "tri.obj"


def test_an_error_in_an_included_file_names_that_file_and_line(tmp_path):
    main = _tree(tmp_path, {"main.xml": _scene(f'{SENSOR}\n<include filename="b.xml"/>'),
                            "b.xml": _scene('\n<shape type="obj"><string name="filename" value="none.obj"/></shape>')})
    with pytest.raises(SceneError, match=rf"^{tmp_path / 'b.xml'}:3: <string name=\"filename\">: mesh file not "
                                         r"found: none.obj \(looked in "):
        mitsuba_xml_to_dict(main)


@pytest.mark.parametrize("files, message", [
    ({"main.xml": _scene('<include filename="gone.xml"/>')},
     r"main.xml:2: <include>: included file not found: gone.xml \(looked in "),
    ({"main.xml": _scene('<include filename="a.xml"/>'), "a.xml": _scene('<include filename="main.xml"/>')},
     r"a.xml:2: <include>: main.xml includes itself \(through main.xml -> a.xml\)"),
    ({"main.xml": _scene('<include filename="a.xml"/>'), "a.xml": "<bsdf/>"},
     r"a.xml:1: <bsdf>: an included file's root must be <scene"),
    ({"main.xml": _scene('<include file="a.xml"/>')}, r"expected <include filename=\"...\"/>"),
    ({"main.xml": _scene('<path value="nowhere"/>')}, r"main.xml:2: <path>: search folder not found: "),
])
def test_bad_includes_are_one_line(tmp_path, files, message):
    with pytest.raises(SceneError, match=message):
        mitsuba_xml_to_dict(_tree(tmp_path, files))


def test_spectra_in_a_scene(tmp_path):
    (tmp_path / "tri.obj").write_text(TRIANGLE)
    (tmp_path / "red.spd").write_text("400 0.1\n600 0.1\n620 0.6\n700 0.6\n")
    shape = ('<shape type="obj"><string name="filename" value="tri.obj"/><bsdf type="diffuse">{}</bsdf>'
             '<emitter type="area">{}</emitter></shape>')
    main = _tree(tmp_path, {"main.xml": _scene(SENSOR + shape.format(
        '<spectrum name="reflectance" filename="red.spd"/>',
        '<spectrum name="radiance" type="blackbody"><float name="temperature" value="3000"/></spectrum>'))})
    data, _ = mitsuba_xml_to_dict(main)
    (albedo,) = (m["albedo"] for m in data["materials"].values())
    emission = data["meshes"][0]["emission"]
    assert albedo[0] > 0.3 and albedo[1] < 0.15 and emission[0] > emission[1] > emission[2] > 0
    # one value: grey for a reflectance, that times the equal-energy white for an emitter
    main.write_text(_scene(SENSOR + shape.format('<spectrum name="reflectance" value="0.25"/>',
                                                 '<spectrum name="radiance" value="2"/>')))
    data, _ = mitsuba_xml_to_dict(main)
    assert [m["albedo"] for m in data["materials"].values()] == [[0.25] * 3]
    np.testing.assert_allclose(data["meshes"][0]["emission"], [2.409588, 1.896582, 1.817832], rtol=1e-5)
    for bad, message in [('value="400:0.1, 300:0.2"', "at least two wavelengths, in increasing order"),
                         ('value="400:0.1, 500"', "expected wavelength:value pairs"),
                         ('type="d65"', "unknown spectrum type 'd65'")]:
        main.write_text(_scene(SENSOR + shape.format(f'<spectrum name="reflectance" {bad}/>', "")))
        with pytest.raises(SceneError, match=message):
            mitsuba_xml_to_dict(main)


def _jaxpt_colours(path: Path) -> dict[str, np.ndarray]:
    data, _ = mitsuba_xml_to_dict(path, lenient=True)  # lenient: the Gaussian pixel filter
    out = {name: np.asarray(m["albedo"]) for name, m in data["materials"].items()}
    out["emitter"] = np.asarray(next(m["emission"] for m in data["meshes"] if "emission" in m))
    return out


@pytest.mark.parametrize("name", CBOX_FILES)
def test_the_cornell_box_files_load_their_colours(name):
    colours = _jaxpt_colours(CBOX / name)
    assert set(colours) == {"box", "white", "red", "green", "light", "emitter"}
    red, green, emitter = colours["red"], colours["green"], colours["emitter"]
    assert red[0] > 0.4 and red[1] < 0.06 and green[1] > 0.35 and green[0] < 0.11 and emitter[0] > emitter[2] > 2


@pytest.mark.parametrize("name", CBOX_FILES)
def test_the_cornell_box_colours_agree_with_mitsuba(name):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    params = mi.traverse(mi.load_file(str(CBOX / name)))
    ours = _jaxpt_colours(CBOX / name)
    for key in params.keys():  # noqa: SIM118 (SceneParameters iterates over (key, value) pairs)
        if key.endswith(".reflectance.value"):
            bsdf = key.split(".")[0]
            np.testing.assert_allclose(ours[bsdf], np.array(params[key]), atol=ATOL, rtol=RTOL, err_msg=key)
        elif key.endswith(".radiance.value"):
            np.testing.assert_allclose(ours["emitter"], np.array(params[key]), atol=ATOL, rtol=RTOL, err_msg=key)


def test_the_spectral_cornell_box_is_the_same_scene_in_one_file_or_in_fragments():
    one, _ = mitsuba_xml_to_dict(CBOX / "cbox.xml")
    parts, _ = mitsuba_xml_to_dict(CBOX / "cbox-spectral.xml")
    assert one["materials"] == parts["materials"]
    assert [{**m, "file": Path(m["file"]).name} for m in one["meshes"]] == \
        [{**m, "file": Path(m["file"]).name} for m in parts["meshes"]]
    assert one["camera"]["filter"] == {"type": "gaussian"} and parts["camera"]["filter"] == {"type": "box"}
    assert {k: v for k, v in one["camera"].items() if k != "filter"} == \
        {k: v for k, v in parts["camera"].items() if k != "filter"}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cbox.xml", "cbox-rgb.xml"])
def test_the_cornell_box_files_render_as_in_mitsuba(name):
    """Loaded in strict mode at 32 x 32 (``-D res=32``) and rendered against Mitsuba 3.9.1's own
    render of the same file (64 x 1024 spp, experiments/make_mitsuba_scenes_reference.py);
    cbox.xml has spectra and a Gaussian filter, cbox-rgb.xml fragments and a box filter."""
    import jaxpt
    from jaxpt.testing import compare_images

    stem = CBOX / name.removesuffix(".xml")
    ref_mean, ref_se = np.load(f"{stem}_32_mean.npy"), np.load(f"{stem}_32_stderr.npy")
    scene = jaxpt.load_scene(CBOX / name, params={"res": "32"})

    def compare(s):
        result = jaxpt.render(s, 512, 11, batches=32, return_stderr=True, progress=False)
        return compare_images(np.asarray(result.image), np.asarray(result.stderr), ref_mean, ref_se,
                              alpha=1e-3, a_dof=31, b_dof=63)

    report = compare(scene)
    assert report.consistent, str(report)
    assert np.all(np.abs(report.channel_z) < 4), str(report)
    # the check can fail: the red wall 3 % brighter is caught
    names = list(scene.material_names)
    albedo = np.asarray(scene.albedo).copy()
    albedo[names.index("red")] *= 1.03
    assert not compare(scene.with_albedo(albedo)).consistent
    if name == "cbox.xml":  # and its Gaussian pixel filter is seen: a box filter is rejected
        from jaxpt.scene import scene_from_dict

        data, _ = mitsuba_xml_to_dict(CBOX / name, params={"res": "32"})
        data["camera"]["filter"] = "box"
        assert not compare(scene_from_dict(data, CBOX, name)).consistent


DELTA = ROOT / "data" / "delta_lights" / "cbox_delta.xml"
HELLO = ROOT / "data" / "mitsuba_scenes" / "hello" / "hello.xml"


def _agrees_with(reference: Path, scene, spp: int = 512) -> bool:
    import jaxpt
    from jaxpt.testing import compare_images

    ref_mean, ref_se = np.load(f"{reference}_mean.npy"), np.load(f"{reference}_stderr.npy")
    result = jaxpt.render(scene, spp, 11, batches=32, return_stderr=True, progress=False)
    return compare_images(np.asarray(result.image), np.asarray(result.stderr), ref_mean, ref_se,
                          alpha=1e-3, a_dof=31, b_dof=63).consistent


@pytest.mark.slow
def test_point_spot_and_directional_lights_render_as_in_mitsuba():
    """The Cornell box lit by a point light, a spot (look-at ``to_world``, cutoff 18, beam 10) and a
    directional light, path traced to depth 6, against Mitsuba 3.9.1 (64 x 1024 spp at 32 x 32,
    experiments/make_delta_lights_reference.py; jaxpt 2,048 spp in 32 batches). The red wall 3 % brighter is caught, and so is
    the spot with glTF's smooth profile instead of Mitsuba's linear one."""
    from jaxpt.scene import scene_from_dict

    data, _ = mitsuba_xml_to_dict(DELTA)
    assert [(x["type"], x["name"]) for x in data["lights"]] == [("point", "bulb"), ("spot", "spot"),
                                                                ("directional", "sun")]
    spot = data["lights"][1]
    np.testing.assert_allclose(spot["direction"], np.subtract([185, 100, 169], [400, 540, 100]) /
                               np.linalg.norm(np.subtract([185, 100, 169], [400, 540, 100])), atol=1e-6)
    assert (spot["position"], spot["cutoff_angle"], spot["beam_width"]) == ([400.0, 540.0, 100.0], 18.0, 10.0)
    scene = scene_from_dict(data, DELTA.parent, DELTA.name)
    reference = DELTA.parent / "cbox_delta_32"
    assert _agrees_with(reference, scene, spp=2048)
    albedo = np.asarray(scene.albedo).copy()
    albedo[list(scene.material_names).index("red")] *= 1.03
    assert not _agrees_with(reference, scene.with_albedo(albedo), spp=2048)
    smooth = {**data, "lights": [data["lights"][0], {**spot, "falloff": "smooth"}, data["lights"][2]]}
    assert not _agrees_with(reference, scene_from_dict(smooth, DELTA.parent, DELTA.name), spp=2048)


@pytest.mark.slow
def test_mitsubas_hello_world_renders_as_in_mitsuba():
    """hello.xml (a teapot under two point lights, the ``direct`` integrator) loads in strict mode
    and renders as Mitsuba 3.9.1 does at 64 x 48 (with face normals on the teapot and one emitter
    sample, see experiments/make_delta_lights_reference.py); the teapot 3 % brighter is caught."""
    import jaxpt

    with pytest.warns(jaxpt.JaxptWarning, match="direct integrator becomes jaxpt's 'mis' with max_depth 2"):
        scene = jaxpt.load_scene(HELLO)
    scene = scene.with_settings(width=64, height=48)
    assert scene.delta_lights.count == 2 and scene.max_depth == 2
    reference = HELLO.parent / "hello_64"
    assert _agrees_with(reference, scene)  # 512 spp in 32 batches of 16: near-normal batch means
    assert not _agrees_with(reference, scene.with_albedo(np.asarray(scene.albedo) * 1.03))
