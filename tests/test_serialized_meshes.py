"""Mitsuba ``.serialized`` meshes (jaxpt.serialized_meshes): files written here in both versions and
both precisions, read back by jaxpt and, where it is installed, by Mitsuba 3 itself; the XML
``serialized`` shape and the scene format's ``shape_index``; one-line errors for damaged files."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from jaxpt import SceneError
from jaxpt.mesh_io import MeshFileError
from jaxpt.serialized_meshes import read_serialized, serialized_mesh_count


def _mesh_record(vertices, faces, uv=None, *, version: int = 4, double: bool = False, name: str = "m",
                 normals: bool = True) -> bytes:
    """One mesh of a .serialized file (the format as documented in jaxpt.serialized_meshes)."""
    real = "<f8" if double else "<f4"
    flags = (0x2000 if double else 0x1000) | (0x0001 if normals else 0) | (0x0002 if uv is not None else 0)
    body = struct.pack("<I", flags)
    if version == 4:
        body += name.encode() + b"\0"
    body += struct.pack("<QQ", len(vertices), len(faces))
    v = np.asarray(vertices, real)
    body += v.tobytes()
    if normals:
        body += np.tile(np.asarray([0, 0, 1], real), (len(v), 1)).tobytes()
    if uv is not None:
        body += np.asarray(uv, real).tobytes()
    body += np.asarray(faces, "<u4").tobytes()
    return struct.pack("<HH", 0x041C, version) + zlib.compress(body)


def _file(path, records: list[bytes], version: int = 4):
    data, offsets = b"", []
    for r in records:
        offsets.append(len(data))
        data += r
    data += struct.pack(f"<{len(offsets)}{'Q' if version == 4 else 'I'}", *offsets) + struct.pack("<I", len(offsets))
    path.write_bytes(data)
    return path


QUAD = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
QUAD_FACES = np.array([[0, 1, 2], [0, 2, 3]])
QUAD_UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64)
TRI = np.array([[0, 0, 1], [2, 0, 1], [0, 3, 1]], np.float64) + 0.125
TRI_FACES = np.array([[0, 2, 1]])


@pytest.mark.parametrize("version,double", [(3, False), (4, False), (4, True)])
def test_meshes_read_back_as_written(tmp_path, version, double):
    path = _file(tmp_path / "m.serialized", [_mesh_record(QUAD, QUAD_FACES, QUAD_UV, version=version, double=double),
                                             _mesh_record(TRI, TRI_FACES, version=version, double=double,
                                                          normals=False)], version)
    assert serialized_mesh_count(path) == 2
    v, f, uv = read_serialized(path, 0)
    np.testing.assert_array_equal(v, QUAD)
    np.testing.assert_array_equal(f, QUAD_FACES)
    np.testing.assert_array_equal(uv, QUAD_UV)
    v, f, uv = read_serialized(path, 1)
    np.testing.assert_array_equal(v, TRI)
    np.testing.assert_array_equal(f, TRI_FACES)
    assert uv is None


def test_mitsuba_reads_the_same_meshes(tmp_path):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    for version in (3, 4):
        path = _file(tmp_path / f"v{version}.serialized", [_mesh_record(QUAD, QUAD_FACES, QUAD_UV, version=version),
                                                           _mesh_record(TRI, TRI_FACES, version=version)], version)
        for index in (0, 1):
            mesh = mi.load_dict({"type": "serialized", "filename": str(path), "shape_index": index})
            v, f, _ = read_serialized(path, index)
            np.testing.assert_allclose(np.asarray(mesh.vertex_positions_buffer()).reshape(-1, 3), v, rtol=1e-7)
            np.testing.assert_array_equal(np.asarray(mesh.faces_buffer()).reshape(-1, 3), f)


def test_an_xml_serialized_shape_and_the_scene_formats_shape_index(tmp_path):
    import jaxpt
    from jaxpt.formats.mitsuba_xml import mitsuba_xml_to_dict

    _file(tmp_path / "m.serialized", [_mesh_record(QUAD, QUAD_FACES), _mesh_record(TRI, TRI_FACES)])
    (tmp_path / "s.xml").write_text("""<scene version="3.0.0">
<sensor type="perspective"><transform name="to_world"><lookat origin="0.5, 0.5, 5" target="0.5, 0.5, 0" up="0, 1, 0"/>
</transform><film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film></sensor>
<shape type="serialized"><string name="filename" value="m.serialized"/><boolean name="face_normals" value="true"/></shape>
<shape type="serialized"><string name="filename" value="m.serialized"/><integer name="shape_index" value="1"/>
<boolean name="face_normals" value="true"/></shape>
<emitter type="constant"/>
</scene>""")
    data, _ = mitsuba_xml_to_dict(tmp_path / "s.xml")
    assert [(m["file"], m["shape_index"]) for m in data["meshes"]] == [("m.serialized", 0), ("m.serialized", 1)]
    scene = jaxpt.load_scene(tmp_path / "s.xml")
    np.testing.assert_allclose(np.asarray(scene.triangles), np.concatenate([QUAD[QUAD_FACES], TRI[TRI_FACES]]),
                               rtol=1e-7)
    with pytest.raises(SceneError, match=r"meshes\[1\]\.file: cannot read mesh .*shape_index 2 is out of range: "
                                         r"the file holds 2 mesh\(es\), 0 to 1"):
        _load_index(tmp_path, data, 2)


def _load_index(tmp_path, data, index):
    from jaxpt.scene import scene_from_dict

    data = {**data, "meshes": [data["meshes"][0], {**data["meshes"][1], "shape_index": index}]}
    return scene_from_dict(data, tmp_path, "s.xml")


@pytest.mark.parametrize("damage,message", [
    (lambda d: b"\0\0" + d[2:], "not a Mitsuba .serialized file"),
    (lambda d: d[:2] + struct.pack("<H", 7) + d[4:], "unsupported .serialized version 7"),
    (lambda d: d[:-4] + struct.pack("<I", 99), "table of meshes"),
    (lambda d: d[:4] + d[4:40] + d[-12:], "damaged"),
])
def test_damaged_files_are_one_line(tmp_path, damage, message):
    good = _file(tmp_path / "good.serialized", [_mesh_record(QUAD, QUAD_FACES)]).read_bytes()
    path = tmp_path / "bad.serialized"
    path.write_bytes(damage(good))
    with pytest.raises(MeshFileError, match=message) as info:
        read_serialized(path)
    assert "\n" not in str(info.value)


def test_an_index_past_the_vertices_is_refused(tmp_path):
    path = _file(tmp_path / "m.serialized", [_mesh_record(TRI, [[0, 1, 3]])])
    with pytest.raises(MeshFileError, match="refers to vertex 3 of 3"):
        read_serialized(path)
