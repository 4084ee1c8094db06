"""Rendering entry points: batches, standard errors, progress, differentiation modes.

``render(scene, spp, seed)`` returns the ``(H, W, 3)`` float32 linear-RGB image (row 0 = top), the
box-filtered mean radiance of each pixel. The ``spp`` samples per pixel are split into ``batches``
independent batches of ``spp / batches`` samples; the image is their mean and the per-pixel standard
error is ``std(batch images, ddof=1) / sqrt(batches)``. Memory is bounded by the lane count and the
batches rendered per call (``group``), never by spp.

Differentiation w.r.t. ``scene.albedo`` (``(M, 3)``) and the albedo textures' ``scene.texels``
(``(T, 3)``; see :meth:`jaxpt.Scene.params`; geometry, visibility, emission and camera are not
differentiated), chosen by ``grad_mode``:

* ``"adjoint"`` (default): reverse mode (``jax.grad``, ``jax.vjp``) through a path-replay adjoint
  (``jax.custom_vjp``): memory independent of spp and of path length. Not usable with ``jax.jvp``.
* ``"forward"``: forward mode (``jax.jvp``, ``jax.jacfwd``) through the same scheduler (the tangents
  ride along the loop), e.g. for Levenberg-Marquardt Jacobians. Not usable with ``jax.grad``.
* ``"naive"``: plain autodiff through a ``lax.scan`` unrolled to ``naive_steps`` bounces; both modes,
  memory grows with spp x depth -- a check for the other two, on small images.

All three trace identical paths for the same seed, so their images agree to float precision
(``"naive"`` up to its truncation at ``naive_steps``).
"""

from __future__ import annotations

import math
import sys
import time
from functools import partial
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxpt.errors import RenderSettingsError, TraversalBoundError
from jaxpt.integrators.naive import naive_images
from jaxpt.integrators.schedule import (
    REPLAY_SAMPLES,
    Job,
    Kernel,
    Work,
    adjoint_call,
    adjoint_gradients,
    alpha_rows,
    emission_rows,
    media_rows,
    primal_advance,
    primal_images,
    primal_images_and_samples,
    primal_running,
    primal_samples_done,
    primal_slots,
    primal_start,
    table_rows,
)
from jaxpt.sampling import SAMPLERS, Strata, seed_key
from jaxpt.scene import Scene

GRAD_MODES = ("adjoint", "forward", "naive")
#: Paths in flight per scheduler call on the CPU, and on accelerators (GPU: wide loops).
DEFAULT_LANES = 8192
DEFAULT_LANES_ACCELERATOR = 1 << 18
SAMPLES_PER_CALL = 1 << 20
#: The host driver's accumulator rows: (batch, pixel) slots one scheduler call can hold (12 bytes
#: each). Calls of whole batches are planned to fit it; a batch of more pixels is split.
DRIVER_SLOTS = 1 << 18
#: ... and the most batches one of its calls can span (the rows of the call's batch-key table).
DRIVER_BATCHES = 1024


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


ADJOINT_ONLY_ALBEDO = (
    "reverse-mode gradients with grad_mode='adjoint' (the path-replay adjoint, the default) are "
    "w.r.t. the albedos, albedo texels, emission, GGX roughness and media only; for another scene parameter "
    "(environment radiance, camera, ...) use grad_mode='naive' (autodiff of the unrolled renderer) "
    "or forward mode (jax.jvp with grad_mode='forward')")


class Tables(NamedTuple):
    """The scene tables the path-replay adjoint differentiates (:meth:`jaxpt.Scene.param_tables`)."""

    albedo: jax.Array    # (M, 3)
    texels: jax.Array    # (T, 3)
    emission: jax.Array  # (N, 3) per triangle
    alpha: jax.Array     # (M,) GGX roughness
    emit_texels: jax.Array  # (E, 3) emission textures' texels
    med_albedo: jax.Array   # (K, 3) media's single-scattering albedo
    med_sigma_t: jax.Array  # (K, 3) media's extinction


def scene_tables(scene: Scene) -> Tables:
    return Tables(scene.albedo, scene.texels, scene.emission, scene.mat_alpha, scene.emit_texels, scene.med_albedo,
                  scene.med_sigma_t)


def _with_tables(scene: Scene, tables: Tables) -> Scene:
    return eqx.tree_at(lambda s: (s.albedo, s.texels, s.emission, s.mat_alpha, s.emit_texels, s.med_albedo,
                                  s.med_sigma_t), scene, tuple(tables))


class _Flag(eqx.Module):
    """A static bool carried through a custom_vjp's residuals (no array leaves)."""

    value: bool = eqx.field(static=True)


def split_table(scene: Scene, grad: jax.Array, with_emission: bool, with_alpha: bool = False) -> Tables:
    """The adjoint's joint-table gradient ``(..., R, 3)`` (rows as in
    :func:`jaxpt.integrators.schedule.adjoint_gradients`) as :class:`Tables` with leading axes
    ``...`` (zeros for the parts it does not hold)."""
    lead = grad.shape[:-2]
    num_mat, num_table = scene.albedo.shape[0], table_rows(scene)
    texels = grad[..., num_mat:num_table, :] if scene.textured else jnp.zeros(lead + scene.texels.shape)
    emission = jnp.zeros(lead + scene.emission.shape, jnp.float32)
    emit_texels = jnp.zeros(lead + scene.emit_texels.shape, jnp.float32)
    num_emission = emission_rows(scene, with_emission)
    if num_emission:
        k = scene.lights.count
        emission = emission.at[..., scene.lights.tri, :].add(grad[..., num_table:num_table + k, :])
        if scene.emission_textured:
            emit_texels = grad[..., num_table + k:num_table + num_emission, :]
    first = num_table + num_emission
    alpha = grad[..., first:first + num_mat, 0] if with_alpha else jnp.zeros(lead + (num_mat,), jnp.float32)
    k = media_rows(scene) // 2
    if k:
        m_first = first + alpha_rows(scene, with_alpha)
        med_albedo, med_sigma = grad[..., m_first:m_first + k, :], grad[..., m_first + k:m_first + 2 * k, :]
    else:
        med_albedo = med_sigma = jnp.zeros(lead + scene.med_albedo.shape, jnp.float32)
    return Tables(grad[..., :num_mat, :], texels, emission, alpha, emit_texels, med_albedo, med_sigma)


@partial(jax.custom_vjp, nondiff_argnums=(0, 1))
def _adjoint_images(work: Work, keep: bool, tables: Tables, scene, root, first_batch):
    return primal_images(_with_tables(scene, tables), root, first_batch, work)


def _adjoint_fwd(work, keep, tables, scene, root, first_batch):
    # symbolic zeros: each input arrives as (value, perturbed); a perturbed scene leaf other than
    # the tables would silently get a zero gradient from this adjoint, so it is an error. The
    # emission and roughness gradients are computed only when they are differentiated. ``keep``:
    # the forward pass keeps each sample's radiance (12 bytes a sample), so that the adjoint
    # replays each path once instead of tracing it again first
    if any(leaf.perturbed for leaf in jax.tree_util.tree_leaves(scene)):
        raise RenderSettingsError(ADJOINT_ONLY_ALBEDO)
    flags = (_Flag(bool(tables.emission.perturbed or tables.emit_texels.perturbed)), _Flag(bool(tables.alpha.perturbed)),
             _Flag(bool(tables.albedo.perturbed or tables.texels.perturbed)))
    tables, scene, root, first_batch = (
        jax.tree_util.tree_map(lambda x: x.value, a) for a in (tables, scene, root, first_batch))
    full = _with_tables(scene, tables)
    if keep:
        images, samples = primal_images_and_samples(full, root, first_batch, work)
    else:
        images, samples = primal_images(full, root, first_batch, work), None
    return images, (tables, scene, root, first_batch, samples, flags)


def _adjoint_bwd(work, keep, res, ct):
    tables, scene, root, first_batch, samples, (with_emission, with_alpha, with_albedo) = res
    scene = _with_tables(scene, tables)
    grad = adjoint_gradients(scene, root, first_batch, work, ct, with_emission.value, with_alpha.value,
                             radiance=samples, with_albedo=with_albedo.value).sum(axis=0)
    return (split_table(scene, grad, with_emission.value, with_alpha.value), None, None, None)


_adjoint_images.defvjp(_adjoint_fwd, _adjoint_bwd, symbolic_zeros=True)


#: Reverse mode keeps each sample's radiance from the forward pass (12 bytes a sample) when a
#: render has at most this many samples; for larger renders the adjoint runs each call's primal
#: again (one call at a time), so that memory stays independent of spp.
KEEP_SAMPLES = 1 << 22


@partial(jax.jit, static_argnames=("work", "grad_mode", "naive_steps", "keep"))
def _group_images(scene: Scene, root, first_batch, work: Work, grad_mode: str, naive_steps: int,
                  keep: bool = False):
    """(G, H, W, 3) images of batches ``first_batch .. first_batch + G - 1``; ``keep``: see
    :data:`KEEP_SAMPLES`."""
    if grad_mode == "adjoint":  # the differentiated tables enter once, as their own argument
        tables = scene_tables(scene)
        frozen = _with_tables(scene, jax.tree_util.tree_map(jax.lax.stop_gradient, tables))
        img = _adjoint_images(work, keep, tables, frozen, root, first_batch)
    elif grad_mode == "forward":
        img = primal_images(scene, root, first_batch, work)
    else:
        img = naive_images(scene, root, first_batch, work, naive_steps)
    return img.reshape(work.num_batches, scene.camera.height, scene.camera.width, 3)


@partial(jax.jit, static_argnames=("work", "with_emission", "with_alpha", "with_albedo"))
def _group_adjoint(scene: Scene, root, first_batch, work: Work, cotangent, with_emission: bool = False,
                   with_alpha: bool = False, with_albedo: bool = True):
    return adjoint_gradients(scene, root, first_batch, work, cotangent, with_emission, with_alpha,
                             with_albedo=with_albedo)


@partial(jax.jit, static_argnames=("kernel",))
def _call_start(kernel: Kernel):
    return primal_start(kernel)


@partial(jax.jit, static_argnames=("kernel",), donate_argnames=("carry",))
def _call_advance(scene: Scene, root, kernel: Kernel, job: Job, carry, iterations):
    """Advance a scheduler call by up to ``iterations`` bounces: (carry, samples done, running)."""
    carry = primal_advance(scene, root, kernel, job, carry, iterations)
    return carry, primal_samples_done(carry), primal_running(job, carry)


@jax.jit
def _call_slots(job: Job, carry):
    return primal_slots(job, carry)


#: Target wall time of one `_call_advance` in the host driver (progress updates this often).
ADVANCE_SECONDS = 0.5


def driver_kernel(plan: Plan) -> Kernel:
    """The static shape of the host driver's programs for ``plan``: the lane count, depths and
    sampler, never the image size, spp or batches (those go in traced :class:`Job` values)."""
    w = plan.work
    return Kernel(DRIVER_SLOTS, DRIVER_BATCHES, w.lanes, w.max_depth, w.rr_depth, w.stratified)


def driver_scene(scene: Scene) -> Scene:
    """``scene`` with its camera's static film blanked (:meth:`jaxpt.camera.Camera.without_film`):
    its pytree structure, hence the compiled programs, do not depend on the image size."""
    return eqx.tree_at(lambda s: s.camera, scene, scene.camera.without_film())


def _call_pieces(plan: Plan, call: int, num_pixels: int, max_slots: int, max_batches: int
                 ) -> list[tuple[int, int, int]]:
    """``(first slot, slots, first batch)`` of the host driver's jobs for scheduler call ``call``
    of ``plan``: groups of its whole batches, at most ``max_batches`` and ``max_slots`` slots each
    (all of them in one job when they fit), or, for a batch of more than ``max_slots`` pixels,
    pieces of it of at most that many slots."""
    g = plan.work.num_batches
    batches = range(call * g, (call + 1) * g)
    if num_pixels <= max_slots:
        step = max(1, min(max_batches, max_slots // num_pixels))
        return [(b * num_pixels, min(step, batches.stop - b) * num_pixels, b) for b in batches[::step]]
    return [(b * num_pixels + f, min(max_slots, num_pixels - f), b) for b in batches
            for f in range(0, num_pixels, max_slots)]


def driver_jobs(scene: Scene, plan: Plan, call: int) -> list[Job]:
    """The traced jobs of scheduler call ``call`` of ``plan`` (:func:`_call_pieces` within
    :data:`DRIVER_SLOTS` slots and :data:`DRIVER_BATCHES` batches)."""
    film, strata = scene.camera.film.traced(), Strata.of(plan.work.spp).traced()
    spp = jnp.int32(plan.work.spp)
    return [Job(film, spp, strata, jnp.int32(first), jnp.int32(count)) for first, count, _ in
            _call_pieces(plan, call, scene.camera.num_pixels, DRIVER_SLOTS, DRIVER_BATCHES)]


def _advanced_calls(scene: Scene, root, plan: Plan, device, progress, desc: str) -> tuple[dict, float]:
    """Single-device host driver of the primal. One compiled program per scene and setting
    (:func:`driver_kernel`) serves every image size, spp and batch count; each scheduler call is
    advanced a few hundred bounces at a time (the same iterations in the same order as one
    `_group_images` call of up to :data:`DRIVER_SLOTS` slots, so the same bits), the progress bar
    counts finished path samples, and the compile time is measured apart (the first, empty
    advance compiles; 0 when the programs are already compiled). Returns ``({call: (G, H, W, 3)},
    compile seconds)``."""
    kernel = driver_kernel(plan)
    cam = scene.camera
    shape = (plan.work.num_batches, cam.height, cam.width, 3)
    per_call = plan.work.num_batches * plan.work.spp * cam.num_pixels
    kscene, root = jax.device_put((driver_scene(scene), root), device)
    parts: dict[int, np.ndarray] = {}
    # committed to the device like the carry an advance returns (else the second advance of a
    # call recompiles: the argument shardings differ)
    start = lambda: jax.device_put(_call_start(kernel), device)
    iterations = 32
    with _progress(per_call * plan.calls, progress, f"{desc} (compiling)", unit="sample") as bar:
        t0 = time.perf_counter()
        jobs = jax.device_put(driver_jobs(scene, plan, 0), device)
        carry, _, _ = _call_advance(kscene, root, kernel, jobs[0], start(), jnp.int32(0))
        _call_slots(jobs[0], carry).block_until_ready()
        compile_seconds = time.perf_counter() - t0
        bar.set_description(desc)
        shown = 0
        for c in range(plan.calls):
            if c:
                jobs = jax.device_put(driver_jobs(scene, plan, c), device)
            pieces = []
            for job in jobs:
                carry, running, base = start(), True, shown
                while running:
                    t = time.perf_counter()
                    carry, done, running = _call_advance(kscene, root, kernel, job, carry, jnp.int32(iterations))
                    done, running = base + int(done), bool(running)
                    dt = time.perf_counter() - t
                    bar.update(done - shown)
                    shown = done
                    iterations = int(np.clip(iterations * ADVANCE_SECONDS / max(dt, 1e-3), 8, 1 << 14))
                pieces.append(np.asarray(_call_slots(job, carry))[:int(job.count)])
            parts[c] = np.concatenate(pieces).reshape(shape)
    return parts, compile_seconds


#: The host driver's gradient calls hold the gradients of up to this many bytes of batches
#: (``G x R x 3`` float32, at most :data:`MAX_ADJOINT_BATCHES` batches): a number that depends on
#: the scene's parameter rows ``R`` only, so that one program serves every image size and spp.
ADJOINT_GRADIENT_BYTES = 1 << 26
MAX_ADJOINT_BATCHES = 64


def adjoint_batch_rows(rows: int) -> int:
    """The batches one gradient call of the host driver can hold, for ``rows`` parameter rows."""
    return int(np.clip(ADJOINT_GRADIENT_BYTES // (12 * max(rows, 1)), 1, MAX_ADJOINT_BATCHES))


@partial(jax.jit, static_argnames=("kernel", "num_batches", "flags"))
def _driver_adjoint(scene: Scene, root, kernel: Kernel, job: Job, cotangent, num_batches: int,
                    flags: tuple[bool, bool, bool]):
    """The path-replay gradients ``(num_batches, R, 3)`` of one job (:func:`_adjoint_calls`)."""
    with_emission, with_alpha, with_albedo = flags
    return adjoint_call(scene, root, kernel, job, cotangent, num_batches, with_emission, with_alpha, None,
                        with_albedo, keep_samples=REPLAY_SAMPLES)


def _adjoint_jobs(plan: Plan, num_pixels: int, batch_rows: int) -> list[tuple[int, int, int]]:
    """``(first slot, slots, first batch)`` of the host driver's gradient calls: the
    :func:`_call_pieces` of every scheduler call of ``plan``, within ``batch_rows`` batches,
    :data:`DRIVER_SLOTS` slots and :data:`REPLAY_SAMPLES` samples."""
    per = min(DRIVER_SLOTS, REPLAY_SAMPLES // plan.work.spp)
    return [piece for c in range(plan.calls) for piece in _call_pieces(plan, c, num_pixels, per, batch_rows)]


def _adjoint_calls(scene: Scene, root, plan: Plan, cotangent: np.ndarray, device, progress,
                   flags: tuple[bool, bool, bool]) -> np.ndarray:
    """Single-device host driver of the path-replay gradients ``(B, R, 3)``: one compiled program
    per scene, setting and differentiated set (``flags``: with emission, roughness, albedo)
    serves every image size, spp and batch count (:func:`_adjoint_jobs`; the pieces of a batch
    add up). A primal pass keeps each sample's radiance, then each lane replays its path.
    ``cotangent`` ``(P, 3)``: d loss / d image (the same for every batch)."""
    kernel = driver_kernel(plan)
    cam, spp, num_pixels = scene.camera, plan.work.spp, scene.camera.num_pixels
    if spp > REPLAY_SAMPLES:
        raise RenderSettingsError(f"a batch of {spp} samples per pixel is more than {REPLAY_SAMPLES}; use more "
                                  "batches")
    flat = np.asarray(cotangent, np.float32).reshape(num_pixels, 3)
    rows = table_rows(scene) + emission_rows(scene, flags[0]) + alpha_rows(scene, flags[1]) + media_rows(scene)
    batch_rows = adjoint_batch_rows(rows)
    film, strata = cam.film.traced(), Strata.of(spp).traced()
    kscene, root = jax.device_put((driver_scene(scene), root), device)
    grads = np.zeros((plan.batches, rows, 3), np.float32)
    with _progress(plan.batches * spp * num_pixels, progress, "gradient", unit="sample") as bar:
        for first, count, batch in _adjoint_jobs(plan, num_pixels, batch_rows):
            at = first - batch * num_pixels  # the first pixel
            ct = np.zeros((kernel.slots, 3), np.float32)
            ct[:count] = np.tile(flat, (-(-(at + count) // num_pixels), 1))[at:at + count]
            job = Job(film, jnp.int32(spp), strata, jnp.int32(first), jnp.int32(count))
            g = np.asarray(_driver_adjoint(kscene, root, kernel, jax.device_put(job, device),
                                           jax.device_put(ct, device), batch_rows, flags))
            n = max(1, count // num_pixels) if at == 0 else 1
            grads[batch:batch + n] += g[:n]
            bar.update(count * spp)
    return grads


#: Mesh axis over which the scheduler calls of a render are sharded.
CALLS_AXIS = "calls"


@partial(jax.jit, static_argnames=("work", "grad_mode", "naive_steps", "mesh"))
def _sharded_images(scene: Scene, root, firsts, work: Work, grad_mode: str, naive_steps: int, mesh):
    """One scheduler call per device of the 1-D ``mesh``: ``firsts`` (D,) first batches sharded
    over the devices; returns the (D G, H, W, 3) images sharded the same way (call order)."""
    body = lambda sc, rt, f: _group_images(sc, rt, f[0], work, grad_mode, naive_steps)
    return jax.shard_map(body, mesh=mesh, in_specs=(P(), P(), P(CALLS_AXIS)), out_specs=P(CALLS_AXIS),
                         check_vma=False)(scene, root, firsts)


@partial(jax.jit, static_argnames=("work", "mesh", "with_emission", "with_alpha", "with_albedo"))
def _sharded_adjoint(scene: Scene, root, cotangent, firsts, work: Work, mesh, with_emission: bool = False,
                     with_alpha: bool = False, with_albedo: bool = True):
    """Like :func:`_sharded_images` for the path-replay gradients: (D G, R, 3)."""
    body = lambda sc, rt, ct, f: _group_adjoint(sc, rt, f[0], work, ct, with_emission, with_alpha, with_albedo)
    return jax.shard_map(body, mesh=mesh, in_specs=(P(), P(), P(), P(CALLS_AXIS)),
                         out_specs=P(CALLS_AXIS), check_vma=False)(scene, root, cotangent, firsts)


def default_batches(spp: int) -> int:
    """The largest divisor of ``spp`` that is at most 16."""
    return max(d for d in range(1, min(spp, 16) + 1) if spp % d == 0)


class Plan(NamedTuple):
    """How a render is cut into scheduler calls: ``calls`` calls of ``work.num_batches`` batches."""

    work: Work
    batches: int
    calls: int


def plan_render(scene: Scene, spp: int, *, batches: int | None = None, max_depth: int | None = None,
                rr_depth: int | None = None, lanes: int | None = None, group: int | None = None,
                sampler: str | None = None, spread: int = 1, platform: str | None = None) -> Plan:
    """Validate settings and choose the batches per call (bounded memory); raises
    :class:`RenderSettingsError`. With ``group=None`` the calls are as large as memory allows
    but, for ``spread`` devices, at least ``min(spread, batches)`` of them (a multiple of
    ``spread`` where the batch count allows), so that every device has work. ``lanes=None``:
    ``DEFAULT_LANES`` on ``platform`` ``"cpu"``, ``DEFAULT_LANES_ACCELERATOR`` on others
    (default: JAX's default backend)."""
    if scene.integrator == "sppm":
        raise RenderSettingsError(
            f"{scene.source}: integrator 'sppm' (photon mapping) has no batches, standard errors or "
            "gradients: render it with jaxpt.render_sppm (render() dispatches to it), or choose "
            "mis, nee or path")
    if isinstance(spp, bool) or int(spp) != spp or spp < 1:
        raise RenderSettingsError(f"spp must be a positive integer, got {spp!r}")
    spp = int(spp)
    b = default_batches(spp) if batches is None else batches
    if isinstance(b, bool) or int(b) != b or b < 1 or spp % b:
        raise RenderSettingsError(f"batches must be a positive divisor of spp={spp}, got {batches!r}")
    b = int(b)
    depth = scene.max_depth if max_depth is None else max_depth
    rr = scene.rr_depth if rr_depth is None else rr_depth
    if int(depth) != depth or depth < -1:
        raise RenderSettingsError(f"max_depth must be -1 (unbounded) or >= 0, got {depth}")
    if int(rr) != rr or rr < 1:
        raise RenderSettingsError(f"rr_depth must be >= 1, got {rr}")
    if lanes is None:
        target = jax.default_backend() if platform is None else platform
        n_lanes = DEFAULT_LANES if target == "cpu" else DEFAULT_LANES_ACCELERATOR
    else:
        n_lanes = lanes
    if int(n_lanes) != n_lanes or n_lanes < 1:
        raise RenderSettingsError(f"lanes must be a positive integer, got {lanes}")
    per_batch = (spp // b) * scene.camera.num_pixels
    if per_batch >= 2**31:
        raise RenderSettingsError("a batch has >= 2^31 samples; use more batches")
    if group is None:
        fits = [g for g in range(1, b + 1) if b % g == 0 and g * per_batch <= max(SAMPLES_PER_CALL, per_batch)
                and g * scene.camera.num_pixels <= DRIVER_SLOTS]
        if spread > 1:
            fits = ([g for g in fits if (b // g) % spread == 0] or [g for g in fits if b // g >= spread]
                    or [1])
        group = max(fits) if fits else 1
    if b % group:
        raise RenderSettingsError(f"group must divide batches={b}, got {group}")
    smp = scene.sampler if sampler is None else sampler
    if smp not in SAMPLERS:
        raise RenderSettingsError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    work = Work(num_batches=int(group), spp=spp // b, lanes=int(n_lanes), max_depth=int(depth),
                rr_depth=int(rr), stratified=smp == "stratified")
    return Plan(work, b, b // group)


def _is_tracing(*xs) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for x in xs for leaf in jax.tree_util.tree_leaves(x))


def _progress(total: int, enabled: bool | None, desc: str, unit: str = "spp"):
    from tqdm.auto import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=unit == "sample", disable=not enabled,
                leave=False)


def _devices(devices) -> list:
    """The devices to spread scheduler calls over: ``None`` = all local devices; given devices
    must belong to this process (under ``jax.distributed`` each process passes its own)."""
    if devices is None:
        return list(jax.local_devices())
    devs = list(devices)
    if not devs:
        raise RenderSettingsError("devices must not be empty")
    if any(d.process_index != jax.process_index() for d in devs):
        raise RenderSettingsError("devices must be local to this process (see jax.local_devices())")
    return devs


def _my_calls(calls: int, distributed: bool) -> list[int]:
    """The calls this process renders: all, or every ``process_count``-th under ``jax.distributed``."""
    if not distributed or jax.process_count() == 1:
        return list(range(calls))
    return list(range(jax.process_index(), calls, jax.process_count()))


def _gather(parts: dict[int, np.ndarray], calls: int, distributed: bool, shape: tuple) -> np.ndarray:
    """Stack per-call results (each of ``shape``) in call order; under ``jax.distributed``
    gather them from all processes (a process may have no calls: it sends zeros)."""
    if distributed and jax.process_count() > 1:
        from jax.experimental import multihost_utils

        local = np.zeros((calls, *shape), np.float32)
        mine = np.zeros((calls,), bool)
        for c, x in parts.items():
            local[c], mine[c] = x, True
        everything = np.asarray(multihost_utils.process_allgather(local))
        owner = np.asarray(multihost_utils.process_allgather(mine))
        return np.concatenate([everything[np.argmax(owner[:, c]), c] for c in range(calls)], axis=0)
    return np.concatenate([parts[c] for c in range(calls)], axis=0)


def _run_calls(run, sharded, args: tuple, plan: Plan, devices, distributed: bool, progress,
               desc: str) -> dict:
    """Run this process's scheduler calls; returns ``{call: host array}``.

    One device: ``run(*args, first_batch)`` per call. Several: rounds of one call per device,
    each round ONE program ``sharded(*args, firsts, mesh)`` over a 1-D `jax.sharding.Mesh` of
    the devices (``shard_map``: every device runs its own call; a last, partial round repeats
    its last call on the spare devices and drops those results, so one executable serves all
    rounds). A call's result depends only on its batches, never on the device that ran it, so
    any device count gives the same bits for the same plan. Two rounds are in flight at a time
    (asynchronous dispatch), so the devices never wait for the host."""
    devs = _devices(devices)
    mine = _my_calls(plan.calls, distributed)
    g = plan.work.num_batches
    pending: list[tuple[list[int], jax.Array]] = []
    parts: dict[int, np.ndarray] = {}
    with _progress(int(plan.work.spp * g * len(mine)), progress, desc) as bar:
        def drain(keep: int):
            while len(pending) > keep:
                calls, out = pending.pop(0)
                host = np.asarray(out)
                for i, c in enumerate(calls):
                    parts[c] = host[i * g:(i + 1) * g]
                bar.update(len(calls) * g * plan.work.spp)

        if len(devs) == 1 or len(mine) == 1:
            placed = jax.device_put(args, devs[0])
            for c in mine:
                pending.append(([c], run(*placed, jnp.int32(c * g))))
                drain(1)
        else:
            mesh = Mesh(np.array(devs), (CALLS_AXIS,))
            placed = jax.device_put(args, NamedSharding(mesh, P()))
            for r in range(0, len(mine), len(devs)):
                calls = mine[r:r + len(devs)]
                padded = calls + [calls[-1]] * (len(devs) - len(calls))
                firsts = jax.device_put(np.asarray(padded, np.int32) * g, NamedSharding(mesh, P(CALLS_AXIS)))
                pending.append((calls, sharded(*placed, firsts, mesh)))
                drain(1)
        drain(0)
    return parts


def _check_finite(values: np.ndarray, scene: Scene, what: str) -> np.ndarray:
    """Raise :class:`TraversalBoundError` if a rendered ``what`` holds NaN (the samples of rays
    stopped by the traversal bound are NaN, see `jaxpt.integrators.path.bounce`)."""
    bad = int(np.isnan(values).sum())
    if bad:
        raise TraversalBoundError(
            f"{bad} {what} value(s) are NaN: a ray was stopped by the traversal bound of "
            f"{scene.accel.max_steps} steps (a jaxpt bug: please report it with the scene) or a value "
            "overflowed (check emission and albedo magnitudes)")
    return values


def _spread(devices, distributed: bool) -> int:
    """How many devices (over all processes, with ``distributed``) the calls are spread over.
    Every process must compute the same plan: with ``devices=None`` this is the global device
    count; with explicit devices, each process is assumed to pass as many as this one."""
    if distributed and jax.process_count() > 1:
        return jax.device_count() if devices is None else len(_devices(devices)) * jax.process_count()
    return len(_devices(devices))


def render_batches(scene: Scene, spp: int = 64, seed: int = 0, *, batches: int | None = None,
                   max_depth: int | None = None, rr_depth: int | None = None, lanes: int | None = None,
                   group: int | None = None, grad_mode: str = "adjoint", naive_steps: int = 64,
                   progress: bool | None = None, sampler: str | None = None, devices=None,
                   distributed: bool = False) -> jax.Array:
    """The independent batch images ``(B, H, W, 3)``, each the mean of ``spp / B`` samples per pixel.

    Batch ``b`` uses keys folded from ``PRNGKey(seed)`` and ``b``; see :func:`render`. Outside of
    JAX transformations the scheduler calls (``group`` batches each) are sharded over ``devices``
    (default: all local devices) with ``jax.shard_map``, one call per device at a time, and, with
    ``distributed=True`` under ``jax.distributed``, over processes. A call's result does not
    depend on where it runs, so for the same plan (seed, batches, ``group``) the result is
    identical bit for bit to a single-device render (except for batches of more than
    :data:`DRIVER_SLOTS` pixels, which the single-device driver cuts into pieces: equal to float
    rounding). With ``group=None`` the plan gives every
    device a call (see :func:`plan_render`), which on more devices can mean smaller calls: the
    same samples, summed in another order (equal to float rounding).
    """
    return _render_batches(scene, spp, seed, batches=batches, max_depth=max_depth, rr_depth=rr_depth,
                           lanes=lanes, group=group, grad_mode=grad_mode, naive_steps=naive_steps,
                           progress=progress, sampler=sampler, devices=devices, distributed=distributed)[0]


def _render_batches(scene: Scene, spp: int, seed: int, *, batches, max_depth, rr_depth, lanes, group,
                    grad_mode, naive_steps, progress, sampler, devices, distributed) -> tuple[jax.Array, float]:
    """:func:`render_batches` and the compile seconds measured by the host driver (0 when traced)."""
    if grad_mode not in GRAD_MODES:
        raise RenderSettingsError(f"grad_mode must be one of {GRAD_MODES}, got {grad_mode!r}")
    tracing = _is_tracing(scene)
    plan = plan_render(scene, spp, batches=batches, max_depth=max_depth, rr_depth=rr_depth, lanes=lanes,
                       group=group, sampler=sampler, spread=1 if tracing else _spread(devices, distributed),
                       platform=None if tracing else _devices(devices)[0].platform)
    root = seed_key(seed)
    if tracing:
        # inside jit / grad / jvp: one device, the calls traced in sequence
        keep = plan.calls * plan.work.num_batches * plan.work.spp * scene.camera.num_pixels <= KEEP_SAMPLES
        images = [_group_images(scene, root, jnp.int32(c * plan.work.num_batches), plan.work, grad_mode,
                                naive_steps, keep) for c in range(plan.calls)]
        return (jnp.concatenate(images, axis=0) if len(images) > 1 else images[0]), 0.0
    devs = _devices(devices)
    shape = (plan.work.num_batches, scene.camera.height, scene.camera.width, 3)
    if grad_mode != "naive" and not distributed and len(devs) == 1:
        parts, compile_seconds = _advanced_calls(scene, root, plan, devs[0], progress, "render")
        return jnp.asarray(_check_finite(_gather(parts, plan.calls, False, shape), scene, "image")), compile_seconds
    run = lambda sc, rt, first: _group_images(sc, rt, first, plan.work, grad_mode, naive_steps)
    sharded = lambda sc, rt, firsts, mesh: _sharded_images(sc, rt, firsts, plan.work, grad_mode, naive_steps,
                                                           mesh)
    parts = _run_calls(run, sharded, (scene, root), plan, devices, distributed, progress, "render")
    return jnp.asarray(_check_finite(_gather(parts, plan.calls, distributed, shape), scene, "image")), 0.0


def batch_stderr(images: jax.Array) -> jax.Array:
    """Standard error of the mean over axis 0: ``std(ddof=1) / sqrt(B)``; NaN for ``B < 2``."""
    images = jax.lax.stop_gradient(images)
    b = images.shape[0]
    if b < 2:
        return jnp.full(images.shape[1:], jnp.nan, images.dtype)
    return jnp.std(images, axis=0, ddof=1) / math.sqrt(b)


def render(scene: Scene, spp: int = 64, seed: int = 0, *, batches: int | None = None,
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

    A scene whose integrator is ``"sppm"`` is rendered by :func:`jaxpt.render_sppm.render_sppm`
    with ``spp`` iterations (one camera path per pixel each); it is consistent, not unbiased, so
    ``return_stderr=True`` raises :class:`RenderSettingsError` (no unbiased standard error exists;
    use ``render_sppm(..., runs=k)`` for the spread of independent runs).
    """
    if scene.integrator == "sppm":
        from jaxpt.render_sppm import NO_STDERR, render_sppm

        if return_stderr:
            raise RenderSettingsError(f"{scene.source}: {NO_STDERR}")
        return jnp.asarray(render_sppm(scene, spp, seed, max_depth=max_depth, rr_depth=rr_depth,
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


def albedo_gradient_batches(scene: Scene, cotangent: jax.Array, spp: int = 64, seed: int = 0, *,
                            batches: int | None = None, max_depth: int | None = None,
                            rr_depth: int | None = None, lanes: int | None = None,
                            group: int | None = None, progress: bool | None = None,
                            sampler: str | None = None, devices=None, distributed: bool = False) -> jax.Array:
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


def param_gradient_batches(scene: Scene, cotangent: jax.Array, spp: int = 64, seed: int = 0, *,
                           names=None, **kw) -> dict[str, jax.Array]:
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
        raise RenderSettingsError(f"{scene.source}: param_gradient_batches: {ADJOINT_ONLY_ALBEDO}")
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


def table_gradient_batches(scene: Scene, cotangent: jax.Array, spp: int = 64, seed: int = 0, *,
                           batches: int | None = None, max_depth: int | None = None,
                           rr_depth: int | None = None, lanes: int | None = None,
                           group: int | None = None, progress: bool | None = None,
                           sampler: str | None = None, devices=None, distributed: bool = False,
                           with_emission: bool = False, with_alpha: bool = False,
                           with_albedo: bool = True) -> jax.Array:
    """Per-batch path-replay gradients ``(B, R, 3)`` w.r.t. the rows of the joint albedo table
    (the ``M`` albedos, then the texels of a textured scene; see :mod:`jaxpt.textures`),
    ``with_emission`` then the emission of each emissive triangle, ``with_alpha`` then each
    material's GGX roughness (:func:`split_table`)."""
    plan = plan_render(scene, spp, batches=batches, max_depth=max_depth, rr_depth=rr_depth, lanes=lanes,
                       group=group, sampler=sampler, spread=_spread(devices, distributed),
                       platform=_devices(devices)[0].platform)
    h, w = scene.camera.height, scene.camera.width
    ct = jnp.asarray(cotangent, jnp.float32)
    if ct.shape != (h, w, 3):
        raise RenderSettingsError(f"cotangent must have shape {(h, w, 3)}, got {ct.shape}")
    flat = jnp.broadcast_to(ct.reshape(1, h * w, 3), (plan.work.num_batches, h * w, 3))
    root = seed_key(seed)
    rows = table_rows(scene) + emission_rows(scene, with_emission) + alpha_rows(scene, with_alpha) + media_rows(scene)
    if not distributed and len(_devices(devices)) == 1:
        grads = _adjoint_calls(scene, root, plan, np.asarray(ct).reshape(h * w, 3), _devices(devices)[0], progress,
                               (with_emission, with_alpha, with_albedo))
        return jnp.asarray(_check_finite(grads, scene, "gradient"))
    # d <ct, mean_b image_b> / d albedo = mean over batches of d <ct, image_b> / d albedo
    run = lambda sc, rt, ct, first: _group_adjoint(sc, rt, first, plan.work, ct, with_emission, with_alpha,
                                                   with_albedo)
    sharded = lambda sc, rt, ct, firsts, mesh: _sharded_adjoint(sc, rt, ct, firsts, plan.work, mesh, with_emission,
                                                                with_alpha, with_albedo)
    parts = _run_calls(run, sharded, (scene, root, flat), plan, devices, distributed, progress, "gradient")
    shape = (plan.work.num_batches, rows, 3)
    return jnp.asarray(_check_finite(_gather(parts, plan.calls, distributed, shape), scene, "gradient"))


def table_vjp(scene: Scene, cotangent: jax.Array, spp: int, seed, *, batches: int | None = None,
              max_depth: int | None = None, rr_depth: int | None = None, lanes: int | None = None,
              group: int | None = None, sampler: str | None = None, with_emission: bool = False,
              with_alpha: bool = False, with_albedo: bool = True) -> Tables:
    """``d <cotangent, render(scene, spp, seed, batches=...)> / d`` :class:`Tables` by the
    path-replay adjoint alone (no primal image is rendered); emission and roughness zeros unless
    ``with_emission`` / ``with_alpha``. Traceable (``seed`` may be a traced integer), e.g. inside a
    jitted optimiser step that takes the residual from a render with another seed (a decorrelated
    gradient)."""
    plan = plan_render(scene, spp, batches=batches, max_depth=max_depth, rr_depth=rr_depth, lanes=lanes,
                       group=group, sampler=sampler)
    h, w = scene.camera.height, scene.camera.width
    ct = jnp.broadcast_to(jnp.reshape(jnp.asarray(cotangent, jnp.float32), (1, h * w, 3)),
                          (plan.work.num_batches, h * w, 3))
    root = seed_key(seed)
    table = sum(adjoint_gradients(scene, root, jnp.int32(c * plan.work.num_batches), plan.work, ct,
                                  with_emission, with_alpha, with_albedo=with_albedo).sum(axis=0)
                for c in range(plan.calls)) / plan.batches
    return split_table(scene, table, with_emission, with_alpha)


def samples_per_second(result: RenderResult, scene: Scene) -> float:
    """Path samples per second of a finished render, compile time excluded."""
    return result.spp * scene.camera.num_pixels / max(result.seconds - result.compile_seconds, 1e-12)


__all__ = [
    "GRAD_MODES",
    "Plan",
    "RenderResult",
    "albedo_gradient_batches",
    "batch_stderr",
    "default_batches",
    "param_gradient_batches",
    "plan_render",
    "render",
    "render_batches",
    "samples_per_second",
    "table_gradient_batches",
]
