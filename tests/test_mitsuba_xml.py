"""The Mitsuba 3 XML importer: the bundled Cornell box as XML gives the same scene as scene.json,
transforms and cameras against hand-computed values (and against Mitsuba itself when it is
installed), substitution and references, and a clear one-line message for every unsupported or
bad piece."""

from __future__ import annotations

import math
import re
import shutil
import warnings

import jax
import numpy as np
import pytest

import jaxpt
from jaxpt import JaxptWarning, SceneError
from jaxpt.formats.mitsuba_xml import IOR_TABLE, load_mitsuba_xml, mitsuba_xml_to_dict, snake_case

from .conftest import CORNELL

SENSOR = """<sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm">
        <integer name="width" value="8"/>
        <integer name="height" value="8"/>
        <rfilter type="box"/>
    </film>
</sensor>"""
SHAPE = '<shape type="rectangle"/>'


def _write(tmp_path, body: str, *, sensor: bool = True, shape: bool = True, version: str = "3.0.0"):
    """A scene file holding ``body`` (plus a valid sensor and a rectangle unless told otherwise)."""
    parts = [f'<scene version="{version}">', SENSOR if sensor else "", body, SHAPE if shape else "", "</scene>"]
    path = tmp_path / "scene.xml"
    path.write_text("\n".join(parts) + "\n")
    return path


def _convert(tmp_path, body: str, **kw):
    opts = {k: kw.pop(k) for k in ("params", "lenient") if k in kw}
    return mitsuba_xml_to_dict(_write(tmp_path, body, **kw), **opts)


def _line_of(path, marker: str) -> int:
    """The 1-based line of ``path`` holding ``marker`` first (independent of the importer)."""
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if marker in line:
            return i
    raise AssertionError(f"{marker!r} not in {path}")


def _error(tmp_path, body: str, **kw) -> tuple[str, object]:
    path = _write(tmp_path, body, **{k: v for k, v in kw.items() if k != "params"})
    with pytest.raises(SceneError) as info:
        mitsuba_xml_to_dict(path, params=kw.get("params"))
    message = str(info.value)
    assert "\n" not in message, message
    return message, path


# ----------------------------------------------------------------------------------------------
# the Cornell box


def test_cornell_xml_gives_the_scene_of_scene_json():
    with pytest.warns(JaxptWarning) as record:
        xml = load_mitsuba_xml(CORNELL / "cornell.xml")
    notes = [str(w.message) for w in record]
    assert len(notes) == 2 and any("use --spp 64" in n for n in notes), notes  # sample_count, sampler
    ref = jaxpt.load_scene(CORNELL / "scene.json")
    # all fields but the source; the camera's focus distance is unused by a pinhole (scene.json's is
    # |target - eye|, the XML's to_world gives a unit distance)
    pinhole = {"focus_distance"}
    # the accel is compared by what it is built over (the scene's triangles, compared below): an
    # engine's BVH handle differs between two builds of the same triangles
    assert xml.accel.name == ref.accel.name and xml.accel.num_triangles == ref.accel.num_triangles
    pairs = [(f, getattr(xml, f), getattr(ref, f)) for f in ref.__dataclass_fields__
             if f not in ("source", "camera", "accel")]
    pairs += [(f"camera.{f}", getattr(xml.camera, f), getattr(ref.camera, f))
              for f in ref.camera.__dataclass_fields__ if f not in pinhole]
    assert xml.camera.aperture_radius == 0
    for name, x_value, ref_value in pairs:
        a, b = jax.tree_util.tree_flatten(x_value), jax.tree_util.tree_flatten(ref_value)
        assert a[1] == b[1], name  # the same structure and static fields
        for x, y in zip(a[0], b[0], strict=True):
            if not isinstance(x, (np.ndarray, jax.Array, float)):
                assert x == y, name
            else:
                np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-7, err_msg=name)
    assert xml.digest == ref.digest  # triangles, materials per triangle, emission, albedo
    # independent values (data/cornell/README.md)
    assert xml.num_triangles == 36 and xml.material_names == ("white", "green", "red")
    light = np.asarray(xml.emission).sum(1) > 0
    np.testing.assert_allclose(np.asarray(xml.emission)[light], [[18.387, 13.9873, 6.75357]] * 2, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(xml.normals)[light], [[0, -1, 0]] * 2, atol=1e-6)
    np.testing.assert_allclose(np.asarray(xml.albedo[1]), [0.105421, 0.37798, 0.076425], rtol=1e-6)
    cam = xml.camera
    np.testing.assert_allclose(np.asarray(cam.eye), [0, 0, 3.9], atol=1e-6)
    np.testing.assert_allclose(np.asarray(cam.forward), [0, 0, -1], atol=1e-7)
    np.testing.assert_allclose(np.asarray(cam.right), [1, 0, 0], atol=1e-7)
    assert (cam.width, cam.height) == (64, 64)
    assert cam.tan_x == pytest.approx(math.tan(math.radians(39.3077) / 2), rel=1e-9)
    assert (xml.max_depth, xml.rr_depth, xml.integrator, xml.sampler) == (-1, 5, "mis", "stratified")


def test_cornell_xml_loads_in_mitsuba():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    scene = mi.load_file(str(CORNELL / "cornell.xml"))
    assert len(scene.emitters()) == 1
    params = mi.traverse(scene.sensors()[0])
    assert params["x_fov"] == pytest.approx(39.3077, rel=1e-6)
    assert tuple(params["film.size"]) == (64, 64)
    lo, hi = np.array(scene.bbox().min), np.array(scene.bbox().max)
    np.testing.assert_allclose(lo, [-1, -1.01, -1], atol=1e-6)  # the large box dips 1 cm below the floor
    np.testing.assert_allclose(hi, [1, 1, 1], atol=1e-6)


# ----------------------------------------------------------------------------------------------
# transforms


def _to_world(tmp_path, steps: str, shape: str = "rectangle") -> np.ndarray:
    data, _ = _convert(tmp_path, f'<shape type="{shape}"><transform name="to_world">{steps}</transform></shape>',
                       shape=False)
    return np.array(data["meshes"][0]["to_world"])


def test_transform_steps_apply_in_document_order(tmp_path):
    # scale 2, then translate x by 1, then rotate 90 degrees about z: p -> Rz (2 p + x)
    m = _to_world(tmp_path, '<scale value="2"/><translate x="1"/><rotate z="1" angle="90"/>')
    expected = [[0, -2, 0, 0], [2, 0, 0, 1], [0, 0, 2, 0], [0, 0, 0, 1]]
    np.testing.assert_allclose(m, expected, atol=1e-12)
    m = _to_world(tmp_path, '<matrix value="1 0 0 5  0 1 0 6  0 0 1 7  0 0 0 1"/><scale x="2" y="3"/>')
    np.testing.assert_allclose(m, [[2, 0, 0, 10], [0, 3, 0, 18], [0, 0, 1, 7], [0, 0, 0, 1]], atol=1e-12)
    m = _to_world(tmp_path, '<rotate value="1, 0, 0" angle="90"/><translate value="0 0 2"/>')
    np.testing.assert_allclose(m, [[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 2], [0, 0, 0, 1]], atol=1e-12)
    # Mitsuba's lookat: columns left = up x dir, dir x left, dir, origin
    m = _to_world(tmp_path, '<lookat origin="1, 2, 3" target="1, 2, 2" up="0, 1, 0"/>')
    np.testing.assert_allclose(m, [[-1, 0, 0, 1], [0, 1, 0, 2], [0, 0, -1, 3], [0, 0, 0, 1]], atol=1e-12)


def test_sphere_center_and_radius_fold_into_to_world(tmp_path):
    body = ('<shape type="sphere"><point name="center" x="1" y="0" z="0"/><float name="radius" value="2"/>'
            '<transform name="to_world"><translate z="5"/><scale value="3"/></transform></shape>')
    data, notes = _convert(tmp_path, body, shape=False)
    mesh = data["meshes"][0]
    assert mesh["shape"] == "sphere"
    # to_world = scale(3) translate(0, 0, 5); then translate(center) scale(radius): x -> 3 (2 x + c) + (0, 0, 15)
    np.testing.assert_allclose(mesh["to_world"], [[6, 0, 0, 3], [0, 6, 0, 0], [0, 0, 6, 15], [0, 0, 0, 1]])
    assert any("icosphere" in n for n in notes)


def test_transformed_rectangle_builds_with_its_vertices_moved(tmp_path):
    body = ('<shape type="rectangle"><transform name="to_world"><rotate x="1" angle="-90"/>'
            '<translate y="-1"/></transform><emitter type="area"><rgb name="radiance" value="1, 2, 3"/>'
            "</emitter></shape>")
    path = _write(tmp_path, body, shape=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", JaxptWarning)  # the camera sees the rectangle edge-on
        scene = load_mitsuba_xml(path)
    v0 = np.asarray(scene.lights.v0)
    corners = np.concatenate([v0, v0 + np.asarray(scene.lights.e1), v0 + np.asarray(scene.lights.e2)])
    # rotating -90 degrees about x maps the rectangle's +z face to +y: the floor y = -1 seen from above
    np.testing.assert_allclose(np.unique(np.round(corners, 6), axis=0),
                               [[-1, -1, -1], [-1, -1, 1], [1, -1, -1], [1, -1, 1]], atol=1e-6)
    np.testing.assert_allclose(np.asarray(scene.normals), [[0, 1, 0]] * 2, atol=1e-6)
    np.testing.assert_allclose(np.asarray(scene.emission), [[1, 2, 3]] * 2)
    assert scene.material_names == ("default_emitter",)  # Mitsuba: an emitter without a BSDF is black
    np.testing.assert_array_equal(np.asarray(scene.albedo), [[0, 0, 0]])


# ----------------------------------------------------------------------------------------------
# cameras


def _camera(tmp_path, params: str, width: int, height: int, kind: str = "perspective") -> dict:
    body = (f'<sensor type="{kind}">{params}<film type="hdrfilm"><integer name="width" value="{width}"/>'
            f'<integer name="height" value="{height}"/><rfilter type="box"/></film></sensor>')
    data, _ = _convert(tmp_path, body, sensor=False)
    return data["camera"]


@pytest.mark.parametrize("axis, width, height, fov_axis, tan", [
    ("x", 40, 30, "x", math.tan(math.radians(25))),
    ("y", 40, 30, "y", math.tan(math.radians(25))),
    ("smaller", 40, 30, "y", math.tan(math.radians(25))),
    ("smaller", 30, 40, "x", math.tan(math.radians(25))),
    ("larger", 30, 40, "y", math.tan(math.radians(25))),
    ("diagonal", 30, 40, "x", math.tan(math.radians(25)) * 30 / 50),  # the diagonal is 50 pixels
])
def test_fov_axis_becomes_x_or_y(tmp_path, axis, width, height, fov_axis, tan):
    cam = _camera(tmp_path, f'<float name="fov" value="50"/><string name="fov_axis" value="{axis}"/>', width, height)
    assert cam["fov_axis"] == fov_axis
    assert math.tan(math.radians(cam["fov"]) / 2) == pytest.approx(tan, rel=1e-12)


def test_focal_length_and_thinlens(tmp_path):
    cam = _camera(tmp_path, '<float name="aperture_radius" value="0.05"/><float name="focus_distance" value="3"/>',
                  36, 24, kind="thinlens")
    # no fov: Mitsuba's default focal length 50 mm on 36 x 24 mm film: tan(fov_x / 2) = 18 / 50
    assert cam["fov_axis"] == "x" and math.tan(math.radians(cam["fov"]) / 2) == pytest.approx(0.36, rel=1e-12)
    assert (cam["aperture_radius"], cam["focus_distance"]) == (0.05, 3.0)
    assert cam["eye"] == [0, 0, 0] and cam["target"] == [0, 0, 1] and cam["up"] == [0, 1, 0]


def test_camera_frame_from_to_world(tmp_path):
    params = ('<float name="fov" value="30"/><transform name="to_world"><rotate y="1" angle="90"/>'
              '<translate x="1" y="2" z="3"/></transform>')
    cam = _camera(tmp_path, params, 8, 8)
    np.testing.assert_allclose(cam["eye"], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(cam["target"], [2, 2, 3], atol=1e-12)  # +z rotated about y by 90 degrees: +x
    np.testing.assert_allclose(cam["up"], [0, 1, 0], atol=1e-12)


def test_camera_rays_match_mitsuba(tmp_path):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    from jaxpt.camera import generate_rays, make_camera

    for fov, (w, h) in [('<float name="fov" value="50"/><string name="fov_axis" value="diagonal"/>', (30, 40)),
                        ('<float name="fov" value="50"/><string name="fov_axis" value="smaller"/>', (48, 32)),
                        ('<string name="focal_length" value="35mm"/>', (40, 30))]:
        body = (f'<sensor type="perspective">{fov}<transform name="to_world"><lookat origin="1, 2, 3" '
                'target="-0.5, 0.2, 0.1" up="0.1, 1, 0.2"/><translate x="0.3"/></transform><film type="hdrfilm">'
                f'<integer name="width" value="{w}"/><integer name="height" value="{h}"/><rfilter type="box"/>'
                "</film></sensor>")
        path = _write(tmp_path, body, sensor=False)
        c = mitsuba_xml_to_dict(path)[0]["camera"]
        cam = make_camera(c["eye"], c["target"], c["up"], c["fov"], w, h, fov_axis=c["fov_axis"])
        pixels = np.array([0, w - 1, (h - 1) * w, h * w - 1, 5 * w + 7])
        origin, direction = generate_rays(cam, jax.numpy.asarray(pixels, "int32"),
                                          jax.numpy.full((len(pixels), 5), 0.5, "float32"))
        sensor = mi.load_file(str(path)).sensors()[0]
        for k, p in enumerate(pixels):
            u, v = (p % w + 0.5) / w, (p // w + 0.5) / h
            ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(u, v), mi.Point2f(0.5, 0.5))
            d = np.array(ray.d)
            np.testing.assert_allclose(d, np.asarray(direction[k]), atol=1e-6)
            o = np.array(ray.o)  # Mitsuba starts the ray on the near plane
            np.testing.assert_allclose(o - np.dot(o - np.asarray(origin[k]), d) * d, origin[k], atol=1e-6)


def test_transforms_and_iors_match_mitsuba(tmp_path):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    steps = ('<lookat origin="1, 2, 3" target="0, 0, 0"/><rotate value="1, 1, 0" angle="30"/>'
             '<scale x="2" z="0.5"/><matrix value="1 0.2 0  0 1 0  0 0 1"/>')
    body = (f'<shape type="rectangle" id="r"><transform name="to_world">{steps}</transform></shape>'
            '<shape type="sphere" id="s"><point name="center" value="1, 0, 0"/><float name="radius" value="2"/>'
            '<transform name="to_world"><translate z="5"/><scale value="3"/></transform></shape>')
    path = _write(tmp_path, body, shape=False)
    meshes = mitsuba_xml_to_dict(path)[0]["meshes"]
    params = mi.traverse(mi.load_file(str(path)))
    for mesh, key in zip(meshes, ("r.to_world", "s.to_world"), strict=True):
        np.testing.assert_allclose(mesh["to_world"], np.array(params[key].matrix), atol=2e-6)
    for name, ior in IOR_TABLE.items():
        bsdf = mi.load_string(f'<scene version="3.0.0"><bsdf type="dielectric" id="b"><string name="int_ior" '
                              f'value="{name}"/><float name="ext_ior" value="1"/></bsdf></scene>')
        assert mi.traverse(bsdf)["b.eta"] == pytest.approx(ior, rel=1e-6), name


# ----------------------------------------------------------------------------------------------
# substitution, references, Mitsuba 0.6 names


def test_defaults_and_params(tmp_path):
    body = ('<default name="w" value="16"/><default name="kind" value="diffuse"/>'
            '<shape type="cube"><bsdf type="$kind" id="m"><rgb name="reflectance" value="$r"/></bsdf></shape>')
    path = _write(tmp_path, body)
    path.write_text(path.read_text().replace('name="width" value="8"', 'name="width" value="$w"'))
    data, _ = mitsuba_xml_to_dict(path, params={"r": "0.25"})
    assert data["camera"]["width"] == 16 and data["materials"]["m"]["albedo"] == [0.25] * 3
    data, notes = mitsuba_xml_to_dict(path, params={"r": "0.5", "w": "32", "unused": "1"})
    assert data["camera"]["width"] == 32 and data["materials"]["m"]["albedo"] == [0.5] * 3
    assert any("'unused'" in n and "not used" in n for n in notes)
    with pytest.raises(SceneError, match=rf"^{re.escape(str(path))}:\d+: <rgb name=\"reflectance\">: .*\$r"):
        mitsuba_xml_to_dict(path)  # $r has no default


def test_refs_and_materials(tmp_path):
    body = ('<bsdf type="diffuse" id="grey"><float name="reflectance" value="0.3"/></bsdf>'
            '<shape type="cube"><ref id="grey"/></shape><shape type="disk"><ref name="bsdf" id="grey"/></shape>'
            '<shape type="cube"><bsdf type="conductor"/></shape>')
    data, _ = _convert(tmp_path, body)
    path = tmp_path / "scene.xml"
    marker = 'type="conductor"'
    mirror = f"conductor_{_line_of(path, marker)}"
    assert data["materials"] == {"grey": {"type": "lambertian", "albedo": [0.3] * 3},
                                 mirror: {"type": "mirror", "albedo": [1.0] * 3},
                                 "default": {"type": "lambertian", "albedo": [0.5] * 3}}
    assert [m["material"] for m in data["meshes"]] == ["grey", "grey", mirror, "default"]


def test_unknown_id_and_ref_cycle(tmp_path):
    message, path = _error(tmp_path, '<shape type="cube"><ref id="nope"/></shape>')
    assert message.startswith(f"{path}:{_line_of(path, 'nope')}: <ref id=\"nope\">: unknown id 'nope'")
    body = ('<bsdf type="twosided" id="a"><ref id="b"/></bsdf>\n<bsdf type="twosided" id="b"><ref id="a"/></bsdf>\n'
            '<shape type="cube"><ref id="a"/></shape>')
    message, path = _error(tmp_path, body)
    line = _line_of(path, '<bsdf type="twosided" id="b">')
    assert message.startswith(f'{path}:{line}: <ref id="a">: '), message
    assert "reference cycle: a -> b -> a" in message
    message, path = _error(tmp_path, '<bsdf type="diffuse" id="x"/>\n<bsdf type="diffuse" id="x"/>')
    assert "duplicate id 'x'" in message


def test_mitsuba_06_names_are_upgraded(tmp_path):
    assert [snake_case(n) for n in ("toWorld", "intIOR", "maxDepth", "sampleCount", "fovAxis", "to_world")] == \
        ["to_world", "int_ior", "max_depth", "sample_count", "fov_axis", "to_world"]
    body = ('<integrator type="path"><integer name="maxDepth" value="7"/><integer name="rrDepth" value="3"/>'
            '</integrator><shape type="rectangle"><boolean name="flipNormals" value="true"/>'
            '<transform name="toWorld"><translate x="2"/></transform><bsdf type="dielectric" id="glass">'
            '<float name="intIOR" value="1.5"/><string name="extIOR" value="water"/>'
            '<srgb name="specularReflectance" value="0.5"/><srgb name="specularTransmittance" value="0.5"/>'
            "</bsdf></shape>")
    data, _ = _convert(tmp_path, body, version="0.6.0", shape=False)
    mesh = data["meshes"][0]
    assert mesh["flip_normals"] is True and mesh["to_world"][0][3] == 2
    glass = data["materials"]["glass"]
    assert glass["ior"] == pytest.approx(1.5 / 1.333, rel=1e-12)
    np.testing.assert_allclose(glass["albedo"], [0.21404114] * 3, rtol=1e-7)  # sRGB 0.5 in linear RGB
    assert (data["integrator"]["max_depth"], data["integrator"]["rr_depth"]) == (7, 3)
    # a Mitsuba 3 file with a 0.6 name: an error with the hint
    message, _ = _error(tmp_path, '<shape type="cube"><transform name="toWorld"><scale value="2"/></transform></shape>')
    assert "unsupported parameter 'toWorld'" in message and "'to_world'" in message


# ----------------------------------------------------------------------------------------------
# outputs checked at the dict level: environment, two_sided, flip_normals, BSDF mappings, settings


def test_environment_emitters(tmp_path):
    data, _ = _convert(tmp_path, '<emitter type="constant"><rgb name="radiance" value="0.1, 0.2, 0.3"/></emitter>')
    assert data["environment"] == {"type": "constant", "radiance": [0.1, 0.2, 0.3]}
    (tmp_path / "sky.exr").write_bytes(b"")  # only its existence is checked here
    body = ('<emitter type="envmap"><string name="filename" value="sky.exr"/><float name="scale" value="2"/>'
            '<transform name="to_world"><rotate y="1" angle="90"/></transform></emitter>')
    env = _convert(tmp_path, body)[0]["environment"]
    assert (env["type"], env["file"], env["scale"]) == ("envmap", "sky.exr", 2.0)
    np.testing.assert_allclose(env["to_world"], [[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]],
                               atol=1e-12)
    assert "environment" not in _convert(tmp_path, "")[0]


def test_delta_light_emitters_and_the_direct_integrator(tmp_path):
    """Mitsuba's defaults (intensity 1 at the origin, +z, cutoff 20 and beam 15 degrees) and its
    conventions: a point's to_world gives its position, a spot's and a directional's local +z
    their direction; ``direct`` is jaxpt's mis at depth 2. (Rendered against Mitsuba in
    tests/test_mitsuba_xml_real.py.)"""
    body = ('<emitter type="point" id="a"/>'
            '<emitter type="point"><transform name="to_world"><translate x="1" y="2" z="3"/></transform>'
            '<rgb name="intensity" value="5, 6, 7"/></emitter>'
            '<emitter type="spot"/>'
            '<emitter type="spot"><transform name="to_world"><lookat origin="0, 4, 0" target="0, 0, 0" up="1, 0, 0"/>'
            '</transform><float name="cutoff_angle" value="40"/></emitter>'
            '<emitter type="directional"><vector name="direction" x="0" y="-2" z="0"/></emitter>'
            '<emitter type="directional"><transform name="to_world"><rotate x="1" angle="90"/></transform>'
            '<rgb name="irradiance" value="2"/></emitter>'
            '<integrator type="direct"><integer name="emitter_samples" value="4"/></integrator>')
    data, notes = _convert(tmp_path, body)
    a, b, spot, aimed, sun, turned = data["lights"]
    assert a == {"type": "point", "name": "a", "intensity": [1.0] * 3, "position": [0.0, 0.0, 0.0]}
    assert b["position"] == [1.0, 2.0, 3.0] and b["intensity"] == [5.0, 6.0, 7.0]
    assert (spot["direction"], spot["position"], spot["cutoff_angle"], spot["beam_width"]) == \
        ([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], 20.0, 15.0)
    np.testing.assert_allclose(aimed["direction"], [0, -1, 0], atol=1e-12)
    assert aimed["position"] == [0.0, 4.0, 0.0] and aimed["beam_width"] == 30.0
    np.testing.assert_allclose(sun["direction"], [0, -1, 0]) and sun["irradiance"] == [1.0] * 3
    np.testing.assert_allclose(turned["direction"], [0, -1, 0], atol=1e-12)
    assert data["integrator"] == {"type": "mis", "max_depth": 2, "rr_depth": 5}
    assert any("direct integrator becomes jaxpt's 'mis' with max_depth 2" in n for n in notes)
    # emitter_samples 0 would leave the delta lights out of Mitsuba's image: said
    _, notes = _convert(tmp_path, '<integrator type="direct"><integer name="emitter_samples" value="0"/></integrator>')
    assert any("emitter_samples 0: Mitsuba's image lacks" in n for n in notes)
    both = ('<emitter type="point"><point name="position" value="0, 0, 0"/><transform name="to_world">'
            '<translate x="1"/></transform></emitter>')
    assert "position: give either position or to_world, not both" in _error(tmp_path, both)[0]
    assert "intensity: must be >= 0" in _error(tmp_path, '<emitter type="spot"><rgb name="intensity" value="-1"/>'
                                                        '</emitter>')[0]
    for spot, message in [('<float name="cutoff_angle" value="190"/>', "cutoff_angle: must be in (0, 180)"),
                          ('<float name="beam_width" value="25"/>', "beam_width: must be in [0, cutoff_angle 20]")]:
        assert message in _error(tmp_path, f'<emitter type="spot">{spot}</emitter>')[0]


def test_twosided_flip_normals_and_bsdfs(tmp_path):
    body = ('<shape type="cube"><boolean name="flip_normals" value="true"/><bsdf type="twosided" id="paper">'
            '<bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.4, 0.6"/></bsdf></bsdf></shape>'
            '<shape type="cube"><bsdf type="twosided" id="chrome"><bsdf type="conductor">'
            '<rgb name="specular_reflectance" value="0.9"/></bsdf></bsdf></shape>'
            '<shape type="cube"><bsdf type="roughconductor" id="brushed"><string name="distribution" value="ggx"/>'
            '<float name="alpha_u" value="0.3"/><float name="alpha_v" value="0.3"/>'
            '<string name="material" value="Au"/></bsdf></shape>'
            '<shape type="cube"><bsdf type="dielectric" id="glass"/></shape>')
    data, notes = _convert(tmp_path, body, shape=False)
    m = data["materials"]
    assert m["paper"] == {"type": "lambertian", "albedo": [0.2, 0.4, 0.6], "two_sided": True}
    assert m["chrome"] == {"type": "mirror", "albedo": [0.9] * 3, "two_sided": True}
    assert m["brushed"] == {"type": "ggx", "albedo": [1.0] * 3, "alpha": 0.3}
    assert m["glass"]["type"] == "dielectric" and m["glass"]["albedo"] == [1.0] * 3
    assert m["glass"]["ior"] == pytest.approx(1.5046 / 1.000277, rel=1e-12)  # Mitsuba's defaults bk7 / air
    assert data["meshes"][0]["flip_normals"] is True and "flip_normals" not in data["meshes"][1]
    assert any("Fresnel" in n and "'Au'" in n for n in notes)


def _mirrored_triangle(tmp_path, flip: bool) -> str:
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")  # front +z
    return ('<shape type="obj"><string name="filename" value="tri.obj"/><boolean name="face_normals" value="true"/>'
            f'<boolean name="flip_normals" value="{str(flip).lower()}"/>'
            '<transform name="to_world"><scale x="-1"/></transform></shape>')


def test_mirrored_mesh_toggles_flip_normals(tmp_path):
    # Mitsuba keeps the winding under a mirror (front -z here), jaxpt keeps the image of the front (+z)
    data, notes = _convert(tmp_path, _mirrored_triangle(tmp_path, False), shape=False)
    assert data["meshes"][0]["flip_normals"] is True and any("toggled" in n for n in notes)
    data, _ = _convert(tmp_path, _mirrored_triangle(tmp_path, True), shape=False)
    assert "flip_normals" not in data["meshes"][0]


def test_mirrored_mesh_front_side_matches_mitsuba(tmp_path):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    from jaxpt.transforms import apply

    for flip in (False, True):
        path = _write(tmp_path, _mirrored_triangle(tmp_path, flip), shape=False)
        mesh = mitsuba_xml_to_dict(path)[0]["meshes"][0]
        triangle = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
        v, f = apply(np.array(mesh["to_world"]), triangle, np.array([[0, 1, 2]]))
        t = v[f[0]]
        front = np.cross(t[1] - t[0], t[2] - t[0]) * (-1 if mesh.get("flip_normals") else 1)  # jaxpt's front
        hit = mi.load_file(str(path)).ray_intersect(mi.Ray3f(mi.Point3f(-0.2, 0.2, 1), mi.Vector3f(0, 0, -1)))
        np.testing.assert_allclose(np.array(hit.sh_frame.n), front / np.linalg.norm(front), atol=1e-6)


def test_settings(tmp_path):
    body = ('<integrator type="path"><integer name="max_depth" value="4"/></integrator>'
            '<shape type="obj"><string name="filename" value="m.obj"/></shape>')
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    path = _write(tmp_path, body)
    path.write_text(path.read_text().replace("<film", '<sampler type="multijitter"/><film'))
    data, notes = mitsuba_xml_to_dict(path)
    assert data["integrator"] == {"type": "mis", "max_depth": 4, "rr_depth": 5, "sampler": "stratified"}
    assert data["meshes"][0]["file"] == "m.obj"
    assert any("face normals" in n for n in notes) and any("'multijitter'" in n for n in notes)
    path.write_text(path.read_text().replace('"multijitter"', '"independent"'))
    assert mitsuba_xml_to_dict(path)[0]["integrator"]["sampler"] == "independent"


# ----------------------------------------------------------------------------------------------
# unsupported pieces: one documented message each, and a note with lenient=True

UNSUPPORTED = [
    *[(f'<shape type="cube"><bsdf type="{t}"/></shape>', f'type="{t}"',
       f"unsupported BSDF '{t}'; supported: diffuse, twosided, conductor, roughconductor, dielectric")
      for t in ("plastic", "thindielectric", "roughdielectric", "principled", "blendbsdf", "mask")],
    (('<shape type="cube"><bsdf type="diffuse"><texture type="checkerboard" name="reflectance"/>'
      '</bsdf></shape>'), 'type="checkerboard"', "'checkerboard' texture: only 'bitmap' textures are supported"),
    (('<shape type="cube"><bsdf type="diffuse"><texture type="bitmap" name="reflectance">'
      '<string name="filename" value="wood.png"/><string name="wrap_mode" value="mirror"/></texture></bsdf>'
      '</shape>'), "wrap_mode", "wrap_mode 'mirror' is not supported (repeat, clamp)"),
    ('<shape type="cube"><bsdf type="roughconductor"/></shape>', "roughconductor", "Mitsuba's default is beckmann"),
    (('<shape type="cube"><bsdf type="roughconductor"><string name="distribution" value="ggx"/>'
      '<float name="alpha_u" value="0.1"/><float name="alpha_v" value="0.2"/></bsdf></shape>'), "roughconductor",
     "anisotropic roughness"),
    ('<shape type="cube"><bsdf type="dielectric"><rgb name="specular_reflectance" value="0.5"/></bsdf></shape>',
     "dielectric", "specular_reflectance [0.5, 0.5, 0.5] != specular_transmittance"),
    ('<shape type="cube"><bsdf type="twosided"><bsdf type="diffuse"/>\n<bsdf type="conductor"/></bsdf></shape>',
     'type="conductor"', "different BSDFs on the front and back"),
    ('<shape type="cube"><bsdf type="diffuse"><float name="roughness" value="0.1"/></bsdf></shape>', "roughness",
     "unsupported parameter 'roughness' of <bsdf type=\"diffuse\">"),
    ('<shape type="bsplinecurve"/>', "bsplinecurve", "unsupported shape 'bsplinecurve'"),
    ('<shape type="sphere"><transform name="to_world"><scale x="2"/></transform></shape>', 'type="sphere"',
     "must not scale non-uniformly"),
    *[(f'<emitter type="{t}"/>', f'type="{t}"', f"unsupported emitter '{t}'") for t in ("projector", "sunsky")],
    ('<emitter type="constant"/>\n<emitter type="envmap"/>', 'type="envmap"', "a second environment emitter"),
    ('<sensor type="orthographic"/>', "orthographic", "unsupported sensor 'orthographic'"),
    ('<integrator type="volpathmis"/>', "volpathmis", "unsupported integrator 'volpathmis'"),
    ('<phase type="hg"/>', "phase", "<phase> at the top level is not supported"),
    ('<shape type="cube"><bsdf type="null"/><medium type="homogeneous" name="exterior"/></shape>', "exterior",
     'a shape\'s medium must be name="interior"'),
    ('<shape type="cube"><bsdf type="null"/><medium type="heterogeneous" name="interior"/></shape>', "heterogeneous",
     "unsupported medium 'heterogeneous'"),
]
SENSOR_PIECES = [
    ('<film type="ldrfilm"/>', "ldrfilm", "unsupported film 'ldrfilm'"),
    ('<film type="hdrfilm"><rfilter type="mitchell"/></film>', "mitchell",
     "unsupported reconstruction filter 'mitchell'; supported: box, tent, gaussian"),
    ('<film type="hdrfilm"><integer name="crop_width" value="4"/><rfilter type="box"/></film>', "crop_width",
     "cropped films are not supported"),
    ('<float name="principal_point_offset_x" value="0.1"/>', "principal_point", "off-centre principal point"),
]


def _sensor_with(piece: str) -> str:
    return f'<sensor type="perspective"><float name="fov" value="40"/>\n{piece}\n</sensor>'


@pytest.mark.parametrize("body, marker, message", UNSUPPORTED + [(_sensor_with(p), m, t) for p, m, t in SENSOR_PIECES])
def test_unsupported_pieces_have_their_message_and_become_notes_when_lenient(tmp_path, body, marker, message):
    # a second, valid sensor after the piece, so that the scene stays usable once the piece is dropped
    path = _write(tmp_path, body.replace("\n", "\n\n"), sensor="<sensor" not in body)
    (tmp_path / "wood.png").write_bytes(b"")  # a texture file that the importer finds (it does not read it)
    if "<sensor" in body:
        path.write_text(path.read_text().replace("</scene>", SENSOR + "\n</scene>"))
    line = _line_of(path, marker)
    with pytest.raises(SceneError) as info:
        mitsuba_xml_to_dict(path)
    text = str(info.value)
    assert text.startswith(f"{path}:{line}: <"), text
    assert message in text and text.endswith("(use --lenient to drop it)") and "\n" not in text, text
    data, notes = mitsuba_xml_to_dict(path, lenient=True)
    assert any(n.startswith(f"{path}:{line}: ") and message in n for n in notes), notes
    assert data["meshes"] or "serialized" in body


def test_lenient_notes_are_warnings(tmp_path):
    path = _write(tmp_path, '<shape type="cube"><bsdf type="plastic"/><emitter type="area"/></shape>')
    with pytest.warns(JaxptWarning, match="unsupported BSDF 'plastic'.*: dropped; the shape gets Mitsuba's default"):
        scene = load_mitsuba_xml(path, lenient=True)
    assert "default_emitter" in scene.material_names  # the dropped BSDF: Mitsuba's default for an emitter


def test_focus_distance_on_a_pinhole_camera_is_accepted_with_a_note(tmp_path):
    """Mitsuba's tutorial cbox.xml sets focus_distance on a perspective sensor: it changes nothing
    there, so the file loads by default (not only with --lenient), the camera is the same as
    without it, and one note says it is unused."""
    path = _write(tmp_path, "")
    data, notes = mitsuba_xml_to_dict(path)
    with_focus = path.read_text().replace('<float name="fov" value="40"/>',
                                          '<float name="fov" value="40"/><float name="focus_distance" value="6"/>')
    path.write_text(with_focus)
    data2, notes2 = mitsuba_xml_to_dict(path)
    assert data2["camera"] == data["camera"]
    line = _line_of(path, "focus_distance")
    focus = [n for n in notes2 if "focus_distance" in n]
    assert len(notes2) == len(notes) + 1
    assert len(focus) == 1 and focus[0].startswith(f"{path}:{line}: ") and "no effect on a pinhole" in focus[0]


def test_a_note_repeated_on_many_elements_is_one_line_with_a_count(tmp_path):
    """Eight cubes with the same dropped BSDF: one note naming the first, the count and the other
    lines (the first five); a different note stays its own line."""
    cubes = "\n".join(f'<shape type="cube" id="c{i}"><bsdf type="plastic"/></shape>' for i in range(8))
    path = _write(tmp_path, cubes + '\n<shape type="cube"><bsdf type="roughplastic"/></shape>')
    lines = [i for i, text in enumerate(path.read_text().splitlines(), 1) if 'type="plastic"' in text]
    assert len(lines) == 8
    _, notes = mitsuba_xml_to_dict(path, lenient=True)
    plastic = [n for n in notes if "'plastic'" in n]
    assert len(plastic) == 1, notes
    others = ", ".join(str(n) for n in lines[1:6])
    assert plastic[0].startswith(f"{path}:{lines[0]}: <bsdf type=\"plastic\">: unsupported BSDF 'plastic'"), plastic
    assert plastic[0].endswith(f"(8 times; also at {others}, ...)"), plastic
    assert sum("'roughplastic'" in n for n in notes) == 1 and len(notes) == 2, notes


# ----------------------------------------------------------------------------------------------
# bad input: one clear line naming the file and the element


@pytest.mark.parametrize("body, marker, message", [
    ('<shape type="cube">\n<float name="x" value="1">\n</shape>', "</shape>", "malformed XML: mismatched tag"),
    ('<shape type="cube"><transform name="to_world">\n<scale x="0"/></transform></shape>', '"cube"><transform',
     "the matrix is singular"),
    ('<shape type="obj">\n<string name="filename" value="missing.obj"/></shape>', "missing.obj",
     "mesh file not found"),
    ('<shape type="cube"><bsdf type="diffuse">\n<rgb name="reflectance" value="1.5"/></bsdf></shape>', "1.5",
     "reflectance: must be in [0, 1]"),
    ('<shape type="cube"><bsdf type="diffuse">\n<rgb name="reflectance" value="0.1 0.2"/></bsdf></shape>', "0.2",
     "expected 1 or 3 numbers"),
    ('<shape type="cube"><bsdf type="dielectric">\n<string name="int_ior" value="glas"/></bsdf></shape>', "glas",
     "unknown IOR name 'glas'"),
    ('<shape type="cube"><bsdf type="conductor">\n<string name="material" value="Gold"/></bsdf></shape>', "Gold",
     "unknown conductor material 'Gold'"),
    ('<integrator type="path">\n<integer name="max_depth" value="2.5"/></integrator>', "2.5", "expected an integer"),
    ('<integrator type="path"/>\n<integrator type="path"/>', 'path"/>', "only one integrator"),
    ('<shape type="cube"><bsdf type="diffuse">\n<float name="reflectance" value="nan"/></bsdf></shape>', "nan",
     "must be finite"),
    ('<shape type="cube"><bsdf type="twosided">\n<bsdf type="dielectric"/></bsdf></shape>', "twosided",
     "only BSDFs without transmission"),
    ('<emitter type="area"/>', "area", "must be nested inside the <shape>"),
    ('<shape type="cube"><unknown/></shape>', "unknown", "unknown element <unknown>"),
])
def test_bad_input_is_one_clear_line(tmp_path, body, marker, message):
    message_, path = _error(tmp_path, body)
    line = _line_of(path, marker) if marker != 'path"/>' else _line_of(path, "<integrator") + 1
    assert message_.startswith(f"{path}:{line}: "), message_
    assert message in message_, message_


@pytest.mark.parametrize("steps, message", [
    ('<scale x="-1"/>', "mirrors the image"),
    ('<scale value="2"/>', "scales or shears"),
])
def test_bad_camera_transforms(tmp_path, steps, message):
    body = (f'<sensor type="perspective"><float name="fov" value="40"/>\n<transform name="to_world">{steps}'
            "</transform></sensor>")
    text, path = _error(tmp_path, body, sensor=False)
    assert text.startswith(f"{path}:{_line_of(path, 'to_world')}: <transform name=\"to_world\">: ") and message in text


def test_scene_level_errors(tmp_path):
    path = tmp_path / "scene.xml"
    for text, message in [("<scene>" + SENSOR + SHAPE + "</scene>", "missing attribute version"),
                          ('<world version="3.0.0"/>', "the root element must be <scene"),
                          (f'<scene version="3.0.0">{SENSOR}</scene>', "no shapes"),
                          (f'<scene version="3.0.0">{SHAPE}</scene>', "no usable <sensor>"),
                          ('<scene version="3.0.0">' + SENSOR + SHAPE + '<sensor type="thinlens"/></scene>',
                           "aperture_radius")]:
        path.write_text(text)
        with pytest.raises(SceneError, match=re.escape(message)) as info:
            mitsuba_xml_to_dict(path)
        line = _line_of(path, "thinlens") if "thinlens" in text else 1
        assert str(info.value).startswith(f"{path}:{line}: <"), info.value
    with pytest.raises(SceneError, match="scene file not found"):
        mitsuba_xml_to_dict(tmp_path / "none.xml")


def test_unreadable_mesh_names_the_xml_element(tmp_path):
    shutil.copy(CORNELL / "floor.obj", tmp_path / "floor.obj")
    (tmp_path / "broken.obj").write_text("# no geometry\n")
    body = ('<shape type="obj"><string name="filename" value="floor.obj"/></shape>\n'
            '<shape type="obj"><string name="filename" value="broken.obj"/></shape>')
    path = _write(tmp_path, body, shape=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", JaxptWarning)
        with pytest.raises(SceneError) as info:
            load_mitsuba_xml(path)
    text = str(info.value)
    assert "meshes[1]" in text and text.endswith(f'(from {path}:{_line_of(path, "broken.obj")}: <shape type="obj">)')
