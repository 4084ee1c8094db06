"""glTF 2.0 import (jaxpt.formats.gltf): round trips through trimesh's exporter and hand-written files,
compared with the values the scenes were built from; the metallic-roughness rule; clear errors."""

from __future__ import annotations

import base64
import io
import json
import math
import struct
import warnings

import numpy as np
import pytest

from jaxpt import JaxptWarning, SceneError
from jaxpt.formats.gltf import describe_gltf_import, gltf_to_dict, load_gltf

trimesh = pytest.importorskip("trimesh")

S = math.sqrt(0.5)
# mean linear colour of a 2x1 sRGB texture with texels (255, 0, 128) and (0, 255, 128):
# sRGB 128 -> ((128/255 + 0.055) / 1.055) ** 2.4 = 0.2158605...
TEXTURE_MEAN = np.array([0.5, 0.5, 0.21586050011389926])


# ----------------------------------------------------------------------------------------------
# a minimal glTF writer (independent of the importer and of trimesh)


class Gltf:
    """Builds a glTF 2.0 file with one buffer; ``write`` stores it as .gltf (data URI) or .glb."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.h: dict = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": []}], "nodes": [],
                        "meshes": [], "accessors": [], "bufferViews": []}

    def _add(self, key: str, item: dict) -> int:
        self.h.setdefault(key, []).append(item)
        return len(self.h[key]) - 1

    def accessor(self, array: np.ndarray, ctype: int, atype: str) -> int:
        data = np.ascontiguousarray(array).tobytes()
        view = self._add("bufferViews", {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)})
        self.blob += data + b"\0" * (-len(data) % 4)
        return self._add("accessors", {"bufferView": view, "componentType": ctype, "type": atype,
                                       "count": len(array)})

    def primitive(self, positions, indices=None, mode: int = 4, material: int | None = None) -> dict:
        prim = {"attributes": {"POSITION": self.accessor(np.asarray(positions, np.float32), 5126, "VEC3")},
                "mode": mode}
        if indices is not None:
            prim["indices"] = self.accessor(np.asarray(indices, np.uint32).ravel(), 5125, "SCALAR")
        if material is not None:
            prim["material"] = material
        return prim

    def mesh(self, *prims: dict) -> int:
        return self._add("meshes", {"primitives": list(prims)})

    def node(self, root: bool = True, **fields) -> int:
        i = self._add("nodes", fields)
        if root:
            self.h["scenes"][0]["nodes"].append(i)
        return i

    def camera(self, yfov: float = 0.8, aspect: float | None = None, **fields) -> int:
        persp = {"yfov": yfov, "znear": 0.01} | ({} if aspect is None else {"aspectRatio": aspect})
        return self._add("cameras", {"type": "perspective", "perspective": persp} | fields)

    def material(self, **fields) -> int:
        return self._add("materials", fields)

    def texture(self, png: bytes) -> int:
        image = self._add("images", {"uri": "data:image/png;base64," + base64.b64encode(png).decode()})
        return self._add("textures", {"source": image})

    def write(self, path) -> None:
        header = json.loads(json.dumps(self.h))
        if str(path).endswith(".glb"):
            header["buffers"] = [{"byteLength": len(self.blob)}]
            text = json.dumps(header).encode()
            text += b" " * (-len(text) % 4)
            body = (struct.pack("<II", len(text), 0x4E4F534A) + text
                    + struct.pack("<II", len(self.blob), 0x004E4942) + bytes(self.blob))
            path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
        else:
            uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(self.blob)).decode()
            header["buffers"] = [{"byteLength": len(self.blob), "uri": uri}]
            path.write_text(json.dumps(header))


TRIANGLE = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


def _png() -> bytes:
    from PIL import Image

    img = Image.new("RGB", (2, 1))
    img.putpixel((0, 0), (255, 0, 128))
    img.putpixel((1, 0), (0, 255, 128))
    out = io.BytesIO()
    img.save(out, format="PNG")
    return out.getvalue()


def _simple(material: dict | None = None, camera: bool = True) -> Gltf:
    """One triangle at z = -3 facing the camera at the origin, with one material (or none)."""
    g = Gltf()
    mat = None if material is None else g.material(**material)
    g.node(mesh=g.mesh(g.primitive(TRIANGLE, [0, 1, 2], material=mat)), translation=[0, 0, -3])
    if camera:
        g.node(camera=g.camera(aspect=4 / 3))
    return g


# ----------------------------------------------------------------------------------------------
# comparing triangles as sets


def _match(got: np.ndarray, expected: np.ndarray, atol: float = 1e-5) -> np.ndarray:
    """For triangles ``got`` (N, 3, 3) the index of the equal triangle of ``expected`` (N, 3, 3), up to a
    cyclic shift of the vertices (same winding); fails unless that is a one-to-one match."""
    assert got.shape == expected.shape, (got.shape, expected.shape)
    shifts = np.stack([np.roll(expected, k, axis=1) for k in range(3)], 1).reshape(len(expected), 3, 9)
    dist = np.abs(got.reshape(len(got), 1, 1, 9) - shifts[None]).max(-1).min(-1)  # (N, E)
    idx = dist.argmin(1)
    assert dist[np.arange(len(got)), idx].max() < atol, dist[np.arange(len(got)), idx].max()
    assert len(set(idx.tolist())) == len(got), "triangles matched twice: not the same set"
    return idx


def _scene_triangles(scene) -> np.ndarray:
    return np.asarray(scene.triangles, np.float64)


def _world(vertices, faces, m) -> np.ndarray:
    """Expected world triangles; a mirroring matrix reverses the winding (the front stays outside)."""
    tris = (np.asarray(vertices) @ m[:3, :3].T + m[:3, 3])[np.asarray(faces)]
    return tris[:, ::-1] if np.linalg.det(m[:3, :3]) < 0 else tris


def _array_triangles(arrays: dict, keys: list[str]) -> np.ndarray:
    return np.concatenate([arrays[k][0][arrays[k][1]] for k in keys])


# ----------------------------------------------------------------------------------------------
# round trip through trimesh's exporter


def _rotation(axis, degrees) -> np.ndarray:
    """Rodrigues' formula (independent of trimesh and of the importer's quaternion code)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(degrees)
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * k @ k
    return m


def _translate(v) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = v
    return m


def _trimesh_scene():
    """Two boxes (one rotated, one mirrored), a quad light and a camera, with what each should become."""
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    # colours k/255: trimesh's exporter stores baseColorFactor through 8-bit colours
    red = PBRMaterial(name="red", baseColorFactor=[204 / 255, 51 / 255, 25 / 255, 1.0], metallicFactor=0.0,
                      roughnessFactor=1.0)
    gold = PBRMaterial(name="gold", baseColorFactor=[229 / 255, 178 / 255, 102 / 255, 1.0], metallicFactor=1.0,
                       roughnessFactor=0.6)
    lamp = PBRMaterial(name="lamp", baseColorFactor=[0.0, 0.0, 0.0, 1.0], metallicFactor=0.0,
                       roughnessFactor=1.0, emissiveFactor=[1.0, 0.75, 0.5])
    box_a = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    box_b = trimesh.creation.box(extents=(0.8, 0.8, 0.8))
    quad = trimesh.Trimesh(vertices=[[-0.3, 1.5, -3.3], [0.3, 1.5, -3.3], [0.3, 1.5, -2.7], [-0.3, 1.5, -2.7]],
                           faces=[[0, 1, 2], [0, 2, 3]], process=False)  # faces -Y
    m_a = _translate([0.5, 0.0, -3.0]) @ _rotation([1, 1, 0], 30.0)
    m_b = _translate([-1.0, 0.2, -4.0]) @ np.diag([-1.5, 1.0, 1.0, 1.0])  # mirrors x
    expected = []  # (mesh, matrix, type, albedo, alpha, emission)
    scene = trimesh.Scene()
    for name, mesh, mat, m, kind, alpha in (("a", box_a, red, m_a, "lambertian", None),
                                            ("b", box_b, gold, m_b, "ggx", 0.36),
                                            ("light", quad, lamp, np.eye(4), "lambertian", None)):
        mesh.visual = TextureVisuals(material=mat)
        scene.add_geometry(mesh, node_name=name, geom_name=name, transform=m)
        expected.append((mesh, m, kind, np.asarray(mat.baseColorFactor[:3], float) / 255, alpha,
                         np.array([1.0, 0.75, 0.5]) if name == "light" else np.zeros(3)))
    scene.camera = trimesh.scene.Camera(name="cam", fov=(60.0, 45.0), resolution=(64, 48))
    cam = _translate([0.2, 0.5, 2.0]) @ _rotation([1, 0, 0], -10.0)
    scene.camera_transform = cam
    return scene, expected, cam


def _export(scene, tmp_path, suffix: str):
    if suffix == "glb":
        path = tmp_path / "scene.glb"
        path.write_bytes(scene.export(file_type="glb"))
        return path
    for name, data in scene.export(file_type="gltf").items():
        (tmp_path / name).write_bytes(data)
    return tmp_path / "model.gltf"


@pytest.mark.parametrize("suffix", ["glb", "gltf"])
def test_round_trip_through_trimesh_export(tmp_path, suffix):
    scene_in, expected, _ = _trimesh_scene()
    path = _export(scene_in, tmp_path, suffix)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", JaxptWarning)  # the dropped specular layers, tested below
        scene = load_gltf(path)
    got = _scene_triangles(scene)
    want = np.concatenate([_world(mesh.vertices, mesh.faces, m) for mesh, m, *_ in expected])
    idx = _match(got, want)
    owner = np.concatenate([np.full(len(mesh.faces), i) for i, (mesh, *_) in enumerate(expected)])[idx]

    normals = np.asarray(scene.normals, np.float64)
    for i, (mesh, m, kind, albedo, alpha, emission) in enumerate(expected):
        sel = owner == i
        mat = np.asarray(scene.tri_material)[sel]
        assert len(set(mat.tolist())) == 1
        k = int(mat[0])
        assert scene.material_names[k] == ["red", "gold", "lamp"][i]
        assert ["lambertian", "mirror", "dielectric", "ggx"][int(scene.mat_type[k])] == kind
        np.testing.assert_allclose(np.asarray(scene.albedo[k]), albedo, atol=1e-6)
        if alpha is not None:
            assert float(scene.mat_alpha[k]) == pytest.approx(alpha, rel=1e-6)
        np.testing.assert_allclose(np.asarray(scene.emission)[sel], np.tile(emission, (sel.sum(), 1)), atol=1e-6)
        if i < 2:  # closed boxes: every front side faces away from the box centre, mirrored or not
            centre = m[:3, 3]
            outward = np.einsum("ij,ij->i", normals[sel], got[sel].mean(1) - centre)
            assert np.all(outward > 0)
        else:
            np.testing.assert_allclose(normals[sel], [[0, -1, 0]] * 2, atol=1e-6)

    c = scene.camera
    np.testing.assert_allclose(np.asarray(c.eye), [0.2, 0.5, 2.0], atol=1e-6)
    t = math.radians(-10.0)
    np.testing.assert_allclose(np.asarray(c.forward), [0, math.sin(t), -math.cos(t)], atol=1e-6)
    np.testing.assert_allclose(np.asarray(c.up), [0, math.cos(t), math.sin(t)], atol=1e-6)
    assert (c.width, c.height) == (round(256 * 60 / 45), 256)  # trimesh writes aspectRatio = fov_x / fov_y
    assert c.tan_y == pytest.approx(math.tan(math.radians(45.0) / 2), rel=1e-6)


def test_dict_is_a_jaxpt_scene_once_the_meshes_are_files(tmp_path):
    """The dictionary is in jaxpt's JSON format: with the arrays written as PLY files under their keys,
    scene_from_dict builds the same scene as load_gltf."""
    from jaxpt.scene import scene_from_dict

    scene_in, _, _ = _trimesh_scene()
    path = _export(scene_in, tmp_path, "glb")
    data, _, arrays = gltf_to_dict(path, width=32, height=24)
    for key, (v, f, _uv) in arrays.items():
        trimesh.Trimesh(vertices=v, faces=f, process=False).export(tmp_path / key)
    (tmp_path / "scene.json").write_text(json.dumps(data))  # JSON-serialisable as is
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", JaxptWarning)
        from_dict = scene_from_dict(json.loads((tmp_path / "scene.json").read_text()), tmp_path, "scene.json")
        direct = load_gltf(path, width=32, height=24)
    np.testing.assert_allclose(np.asarray(from_dict.triangles), np.asarray(direct.triangles), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(from_dict.albedo), np.asarray(direct.albedo))
    assert (from_dict.camera.width, from_dict.camera.height) == (32, 24)


# ----------------------------------------------------------------------------------------------
# hand-written files: hierarchy, TRS, instancing, strips, mirrored nodes, camera in the hierarchy


@pytest.mark.parametrize("suffix", ["gltf", "glb"])
def test_hierarchy_instancing_strip_and_camera(tmp_path, suffix):
    g = Gltf()
    mat = g.material(name="paint", doubleSided=True,
                     pbrMetallicRoughness={"baseColorFactor": [0.2, 0.4, 0.6, 1.0], "metallicFactor": 0.0})
    tri = g.mesh(g.primitive(TRIANGLE, [0, 1, 2], material=mat))
    quad = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    strip = g.mesh(g.primitive(quad, mode=5, material=mat),  # triangles (0 1 2), (2 1 3)
                   g.primitive(quad, [0, 1, 2, 3], mode=1), g.primitive(quad, mode=0))
    cam = g.camera(yfov=0.5, aspect=2.0, name="view")
    # parent: 90 degrees about +y ((x, y, z) -> (z, y, -x)), then moved to z = -5
    g.node(name="parent", translation=[0, 0, -5], rotation=[0, S, 0, S], children=[1, 2, 3])
    g.node(root=False, mesh=tri)
    g.node(root=False, mesh=tri, translation=[1, 0, 0], scale=[2, 2, 2])
    g.node(root=False, camera=cam, translation=[0, 0, 3])
    g.node(mesh=strip, scale=[-1, 1, 1])
    path = tmp_path / f"scene.{suffix}"
    g.write(path)
    data, notes, arrays = gltf_to_dict(path)

    keys = [m["file"] for m in data["meshes"]]
    assert keys == ["node1_mesh0_prim0.ply", "node2_mesh0_prim0.ply", "node4_mesh1_prim0.ply"]
    # by hand: instance 1 = R p + T, instance 2 = R (2 p + [1, 0, 0]) + T; the mirrored strip with its
    # winding swapped, so that its front side stays +z
    want = np.array([[[0, 0, -5], [0, 0, -6], [0, 1, -5]],
                     [[0, 0, -6], [0, 0, -8], [0, 2, -6]],
                     [[0, 0, 0], [0, 1, 0], [-1, 0, 0]],
                     [[0, 1, 0], [-1, 1, 0], [-1, 0, 0]]], float)
    got = _array_triangles(arrays, keys)
    _match(got, want)
    normals = np.cross(got[:, 1] - got[:, 0], got[:, 2] - got[:, 0])
    np.testing.assert_allclose(normals[2:] / np.linalg.norm(normals[2:], axis=1, keepdims=True),
                               [[0, 0, 1]] * 2, atol=1e-12)
    assert all(v.dtype == np.float64 for v, _, _ in arrays.values())

    assert data["materials"] == {"paint": {"type": "lambertian", "albedo": [0.2, 0.4, 0.6], "two_sided": True}}
    assert all(m["material"] == "paint" and "emission" not in m for m in data["meshes"])
    c = data["camera"]
    np.testing.assert_allclose(c["eye"], [3, 0, -5], atol=1e-12)
    np.testing.assert_allclose(np.subtract(c["target"], c["eye"]), [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(c["up"], [0, 1, 0], atol=1e-12)
    assert c["fov"] == pytest.approx(math.degrees(0.5), rel=1e-12) and c["fov_axis"] == "y"
    assert (c["width"], c["height"]) == (512, 256)
    summary = describe_gltf_import(notes)
    assert "LINES primitives" in summary and "meshes[1].primitives[1]" in summary
    assert "POINTS primitives" in summary and "meshes[1].primitives[2]" in summary


def test_quantized_positions_are_dequantized(tmp_path):
    """KHR_mesh_quantization: normalized int16 positions (stride 8) are v / 32767, then the node scale."""
    g = _simple()
    q = np.array([[0, 0, 0, 0], [32767, 0, 0, 0], [0, 16384, -32767, 0]], np.int16)
    view = g._add("bufferViews", {"buffer": 0, "byteOffset": len(g.blob), "byteLength": q.nbytes,
                                  "byteStride": 8})
    g.blob += q.tobytes()
    g.h["accessors"][0] = {"bufferView": view, "componentType": 5122, "type": "VEC3", "count": 3,
                           "normalized": True}
    g.h["nodes"][0]["scale"] = [2.0, 2.0, 2.0]
    g.h["extensionsUsed"] = g.h["extensionsRequired"] = ["KHR_mesh_quantization"]
    path = tmp_path / "q.glb"
    g.write(path)
    _, _, arrays = gltf_to_dict(path)
    (v, f, _uv), = arrays.values()
    want = np.array([[0, 0, -3], [2, 0, -3], [0, 2 * 16384 / 32767, -5]])
    np.testing.assert_allclose(v[f[0]], want, rtol=1e-12)


def test_external_buffer_with_a_percent_encoded_uri(tmp_path):
    g = _simple()
    (tmp_path / "my data.bin").write_bytes(bytes(g.blob))
    p = tmp_path / "external.gltf"
    g.write(p)
    header = json.loads(p.read_text())
    header["buffers"][0]["uri"] = "my%20data.bin"
    p.write_text(json.dumps(header))
    _, _, arrays = gltf_to_dict(p)
    (v, f, _uv), = arrays.values()
    np.testing.assert_allclose(v[f[0]], np.add(TRIANGLE, [0, 0, -3]), rtol=1e-12)


@pytest.mark.parametrize("width, height, expected", [(None, None, (341, 256)), (400, None, (400, 300)),
                                                     (None, 120, (160, 120)), (64, 64, (64, 64))])
def test_image_size_from_arguments_and_aspect_ratio(tmp_path, width, height, expected):
    path = tmp_path / "s.gltf"
    _simple().write(path)
    data, _, _ = gltf_to_dict(path, width=width, height=height)
    assert (data["camera"]["width"], data["camera"]["height"]) == expected


def test_textures_emission_transmission_and_lights(tmp_path):
    g = Gltf()
    tex = g.texture(_png())
    mats = [
        g.material(name="textured", pbrMetallicRoughness={"baseColorFactor": [1.0, 0.5, 1.0, 1.0],
                                                          "baseColorTexture": {"index": tex},
                                                          "metallicFactor": 0.0}),
        g.material(name="lamp", emissiveFactor=[1.0, 0.5, 0.25],
                   extensions={"KHR_materials_emissive_strength": {"emissiveStrength": 8.0}}),
        g.material(name="glass", pbrMetallicRoughness={"baseColorFactor": [0.9, 0.95, 1.0, 1.0]},
                   extensions={"KHR_materials_transmission": {"transmissionFactor": 1.0},
                               "KHR_materials_ior": {"ior": 1.33}}),
        g.material(name="screen", emissiveFactor=[1.0, 1.0, 1.0], emissiveTexture={"index": tex},
                   alphaMode="BLEND", extensions={"KHR_materials_emissive_strength": {"emissiveStrength": 2.0}}),
    ]
    for i, mat in enumerate(mats):
        g.node(mesh=g.mesh(g.primitive(TRIANGLE, [0, 1, 2], material=mat)), translation=[0, 0, -2 - i])
    g.h["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "point", "name": "bulb"}]}}
    g.node(extensions={"KHR_lights_punctual": {"light": 0}}, translation=[0, 2, 0])
    g.node(camera=g.camera())
    path = tmp_path / "materials.glb"
    g.write(path)
    data, notes, _ = gltf_to_dict(path)

    m = data["materials"]
    assert m["textured"]["type"] == "lambertian"
    # the mesh has no TEXCOORD_0, so the texture is averaged (over its float32 texels)
    np.testing.assert_allclose(m["textured"]["albedo"], np.array([1.0, 0.5, 1.0]) * TEXTURE_MEAN, rtol=1e-6)
    assert m["glass"] == {"type": "dielectric", "albedo": [0.9, 0.95, 1.0], "ior": 1.33}
    emission = {e["material"]: e.get("emission") for e in data["meshes"]}
    np.testing.assert_allclose(emission["lamp"], [8.0, 4.0, 2.0], rtol=1e-12)
    # the same for the emissive texture: mapped as an emission texture, then averaged for want of uv
    np.testing.assert_allclose(emission["screen"], 2.0 * TEXTURE_MEAN, rtol=1e-6)
    assert emission["textured"] is None and emission["glass"] is None

    summary = describe_gltf_import(notes)
    assert "baseColorTexture averaged" in summary and "emissiveTexture averaged" in summary
    assert "lights[0] 'bulb' at nodes[4]: a point light" in summary
    assert data["lights"] == [{"type": "point", "name": "bulb", "position": [0.0, 2.0, 0.0],
                               "intensity": [1.0, 1.0, 1.0]}]
    assert "alphaMode BLEND ignored" in summary
    assert "transmission 1 -> smooth dielectric, ior 1.33" in summary


# ----------------------------------------------------------------------------------------------
# the metallic-roughness rule


@pytest.mark.parametrize("metallic, roughness, expected", [
    (0.0, 0.5, {"type": "lambertian"}),
    (0.49, 0.0, {"type": "lambertian"}),
    (0.5, 0.5, {"type": "ggx", "alpha": 0.25}),
    (1.0, 1.0, {"type": "ggx", "alpha": 1.0}),
    (1.0, 0.2, {"type": "ggx", "alpha": 0.04}),
    (1.0, 0.04, {"type": "ggx", "alpha": 0.0016}),
    (1.0, 0.03, {"type": "mirror"}),  # alpha 9e-4 < 1e-3
    (1.0, 0.0, {"type": "mirror"}),
])
def test_metallic_roughness_rule(tmp_path, metallic, roughness, expected):
    path = tmp_path / "m.gltf"
    _simple({"name": "m", "pbrMetallicRoughness": {"baseColorFactor": [0.3, 0.6, 0.9, 1.0],
                                                   "metallicFactor": metallic, "roughnessFactor": roughness}}
            ).write(path)
    data, _, _ = gltf_to_dict(path)
    got = data["materials"]["m"]
    assert got["albedo"] == [0.3, 0.6, 0.9]
    assert {k: v for k, v in got.items() if k != "albedo"}.keys() == expected.keys()
    assert got["type"] == expected["type"]
    if "alpha" in expected:
        assert got["alpha"] == pytest.approx(expected["alpha"], rel=1e-12)


def test_primitive_without_material_gets_gltfs_default_material(tmp_path):
    path = tmp_path / "d.gltf"
    _simple(None).write(path)
    data, notes, _ = gltf_to_dict(path)
    assert any("glTF's default material" in n for n in notes)
    assert data["materials"] == {"gltf_default": {"type": "ggx", "albedo": [1.0, 1.0, 1.0], "alpha": 1.0}}
    assert data["meshes"][0]["material"] == "gltf_default"


def test_base_colour_is_clipped_and_metallic_texture_averaged(tmp_path):
    g = _simple()
    tex = g.texture(_png())  # linear G mean 0.5 (roughness), B mean 128/255 (metallic)
    g.h["meshes"][0]["primitives"][0]["material"] = g.material(
        name="m", pbrMetallicRoughness={"baseColorFactor": [1.5, 0.5, -0.1, 1.0], "metallicFactor": 1.0,
                                        "roughnessFactor": 0.8, "metallicRoughnessTexture": {"index": tex}})
    path = tmp_path / "t.glb"
    g.write(path)
    data, notes, _ = gltf_to_dict(path)
    assert data["materials"]["m"]["type"] == "ggx"  # metallic 128/255 >= 0.5
    assert data["materials"]["m"]["albedo"] == [1.0, 0.5, 0.0]
    assert data["materials"]["m"]["alpha"] == pytest.approx((0.8 * 0.5) ** 2, rel=1e-12)
    summary = describe_gltf_import(notes)
    assert "clipped to [0, 1]" in summary and "metallicRoughnessTexture averaged" in summary


# ----------------------------------------------------------------------------------------------
# bad input: one clear line naming the file and the element


def _malformed(tmp_path):
    p = tmp_path / "bad.gltf"
    p.write_text('{"asset": {"version": "2.0"}, "nodes": [')
    return p


def _truncated(tmp_path):
    p = tmp_path / "cut.glb"
    _simple().write(p)
    p.write_bytes(p.read_bytes()[:-40])
    return p


def _write(tmp_path, name, g):
    p = tmp_path / name
    g.write(p)
    return p


def _orthographic(tmp_path):
    g = _simple(camera=False)
    g.node(camera=g._add("cameras", {"type": "orthographic", "orthographic": {"xmag": 1, "ymag": 1,
                                                                               "znear": 0, "zfar": 9}}))
    return _write(tmp_path, "ortho.gltf", g)


def _points_only(tmp_path):
    g = Gltf()
    g.node(mesh=g.mesh(g.primitive(TRIANGLE, mode=0)))
    g.node(camera=g.camera())
    return _write(tmp_path, "points.glb", g)


def _bad_mesh_index(tmp_path):
    g = _simple()
    g.h["nodes"][0]["mesh"] = 7
    return _write(tmp_path, "index.gltf", g)


def _accessor_overflow(tmp_path):
    g = _simple()
    g.h["accessors"][0]["count"] = 50
    return _write(tmp_path, "overflow.glb", g)


def _old_version(tmp_path):
    g = _simple()
    g.h["asset"]["version"] = "1.0"
    return _write(tmp_path, "old.gltf", g)


def _required_extension(tmp_path):
    g = _simple()
    g.h["extensionsUsed"] = g.h["extensionsRequired"] = ["EXT_meshopt_compression"]
    return _write(tmp_path, "meshopt.glb", g)


def _sparse_positions(tmp_path):
    g = _simple()
    g.h["accessors"][0]["sparse"] = {"count": 1, "indices": {"bufferView": 0, "componentType": 5125},
                                     "values": {"bufferView": 0}}
    return _write(tmp_path, "sparse.gltf", g)


def _missing_bin(tmp_path):
    g = _simple()
    p = tmp_path / "external.gltf"
    g.write(p)
    header = json.loads(p.read_text())
    header["buffers"][0]["uri"] = "external.bin"  # never written
    p.write_text(json.dumps(header))
    return p


@pytest.mark.parametrize("make, expected", [
    (_malformed, ["bad.gltf", "malformed JSON", "line 1"]),
    (_truncated, ["cut.glb", "truncated GLB", "re-export"]),
    (lambda tmp_path: tmp_path / "missing.glb", ["missing.glb", "not found"]),
    (_orthographic, ["ortho.gltf", "cameras[0]", "orthographic cameras are not supported"]),
    (_points_only, ["points.glb", "no triangles", "1 POINTS"]),
    (_bad_mesh_index, ["index.gltf", "nodes[0].mesh", "got 7"]),
    (_accessor_overflow, ["overflow.glb", "accessors[0]", "bufferViews[0]"]),
    (_old_version, ["old.gltf", "asset.version", "2.0"]),
    (_required_extension, ["meshopt.glb", "extensionsRequired", "EXT_meshopt_compression"]),
    (_sparse_positions, ["sparse.gltf", "accessors[0]", "meshes[0].primitives[0]", "sparse"]),
    (_missing_bin, ["external.gltf", "buffers[0].uri", "external.bin", "not found"]),
])
def test_bad_input_raises_one_clear_line(tmp_path, make, expected):
    path = make(tmp_path)
    with pytest.raises(SceneError) as info:
        gltf_to_dict(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path) + ": ")
    for part in expected:
        assert part in message, (part, message)


# ----------------------------------------------------------------------------------------------
# load_gltf reports what it dropped


def test_load_gltf_warns_about_dropped_items(tmp_path):
    g = _simple()
    tex = g.texture(_png())
    g.h["meshes"][0]["primitives"][0]["material"] = g.material(
        name="tex", pbrMetallicRoughness={"baseColorTexture": {"index": tex}, "metallicFactor": 0.0})
    g.h["meshes"][0]["primitives"].append(g.primitive(TRIANGLE, [0, 1], mode=1))
    g.h["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "spot"}]}}
    g.node(extensions={"KHR_lights_punctual": {"light": 0}})
    path = tmp_path / "warn.glb"
    g.write(path)
    with pytest.warns(JaxptWarning) as record:
        scene = load_gltf(path)
    messages = [str(w.message) for w in record]
    for part in ("baseColorTexture averaged", "1 LINES primitives", "specular layer"):
        assert any(part in m and m.startswith(f"{path}: ") for m in messages), (part, messages)
    assert not any("no emitters" in m for m in messages)  # the spot lights it
    assert scene.num_triangles == 1 and scene.material_names == ("tex",) and scene.delta_lights.count == 1
    np.testing.assert_allclose(np.asarray(scene.albedo[0]), TEXTURE_MEAN, rtol=1e-6)

    summary = describe_gltf_import(gltf_to_dict(path)[1])
    first, *rest = summary.splitlines()
    assert first.startswith("glTF import: ") and "dropped" in first
    assert "dropped:" in rest and "approximated:" in rest and "mapped:" in rest
    assert any("lights[0] at nodes[2]: a spot light" in line for line in rest)


# ----------------------------------------------------------------------------------------------
# KHR_lights_punctual


def _aim(direction) -> list[float]:
    """A column-major glTF node matrix whose local -Z points along ``direction`` (a rotation)."""
    z = -np.asarray(direction, np.float64) / np.linalg.norm(direction)
    x = np.cross([0.0, 1.0, 0.3], z)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, np.cross(z, x), z
    return m


def _lit_plane(tmp_path, light: dict, light_matrix: np.ndarray):
    """The scene of jaxpt.testing.scenes.delta_light_plane as a glTF file: a 20 x 20 plane at y = 0
    (albedo 0.6, 0.5, 0.4; not metallic), a camera at (0, 5, 0) looking down (+Y of the image along
    -Z), and ``light`` at a node with ``light_matrix`` (4 x 4, world)."""
    g = Gltf()
    mat = g.material(pbrMetallicRoughness={"baseColorFactor": [0.6, 0.5, 0.4, 1.0], "metallicFactor": 0.0})
    quad = [[-10, 0, -10], [-10, 0, 10], [10, 0, 10], [10, 0, -10]]  # counter-clockwise seen from +y
    g.node(mesh=g.mesh(g.primitive(quad, [0, 1, 2, 0, 2, 3], material=mat)))
    g.node(camera=g.camera(yfov=math.radians(60)), translation=[0, 5, 0], rotation=[-S, 0, 0, S])
    g.h["extensions"] = {"KHR_lights_punctual": {"lights": [light]}}
    g.node(extensions={"KHR_lights_punctual": {"light": 0}}, matrix=light_matrix.T.ravel().tolist())
    path = tmp_path / "lit.glb"
    g.write(path)
    return path


def test_punctual_lights_are_placed_by_their_nodes(tmp_path):
    """A spot under a parent that moves and turns it, a directional and a point: positions at the
    node's world origin, directions along its world -Z, colour x intensity, glTF's cone angles."""
    g = Gltf()
    g.node(mesh=g.mesh(g.primitive(TRIANGLE, [0, 1, 2])), translation=[0, 0, -3])
    g.node(camera=g.camera())
    g.h["extensions"] = {"KHR_lights_punctual": {"lights": [
        {"type": "spot", "name": "s", "color": [1.0, 0.5, 0.25], "intensity": 8.0, "range": 10.0,
         "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.5}},
        {"type": "directional", "intensity": 3.0},
        {"type": "point"}]}}
    child = g.node(root=False, extensions={"KHR_lights_punctual": {"light": 0}}, translation=[1, 0, 0])
    g.node(children=[child], translation=[0, 2, 0], rotation=[0, S, 0, S])  # +90 degrees about +y
    g.node(extensions={"KHR_lights_punctual": {"light": 1}}, rotation=[-S, 0, 0, S])  # -Z turned to -Y
    g.node(extensions={"KHR_lights_punctual": {"light": 2}})
    path = tmp_path / "lights.gltf"
    g.write(path)
    data, notes, _ = gltf_to_dict(path)
    spot, sun, bulb = data["lights"]
    np.testing.assert_allclose(spot["position"], [0, 2, -1], atol=1e-12)  # (1, 0, 0) turned about +y
    np.testing.assert_allclose(spot["direction"], [-1, 0, 0], atol=1e-12)  # -Z turned about +y
    assert spot["intensity"] == [8.0, 4.0, 2.0] and spot["falloff"] == "smooth"
    assert spot["cutoff_angle"] == pytest.approx(math.degrees(0.5)) and spot["beam_width"] == pytest.approx(
        math.degrees(0.2))
    np.testing.assert_allclose(sun["direction"], [0, -1, 0], atol=1e-12)
    assert sun["irradiance"] == [3.0, 3.0, 3.0] and "position" not in sun
    assert bulb["position"] == [0.0, 0.0, 0.0] and bulb["intensity"] == [1.0, 1.0, 1.0]
    assert any("range 10.0 ignored" in n for n in notes)
    assert "environment" not in data  # lit: no default sky


@pytest.mark.parametrize("light,message", [
    ({"type": "area"}, r"lights\[0\]\.type: expected 'point', 'spot' or 'directional'"),
    ({"type": "point", "intensity": -1.0}, "color and intensity must be >= 0"),
    ({"type": "spot", "spot": {"innerConeAngle": 0.6, "outerConeAngle": 0.5}}, "innerConeAngle < outerConeAngle"),
])
def test_bad_punctual_lights_are_one_line(tmp_path, light, message):
    path = _lit_plane(tmp_path, light, np.eye(4))
    with pytest.raises(SceneError, match=message) as info:
        gltf_to_dict(path)
    assert "\n" not in str(info.value)


@pytest.mark.slow
def test_a_gltf_spot_light_renders_its_closed_form(tmp_path):
    """A glTF spot (smooth profile) on a plane against the closed form of the same scene
    (jaxpt.testing.scenes.delta_light_plane); a spot 2 % brighter is caught."""
    import jaxpt
    from jaxpt.testing import compare_images
    from jaxpt.testing.scenes import delta_light_plane

    target, position = np.array([0.8, 0.0, 0.3]), np.array([0.0, 2.0, 0.0])
    m = _aim(target - position)
    m[:3, 3] = position
    cone = {"innerConeAngle": math.radians(15), "outerConeAngle": math.radians(30)}
    expected = delta_light_plane({"type": "spot", "position": position.tolist(), "target": target.tolist(),
                                  "intensity": [3.0, 2.0, 1.0], "cutoff_angle": 30, "beam_width": 15,
                                  "falloff": "smooth"})

    def agrees(intensity: float) -> bool:
        light = {"type": "spot", "color": [1.0, 2 / 3, 1 / 3], "intensity": intensity, "spot": cone}
        scene = load_gltf(_lit_plane(tmp_path, light, m), width=16, height=16)
        assert scene.max_depth == -1 and scene.delta_lights.count == 1
        r = jaxpt.render(scene.with_settings(max_depth=2), 256, 7, batches=16, return_stderr=True, progress=False)
        return compare_images(np.asarray(r.image), np.asarray(r.stderr), expected[1], expected[2], alpha=1e-3,
                              a_dof=15).consistent

    assert agrees(3.0)
    assert not agrees(3.06)
