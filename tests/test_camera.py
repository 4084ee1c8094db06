"""Primary rays follow the documented film convention (data/cornell/README.md)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxpt.camera import generate_rays, make_camera


def _reference_direction(u, v, fov, w, h, axis="x"):
    """The README formula, written independently in numpy float64 (camera looking down -z)."""
    t = np.tan(np.radians(fov) / 2)
    tx, ty = (t, t * h / w) if axis == "x" else (t * w / h, t)
    d = np.array([0.0, 0.0, -1.0]) + (2 * u - 1) * tx * np.array([1.0, 0, 0]) + (1 - 2 * v) * ty * np.array([0, 1.0, 0])
    return d / np.linalg.norm(d)


def test_pixel_rays_match_readme_formula():
    w, h = 7, 5
    for axis in ("x", "y"):
        cam = make_camera([0, 0, 3.9], [0, 0, 0], [0, 1, 0], 39.3077, w, h, fov_axis=axis)
        rng = np.random.default_rng(0)
        pix = rng.integers(0, w * h, 50)
        xi = rng.random((50, 5)).astype(np.float32)
        o, d = generate_rays(cam, jnp.asarray(pix, jnp.int32), jnp.asarray(xi))
        for k in range(50):
            r, c = divmod(int(pix[k]), w)
            ref = _reference_direction((c + xi[k, 0]) / w, (r + xi[k, 1]) / h, 39.3077, w, h, axis)
            np.testing.assert_allclose(np.asarray(d[k]), ref, atol=2e-6)
        np.testing.assert_allclose(np.asarray(o), np.broadcast_to([0, 0, 3.9], (50, 3)), atol=1e-6)


def test_row_zero_is_top_and_col_zero_is_left():
    cam = make_camera([0, 0, 3.9], [0, 0, 0], [0, 1, 0], 40.0, 4, 4)
    _, d = generate_rays(cam, jnp.array([0, 15], jnp.int32), jnp.full((2, 5), 0.5))
    assert d[0, 1] > 0 and d[0, 0] < 0  # top-left pixel looks up and left
    assert d[1, 1] < 0 and d[1, 0] > 0  # bottom-right looks down and right


def test_thin_lens_focuses_on_the_focal_plane():
    cam = make_camera([0, 0, 0], [0, 0, -1], [0, 1, 0], 30.0, 4, 4, aperture_radius=0.1, focus_distance=2.0)
    rng = np.random.default_rng(1)
    xi = rng.random((64, 5)).astype(np.float32)
    xi[:, :2] = 0.5
    o, d = generate_rays(cam, jnp.full((64,), 5, jnp.int32), jnp.asarray(xi))
    o, d = np.asarray(o), np.asarray(d)
    assert np.ptp(o[:, 0]) > 0.05  # origins spread over the lens
    t = (-2.0 - o[:, 2]) / d[:, 2]
    focus = o + t[:, None] * d
    np.testing.assert_allclose(focus, np.broadcast_to(focus[0], focus.shape), atol=1e-5)  # one point
