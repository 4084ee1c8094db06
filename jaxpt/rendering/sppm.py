"""Photon-mapping renders (host driver): ``render_sppm(scene, iterations, seed)``.

Stochastic progressive photon mapping (:mod:`jaxpt.integrators._sppm`) renders the same quantity as
the path tracer, the ``(H, W, 3)`` linear-RGB box-filtered pixel radiance (row 0 = top, same camera,
``max_depth`` and ``rr_depth`` conventions), with a different error: it is **consistent, not
unbiased**. Its bias (the blur of the density estimate over the gather radius) and its variance
both vanish as the iterations grow (radius ``R_i^2 ~ i^(alpha - 1)``), but at any finite iteration
count the image is biased, so it has **no unbiased standard error**. ``runs > 1`` renders
independent runs and reports their spread (``std(ddof=1) / sqrt(runs)`` of the run images), which
measures the noise of the mean and says nothing about the bias.

Defaults (per scene, :class:`jaxpt.SPPMOptions`): photons per iteration = the pixel count
(at least 16,384); initial radius = 1/100 of the scene's bounding-box diagonal; ``alpha = 2/3``;
direct light at the visible points by next-event estimation.

Compilation: :func:`render_sppm` renders in a pixel pool (:func:`pixel_pool`: the next power of
two of pixels, at least ``ExecutionOptions.min_pixel_pool``) with the film traced, so one compiled iteration
serves every image size in a pool; :func:`sppm_image` (traceable) is exact-size.

Memory per iteration: visible points ``Q x ~90`` bytes (Q pool rows), photon lanes ``lanes x ~80``
bytes, the deposit buffer ``buffer x ~64`` bytes plus its hash table (``2 x buffer`` to
``4 x buffer`` int32), and the gather's ``Q x 8`` candidate segments and ``chunk`` pairs. None of it
grows with the photon count or the iterations.
"""

from __future__ import annotations

import time
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxpt.camera import Film
from jaxpt.compile_options import scene_jit
from jaxpt.errors import RenderSettingsError, TraversalBoundError
from jaxpt.integrators._sppm import SPPMWork, estimate, initial_state, sppm_iteration
from jaxpt.options import ExecutionOptions, check_integer
from jaxpt.sampling import seed_key
from jaxpt.scene import Scene

#: The fewest photons per iteration by default (else one per pixel).
MIN_DEFAULT_PHOTONS = 1 << 14
#: Initial radius as a fraction of the scene's bounding-box diagonal.
DEFAULT_RADIUS_FRACTION = 0.01
def pixel_pool(num_pixels: int, minimum: int = ExecutionOptions.min_pixel_pool) -> int:
    """Rows of the pixel pool :func:`render_sppm` renders an image of ``num_pixels`` pixels in: the
    power of two >= it, at least ``minimum`` (the scene's ``ExecutionOptions.min_pixel_pool``). The
    image size is a traced value, so one compiled program serves every image whose pixels fit the
    same pool (e.g. 64x64 to 90x90)."""
    return max(minimum, 1 << (int(num_pixels) - 1).bit_length())

NO_STDERR = ("SPPM is consistent but not unbiased: its image is biased at any finite number of "
             "iterations, so no unbiased standard error exists. Use runs > 1 for the spread of "
             "independent runs (the noise only, not the bias).")


class Snapshot(NamedTuple):
    """A progressive estimate after some iterations: ``image`` (H, W, 3), its ``photon_image`` part
    (the gathered photons: the image minus the emission and next-event estimates), and the
    seconds since the run's first iteration started (compile excluded)."""

    image: np.ndarray
    photon_image: np.ndarray
    seconds: float


class SPPMResult(NamedTuple):
    """An SPPM render: ``image`` (H, W, 3) linear RGB (the mean of the runs), ``spread`` (H, W, 3)
    the standard deviation of the run images over sqrt(runs) (``None`` for one run; noise only),
    ``radius`` (H, W) the final gather radii of the first run (world units), the settings used,
    wall and compile seconds, and ``snapshots`` ``{iterations: Snapshot}`` of the first run (with
    ``snapshots=``).
    ``stderr`` is always ``None``: see ``note``."""

    image: np.ndarray
    spread: np.ndarray | None
    radius: np.ndarray
    iterations: int
    photons: int
    initial_radius: float
    alpha: float
    direct: str
    runs: int
    seconds: float
    compile_seconds: float
    snapshots: dict | None = None
    stderr: None = None
    note: str = NO_STDERR


class SPPMSettings(NamedTuple):
    """Resolved settings: the static ``work``, the photons per iteration, ``alpha`` and the initial
    radius (world units)."""

    work: SPPMWork
    photons: int
    alpha: float
    radius: float

    def traced(self) -> tuple[jax.Array, jax.Array]:
        """``(photons, alpha)`` as the traced arguments of `sppm_iteration`."""
        return jnp.int32(self.photons), jnp.float32(self.alpha)


@scene_jit(static_argnames=("work",), donate_argnames=("state",))
def _iteration(scene: Scene, state, root, iteration, photons, alpha, film: Film, work: SPPMWork):
    """One iteration over a pixel pool; ``scene``'s film blanked, ``film`` traced (no image size
    is compiled in, only the pool's rows)."""
    return sppm_iteration(scene, state, root, iteration, photons, alpha, work, film)


@partial(jax.jit, static_argnames=("iterations", "work"))
def _image(scene: Scene, root, radius, photons, alpha, iterations: int, work: SPPMWork):
    state = initial_state(scene.camera.num_pixels, radius)
    body = lambda i, st: sppm_iteration(scene, st, root, i, photons, alpha, work)
    state = jax.lax.fori_loop(0, iterations, body, state)
    img = estimate(state, iterations, photons).reshape(scene.camera.height, scene.camera.width, 3)
    return jnp.where(state.exceeded > 0, jnp.nan, img)


def sppm_image(scene: Scene, iterations: int, seed: int = 0, **settings) -> jax.Array:
    """The ``(H, W, 3)`` SPPM image of one run as a traceable JAX function (no progress, no host
    loop): ``render_sppm(scene, iterations, seed, **settings).image`` of one run (equal to float
    rounding: the iterations are fused into one program), differentiable w.r.t. ``scene.albedo`` in
    **forward mode** (``jax.jvp``, ``jax.jacfwd``).
    ``settings``: ``photons``, ``radius``, ``alpha``, ``direct``, ``max_depth``, ``rr_depth``,
    ``lanes`` as for :func:`render_sppm`. A ray stopped by the traversal bound makes the image NaN."""
    iterations = check_integer(iterations, "iterations")
    st = sppm_settings(scene, **settings)
    return _image(scene, jax.random.fold_in(seed_key(seed), 0), jnp.float32(st.radius), *st.traced(),
                  iterations, st.work)


def sppm_settings(scene: Scene, *, photons: int | None = None, radius: float | None = None,
                  alpha: float | None = None, direct: str | None = None, max_depth: int | None = None,
                  rr_depth: int | None = None, lanes: int | None = None) -> SPPMSettings:
    """The iteration settings: arguments over the scene's :class:`jaxpt.RenderOptions` (validated
    there: raises :class:`RenderSettingsError`); ``lanes`` are photon paths in flight (default: the
    scene's ``ExecutionOptions.photon_lanes``)."""
    options = scene.options.replace(max_depth=max_depth, rr_depth=rr_depth, sppm=scene.sppm.replace(
        photons=photons, radius=radius, alpha=alpha, direct=direct))
    opt = options.sppm
    p = max(scene.camera.num_pixels, MIN_DEFAULT_PHOTONS) if opt.photons is None else opt.photons
    r = DEFAULT_RADIUS_FRACTION * scene.extent if opt.radius is None else opt.radius
    a, d, depth, rr = opt.alpha, opt.direct, options.max_depth, options.rr_depth
    ex = options.execution
    n_lanes = ex.photon_lanes if lanes is None else check_integer(lanes, "lanes")
    n_lanes = min(n_lanes, p)
    work = SPPMWork(lanes=n_lanes, buffer=ex.photon_buffer_per_lane * n_lanes, direct=str(d), max_depth=depth,
                    rr_depth=rr)
    return SPPMSettings(work, p, float(a), float(r))


def render_sppm(scene: Scene, iterations: int | None = None, seed: int = 0, *, photons: int | None = None,
                radius: float | None = None, alpha: float | None = None, direct: str | None = None,
                max_depth: int | None = None, rr_depth: int | None = None, lanes: int | None = None,
                runs: int = 1, progress: bool | None = None, snapshots: tuple[int, ...] = ()) -> SPPMResult:
    """Render ``scene`` with stochastic progressive photon mapping; see the module docs.

    ``iterations`` (default: the scene's, 64) each trace one camera path per pixel and ``photons``
    photons; run ``r`` of ``runs`` uses keys folded from ``PRNGKey(seed)`` and ``r``, so runs are
    independent and the same arguments give the same image. The other arguments override the
    scene's :class:`jaxpt.SPPMOptions` and depths. The progress bar counts iterations.
    ``snapshots``: iteration counts (<= ``iterations``) at which the first run's estimate is kept
    (a progressive render's prefix is the render with fewer iterations: the same bits).
    Raises :class:`TraversalBoundError` if a ray hit the traversal bound (a bug).
    """
    from jaxpt.rendering.driver import driver_scene, progress_bar

    if scene.emission_textured:
        raise RenderSettingsError(f"{scene.source}: sppm does not support emission textures (photons leave "
                                  "emitters with constant radiance); use the mis, nee or path integrator")
    n_it = check_integer(scene.sppm.iterations if iterations is None else iterations, "iterations")
    runs = check_integer(runs, "runs")
    keep = sorted({int(k) for k in snapshots})
    if keep and not 1 <= keep[0] <= keep[-1] <= n_it:
        raise RenderSettingsError(f"snapshots must lie in [1, iterations={n_it}], got {tuple(snapshots)}")
    shots: dict[int, Snapshot] = {}
    st = sppm_settings(scene, photons=photons, radius=radius, alpha=alpha, direct=direct,
                       max_depth=max_depth, rr_depth=rr_depth, lanes=lanes)
    work, r0, traced = st.work, st.radius, st.traced()
    t0 = time.perf_counter()
    h, w, num_pixels = scene.camera.height, scene.camera.width, scene.camera.num_pixels
    pool = pixel_pool(num_pixels, scene.options.execution.min_pixel_pool)
    kscene, film = driver_scene(scene), scene.camera.film.traced()
    pixels = lambda x: np.asarray(x)[:num_pixels]  # the image's rows of the pool
    images, radii = [], []
    compile_seconds = 0.0
    step = None
    with progress_bar(n_it * runs, progress, "sppm (compiling)", unit="iteration") as bar:
        for r in range(runs):
            root = jax.random.fold_in(seed_key(seed), r)
            state = initial_state(num_pixels, r0, pool)
            if step is None:
                tc = time.perf_counter()
                step = _iteration.for_scene(kscene).lower(kscene, state, root, jnp.int32(0), *traced, film, work=work).compile()
                compile_seconds = time.perf_counter() - tc
                bar.set_description("sppm")
            t_run = time.perf_counter()
            for i in range(n_it):
                state = step(kscene, state, root, jnp.int32(i), *traced, film)
                bar.update(1)
                if r == 0 and i + 1 in keep:
                    img = pixels(estimate(state, i + 1, st.photons)).reshape(h, w, 3)
                    direct = pixels(state.direct).reshape(h, w, 3) / (i + 1)
                    shots[i + 1] = Snapshot(img, img - direct, time.perf_counter() - t_run)
            bad = int(state.exceeded)
            if bad:
                raise TraversalBoundError(
                    f"{bad} ray(s) were stopped by the traversal bound of {scene.accel.step_bound} steps "
                    "(a jaxpt bug: please report it with the scene)")
            images.append(pixels(estimate(state, n_it, st.photons)).reshape(h, w, 3))
            radii.append(pixels(state.radius).reshape(h, w))
    stack = np.stack(images)
    spread = stack.std(axis=0, ddof=1) / np.sqrt(runs) if runs > 1 else None
    return SPPMResult(stack.mean(axis=0), spread, radii[0], n_it, st.photons, r0, st.alpha, work.direct,
                      runs, time.perf_counter() - t0, compile_seconds, shots or None)


__all__ = ["NO_STDERR", "SPPMResult", "SPPMSettings", "Snapshot", "pixel_pool", "render_sppm", "sppm_image",
           "sppm_settings"]
