"""Distributed ray tracing effects of the camera against geometric predictions: thin-lens depth of
field (circle of confusion) and camera motion blur.

An emitting half-plane (x > 0) at depth z, nothing else, max_depth 1: a pixel's value is Le times
the probability that its camera ray hits the half-plane, which for a thin lens of radius A focused at
distance f is a step blurred by a uniform disk of radius r = A |f/z - 1| W / (2 f tan_x) pixels,
then box-filtered over the pixel. In focus (z = f) the edge stays sharp.
"""

from __future__ import annotations

import numpy as np
import pytest

import jaxpt
from jaxpt.testing import mean_test_from_stats

W, H = 32, 2
FOV = 20.0
LE = 4.0


def _scene(z: float, aperture: float, focus: float):
    v = np.array([[0.0, -50, -z], [50, -50, -z], [50, 50, -z], [0.0, 50, -z]])
    mesh = jaxpt.MeshSpec(v, np.array([[0, 1, 2], [0, 2, 3]]), "black", (LE, LE, LE))
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov=FOV, width=W, height=H,
                           aperture_radius=aperture, focus_distance=focus)
    return jaxpt.build_scene([mesh], {"black": [0.0, 0.0, 0.0]}, cam, max_depth=1, integrator="path")


def _disk_cdf(s: np.ndarray, r: float) -> np.ndarray:
    """P(X < s) for X the x coordinate of a uniform disk of radius r."""
    if r == 0:
        return (s > 0).astype(float)
    s = np.clip(s, -r, r)
    return (r * r * np.arccos(-s / r) + s * np.sqrt(r * r - s * s)) / (np.pi * r * r)


def _predicted_row(r: float) -> np.ndarray:
    """Box-filtered blurred step; the edge (x = 0) projects to the image centre, pixel W/2."""
    x = np.linspace(0, W, W * 4000, endpoint=False) + 1 / 8000
    return LE * _disk_cdf(x - W / 2, r).reshape(W, -1).mean(axis=1)


@pytest.mark.parametrize("z", [2.0, 3.0, 6.0])
def test_defocused_edge_blurs_by_the_circle_of_confusion(z):
    focus, aperture = 3.0, 0.05
    scene = _scene(z, aperture, focus)
    res = jaxpt.render(scene, spp=2048, seed=1, batches=16, return_stderr=True, progress=False)
    row = np.asarray(res.image)[:, :, 0].mean(axis=0)
    se = np.sqrt((np.asarray(res.stderr)[:, :, 0] ** 2).sum(axis=0)) / H
    r = aperture * abs(focus / z - 1) * W / (2 * focus * np.tan(np.radians(FOV) / 2))
    expected = _predicted_row(r)
    test = mean_test_from_stats(row, se, expected, alpha=1e-3, dof=15)
    assert test.consistent, f"r = {r:.3f} px\n{test}"
    if z != focus:
        # the test can tell: a 25 % wrong blur radius would be rejected
        wrong = mean_test_from_stats(row, se, _predicted_row(1.25 * r), alpha=1e-3, dof=15)
        assert not wrong.consistent
    else:
        assert r == 0.0
        # sharp: nothing crosses the edge but float round-off of rays aimed exactly at it
        assert np.all(row[: W // 2 - 1] == 0.0) and np.all(row[W // 2 + 1:] == LE)
        assert row[W // 2 - 1] < 0.01 * LE and row[W // 2] > 0.99 * LE


def test_pinhole_is_the_zero_aperture_limit():
    a = np.asarray(jaxpt.render(_scene(2.0, 0.0, 3.0), spp=16, seed=0, progress=False))
    np.testing.assert_allclose(a[0, :, 0], _predicted_row(0.0), atol=1e-6)


def test_camera_motion_blurs_an_edge_into_a_ramp():
    # the camera translates by D along +x during the shutter: the edge at depth z sweeps
    # s = D W / (2 z tan_x) pixels to the left, so a pixel sees the emitter for the fraction
    # 1 - clip((W/2 - x) / s, 0, 1) of the shutter, box-filtered over the pixel
    z, shift = 3.0, 0.12
    v = np.array([[0.0, -50, -z], [50, -50, -z], [50, 50, -z], [0.0, 50, -z]])
    mesh = jaxpt.MeshSpec(v, np.array([[0, 1, 2], [0, 2, 3]]), "black", (LE, LE, LE))
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov=FOV, width=W, height=H,
                           shutter_motion=(shift, 0.0, 0.0))
    scene = jaxpt.build_scene([mesh], {"black": [0.0, 0.0, 0.0]}, cam, max_depth=1, integrator="path")
    res = jaxpt.render(scene, spp=2048, seed=2, batches=16, return_stderr=True, progress=False)
    row = np.asarray(res.image)[:, :, 0].mean(axis=0)
    se = np.sqrt((np.asarray(res.stderr)[:, :, 0] ** 2).sum(axis=0)) / H
    s = shift * W / (2 * z * np.tan(np.radians(FOV) / 2))

    def predicted(s):
        x = np.linspace(0, W, W * 4000, endpoint=False) + 1 / 8000
        return LE * (1 - np.clip((W / 2 - x) / s, 0, 1)).reshape(W, -1).mean(axis=1)

    test = mean_test_from_stats(row, se, predicted(s), alpha=1e-3, dof=15)
    assert test.consistent, f"s = {s:.3f} px\n{test}"
    assert s > 2 and not mean_test_from_stats(row, se, predicted(1.2 * s), alpha=1e-3, dof=15).consistent
