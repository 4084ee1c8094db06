"""Mirror, glass and GGX surfaces inside the path tracer: closed forms, estimator agreement and
adjoint = autodiff."""

from __future__ import annotations

import numpy as np
import pytest

import jaxpt
from jaxpt.scene import Material
from jaxpt.testing import compare_images, mean_test

from .conftest import adjoint_and_naive

LE = np.array([3.0, 2.0, 1.0])


def _quad(z: float, size: float, facing: float):
    """A square at depth z (plane z = const), normal (0, 0, facing)."""
    s = size
    v = np.array([[-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]]) if facing > 0 else np.array([[0, 2, 1], [0, 3, 2]])
    return v, f


def _camera(**kw):
    return jaxpt.CameraSpec(eye=(0.0, 0.0, 2.0), target=(0.0, 0.0, 0.0), fov=2.0, width=4, height=4, **kw)


def test_mirror_reflects_albedo_times_emission():
    # camera at z=2 looking down -z at a 45-degree mirror that sends the view to +x, where an emitter faces it
    mv = np.array([[-1, -1, -1], [1, -1, 1], [1, 1, 1], [-1, 1, -1]], float)  # plane x = z, normal (-1,0,1)/sqrt2
    ev = np.array([[-5, -5, -5], [-5, 5, -5], [-5, 5, 5], [-5, -5, 5]], float)  # x = -5, facing +x
    meshes = [jaxpt.MeshSpec(mv, np.array([[0, 1, 2], [0, 2, 3]]), "mirror"),
              jaxpt.MeshSpec(ev, np.array([[0, 1, 2], [0, 2, 3]]), "black", tuple(LE))]
    albedo = (0.9, 0.5, 0.25)
    for integrator in ("path", "mis"):
        scene = jaxpt.build_scene(meshes, {"mirror": Material("mirror", albedo), "black": [0, 0, 0]}, _camera(),
                                  integrator=integrator)
        assert float(scene.normals[0, 2]) > 0.5  # the mirror faces the camera
        img = np.asarray(jaxpt.render(scene, 4, 0, progress=False))
        np.testing.assert_allclose(img, np.broadcast_to(np.asarray(albedo) * LE, img.shape), rtol=1e-5)


@pytest.mark.parametrize("integrator", ["path", "mis"])
def test_glass_slab_transmits_the_fresnel_series(integrator):
    # emitter behind a glass slab (two parallel faces, closed by the far side being irrelevant at
    # normal incidence); at normal incidence F = ((n-1)/(n+1))^2 and with all internal bounces the
    # transmitted radiance is Le (1-F)^2 / (1 - F^2) = Le (1-F)/(1+F) (the 1/eta^2 and eta^2 cancel)
    ior = 2.5  # F = 0.18: the internal reflections matter
    front_v, front_f = _quad(0.0, 50.0, +1.0)
    back_v, back_f = _quad(-0.2, 50.0, -1.0)
    ev, ef = _quad(-1.0, 50.0, +1.0)
    meshes = [jaxpt.MeshSpec(front_v, front_f, "glass"), jaxpt.MeshSpec(back_v, back_f, "glass"),
              jaxpt.MeshSpec(ev, ef, "black", tuple(LE))]
    scene = jaxpt.build_scene(meshes, {"glass": Material("dielectric", (1.0, 1.0, 1.0), ior=ior),
                                       "black": [0, 0, 0]}, _camera(), integrator=integrator, rr_depth=50)
    images = np.asarray(jaxpt.render_batches(scene, 1024, 1, batches=16, progress=False)).mean(axis=(1, 2))
    f = ((ior - 1) / (ior + 1)) ** 2
    expected = LE * (1 - f) / (1 + f)
    test = mean_test(images, expected, alpha=1e-3)
    assert test.consistent, str(test)
    # sharp enough to tell the single-pass value (1-F)^2 from the full series
    assert np.all(np.abs(LE * (1 - f) ** 2 - expected) > 5 * test.stderr)


def _ggx_box(integrator: str, alpha: float):
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)[:, ::-1]  # inward
    light = trimesh.creation.box(extents=(0.5, 0.02, 0.5))
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.35)
    meshes = [jaxpt.MeshSpec(v, f, "walls"),
              jaxpt.MeshSpec(np.asarray(light.vertices) + [0, 0.9, 0], light.faces, "walls", (5.0, 5.0, 5.0)),
              jaxpt.MeshSpec(np.asarray(sphere.vertices) + [0.3, -0.5, 0], sphere.faces, "metal"),
              jaxpt.MeshSpec(np.asarray(sphere.vertices) + [-0.4, -0.5, 0.2], sphere.faces, "glass")]
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 0.95), target=(0.0, -0.3, 0.0), fov=70.0, width=12, height=12)
    mats = {"walls": [0.7, 0.6, 0.5], "metal": Material("ggx", (0.9, 0.8, 0.6), alpha=alpha),
            "glass": Material("dielectric", (1.0, 1.0, 1.0), ior=1.5)}
    # brute-force ray queries: the grid is tested against them in test_accel.py, and its programs
    # take ~3x longer to compile (most of these tests' time)
    return jaxpt.build_scene(meshes, mats, cam, integrator=integrator, accel_kind="bruteforce")


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [0.05, 0.3])
def test_estimators_agree_on_glossy_and_glass(alpha):
    a = jaxpt.render(_ggx_box("path", alpha), 1024, 1, batches=16, return_stderr=True, progress=False)
    b = jaxpt.render(_ggx_box("mis", alpha), 512, 2, batches=16, return_stderr=True, progress=False)
    report = compare_images(a.image, a.stderr, b.image, b.stderr, alpha=1e-3, a_dof=15, b_dof=15)
    assert report.consistent, str(report)
    assert np.all(report.channel_rel_stderr < 0.03)  # a ~8 % disagreement of a channel mean would show


def test_adjoint_matches_autodiff_with_all_materials():
    scene = _ggx_box("mis", 0.2).with_settings(width=6, height=6)
    p_adj, g_adj, p_nai, g_nai = adjoint_and_naive(scene, 8, 3, naive_steps=128)
    assert p_adj == pytest.approx(p_nai, rel=1e-6)
    np.testing.assert_allclose(g_adj, g_nai, rtol=1e-4, atol=1e-5)
    assert np.all(np.isfinite(g_adj)) and float(np.abs(g_adj[1]).sum()) > 0  # metal albedo used
