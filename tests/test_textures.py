"""Albedo textures: bilinear lookups against a numpy reference, sRGB decoding, texture coordinates
from OBJ / PLY / glTF / rectangle, the textured Cornell box against Mitsuba 3, exact texel
gradients (forward mode, central differences with common random numbers, plain autodiff, the
dot-product test), zero texels, and bad input."""

from __future__ import annotations

import json
import shutil
import struct
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.errors import SceneError
from jaxpt.formats.gltf import load_gltf
from jaxpt.formats.mitsuba_xml import mitsuba_xml_to_dict
from jaxpt.mesh_io import read_mesh_uv
from jaxpt.scene import scene_from_dict
from jaxpt.testing import compare_images
from jaxpt.textures import WRAP_MODES, Texture, load_texture, lookup, pack_textures, texel_reads

ROOT = Path(__file__).resolve().parents[1]
TEXTURED = ROOT / "data" / "textured"


def _textured(width: int = 8, **settings):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jaxpt.JaxptWarning)
        scene = jaxpt.load_scene(TEXTURED / "textured.xml")
    return scene.with_settings(width=width, height=width, **settings)


# ----------------------------------------------------------------------------------------------
# lookups


def _bilinear_reference(image: np.ndarray, u: float, v: float, wrap: str) -> np.ndarray:
    """Mitsuba's bitmap lookup written out per point: texel centres at (i + 1/2) / W."""
    h, w = image.shape[:2]
    x, y = u * w - 0.5, v * h - 0.5
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - x0, y - y0

    def texel(i, j):
        if wrap == "repeat":
            i, j = i % w, j % h
        else:
            i, j = min(max(i, 0), w - 1), min(max(j, 0), h - 1)
        return image[j, i].astype(np.float64)

    return ((1 - fx) * (1 - fy) * texel(x0, y0) + fx * (1 - fy) * texel(x0 + 1, y0)
            + (1 - fx) * fy * texel(x0, y0 + 1) + fx * fy * texel(x0 + 1, y0 + 1))


@pytest.mark.parametrize("wrap", WRAP_MODES)
def test_bilinear_lookup_matches_a_per_point_reference(wrap):
    rng = np.random.default_rng(3)
    image = rng.random((5, 7, 3)).astype(np.float32)
    constant = np.array([[0.2, 0.4, 0.6], [0.0, 0.0, 0.0]], np.float32)  # the (M, 3) albedos; row 1 unused
    texels, mat_texture, _ = pack_textures([None, Texture(image, wrap)])
    uv = rng.uniform(-1.7, 2.6, (400, 2)).astype(np.float32)
    uv[:8] = [[0, 0], [1, 1], [0.5, 0.5], [1 / 14, 1 / 10], [0.999, 0.001], [-0.25, 1.3], [2.0, -1.0], [0.3, 1.0]]
    material = jnp.ones((len(uv),), jnp.int32)
    got = lookup(jnp.asarray(constant), jnp.asarray(texels), texel_reads(jnp.asarray(mat_texture), material,
                                                                         jnp.asarray(uv)))
    want = np.array([_bilinear_reference(image, u, v, wrap) for u, v in uv])
    np.testing.assert_allclose(np.asarray(got), want, rtol=0, atol=2e-6)
    # a constant material reads its own row with weight exactly 1, wherever it is hit
    reads = texel_reads(jnp.asarray(mat_texture), jnp.zeros((len(uv),), jnp.int32), jnp.asarray(uv))
    assert np.all(np.asarray(lookup(jnp.asarray(constant), jnp.asarray(texels), reads)) == constant[0])


def test_lookup_at_texel_centres_returns_the_texel_exactly():
    image = np.random.default_rng(1).random((4, 6, 3)).astype(np.float32)
    image[0, 0], image[1, 2] = 0.0, 1.0  # zero and one texels come back exactly
    texels, mat_texture, _ = pack_textures([Texture(image, "clamp")])
    j, i = np.mgrid[0:4, 0:6]
    uv = np.stack([(i.ravel() + 0.5) / 6, (j.ravel() + 0.5) / 4], axis=1).astype(np.float32)
    got = lookup(jnp.zeros((1, 3)), jnp.asarray(texels),
                 texel_reads(jnp.asarray(mat_texture), jnp.zeros((24,), jnp.int32), jnp.asarray(uv)))
    np.testing.assert_allclose(np.asarray(got), image.reshape(-1, 3), rtol=0, atol=1e-7)
    assert np.asarray(got)[0].tolist() == [0.0, 0.0, 0.0] and np.asarray(got)[8].tolist() == [1.0, 1.0, 1.0]


def test_png_textures_are_srgb_decoded_unless_raw(tmp_path):
    from PIL import Image

    levels = np.array([[[0, 10, 128], [200, 255, 64]]], np.uint8)
    Image.fromarray(levels, "RGB").save(tmp_path / "t.png")
    c = levels / 255.0
    srgb = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)  # IEC 61966-2-1
    np.testing.assert_allclose(load_texture(tmp_path / "t.png"), srgb, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(load_texture(tmp_path / "t.png", raw=True), c, rtol=1e-6)
    np.save(tmp_path / "t.npy", srgb.astype(np.float32))  # .npy (like EXR) is linear as stored
    np.testing.assert_array_equal(load_texture(tmp_path / "t.npy"), srgb.astype(np.float32))


# ----------------------------------------------------------------------------------------------
# texture coordinates


def test_uv_of_obj_and_ply_follow_mitsubas_loaders():
    # OBJ: Mitsuba flips vt's v (surface v = 1 - vt.v); PLY: u, v as stored
    uv = read_mesh_uv(TEXTURED / "floor_uv.obj")[2]
    np.testing.assert_allclose(uv, [[-0.5, 1.5], [1.5, 1.5], [1.5, -0.5], [-0.5, -0.5]])
    uv = read_mesh_uv(TEXTURED / "ceiling_uv.ply")[2]
    np.testing.assert_allclose(uv, [[0.1, 0.0], [0.9, 0.2], [1.0, 1.0], [0.0, 0.8]], atol=1e-7)
    assert read_mesh_uv(ROOT / "data" / "cornell" / "floor.obj")[2] is None


def _glb_texcoords(path: Path) -> np.ndarray:
    """TEXCOORD_0 of the first primitive of a .glb, decoded here from its JSON and binary chunks."""
    data = path.read_bytes()
    json_len = struct.unpack_from("<I", data, 12)[0]
    header = json.loads(data[20:20 + json_len])
    binary = data[20 + json_len + 8:]
    acc = header["accessors"][header["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"]]
    view = header["bufferViews"][acc["bufferView"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.frombuffer(binary, np.float32, acc["count"] * 2, start).reshape(-1, 2)


def test_uv_of_gltf_is_its_texcoord_0(tmp_path):
    import trimesh

    mesh = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False,
                           visual=trimesh.visual.TextureVisuals(uv=[[0.1, 0.2], [0.7, 0.3], [0.4, 0.9]]))
    mesh.export(tmp_path / "t.glb")
    stored = _glb_texcoords(tmp_path / "t.glb")
    # glTF's uv origin is the image's top-left corner, as Mitsuba's surface uv: used as stored
    np.testing.assert_allclose(read_mesh_uv(tmp_path / "t.glb")[2], stored, atol=1e-6)


def test_rectangle_uv_and_mesh_without_uv_error():
    scene = _textured()
    back = scene.material_names.index("back")
    tri = int(np.flatnonzero(np.asarray(scene.tri_material) == back)[0])
    # the rectangle [-1, 1]^2 at z = -1: uv = ((x + 1) / 2, (y + 1) / 2) at its corners
    np.testing.assert_allclose(np.asarray(scene.tri_uv[tri]), [[0, 0], [1, 0], [1, 1]])
    data, _ = mitsuba_xml_to_dict(TEXTURED / "textured.xml")
    data["meshes"][4]["material"] = "back"  # the green wall's OBJ has no vt
    with pytest.raises(SceneError, match=r"meshes\[4\] \(\.\./cornell/green-wall\.obj\) has no texture coordinates"):
        scene_from_dict(data, TEXTURED, "t.json")
    data, _ = mitsuba_xml_to_dict(TEXTURED / "textured.xml")
    data["meshes"][3]["flip_tex_coords"] = True  # the rectangle
    with pytest.raises(SceneError, match=r"meshes\[3\]\.flip_tex_coords: applies to mesh files only"):
        scene_from_dict(data, TEXTURED, "t.json")
    data["meshes"][3].pop("flip_tex_coords")
    data["meshes"][1]["flip_tex_coords"] = "yes"  # the floor's OBJ
    with pytest.raises(SceneError, match=r"meshes\[1\]\.flip_tex_coords: expected true or false"):
        scene_from_dict(data, TEXTURED, "t.json")


# ----------------------------------------------------------------------------------------------
# rendering


def test_uniform_texture_renders_as_its_constant(cornell):
    data = json.loads((ROOT / "data" / "cornell" / "scene.json").read_text())
    for m in data["meshes"]:
        if m.get("file") == "back.obj":
            m.update(shape="rectangle", to_world=[{"translate": [0, 0, -1]}], material="back")
            del m["file"]
    data["camera"].update(width=12, height=12)
    const = dict(data, materials={**data["materials"], "back": [0.3, 0.5, 0.7]})
    tex = dict(data, materials={**data["materials"], "back": {"albedo": np.full((3, 5, 3), [0.3, 0.5, 0.7])}})
    a = jaxpt.render(scene_from_dict(const, ROOT / "data" / "cornell", "c"), 8, 4, progress=False)
    b = jaxpt.render(scene_from_dict(tex, ROOT / "data" / "cornell", "t"), 8, 4, progress=False)
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=2e-5, atol=1e-7)


@pytest.mark.slow
def test_textured_cornell_matches_mitsuba():
    # data/textured/textured_32_*.npy: Mitsuba 3.9.1, 64 x 1024 spp (experiments/make_textured_reference.py).
    # The back wall (rectangle, clamp), floor (OBJ vt, repeat) and ceiling (PLY u, v, raw) are
    # textured; each wrong convention (an unflipped OBJ v, a flipped PLY v, repeat for clamp,
    # sRGB for raw) was measured to fail this comparison with p < 1e-13 at 256 spp.
    scene = _textured(32)
    ref_mean, ref_se = np.load(TEXTURED / "textured_32_mean.npy"), np.load(TEXTURED / "textured_32_stderr.npy")
    result = jaxpt.render(scene, 512, 2027, batches=32, return_stderr=True, progress=False)
    report = compare_images(np.asarray(result.image), np.asarray(result.stderr), ref_mean, ref_se, alpha=1e-3,
                            a_dof=31, b_dof=63)
    # the verdict is on 8x8 pixel blocks and channels: pixels on the box's front edges (rows 0-1,
    # slivers of geometry) have 16-sample batch means far from normal, so no per-pixel count here
    # (at 32 samples per batch, 1024 spp, |z| > 4 fell to 0.03 %, the t_31 rate)
    assert report.consistent, str(report)
    assert np.all(np.abs(report.channel_z) < 4), str(report)
    # sharp enough: a 2.5 % error of a channel's mean would show at 4 standard errors
    assert np.all(report.channel_rel_stderr < 0.006), str(report)


# ----------------------------------------------------------------------------------------------
# gradients w.r.t. texels


def _weights(scene, seed=0):
    h, w = scene.camera.height, scene.camera.width
    return jnp.asarray(np.random.default_rng(seed).random((h, w, 3)), jnp.float32)


def test_texel_gradients_adjoint_forward_and_dot_product():
    # the path-replay adjoint (reverse) against forward mode on the same paths: <g, t> = d/de <v, I(x + e t)>
    scene = _textured(8)
    v = _weights(scene)
    spp, seed = 8, 3

    def f(texels, mode):
        return jnp.sum(v * jaxpt.render(scene.with_texels(texels), spp, seed, grad_mode=mode, progress=False))

    g = jax.grad(lambda t: f(t, "adjoint"))(scene.texels)
    rng = np.random.default_rng(5)
    for _ in range(3):
        t = jnp.asarray(rng.normal(size=scene.texels.shape), jnp.float32)
        _, jv = jax.jvp(lambda x: f(x, "forward"), (scene.texels,), (t,))
        assert abs(float(jnp.sum(g * t)) - float(jv)) <= 1e-4 * abs(float(jv)) + 1e-6
    # every texture got gradient, including the clamped back wall's edge texels
    per = jaxpt.param_gradient_batches(scene, v, spp, seed, progress=False)
    assert per["back.albedo"].shape[1:] == (12, 16, 3) and per["white.albedo"].shape[1:] == (3,)
    np.testing.assert_allclose(np.asarray(per["floor.albedo"].mean(0)).reshape(-1, 3),
                               np.asarray(g[192:384]), rtol=1e-5, atol=1e-7)
    assert np.count_nonzero(np.asarray(per["back.albedo"]).sum(0)) > 0.9 * 12 * 16 * 3


def test_texel_gradients_against_central_differences_with_common_random_numbers():
    # no roulette and depth 3: for fixed random numbers the image is a quadratic in any one texel,
    # so central differences are exact up to float rounding
    scene = _textured(8, max_depth=3, rr_depth=50)
    v = _weights(scene, 1)
    spp, seed = 4, 9
    render = lambda s: jnp.sum(v * jaxpt.render(s, spp, seed, progress=False))
    g = jax.grad(lambda t: render(scene.with_texels(t)))(scene.texels)
    g_np = np.abs(np.asarray(g)).max(axis=1)
    h = 0.1
    for row in np.argsort(g_np)[-3:]:  # the texels that matter most
        for c in range(3):
            plus = float(render(scene.with_texels(scene.texels.at[row, c].add(h))))
            minus = float(render(scene.with_texels(scene.texels.at[row, c].add(-h))))
            fd = (plus - minus) / (2 * h)
            # float32 rounding of the two image sums (~ 1e-6 relative each), amplified by 1 / (2 h)
            rounding = 2e-6 * (abs(plus) + abs(minus)) / (2 * h)
            assert abs(fd - float(g[row, c])) <= 1e-4 * abs(fd) + rounding, (row, c, fd, float(g[row, c]))


def test_texel_gradients_path_replay_equals_plain_autodiff_with_zero_texels():
    scene = _textured(6, max_depth=4)
    texels = np.asarray(scene.texels).copy()
    texels[::3] = 0.0  # exact zeros: the adjoint's zero-albedo channel must keep them exact
    texels[1::7] = 1.0
    scene = scene.with_texels(texels)
    v = _weights(scene, 2)

    def f(t, mode):
        img = jaxpt.render(scene.with_texels(t), 4, 1, grad_mode=mode, naive_steps=4, progress=False)
        return jnp.sum(v * img)

    g_adj = np.asarray(jax.grad(lambda t: f(t, "adjoint"))(scene.texels))
    g_naive = np.asarray(jax.grad(lambda t: f(t, "naive"))(scene.texels))
    assert np.all(np.isfinite(g_adj))
    np.testing.assert_allclose(g_adj, g_naive, rtol=2e-4, atol=2e-6)
    assert np.count_nonzero(g_adj[::3]) > 0  # zero texels do get gradients


def test_params_round_trip_and_shapes():
    scene = _textured(4)
    p = scene.params()
    assert p["back.albedo"].shape == (12, 16, 3) and p["red.albedo"].shape == (3,)
    q = {"back.albedo": p["back.albedo"] * 0.5, "red.albedo": jnp.array([0.1, 0.2, 0.3])}
    s2 = scene.with_params(q)
    np.testing.assert_allclose(np.asarray(s2.params()["back.albedo"]), np.asarray(p["back.albedo"]) * 0.5)
    np.testing.assert_allclose(np.asarray(s2.params()["red.albedo"]), [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(np.asarray(s2.params()["floor.albedo"]), np.asarray(p["floor.albedo"]))
    with pytest.raises(SceneError, match="unknown parameter 'back.emission'"):
        scene.with_params({"back.emission": 1.0})
    with pytest.raises(SceneError, match=r"expected shape \(12, 16, 3\)"):
        scene.with_params({"back.albedo": jnp.zeros((4, 4, 3))})


# ----------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("albedo, match", [
    ({"texture": "missing.png"}, r"materials\.back\.albedo\.texture: texture file not found: .*missing\.png"),
    ({"texture": "floor_uv.obj"}, r"unknown texture format '\.obj'"),
    ({"texture": "texture.png", "wrap": "mirror"}, r"materials\.back\.albedo\.wrap: unknown wrap mode 'mirror'"),
    ({"texture": "texture.png", "filter": 1}, r"unknown key\(s\) 'filter'"),
    ({"texture": "texture.png", "raw": "yes"}, r"albedo\.raw: expected true or false"),
    (np.zeros((0, 4, 3)), r"the texture image is empty"),
    (np.full((2, 2, 3), np.nan), r"4 texel\(s\) are not finite"),
    (np.full((2, 2, 3), 1.5), r"albedo texels must lie in \[0, 1\]"),
])
def test_bad_textures_raise_one_line_errors(albedo, match):
    data, _ = mitsuba_xml_to_dict(TEXTURED / "textured.xml")
    data["materials"]["back"] = {"albedo": albedo}
    with pytest.raises(SceneError, match=match) as err:
        scene_from_dict(data, TEXTURED, "t.json")
    assert "\n" not in str(err.value) and str(err.value).startswith("t.json: ")


def test_unreadable_texture_files(tmp_path):
    from PIL import Image

    (tmp_path / "broken.png").write_bytes(b"not a png")
    Image.fromarray(np.full((2, 3), 40000, np.uint16)).save(tmp_path / "deep.png")  # 16 bits: not sRGB 8-bit
    for name, match in (("broken.png", r"cannot read texture .*broken\.png"),
                        ("deep.png", r"deep\.png: image mode 'I;16' \(not 8 bits per channel\) is not supported")):
        with pytest.raises(SceneError, match=match):
            jaxpt.build_scene([jaxpt.MeshSpec(*_quad(), "m", (1, 1, 1), uv=_quad()[0][:, :2])],
                              {"m": {"albedo": {"texture": str(tmp_path / name)}}},
                              jaxpt.CameraSpec((0, 0, 3), (0, 0, 0)))


def _quad():
    return np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float), np.array([[0, 1, 2], [0, 2, 3]])


def _textured_triangle_glb(path: Path, levels: np.ndarray, material, sampler: dict | None = None):
    """Write a GLB of one triangle with TEXCOORD_0 (``TRI_UV``) and a camera; ``material(g, tex)``
    returns the material index given the ``Gltf`` builder and the PNG texture of ``levels``."""
    import io

    from PIL import Image

    from .test_gltf import Gltf

    png = io.BytesIO()
    Image.fromarray(levels, "RGB").save(png, format="PNG")
    g = Gltf()
    tex = g.texture(png.getvalue())
    if sampler is not None:
        g.h["samplers"] = [sampler]
        g.h["textures"][tex]["sampler"] = 0
    prim = g.primitive([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [0, 1, 2], material=material(g, tex))
    prim["attributes"]["TEXCOORD_0"] = g.accessor(TRI_UV, 5126, "VEC2")
    g.node(mesh=g.mesh(prim), translation=[0, 0, -3])
    g.node(camera=g.camera())
    g.write(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jaxpt.JaxptWarning)
        return load_gltf(path, width=4, height=4)


TRI_UV = np.array([[0.1, 0.2], [0.7, 0.3], [0.4, 0.9]], np.float32)


def test_gltf_base_color_texture_becomes_a_bitmap_albedo(tmp_path):
    levels = np.random.default_rng(4).integers(0, 256, (3, 4, 3)).astype(np.uint8)
    scene = _textured_triangle_glb(
        tmp_path / "t.glb", levels,
        lambda g, tex: g.material(name="tex", pbrMetallicRoughness={
            "baseColorTexture": {"index": tex}, "metallicFactor": 0.0, "baseColorFactor": [1.0, 0.5, 1.0, 1.0]},
            emissiveFactor=[1.0, 1.0, 1.0]),
        sampler={"wrapS": 33071, "wrapT": 33071})  # CLAMP_TO_EDGE
    (slot,) = [s for s in scene.textures if s is not None]
    assert (slot.height, slot.width, slot.wrap) == (3, 4, "clamp")
    c = levels / 255.0
    srgb = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4) * [1.0, 0.5, 1.0]
    np.testing.assert_allclose(np.asarray(scene.params()["tex.albedo"]), srgb, rtol=1e-5, atol=1e-7)
    # glTF's uv origin is the image's top-left corner, as Mitsuba's surface uv: TEXCOORD_0 as stored
    np.testing.assert_allclose(np.asarray(scene.tri_uv)[0], TRI_UV, atol=1e-6)


def test_mitsuba_bitmap_textures_map_to_texture_objects(tmp_path):
    data, _ = mitsuba_xml_to_dict(TEXTURED / "textured.xml")
    assert data["materials"]["back"]["albedo"] == {"texture": "texture.png", "wrap": "clamp", "raw": False}
    assert data["materials"]["ceiling"]["albedo"] == {"texture": "texture.png", "wrap": "repeat", "raw": True}
    xml = (TEXTURED / "textured.xml").read_text()
    for name in ("../cornell/", "floor_uv.obj", "ceiling_uv.ply"):  # the mesh files are checked: point to them
        xml = xml.replace(f'value="{name}', f'value="{TEXTURED}/{name}')
    clamp = '<string name="wrap_mode" value="clamp"/>'
    shutil.copy(TEXTURED / "texture.png", tmp_path / "texture.png")  # texture files are looked up too
    for changed, match in [(clamp.replace("clamp", "mirror"), "wrap_mode 'mirror' is not supported"),
                           (clamp + '<string name="filter_type" value="nearest"/>',
                            "filter_type nearest is not supported")]:
        path = tmp_path / "bad.xml"
        path.write_text(xml.replace(clamp, changed, 1))
        with pytest.raises(SceneError, match=match):
            mitsuba_xml_to_dict(path)


def test_mitsuba_area_radiance_bitmap_becomes_an_emission_texture(tmp_path):
    import shutil

    shutil.copy(TEXTURED / "texture.png", tmp_path / "le.png")
    (tmp_path / "lamp.xml").write_text("""<scene version="3.0.0">
  <sensor type="perspective"><float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0, 0, 3" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="4"/><integer name="height" value="4"/></film></sensor>
  <shape type="rectangle"><bsdf type="diffuse"/>
    <emitter type="area"><texture type="bitmap" name="radiance"><string name="filename" value="le.png"/>
      <string name="wrap_mode" value="clamp"/></texture></emitter></shape>
</scene>""")
    data, _ = mitsuba_xml_to_dict(tmp_path / "lamp.xml")
    (mesh,) = data["meshes"]
    assert mesh["emission"] == {"texture": "le.png", "wrap": "clamp", "raw": False}
    scene = jaxpt.load_scene(tmp_path / "lamp.xml")
    assert scene.emission_textured
    (name,) = [n for n in scene.param_names() if n.endswith(".emission")]
    np.testing.assert_allclose(scene.params()[name], load_texture(TEXTURED / "texture.png"), rtol=1e-6)


def test_textured_furnace_at_depth_two_has_the_known_mean():
    # a closed box whose every wall emits Le = 1 on its inside: with max_depth 2 a visible point x
    # sees Le in every direction, so L(x) = Le (1 + rho(x)) exactly, whatever the geometry. The
    # camera sees only the textured back wall (z = -1, uv affine in x, y), so each pixel's mean is
    # Le (1 + the texture averaged over the pixel's footprint), found here by a 24x24 midpoint rule
    # over the film with the camera's own rays and a per-point numpy lookup
    from jaxpt.camera import generate_rays
    from jaxpt.testing import mean_test

    rng = np.random.default_rng(7)
    tex = rng.uniform(0.2, 0.9, (4, 5, 3)).astype(np.float32)
    quad = lambda pts: (np.asarray(pts, float), np.array([[0, 1, 2], [0, 2, 3]]))
    back_v, back_f = quad([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1]])  # faces +z (inside)
    back_uv = np.stack([(back_v[:, 0] + 1) / 2, (1 - back_v[:, 1]) / 2], axis=1)
    box = __import__("trimesh").creation.box(extents=(2.0, 2.0, 2.0))
    bv, bf = np.asarray(box.vertices), np.asarray(box.faces)[:, ::-1]
    keep = ~np.all(np.isclose(bv[bf][:, :, 2], -1.0), axis=1)  # the box without its back face
    meshes = [jaxpt.MeshSpec(back_v, back_f, "tex", (1.0, 1.0, 1.0), name="back", uv=back_uv),
              jaxpt.MeshSpec(bv, bf[keep], "grey", (1.0, 1.0, 1.0), name="rest")]
    n = 8
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 0.9), target=(0.0, 0.0, -1.0), fov=40.0, width=n, height=n)
    scene = jaxpt.build_scene(meshes, {"tex": tex, "grey": [0.5, 0.5, 0.5]}, cam, max_depth=2,
                              accel_kind="bruteforce")
    images = jaxpt.render_batches(scene, 256, 1, batches=16, progress=False)

    k = 24
    sub = (np.arange(k) + 0.5) / k
    xi = np.zeros((n * n * k * k, 5), np.float32)
    pixel = np.repeat(np.arange(n * n), k * k)
    xi[:, 0] = np.tile(np.repeat(sub, k), n * n)
    xi[:, 1] = np.tile(np.tile(sub, k), n * n)
    o, d = (np.asarray(a, np.float64) for a in generate_rays(scene.camera, jnp.asarray(pixel, jnp.int32),
                                                              jnp.asarray(xi)))
    t = (-1.0 - o[:, 2]) / d[:, 2]
    x, y = o[:, 0] + t * d[:, 0], o[:, 1] + t * d[:, 1]
    assert np.abs(x).max() < 1 and np.abs(y).max() < 1  # only the back wall is seen
    rho = np.array([_bilinear_reference(tex, (a + 1) / 2, (1 - b) / 2, "repeat") for a, b in zip(x, y)])
    expected = 1.0 + rho.reshape(n, n, k * k, 3).mean(axis=2)
    test = mean_test(np.asarray(images), expected, alpha=1e-3)
    assert test.consistent, str(test)
    # sharp enough to see a 1 % bias, and to tell the texture from its mean
    assert not mean_test(np.asarray(images), 1.01 * expected, alpha=1e-3).consistent
    flat = 1.0 + tex.reshape(-1, 3).mean(axis=0)
    assert not mean_test(np.asarray(images), np.broadcast_to(flat, expected.shape), alpha=1e-3).consistent


def test_gltf_emissive_texture_becomes_an_emission_texture(tmp_path):
    levels = np.random.default_rng(6).integers(0, 256, (2, 3, 3)).astype(np.uint8)
    scene = _textured_triangle_glb(
        tmp_path / "e.glb", levels,
        lambda g, tex: g.material(name="glow", pbrMetallicRoughness={"metallicFactor": 0.0},
                                  emissiveTexture={"index": tex}, emissiveFactor=[1.0, 0.5, 0.25],
                                  extensions={"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}}))
    assert scene.emission_textured
    c = levels / 255.0
    expected = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4) * np.array([1.0, 0.5, 0.25]) * 4.0
    (name,) = [n for n in scene.param_names() if n.endswith(".emission")]
    np.testing.assert_allclose(np.asarray(scene.params()[name]), expected, rtol=1e-5, atol=1e-7)
