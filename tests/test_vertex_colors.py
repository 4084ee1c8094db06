"""Per-vertex-colour albedos: reading PLY colours, barycentric interpolation, rendering, gradients
w.r.t. every vertex's colour (adjoint, forward mode, plain autodiff), and bad input."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import jaxpt
from jaxpt.integrators._vertex import surface_albedo
from jaxpt.io import srgb_decode
from jaxpt.mesh_io import read_vertex_colors


def _box_scene(walls, colors=None, size: int = 6, integrator: str = "mis"):
    """A closed box (inward faces) lit by a small emitter, a sphere inside; ``walls`` is the walls'
    material, ``colors`` their vertex colours (8, 3)."""
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)[:, ::-1]
    light = trimesh.creation.box(extents=(0.5, 0.02, 0.5))
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=0.4)
    meshes = [jaxpt.MeshSpec(v, f, "walls", colors=colors),
              jaxpt.MeshSpec(np.asarray(light.vertices) + [0, 0.9, 0], light.faces, "lamp", (6.0, 6.0, 6.0)),
              jaxpt.MeshSpec(np.asarray(sphere.vertices) + [0.2, -0.6, 0], sphere.faces, "ball")]
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 0.95), target=(0.0, -0.2, 0.0), fov=80.0, width=size, height=size)
    mats = {"walls": walls, "lamp": [0.0, 0.0, 0.0], "ball": [0.6, 0.6, 0.6]}
    return jaxpt.build_scene(meshes, mats, cam, integrator=integrator, accel_kind="bruteforce")


COLORS = np.random.default_rng(0).uniform(0.1, 0.9, (8, 3))


def test_lookup_is_the_barycentric_interpolation_of_the_corners():
    scene = _box_scene("vertex_colors", COLORS)
    assert scene.params()["walls.albedo"].shape == (8, 3)
    walls = scene.material_index("walls")
    tris = np.flatnonzero(np.asarray(scene.tri_material) == walls)
    rng = np.random.default_rng(1)
    tri = rng.choice(tris, 64)
    b = rng.dirichlet(np.ones(3), 64)
    albedo, _ = surface_albedo(scene, jnp.full(64, walls, jnp.int32), jnp.asarray(tri, jnp.int32),
                               jnp.asarray(b[:, 1], jnp.float32), jnp.asarray(b[:, 2], jnp.float32))
    faces = np.asarray(trimesh.creation.box(extents=(2.0, 2.0, 2.0)).faces)[:, ::-1]
    expected = np.einsum("lk,lkc->lc", b, COLORS[faces[tri - tris[0]]])
    np.testing.assert_allclose(albedo, expected, rtol=0, atol=2e-6)
    # the other materials keep their constants
    ball = scene.material_index("ball")
    other, _ = surface_albedo(scene, jnp.full(4, ball, jnp.int32), jnp.zeros(4, jnp.int32),
                              jnp.full(4, 0.3, jnp.float32), jnp.full(4, 0.3, jnp.float32))
    np.testing.assert_array_equal(other, np.full((4, 3), 0.6, np.float32))


def test_uniform_vertex_colours_render_as_their_constant():
    rho = np.array([0.7, 0.5, 0.3])
    a = jaxpt.render(_box_scene(list(rho)), 16, 3, progress=False)
    b = jaxpt.render(_box_scene("vertex_colors", np.tile(rho, (8, 1))), 16, 3, progress=False)
    np.testing.assert_allclose(b, a, rtol=2e-5, atol=1e-6)


def test_vertex_colour_gradients_adjoint_forward_and_autodiff(integrator: str = "mis"):
    colors = COLORS.copy()
    colors[3] = [0.0, 0.4, 1.0]  # a vertex with a channel exactly 0 and one exactly 1
    scene = _box_scene("vertex_colors", colors, integrator=integrator)
    v = jnp.asarray(np.random.default_rng(2).random((6, 6, 3)), jnp.float32)
    names = ("walls.albedo", "ball.albedo")
    p0 = {n: scene.params()[n] for n in names}

    def loss(mode):
        return lambda p: jnp.sum(v * jaxpt.render(scene.with_params(p), 8, 4, grad_mode=mode, naive_steps=128,
                                                  progress=False))

    g_adj = jax.grad(loss("adjoint"))(p0)
    g_nai = jax.grad(loss("naive"))(p0)
    for n in names:
        np.testing.assert_allclose(g_adj[n], g_nai[n], rtol=2e-4, atol=1e-5 * float(np.abs(g_nai[n]).max()))
    assert np.all(np.abs(np.asarray(g_adj["walls.albedo"])).sum(axis=1) > 0)  # every vertex is seen
    t = {n: jnp.asarray(np.random.default_rng(3).normal(size=p0[n].shape), jnp.float32) for n in names}
    _, jvp = jax.jvp(loss("forward"), (p0,), (t,))
    assert sum(float(jnp.sum(g_adj[n] * t[n])) for n in names) == pytest.approx(float(jvp), rel=2e-4)


def _write_ply(path, vertices, faces, colors, kind: str = "uchar"):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x", "property float y",
             "property float z", f"property {kind} red", f"property {kind} green", f"property {kind} blue",
             f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(map(str, [*p, *c])) for p, c in zip(vertices, colors)]
    lines += [" ".join(map(str, [3, *f])) for f in faces]
    path.write_text("\n".join(lines) + "\n")


def test_ply_colours_8_bit_srgb_decoded_unless_raw_floats_linear(tmp_path):
    quad_v = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]
    quad_f = [[0, 1, 2], [0, 2, 3]]
    u8 = np.array([[255, 128, 0], [64, 32, 16], [10, 200, 100], [1, 2, 3]])
    _write_ply(tmp_path / "u8.ply", quad_v, quad_f, u8)
    np.testing.assert_allclose(read_vertex_colors(tmp_path / "u8.ply"), srgb_decode(u8 / 255.0), rtol=1e-12)
    np.testing.assert_allclose(read_vertex_colors(tmp_path / "u8.ply", raw=True), u8 / 255.0, rtol=1e-12)
    fl = np.array([[0.25, 0.5, 0.75], [0.0, 1.0, 0.5], [0.1, 0.2, 0.3], [0.9, 0.8, 0.7]])
    _write_ply(tmp_path / "f.ply", quad_v, quad_f, fl, kind="float")
    np.testing.assert_allclose(read_vertex_colors(tmp_path / "f.ply"), fl, rtol=1e-7)
    # through a scene file: the parameter holds the file's vertices in order
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(json.dumps({
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 60, "width": 4, "height": 4},
        "materials": {"paint": {"albedo": {"vertex_colors": True}}, "plain": [0.5, 0.5, 0.5]},
        "meshes": [{"file": "f.ply", "material": "paint"},
                   {"shape": "rectangle", "material": "plain", "emission": [1, 1, 1],
                    "to_world": [{"rotate": {"axis": [0, 1, 0], "angle": 180}}, {"translate": [0, 0, 2]}]}]}))
    scene = jaxpt.load_scene(scene_file)
    np.testing.assert_allclose(scene.params()["paint.albedo"], fl, rtol=1e-7)


def test_vertex_colour_bad_input(tmp_path):
    with pytest.raises(jaxpt.SceneError, match=r"meshes\[0\] \(mesh\) has no vertex colours"):
        _box_scene("vertex_colors")
    with pytest.raises(jaxpt.SceneError, match=r"must lie in \[0, 1\]"):
        _box_scene("vertex_colors", COLORS * 2.0)
    with pytest.raises(jaxpt.SceneError, match=r"must be \(8, 3\) finite"):
        _box_scene("vertex_colors", COLORS[:5])
    with pytest.raises(jaxpt.SceneError, match="vertex_colors: expected true"):
        _box_scene({"albedo": {"vertex_colors": "yes"}})
