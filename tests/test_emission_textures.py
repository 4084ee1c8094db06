"""Emission textures: an emitter's radiance read from a bitmap at the hit's (or the light sample's)
uv. Checked by BSDF sampling alone (reads the texture where a ray lands) agreeing with MIS (mostly
where next-event estimation samples the light), a mirrored texture being caught by that comparison,
exact linearity (central differences equal the adjoint's directional derivative), the adjoint
against plain autodiff, and bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import jaxpt
from jaxpt.testing import compare_images

# 4 x 6 texels, bright on the left (u < 1/2), dim on the right, with some colour: an asymmetric
# light, so that a mirrored lookup lights the walls differently
TEX = np.concatenate([np.full((4, 3, 3), [9.0, 7.0, 5.0]), np.full((4, 3, 3), [0.5, 1.0, 1.5])], axis=1)
TEX = TEX * np.linspace(0.6, 1.4, 4)[:, None, None]


def _scene(emission, integrator: str = "mis", size: int = 16, with_uv: bool = True):
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)[:, ::-1]
    h = 0.6  # a downward-facing quad light under the ceiling, uv over its extent
    lv = np.array([[-h, 0.95, -h], [h, 0.95, -h], [h, 0.95, h], [-h, 0.95, h]])
    lf = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.stack([(lv[:, 0] + h) / (2 * h), (lv[:, 2] + h) / (2 * h)], axis=1) if with_uv else None
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=0.35)
    meshes = [jaxpt.MeshSpec(v, f, "walls"), jaxpt.MeshSpec(lv, lf, "lamp", emission, name="lamp", uv=uv),
              jaxpt.MeshSpec(np.asarray(sphere.vertices) + [0.3, -0.6, 0.1], sphere.faces, "walls")]
    # the camera looks down at the floor: it does not see the light, so every texel it sees
    # arrives by a bounce (BSDF-sampled hits or light samples)
    cam = jaxpt.CameraSpec(eye=(0.0, 0.2, 0.9), target=(0.0, -1.0, 0.0), fov=75.0, width=size, height=size)
    return jaxpt.build_scene(meshes, {"walls": [0.7, 0.7, 0.7], "lamp": [0.0, 0.0, 0.0]}, cam,
                             integrator=integrator, accel_kind="bruteforce", max_depth=3)


def test_uniform_emission_texture_renders_as_its_constant():
    le = [4.0, 3.0, 2.0]
    a = jaxpt.render(_scene(tuple(le)), 16, 3, progress=False)
    scene = _scene(np.tile(np.asarray(le), (3, 5, 1)))
    assert scene.emission_textured and scene.params()["lamp.emission"].shape == (3, 5, 3)
    np.testing.assert_allclose(jaxpt.render(scene, 16, 3, progress=False), a, rtol=2e-5, atol=1e-6)


@pytest.mark.slow
def test_estimators_agree_and_a_mirrored_texture_is_caught():
    # path reads the texture only where BSDF-sampled rays hit the light; mis also (and mostly)
    # where light samples land, so a wrong light-sample lookup makes the two disagree
    path = jaxpt.render(_scene(TEX, "path"), 1024, 1, batches=32, return_stderr=True, progress=False)
    mis = jaxpt.render(_scene(TEX, "mis"), 256, 2, batches=32, return_stderr=True, progress=False)
    report = compare_images(path.image, path.stderr, mis.image, mis.stderr, alpha=1e-3, a_dof=31, b_dof=31)
    assert report.consistent, str(report)
    # the same comparison sees a light-sample lookup that mirrors u
    mirrored = jaxpt.render(_scene(TEX[:, ::-1], "mis"), 256, 2, batches=32, return_stderr=True, progress=False)
    report = compare_images(path.image, path.stderr, mirrored.image, mirrored.stderr, alpha=1e-3, a_dof=31, b_dof=31)
    assert not report.consistent, str(report)


def test_emission_texels_are_linear_and_the_adjoint_matches():
    scene = _scene(TEX, "mis", size=6)
    v = jnp.asarray(np.random.default_rng(0).random((6, 6, 3)), jnp.float32)
    p0 = {"lamp.emission": scene.params()["lamp.emission"], "walls.albedo": scene.params()["walls.albedo"]}

    def loss(mode):
        return lambda p: jnp.sum(v * jaxpt.render(scene.with_params(p), 8, 5, grad_mode=mode, naive_steps=64,
                                                  progress=False))

    g_adj = jax.grad(loss("adjoint"))(p0)
    g_nai = jax.grad(loss("naive"))(p0)  # the same paths, plain autodiff: every texel's derivative
    for n in p0:
        np.testing.assert_allclose(g_adj[n], g_nai[n], rtol=2e-4, atol=1e-5 * float(np.abs(g_nai[n]).max()))
    assert np.count_nonzero(np.asarray(g_adj["lamp.emission"]).sum(-1)) == TEX.shape[0] * TEX.shape[1]
    # the image is linear in the emission for fixed random numbers: central differences along a
    # random direction of the texels are exact, and equal the adjoint's directional derivative
    t = jnp.asarray(np.random.default_rng(1).normal(size=TEX.shape), jnp.float32)
    h = 0.5
    shifted = lambda s: float(loss("adjoint")({**p0, "lamp.emission": p0["lamp.emission"] + s * t}))
    fd = (shifted(h) - shifted(-h)) / (2 * h)
    assert float(jnp.sum(g_adj["lamp.emission"] * t)) == pytest.approx(fd, rel=1e-4)


def test_emission_texture_bad_input(tmp_path):
    with pytest.raises(jaxpt.SceneError, match=r"meshes\[1\] \(lamp\) has no texture coordinates, but its emission"):
        _scene(TEX, with_uv=False)
    with pytest.raises(jaxpt.SceneError, match="radiance texels must be >= 0"):
        _scene(-TEX)
    from jaxpt.textures import parse_texture

    np.save(tmp_path / "le.npy", TEX.astype(np.float32))
    assert parse_texture({"texture": "le.npy", "scale": 2.0}, tmp_path, "x", radiance=True).image.max() == \
        pytest.approx(2 * TEX.max(), rel=1e-6)
    with pytest.raises(jaxpt.SceneError, match=r"x\.scale: expected a finite number >= 0"):
        parse_texture({"texture": "le.npy", "scale": -1}, tmp_path, "x", radiance=True)
    with pytest.raises(jaxpt.SceneError, match="unknown key"):
        parse_texture({"texture": "le.npy", "scale": 2.0}, tmp_path, "x")  # albedos have no scale
    sppm = _scene(TEX).with_settings(integrator="sppm")
    with pytest.raises(jaxpt.RenderSettingsError, match="sppm does not support emission textures"):
        jaxpt.render(sppm, 1, 0, progress=False)


def test_emission_texture_in_a_scene_file(tmp_path):
    import json

    np.save(tmp_path / "le.npy", TEX.astype(np.float32))
    (tmp_path / "scene.json").write_text(json.dumps({
        "camera": {"eye": [0, 0, 1.2], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 60, "width": 4, "height": 4},
        "materials": {"white": [0.5, 0.5, 0.5]},
        "meshes": [{"shape": "rectangle", "material": "white",
                    "emission": {"texture": "le.npy", "wrap": "clamp", "scale": 0.5}}]}))
    scene = jaxpt.load_scene(tmp_path / "scene.json")
    np.testing.assert_allclose(scene.params()["rectangle.emission"], 0.5 * TEX, rtol=1e-6)
    img = jaxpt.render(scene, 4, 0, progress=False)  # the rectangle fills the view: the texture's texels
    assert float(jnp.max(img)) <= 0.5 * TEX.max() * (1 + 1e-5) and float(jnp.min(img)) >= 0.5 * TEX.min() * (1 - 1e-5)
