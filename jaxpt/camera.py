"""Pinhole and thin-lens cameras and primary-ray generation.

Conventions (the same as ``data/cornell/README.md``):

* film coordinates ``(u, v)`` in ``[0, 1]^2``, ``u`` to the right, ``v`` downwards; row 0 is the top
  of the image, pixel ``(row r, col c)`` covers ``u in [c/W, (c+1)/W]``, ``v in [r/H, (r+1)/H]``;
* ``fov`` is the FULL field of view in degrees along ``fov_axis`` ("x" = image width, "y" = height);
* ray through ``(u, v)``: ``d = normalize(forward + (2u-1) tan_x right + (1-2v) tan_y up)`` with
  ``tan_x = tan(fov/2)``, ``tan_y = tan_x H/W`` for ``fov_axis="x"`` (and symmetrically for "y");
* pixel filter (:mod:`jaxpt.pixel_filters`): each sample's film position is drawn from the
  camera's filter centred on its pixel and kept on the film, and carries weight 1; the default
  box filter draws it uniformly over the pixel square.

Motion blur: with ``shutter_motion`` (a world-space translation over the shutter interval) each
path gets its own time, uniform in the interval, and the camera (eye, lens, film) is translated by
that fraction of the motion.

A thin lens (``aperture_radius > 0``) samples the ray origin uniformly on a disk of that radius
(world units) around the eye, in the plane spanned by ``right`` and ``up``, and aims at the point the
pinhole ray hits on the plane at ``focus_distance`` along ``forward``.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jaxpt.errors import SceneError
from jaxpt.pixel_filters import BOX, PixelFilter, film_position
from jaxpt.vector import dot3


class Film(NamedTuple):
    """The image plane of a camera: ``width`` x ``height`` pixels and the half-extent tangents
    (module docs). Python numbers on the host (:attr:`Camera.film`), or () arrays where a
    compiled program must serve every image size (:meth:`traced`)."""

    width: jax.Array | int
    height: jax.Array | int
    tan_x: jax.Array | float
    tan_y: jax.Array | float

    @property
    def num_pixels(self) -> jax.Array | int:
        return self.width * self.height

    def traced(self) -> Film:
        """The same film as () int32 / float32 arrays (a jit argument: no recompilation per size)."""
        return Film(jnp.int32(self.width), jnp.int32(self.height), jnp.float32(self.tan_x), jnp.float32(self.tan_y))


class Camera(eqx.Module):
    """A camera as a pytree. Vectors are world-space float32 ``(3,)``; the basis is orthonormal.
    The film (resolution and field of view tangents) is static: :meth:`without_film` and a traced
    :class:`Film` let one compiled program render every image size."""

    eye: jax.Array
    forward: jax.Array
    right: jax.Array
    up: jax.Array
    tan_x: float = eqx.field(static=True)
    tan_y: float = eqx.field(static=True)
    aperture_radius: float = eqx.field(static=True)
    focus_distance: float = eqx.field(static=True)
    width: int = eqx.field(static=True)
    height: int = eqx.field(static=True)
    shutter_motion: tuple[float, float, float] = eqx.field(static=True, default=(0.0, 0.0, 0.0))
    pixel_filter: PixelFilter = eqx.field(static=True, default=BOX)

    @property
    def num_pixels(self) -> int:
        return self.width * self.height

    @property
    def film(self) -> Film:
        return Film(self.width, self.height, self.tan_x, self.tan_y)

    def without_film(self) -> Camera:
        """The camera with its static film fields blanked (``width = height = -1``), so that its
        pytree structure does not depend on the image size; rays then need an explicit
        :class:`Film` (:func:`generate_rays`)."""
        return Camera(self.eye, self.forward, self.right, self.up, 0.0, 0.0, self.aperture_radius,
                      self.focus_distance, -1, -1, self.shutter_motion, self.pixel_filter)

    def with_resolution(self, width: int, height: int, *, keep_fov_axis: str = "x") -> Camera:
        """The same camera at another resolution, keeping the field of view along ``keep_fov_axis``."""
        if keep_fov_axis == "x":
            tan_x = self.tan_x
            tan_y = tan_x * height / width
        else:
            tan_y = self.tan_y
            tan_x = tan_y * width / height
        return Camera(self.eye, self.forward, self.right, self.up, float(tan_x), float(tan_y),
                      self.aperture_radius, self.focus_distance, int(width), int(height), self.shutter_motion,
                      self.pixel_filter)


def make_camera(
    eye, target, up, fov: float, width: int, height: int, *, fov_axis: str = "x",
    aperture_radius: float = 0.0, focus_distance: float | None = None, where: str = "camera",
    shutter_motion=(0.0, 0.0, 0.0), pixel_filter: PixelFilter = BOX,
) -> Camera:
    """Build a :class:`Camera` (host side) from look-at parameters; raises :class:`SceneError`.

    ``fov`` in degrees (full angle along ``fov_axis``), ``width``/``height`` in pixels.
    ``focus_distance`` defaults to ``|target - eye|``. ``shutter_motion``: world-space translation of
    the whole camera over the shutter interval (motion blur; 0 = none). ``pixel_filter``: see
    :mod:`jaxpt.pixel_filters` (default: the box).
    """
    eye = np.asarray(eye, np.float64)
    target = np.asarray(target, np.float64)
    up = np.asarray(up, np.float64)
    view = target - eye
    dist = float(np.linalg.norm(view))
    if dist == 0.0:
        raise SceneError(f"{where}: degenerate camera: eye == target ({eye.tolist()})")
    forward = view / dist
    right = np.cross(forward, up)
    norm_right = float(np.linalg.norm(right))
    if np.linalg.norm(up) == 0.0 or norm_right < 1e-6 * np.linalg.norm(up):
        raise SceneError(f"{where}: degenerate camera: up {up.tolist()} is parallel to the view direction")
    right /= norm_right
    true_up = np.cross(right, forward)
    if not 0.0 < fov < 180.0:
        raise SceneError(f"{where}.fov: must be in (0, 180) degrees, got {fov}")
    if fov_axis not in ("x", "y"):
        raise SceneError(f"{where}.fov_axis: must be 'x' or 'y', got {fov_axis!r}")
    for name, n in (("width", width), ("height", height)):
        if int(n) != n or n < 1:
            raise SceneError(f"{where}.{name}: must be a positive integer, got {n}")
    half = np.tan(np.radians(fov) / 2.0)
    if fov_axis == "x":
        tan_x, tan_y = half, half * height / width
    else:
        tan_y, tan_x = half, half * width / height
    if aperture_radius < 0 or not np.isfinite(aperture_radius):
        raise SceneError(f"{where}.aperture_radius: must be finite and >= 0, got {aperture_radius}")
    focus = dist if focus_distance is None else float(focus_distance)
    if not (focus > 0 and np.isfinite(focus)):
        raise SceneError(f"{where}.focus_distance: must be finite and > 0, got {focus_distance}")
    motion = tuple(float(x) for x in np.asarray(shutter_motion, np.float64).reshape(3))
    if not all(np.isfinite(motion)):
        raise SceneError(f"{where}.shutter_motion: must be finite, got {list(motion)}")
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    return Camera(f32(eye), f32(forward), f32(right), f32(true_up), float(tan_x), float(tan_y),
                  float(aperture_radius), focus, int(width), int(height), motion, pixel_filter)


def generate_rays(camera: Camera, pixel: Int[Array, " R"], xi: Float[Array, "R 5"], film: Film | None = None
                  ) -> tuple[Float[Array, "R 3"], Float[Array, "R 3"]]:
    """Primary rays for flat pixel indices ``pixel`` (R,) int32 (``row * W + col``).

    ``xi`` (R, 5) uniform numbers in [0, 1): two for the film position (drawn from the pixel
    filter), two for the lens,
    one for the time in the shutter interval (camera motion blur). ``film``: the image plane
    (default: the camera's own; a traced one serves every image size).
    Returns origins and unit directions, each (R, 3) float32.
    """
    film = camera.film if film is None else film
    w, h = film.width, film.height
    row = (pixel // w).astype(jnp.float32)
    col = (pixel % w).astype(jnp.float32)
    u = film_position(camera.pixel_filter, xi[:, 0], col, w) / jnp.float32(w)
    v = film_position(camera.pixel_filter, xi[:, 1], row, h) / jnp.float32(h)
    sx = (2.0 * u - 1.0) * film.tan_x
    sy = (1.0 - 2.0 * v) * film.tan_y
    d = camera.forward[None, :] + sx[:, None] * camera.right[None, :] + sy[:, None] * camera.up[None, :]
    origin = jnp.broadcast_to(camera.eye, d.shape)
    if camera.aperture_radius > 0.0:
        # the pinhole ray reaches the focal plane (distance focus_distance along forward) at t = f,
        # because d's forward component is 1
        focus_point = origin + camera.focus_distance * d
        r = camera.aperture_radius * jnp.sqrt(xi[:, 2])
        phi = 2.0 * jnp.pi * xi[:, 3]
        lens = (r * jnp.cos(phi))[:, None] * camera.right[None, :] + (r * jnp.sin(phi))[:, None] * camera.up[None, :]
        origin = origin + lens
        d = focus_point - origin
    if any(m != 0.0 for m in camera.shutter_motion):
        origin = origin + xi[:, 4:5] * jnp.asarray(camera.shutter_motion, jnp.float32)[None, :]
    d = d / jnp.sqrt(dot3(d, d))[:, None]
    return origin, d
