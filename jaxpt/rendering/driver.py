"""The host driver of renders and gradients: devices, progress, gathering and timing.

Not traceable (it runs compiled programs and reads their results on the host); the pure programs
it runs are in :mod:`jaxpt.rendering.core`, and :mod:`jaxpt.rendering` chooses between the two.

* One compiled program per scene and setting serves every image size, spp and batch count
  (:func:`driver_kernel`: the sizes are traced :class:`Job` values), on one device or several.
* One device (the default on a CPU): each scheduler call advances a few hundred bounces at a
  time, so the progress bar counts finished path samples and a slow render is told from a hung
  one; the compile time is measured apart.
* Several devices, or processes under ``jax.distributed``: the same jobs in rounds of one per
  device (``jax.shard_map`` over a 1-D mesh), gathered in call order; gradients always run in
  such rounds (one device: a mesh of one).

A job's result never depends on the device that ran it, so every device count gives the same
bits for the same plan. The exact-size programs of :mod:`jaxpt.rendering.core` give the same bits
too, except for batches of more than ``ExecutionOptions.driver_slots`` pixels, which the
driver cuts into pieces (equal to float rounding).
"""

from __future__ import annotations

import sys
import time
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxpt.compile_options import scene_jit
from jaxpt.errors import RenderSettingsError, TraversalBoundError
from jaxpt.integrators._schedule import (
    Job,
    Kernel,
    adjoint_call,
    gradient_rows,
    primal_advance,
    primal_running,
    primal_samples_done,
    primal_slots,
    primal_start,
)
from jaxpt.options import ExecutionOptions
from jaxpt.rendering import core
from jaxpt.sampling import Strata, seed_key
from jaxpt.scene import Scene


def progress_bar(total: int, enabled: bool | None, desc: str, unit: str = "spp"):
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


def _in_rounds(items: list, devs: list, replicated: tuple, launch, take) -> None:
    """Run ``items`` (the jobs of this process) in rounds of one per device of ``devs``.

    Each round is ONE program ``launch(placed, round, mesh)`` over a 1-D `jax.sharding.Mesh` of
    the devices (``shard_map``: every device runs its own item) that returns a ``(D, ...)`` array;
    ``placed`` are the ``replicated`` arguments put on every device. A last, partial round
    repeats its last item on the spare devices and drops those results, so one executable serves
    all rounds and every render (fewer items than devices: one partial round).
    ``take(item, host_row)`` collects each result. Two rounds are in flight at a time
    (asynchronous dispatch), so the devices never wait for the host."""
    if not items:
        return
    mesh = Mesh(np.array(devs), (CALLS_AXIS,))
    placed = jax.device_put(replicated, NamedSharding(mesh, P()))
    pending: list[tuple[list, jax.Array]] = []

    def drain(keep: int):
        while len(pending) > keep:
            rnd, out = pending.pop(0)
            host = np.asarray(out)
            for i, item in enumerate(rnd):
                take(item, host[i])

    for r in range(0, len(items), len(devs)):
        rnd = items[r:r + len(devs)]
        pending.append((rnd, launch(placed, rnd + [rnd[-1]] * (len(devs) - len(rnd)), mesh)))
        drain(1)
    drain(0)


def _sharded_jobs(scene: Scene, spp: int, pieces: list[tuple[int, int, int]], mesh) -> Job:
    """The traced jobs of ``pieces`` stacked into one :class:`Job` of ``(D,)`` leaves, sharded
    one per device of ``mesh``."""
    jobs = _traced_jobs(scene, spp, pieces)
    stacked = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *jobs)
    return jax.device_put(stacked, NamedSharding(mesh, P(CALLS_AXIS)))


def check_finite(values: np.ndarray, scene: Scene, what: str) -> np.ndarray:
    """Raise :class:`TraversalBoundError` if a rendered ``what`` holds NaN (the samples of rays
    stopped by the traversal bound are NaN, see `jaxpt.integrators._path.bounce`)."""
    bad = int(np.isnan(values).sum())
    if bad:
        raise TraversalBoundError(
            f"{bad} {what} value(s) are NaN: a ray was stopped by the traversal bound of "
            f"{scene.accel.step_bound} steps (a jaxpt bug: please report it with the scene) or a value "
            "overflowed (check emission and albedo magnitudes)")
    return values


def _spread(devices, distributed: bool) -> int:
    """How many devices (over all processes, with ``distributed``) the calls are spread over.
    Every process must compute the same plan: with ``devices=None`` this is the global device
    count; with explicit devices, each process is assumed to pass as many as this one."""
    if distributed and jax.process_count() > 1:
        return jax.device_count() if devices is None else len(_devices(devices)) * jax.process_count()
    return len(_devices(devices))


#: Mesh axis over which the scheduler calls of a render are sharded.
CALLS_AXIS = "calls"


def _one_job(jobs: Job) -> Job:
    """Inside ``shard_map``: this device's job (the leaves of a ``(1,)`` shard)."""
    return jax.tree.map(lambda x: x[0], jobs)


@scene_jit(static_argnames=("kernel", "mesh"))
def _sharded_slots(scene: Scene, root, kernel: Kernel, jobs: Job, mesh):
    """One job per device of the 1-D ``mesh`` (``jobs``: ``(D,)`` leaves sharded over it), each
    run to its end in the host driver's program (:func:`driver_kernel`: no image size, spp or
    batch count is compiled in); returns the mean radiance per slot ``(D, slots, 3)``."""
    def body(sc, rt, js):
        job = _one_job(js)
        carry = primal_advance(sc, rt, kernel, job, primal_start(kernel), jnp.int32(np.iinfo(np.int32).max))
        return primal_slots(job, carry)[None]

    return jax.shard_map(body, mesh=mesh, in_specs=(P(), P(), P(CALLS_AXIS)), out_specs=P(CALLS_AXIS),
                         check_vma=False)(scene, root, jobs)


@partial(jax.jit, static_argnames=("kernel",))
def _call_start(kernel: Kernel):
    return primal_start(kernel)


@scene_jit(static_argnames=("kernel",), donate_argnames=("carry",))
def _call_advance(scene: Scene, root, kernel: Kernel, job: Job, carry, iterations):
    """Advance a scheduler call by up to ``iterations`` bounces: (carry, samples done, running)."""
    carry = primal_advance(scene, root, kernel, job, carry, iterations)
    return carry, primal_samples_done(carry), primal_running(job, carry)


@jax.jit
def _call_slots(job: Job, carry):
    return primal_slots(job, carry)


def driver_kernel(plan: core.Plan) -> Kernel:
    """The static shape of the host driver's programs for ``plan``: the lane count, depths and
    sampler, never the image size, spp or batches (those go in traced :class:`Job` values)."""
    return Kernel(plan.execution.driver_slots, plan.execution.driver_batches, plan.work.paths)


def driver_scene(scene: Scene) -> Scene:
    """``scene`` with its camera's static film blanked (:meth:`jaxpt.camera.Camera.without_film`):
    its pytree structure, hence the compiled programs, do not depend on the image size."""
    return eqx.tree_at(lambda s: s.camera, scene, scene.camera.without_film())


def _call_pieces(plan: core.Plan, call: int, num_pixels: int, max_slots: int, max_batches: int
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


def _traced_jobs(scene: Scene, spp: int, pieces: list[tuple[int, int, int]]) -> list[Job]:
    """The traced :class:`Job` of each ``(first slot, slots, first batch)`` piece, ``spp``
    samples per pixel: the values the host driver's programs take, so none is compiled in."""
    film, strata, n = scene.camera.film.traced(), Strata.of(spp).traced(), jnp.int32(spp)
    return [Job(film, n, strata, jnp.int32(first), jnp.int32(count)) for first, count, _ in pieces]


def driver_jobs(scene: Scene, plan: core.Plan, call: int) -> list[Job]:
    """The traced jobs of scheduler call ``call`` of ``plan`` (:func:`_call_pieces` within the
    plan's ``execution.driver_slots`` slots and ``execution.driver_batches`` batches)."""
    ex = plan.execution
    return _traced_jobs(scene, plan.work.spp,
                        _call_pieces(plan, call, scene.camera.num_pixels, ex.driver_slots, ex.driver_batches))


def _advanced_calls(scene: Scene, root, plan: core.Plan, device, progress, desc: str) -> tuple[dict, float]:
    """Single-device host driver of the primal. One compiled program per scene and setting
    (:func:`driver_kernel`) serves every image size, spp and batch count; each scheduler call is
    advanced a few hundred bounces at a time (the same iterations in the same order as one
    `group_images` call of up to ``plan.execution.driver_slots`` slots, so the same
    bits), the progress bar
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
    with progress_bar(per_call * plan.calls, progress, f"{desc} (compiling)", unit="sample") as bar:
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
                    iterations = int(np.clip(iterations * plan.execution.advance_seconds / max(dt, 1e-3), 8, 1 << 14))
                pieces.append(np.asarray(_call_slots(job, carry))[:int(job.count)])
            parts[c] = np.concatenate(pieces).reshape(shape)
    return parts, compile_seconds


def _sharded_calls(scene: Scene, root, plan: core.Plan, devs: list, calls: list[int], progress
                   ) -> dict[int, np.ndarray]:
    """Several devices, or processes under ``jax.distributed``: this process's scheduler
    ``calls``, their jobs (the single-device driver's :func:`driver_jobs`) run in rounds of one
    per device (:func:`_in_rounds`) in the same compiled program for every image size, spp and
    batch count (:func:`_sharded_slots`). Each job gives the bits it gives on one device.
    Returns ``{call: (G, H, W, 3)}``."""
    kernel = driver_kernel(plan)
    cam, g, spp = scene.camera, plan.work.num_batches, plan.work.spp
    per_call = g * cam.num_pixels
    pieces = [(c, piece) for c in calls
              for piece in _call_pieces(plan, c, cam.num_pixels, plan.execution.driver_slots,
                                        plan.execution.driver_batches)]
    slots = {c: np.zeros((per_call, 3), np.float32) for c in calls}
    with progress_bar(per_call * spp * len(calls), progress, "render", unit="sample") as bar:
        def launch(placed, rnd, mesh):
            return _sharded_slots(*placed, kernel, _sharded_jobs(scene, spp, [p for _, p in rnd], mesh), mesh)

        def take(item, row):
            c, (first, count, _) = item
            at = first - c * per_call
            slots[c][at:at + count] = row[:count]
            bar.update(count * spp)

        _in_rounds(pieces, devs, (driver_scene(scene), root), launch, take)
    return {c: x.reshape(g, cam.height, cam.width, 3) for c, x in slots.items()}


def adjoint_batch_rows(rows: int, execution: ExecutionOptions) -> int:
    """The batches one gradient call of the host driver can hold, for ``rows`` parameter rows: the
    gradients of at most ``execution.adjoint_gradient_bytes`` (``G x K x 3`` float32) and
    ``execution.max_adjoint_batches`` batches, a number that depends on the scene's parameter rows
    ``K`` only, so that one program serves every image size and spp."""
    return int(np.clip(execution.adjoint_gradient_bytes // (12 * max(rows, 1)), 1, execution.max_adjoint_batches))


@scene_jit(static_argnames=("kernel", "num_batches", "flags", "mesh", "kept_samples"))
def _driver_adjoint(scene: Scene, root, kernel: Kernel, jobs: Job, cotangents, num_batches: int,
                    flags: tuple[bool, bool, bool], mesh, kept_samples: int):
    """The path-replay gradients ``(D, num_batches, K, 3)`` of one job per device of the 1-D
    ``mesh`` (``jobs`` and the per-slot ``cotangents`` ``(D, slots, 3)`` sharded over it; see
    :func:`_adjoint_calls`); each keeps its samples' radiance (``kept_samples`` rows)."""
    with_emission, with_alpha, with_albedo = flags

    def body(sc, rt, js, ct):
        return adjoint_call(sc, rt, kernel, _one_job(js), ct[0], num_batches, with_emission, with_alpha, None,
                            with_albedo, keep_samples=kept_samples)[None]

    return jax.shard_map(body, mesh=mesh, in_specs=(P(), P(), P(CALLS_AXIS), P(CALLS_AXIS)),
                         out_specs=P(CALLS_AXIS), check_vma=False)(scene, root, jobs, cotangents)


def _adjoint_jobs(plan: core.Plan, num_pixels: int, batch_rows: int, calls: list[int] | None = None
                  ) -> list[tuple[int, int, int]]:
    """``(first slot, slots, first batch)`` of the host driver's gradient calls: the
    :func:`_call_pieces` of the scheduler ``calls`` of ``plan`` (default: all), within
    ``batch_rows`` batches, ``plan.execution.driver_slots`` slots and
    ``plan.execution.kept_samples`` samples."""
    per = min(plan.execution.driver_slots, plan.execution.kept_samples // plan.work.spp)
    calls = range(plan.calls) if calls is None else calls
    return [piece for c in calls for piece in _call_pieces(plan, c, num_pixels, per, batch_rows)]


def _adjoint_calls(scene: Scene, root, plan: core.Plan, cotangent: np.ndarray, devs: list, calls: list[int],
                   progress, flags: tuple[bool, bool, bool]) -> dict[int, np.ndarray]:
    """Host driver of the path-replay gradients of this process's scheduler ``calls``: one
    compiled program per scene, setting, differentiated set (``flags``: with emission,
    roughness, albedo) and device count serves every image size, spp and batch count
    (:func:`_adjoint_jobs`; the pieces of a batch add up), its jobs run in rounds of one per
    device (:func:`_in_rounds`). A primal pass keeps each sample's radiance, then each lane
    replays its path. ``cotangent`` ``(P, 3)``: d loss / d image (the same for every batch).
    Returns ``{call: (G, K, 3)}``."""
    kernel = driver_kernel(plan)
    spp, num_pixels, g = plan.work.spp, scene.camera.num_pixels, plan.work.num_batches
    kept = plan.execution.kept_samples
    if spp > kept:
        raise RenderSettingsError(f"a batch of {spp} samples per pixel is more than {kept}; use more batches")
    flat = np.asarray(cotangent, np.float32).reshape(num_pixels, 3)
    rows = gradient_rows(scene, flags[0], flags[1])
    batch_rows = adjoint_batch_rows(rows, plan.execution)
    pieces = _adjoint_jobs(plan, num_pixels, batch_rows, calls)
    grads = np.zeros((plan.batches, rows, 3), np.float32)
    with progress_bar(len(calls) * g * spp * num_pixels, progress, "gradient", unit="sample") as bar:
        def piece_cotangent(piece):
            first, count, batch = piece
            at = first - batch * num_pixels  # the first pixel
            ct = np.zeros((kernel.slots, 3), np.float32)
            ct[:count] = np.tile(flat, (-(-(at + count) // num_pixels), 1))[at:at + count]
            return ct

        def launch(placed, rnd, mesh):
            cts = jax.device_put(np.stack([piece_cotangent(p) for p in rnd]), NamedSharding(mesh, P(CALLS_AXIS)))
            return _driver_adjoint(*placed, kernel, _sharded_jobs(scene, spp, rnd, mesh), cts, batch_rows, flags,
                                   mesh, kept)

        def take(piece, g_piece):
            first, count, batch = piece
            n = max(1, count // num_pixels) if first == batch * num_pixels else 1
            grads[batch:batch + n] += g_piece[:n]
            bar.update(count * spp)

        _in_rounds(pieces, devs, (driver_scene(scene), root), launch, take)
    return {c: grads[c * g:(c + 1) * g] for c in calls}


def host_plan(scene: Scene, spp: int, devices=None, distributed: bool = False, **settings) -> core.Plan:
    """:func:`jaxpt.rendering.core.plan_render` for ``devices`` (default: all local ones): every
    device gets a call, and the lanes default to those of the devices' platform."""
    return core.plan_render(scene, spp, spread=_spread(devices, distributed), platform=_devices(devices)[0].platform,
                            **settings)


def drive_images(scene: Scene, plan: core.Plan, seed: int, grad_mode: str, naive_steps: int, progress, devices,
                 distributed: bool) -> tuple[np.ndarray, float]:
    """The ``(B, H, W, 3)`` batch images of ``plan`` on the host's devices, and the seconds spent
    compiling (measured by the single-device driver; 0 otherwise). ``grad_mode="naive"`` (a
    different estimator: truncated at ``naive_steps`` bounces) runs the exact-size core on the
    first device. Raises :class:`TraversalBoundError` for NaN samples."""
    root = seed_key(seed)
    devs = _devices(devices)
    shape = (plan.work.num_batches, scene.camera.height, scene.camera.width, 3)
    if grad_mode == "naive":
        g = plan.work.num_batches
        parts = {}
        with progress_bar(plan.calls * g * plan.work.spp, progress, "render") as bar, jax.default_device(devs[0]):
            for c in range(plan.calls):
                parts[c] = np.asarray(core.group_images(scene, root, jnp.int32(c * g), plan.work, "naive", naive_steps))
                bar.update(g * plan.work.spp)
        return check_finite(_gather(parts, plan.calls, False, shape), scene, "image"), 0.0
    if not distributed and len(devs) == 1:
        parts, compile_seconds = _advanced_calls(scene, root, plan, devs[0], progress, "render")
        return check_finite(_gather(parts, plan.calls, False, shape), scene, "image"), compile_seconds
    parts = _sharded_calls(scene, root, plan, devs, _my_calls(plan.calls, distributed), progress)
    return check_finite(_gather(parts, plan.calls, distributed, shape), scene, "image"), 0.0


def drive_table_gradients(scene: Scene, plan: core.Plan, seed: int, cotangent: np.ndarray,
                          flags: tuple[bool, bool, bool], progress, devices, distributed: bool) -> np.ndarray:
    """Per-batch path-replay gradients ``(B, K, 3)`` of ``<cotangent, image_b>`` (``cotangent``
    ``(H, W, 3)``) w.r.t. the joint parameter table (:func:`jaxpt.rendering.core.split_table`);
    ``flags``: with emission, roughness, albedo. Raises :class:`TraversalBoundError` for NaN."""
    h, w = scene.camera.height, scene.camera.width
    parts = _adjoint_calls(scene, seed_key(seed), plan, np.asarray(cotangent).reshape(h * w, 3), _devices(devices),
                           _my_calls(plan.calls, distributed), progress, flags)
    rows = gradient_rows(scene, flags[0], flags[1])
    return check_finite(_gather(parts, plan.calls, distributed, (plan.work.num_batches, rows, 3)), scene, "gradient")


__all__ = [
    "check_finite",
    "drive_images",
    "drive_table_gradients",
    "driver_jobs",
    "driver_kernel",
    "driver_scene",
    "host_plan",
    "progress_bar",
]
