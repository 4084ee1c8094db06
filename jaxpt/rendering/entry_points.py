"""Rendering entry points: images, batches, standard errors and gradients.

Each entry point validates its settings once (:func:`jaxpt.rendering.core.plan_render`, over the
scene's :class:`jaxpt.RenderOptions`) and then runs one of two things: inside JAX transformations
(the scene or seed holds tracers) the pure core :mod:`jaxpt.rendering.core`; outside, the host
driver :mod:`jaxpt.rendering.driver` (devices, progress, timing, gathering). Both give the same bits.

``render(scene, spp, seed)`` returns the ``(H, W, 3)`` float32 linear-RGB image (row 0 = top), the
box-filtered mean radiance of each pixel. The ``spp`` samples per pixel are split into ``batches``
independent batches of ``spp / batches`` samples; the image is their mean and the per-pixel standard
error is ``std(batch images, ddof=1) / sqrt(batches)``. Memory is bounded by the lane count and the
batches rendered per call (``group``), never by spp.

Differentiation w.r.t. the scene's parameters (:meth:`jaxpt.Scene.params`: albedos and their
textures, emission, GGX roughness, the media's albedo and extinction, the environment's radiance;
geometry, visibility and the camera are not differentiated), chosen by ``grad_mode``:

* ``"adjoint"`` (default): reverse mode (``jax.grad``, ``jax.vjp``) through a path-replay adjoint
  (``jax.custom_vjp``): memory independent of spp and of path length, for every parameter but the
  environment's radiance (:func:`adjoint_param_names`). Not usable with ``jax.jvp``.
* ``"forward"``: forward mode (``jax.jvp``, ``jax.jacfwd``) through the same scheduler (the tangents
  ride along the loop), e.g. for Levenberg-Marquardt Jacobians. Not usable with ``jax.grad``.
* ``"naive"``: plain autodiff through a ``lax.scan`` unrolled to ``naive_steps`` bounces; both modes,
  memory grows with spp x depth -- a check for the other two, on small images.

All three trace identical paths for the same seed, so their images agree to float precision
(``"naive"`` up to its truncation at ``naive_steps``).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxpt.compile_options import holds_tracers
from jaxpt.errors import RenderSettingsError
from jaxpt.rendering.core import (
    ADJOINT_PARAMETERS_ONLY,
    check_grad_mode,
    plan_render,
    render_images,
    split_table,
)
from jaxpt.rendering.driver import drive_images, drive_table_gradients, host_plan
from jaxpt.scene import Scene


class RenderResult(NamedTuple):
    """Image ``(H, W, 3)``, its per-pixel standard error ``(H, W, 3)`` (NaN if ``batches < 2``),
    the spp, the number of batches, the wall time in seconds and the part of it spent compiling
    (0 when the programs were already compiled in this process)."""

    image: jax.Array
    stderr: jax.Array
    spp: int
    batches: int
    seconds: float
    compile_seconds: float = 0.0


def _traced(scene, seed, devices, distributed: bool, progress) -> bool:
    """Whether the call is inside a JAX transformation (the scene or seed, or any pytree passed
    as ``scene``, holds tracers): it then runs the pure core, and the host driver's own options
    are an error rather than dropped."""
    tracing = holds_tracers((scene, seed))
    if tracing and (devices is not None or distributed or progress):
        raise RenderSettingsError(
            "devices, distributed and progress belong to the host driver; inside jax.jit, jax.grad, "
            "jax.jvp or jax.vmap a render is one traced program on one device (leave them unset)")
    return tracing


def render_batches(scene: Scene, spp: int = 64, seed: int | Array = 0, *, batches: int | None = None,
                   max_depth: int | None = None, rr_depth: int | None = None, lanes: int | None = None,
                   group: int | None = None, grad_mode: str = "adjoint", naive_steps: int = 64,
                   progress: bool | None = None, sampler: str | None = None, devices=None,
                   distributed: bool = False) -> Float[Array, "B H W 3"]:
    """The independent batch images ``(B, H, W, 3)``, each the mean of ``spp / B`` samples per pixel.

    Batch ``b`` uses keys folded from ``PRNGKey(seed)`` and ``b``; see :func:`render`. Inside JAX
    transformations this is :func:`jaxpt.rendering.core.render_images` (one device; ``devices``,
    ``distributed`` and ``progress=True`` raise). Outside, the host driver
    (:mod:`jaxpt.rendering.driver`) shards the scheduler calls (``group`` batches each) over
    ``devices`` (default: all local devices) with ``jax.shard_map``, one call per device at a
    time, and, with ``distributed=True`` under ``jax.distributed``, over processes, in one
    compiled program for every image size, spp and batch count. A call's result does not depend
    on where it runs, so for the same plan (seed, batches, ``group``) the result is identical bit
    for bit to a single-device render, and to the traced core except for batches of more than
    :attr:`jaxpt.options.ExecutionOptions.driver_slots` pixels, which the driver cuts into pieces (equal to
    float rounding). With ``group=None`` the plan gives every
    device a call (see :func:`jaxpt.rendering.core.plan_render`), which on more devices can mean
    smaller calls: the same samples, summed in another order (equal to float rounding).
    """
    return _render_batches(scene, spp, seed, batches=batches, max_depth=max_depth, rr_depth=rr_depth,
                           lanes=lanes, group=group, grad_mode=grad_mode, naive_steps=naive_steps,
                           progress=progress, sampler=sampler, devices=devices, distributed=distributed)[0]


def _render_batches(scene: Scene, spp: int, seed: int | Array, *, batches, devices, distributed, progress, grad_mode,
                    naive_steps, **settings) -> tuple[Float[Array, "B H W 3"], float]:
    """:func:`render_batches` and the compile seconds measured by the host driver (0 when traced)."""
    check_grad_mode(grad_mode)
    if _traced(scene, seed, devices, distributed, progress):
        return render_images(scene, plan_render(scene, spp, batches=batches, **settings), seed, grad_mode,
                             naive_steps), 0.0
    plan = host_plan(scene, spp, devices, distributed, batches=batches, **settings)
    images, compile_seconds = drive_images(scene, plan, seed, grad_mode, naive_steps, progress, devices, distributed)
    return jnp.asarray(images), compile_seconds


def batch_stderr(images: Float[Array, "B ..."]) -> Float[Array, " ..."]:
    """Standard error of the mean over axis 0: ``std(ddof=1) / sqrt(B)``; NaN for ``B < 2``."""
    images = jax.lax.stop_gradient(images)
    b = images.shape[0]
    if b < 2:
        return jnp.full(images.shape[1:], jnp.nan, images.dtype)
    return jnp.std(images, axis=0, ddof=1) / math.sqrt(b)


def render(scene: Scene, spp: int = 64, seed: int | Array = 0, *, batches: int | None = None,
           max_depth: int | None = None, rr_depth: int | None = None, lanes: int | None = None,
           group: int | None = None, grad_mode: str = "adjoint", naive_steps: int = 64,
           progress: bool | None = None, return_stderr: bool = False, sampler: str | None = None,
           devices=None, distributed: bool = False):
    """Render ``scene``: ``(H, W, 3)`` float32 linear radiance, row 0 = top.

    ``spp`` samples per pixel in ``batches`` independent batches (default: the largest divisor of spp
    up to 16); the same (scene, spp, seed, batches, lanes, group) gives the same image bit for bit
    on XLA:CPU (other lanes or groups sum the same samples in another order: equal to float
    rounding; on GPUs scatter-adds are atomic, see the README), different seeds are independent. ``max_depth``/``rr_depth`` override the scene's integrator settings; ``lanes`` is
    the number of paths in flight (memory ~ lanes x 200 bytes); ``group`` batches per compiled call.
    ``sampler``: ``"stratified"`` (default: film positions and first bounces stratified within each
    batch) or ``"independent"``. With ``return_stderr=True`` returns a :class:`RenderResult`.
    Differentiable w.r.t. ``scene.albedo`` as described in the module docs (``grad_mode``).

    A scene whose integrator is ``"sppm"`` is rendered by :func:`jaxpt.rendering.sppm.render_sppm`
    with ``spp`` iterations (one camera path per pixel each); it is consistent, not unbiased, so
    ``return_stderr=True`` raises :class:`RenderSettingsError` (no unbiased standard error exists;
    use ``render_sppm(..., runs=k)`` for the spread of independent runs); ``lanes`` are then
    photon lanes, and the settings photon mapping has no use for (batches, group, sampler,
    grad_mode, devices, distributed) raise, as does a traced call (use :func:`jaxpt.sppm_image`).
    """
    if scene.integrator == "sppm":
        from jaxpt.rendering.sppm import NO_STDERR, render_sppm

        if return_stderr:
            raise RenderSettingsError(f"{scene.source}: {NO_STDERR}")
        unused = [name for name, value, default in (
            ("batches", batches, None), ("group", group, None), ("sampler", sampler, None),
            ("grad_mode", grad_mode, "adjoint"), ("devices", devices, None), ("distributed", distributed, False))
            if value != default]
        if unused:
            raise RenderSettingsError(f"{scene.source}: photon mapping (integrator 'sppm') does not take "
                                      f"{', '.join(unused)}; see jaxpt.render_sppm")
        if _traced(scene, seed, None, False, False):
            raise RenderSettingsError(f"{scene.source}: render() of a photon-mapping scene runs on the host; "
                                      "inside jax transformations use jaxpt.sppm_image")
        return jnp.asarray(render_sppm(scene, spp, seed, max_depth=max_depth, rr_depth=rr_depth, lanes=lanes,
                                       progress=progress).image)
    start = time.perf_counter()
    images, compile_seconds = _render_batches(
        scene, spp, seed, batches=batches, max_depth=max_depth, rr_depth=rr_depth, lanes=lanes, group=group,
        grad_mode=grad_mode, naive_steps=naive_steps, progress=progress, sampler=sampler, devices=devices,
        distributed=distributed)
    image = jnp.mean(images, axis=0)
    if not return_stderr:
        return image
    return RenderResult(image, batch_stderr(images), int(spp), int(images.shape[0]),
                        time.perf_counter() - start, compile_seconds)


def albedo_gradient_batches(scene: Scene, cotangent: Float[ArrayLike, "H W 3"], spp: int = 64, seed: int = 0, *,
                            batches: int | None = None, max_depth: int | None = None,
                            rr_depth: int | None = None, lanes: int | None = None,
                            group: int | None = None, progress: bool | None = None,
                            sampler: str | None = None, devices=None, distributed: bool = False
                            ) -> Float[Array, "B M 3"]:
    """Per-batch path-replay gradients ``(B, M, 3)`` of ``<cotangent, image>`` w.r.t. the albedos.

    ``cotangent`` is ``(H, W, 3)`` (d loss / d image); the mean over the batches is the gradient of
    ``<cotangent, render(scene, spp, seed, batches=B)>``, their spread gives its standard error.
    A ``seed`` other than the primal render's gives a decorrelated gradient estimate. ``devices``
    and ``distributed`` spread the work as in :func:`render_batches`. The row of a textured
    material is the sum of its texels' gradients: the derivative w.r.t. adding the same amount
    to every texel (per channel); :func:`param_gradient_batches` gives the texels' own.
    """
    names = [f"{n}.albedo" for m, n in enumerate(scene.material_names) if m not in scene.null_materials]
    grads = param_gradient_batches(scene, cotangent, spp, seed, names=names, batches=batches, max_depth=max_depth,
                                   rr_depth=rr_depth, lanes=lanes, group=group, progress=progress,
                                   sampler=sampler, devices=devices, distributed=distributed)
    rows = {n: grads[n].reshape(grads[n].shape[0], -1, 3).sum(axis=1) for n in names}
    zero = jnp.zeros_like(next(iter(rows.values())))  # a null material has no albedo: gradient 0
    return jnp.stack([rows.get(f"{n}.albedo", zero) for n in scene.material_names], axis=1)


def param_gradient_batches(scene: Scene, cotangent: Float[ArrayLike, "H W 3"], spp: int = 64, seed: int = 0, *,
                           names=None, **kw) -> dict[str, Float[Array, "B ..."]]:
    """Per-batch path-replay gradients of ``<cotangent, image>`` w.r.t. the named parameters
    (:meth:`jaxpt.Scene.params`; default: all albedos, emitters and GGX roughnesses):
    ``{name: (B, *shape)}``, e.g. ``(B, 3)`` for a constant albedo, ``(B, H, W, 3)`` for a
    texture, ``(B,)`` for a roughness. Keywords as in :func:`albedo_gradient_batches`;
    ``"<emitter>.emission"`` gives ``(B, 3)``, the sum over the mesh's triangles. The environment's
    radiance is not differentiated by the adjoint (an error; use ``jax.jvp`` with
    ``grad_mode="forward"``). The gradients w.r.t. the adjoint's tables are mapped to the
    parameters by the ``jax.vjp`` of :meth:`jaxpt.Scene.param_tables`."""
    adjoint = adjoint_param_names(scene)
    names = adjoint if names is None else tuple(names)
    scene.check_param_names(names)
    if not all(n in adjoint for n in names):
        raise RenderSettingsError(f"{scene.source}: param_gradient_batches: {ADJOINT_PARAMETERS_ONLY}")
    flags = adjoint_flags(names)
    table = table_gradient_batches(scene, cotangent, spp, seed, **flags, **kw)
    current = scene.params()
    _, pull = jax.vjp(scene.param_tables, {n: current[n] for n in names})
    return jax.vmap(lambda *g: pull(g)[0])(*split_table(scene, table, flags["with_emission"], flags["with_alpha"]))


#: Parameter name suffixes the path-replay adjoint differentiates.
ADJOINT_SUFFIXES = (".albedo", ".emission", ".alpha", ".sigma_t")


def adjoint_param_names(scene: Scene) -> tuple[str, ...]:
    """The parameters of ``scene`` that the path-replay adjoint differentiates: the materials'
    albedos and roughness, the emitters' radiance and the media's albedo and extinction (not the
    environment)."""
    return tuple(n for n in scene.param_names() if n.endswith(ADJOINT_SUFFIXES))


def adjoint_flags(names) -> dict[str, bool]:
    """The adjoint's ``with_emission``/``with_alpha``/``with_albedo`` for parameter names."""
    return {"with_emission": any(n.endswith(".emission") for n in names),
            "with_alpha": any(n.endswith(".alpha") for n in names),
            "with_albedo": any(n.endswith(".albedo") for n in names)}


def table_gradient_batches(scene: Scene, cotangent: Float[ArrayLike, "H W 3"], spp: int = 64, seed: int = 0, *,
                           batches: int | None = None, max_depth: int | None = None,
                           rr_depth: int | None = None, lanes: int | None = None,
                           group: int | None = None, progress: bool | None = None,
                           sampler: str | None = None, devices=None, distributed: bool = False,
                           with_emission: bool = False, with_alpha: bool = False,
                           with_albedo: bool = True) -> Float[Array, "B K 3"]:
    """Per-batch path-replay gradients ``(B, K, 3)`` w.r.t. the rows of the joint albedo table
    (the ``M`` albedos, then the texels of a textured scene; see :mod:`jaxpt.textures`),
    ``with_emission`` then the emission of each emissive triangle, ``with_alpha`` then each
    material's GGX roughness (:func:`jaxpt.rendering.core.split_table`). Host only (the traceable
    gradient is ``jax.grad`` of :func:`render`, or :func:`jaxpt.rendering.core.table_vjp`)."""
    if _traced((scene, cotangent), seed, None, False, False):
        raise RenderSettingsError("the gradient batches run on the host; inside jax transformations take "
                                  "jax.grad / jax.vjp of jaxpt.render, or jaxpt.rendering.core.table_vjp")
    plan = host_plan(scene, spp, devices, distributed, batches=batches, max_depth=max_depth, rr_depth=rr_depth,
                     lanes=lanes, group=group, sampler=sampler)
    h, w = scene.camera.height, scene.camera.width
    ct = np.asarray(cotangent, np.float32)
    if ct.shape != (h, w, 3):
        raise RenderSettingsError(f"cotangent must have shape {(h, w, 3)}, got {ct.shape}")
    return jnp.asarray(drive_table_gradients(scene, plan, seed, ct, (with_emission, with_alpha, with_albedo),
                                             progress, devices, distributed))


def samples_per_second(result: RenderResult, scene: Scene) -> float:
    """Path samples per second of a finished render, compile time excluded."""
    return result.spp * scene.camera.num_pixels / max(result.seconds - result.compile_seconds, 1e-12)


__all__ = [
    "RenderResult",
    "albedo_gradient_batches",
    "batch_stderr",
    "param_gradient_batches",
    "render",
    "render_batches",
    "samples_per_second",
    "table_gradient_batches",
]
