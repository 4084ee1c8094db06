"""Lane-pool schedulers: keep ``L`` lanes busy by refilling finished paths with new samples.

A vmapped loop over bounces runs until its slowest path ends; here, instead, a ``while_loop`` traces
one segment for all ``L`` lanes per iteration and hands lanes whose path ended to the next samples of
the work list (when at least a quarter of the lanes are free), so nearly all lanes do useful work.

Work list: a call renders ``count`` consecutive slots of the render's ``(batch, pixel)`` pairs
(slot ``batch P + pixel``, from slot ``first``), ``spp`` samples each (a :class:`Job`). Sample id
``s`` is sample ``j = s // count`` of slot ``first + s mod count``; its key is
``fold_in(fold_in(fold_in(root, batch), pixel), j)``, so results do not depend on ``L`` or on how
the render is cut into calls (up to the order of the float sums). The program's shapes are the
lane count, the accumulator's rows and the batch-key table's rows (a :class:`Kernel`), never the
image size, spp or batches:
the host driver renders every size with one compiled program (:func:`primal_advance` with a
traced job); inside ``jit``/``grad``/``jvp`` a call holds whole batches, with static sizes
(:func:`exact_call`).

* :func:`primal_images` returns the per-batch images ``(G, P, 3)`` (mean over the batch's samples);
  it is differentiable in forward mode (``jax.jvp``: the while_loop carries the tangents).
* :func:`adjoint_gradients` is the path-replay adjoint (Vicini et al. 2021, PRB): given the
  cotangent of the per-batch images it returns their gradient per batch w.r.t. the albedo table,
  the texels, the emitters' radiance and the GGX roughness, in memory independent of the path
  length. Each lane replays its path from the same random numbers, knowing its radiance ``C``
  from a primal pass (:func:`primal_images_and_samples`: the custom_vjp's forward pass, or one
  the adjoint runs first), and runs the same bounce as the primal (:func:`jaxpt.integrators._path.bounce`'s four
  steps) with a ``jax.vjp`` around its shading step: the vertex's derivative comes from autodiff
  of its local contribution w.r.t. the parameters it read, with cotangent ``delta`` for the
  radiance it adds and ``delta x R / throughput`` for the throughput it passes on (``R``, the
  radiance still to come, is linear in it). Nothing is derived by hand per parameter, except
  where an albedo channel is exactly 0: there ``R / throughput`` is undefined, so the lane
  carries the throughput that skips that vertex's factor and adds the radiance it gathers later
  directly, and the adjoint stays exact there too. With albedo textures the derivative is
  w.r.t. the joint table ``[albedo; texels]``: a vertex's albedo is a bilinear combination of the
  rows it read, and each row gets its weight times the vertex's albedo cotangent
  (:mod:`jaxpt.textures`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpt.camera import Film
from jaxpt.integrators._path import PathState, bounce, start_paths
from jaxpt.integrators._vertex import select_lanes
from jaxpt.options import ExecutionOptions
from jaxpt.sampling import Strata, batch_keys, sample_keys_and_strata
from jaxpt.vector import safe_div


@dataclass(frozen=True)
class PathSettings:
    """What every path program is compiled for, whatever its size: ``lanes`` L paths in flight,
    the depths (:mod:`jaxpt.integrators._path`) and whether film positions and first bounces are
    ``stratified`` (else independent). Shared by :class:`Work` and :class:`Kernel`."""

    lanes: int
    max_depth: int
    rr_depth: int
    stratified: bool = True


class _WithPathSettings:
    """The fields of :class:`PathSettings`, read through a record's ``paths``."""

    paths: PathSettings

    @property
    def lanes(self) -> int:
        return self.paths.lanes

    @property
    def max_depth(self) -> int:
        return self.paths.max_depth

    @property
    def rr_depth(self) -> int:
        return self.paths.rr_depth

    @property
    def stratified(self) -> bool:
        return self.paths.stratified


@dataclass(frozen=True)
class Work(_WithPathSettings):
    """Static description of one scheduler call over whole batches (hashable: a jit static
    argument), as :func:`jaxpt.rendering.core.plan_render` makes it: ``num_batches`` G batches of
    ``spp`` samples per pixel each, run with ``paths``. The programs run by the host driver do not
    depend on it: they take a :class:`Kernel` and a traced :class:`Job`."""

    num_batches: int
    spp: int
    paths: PathSettings


@dataclass(frozen=True)
class Kernel(_WithPathSettings):
    """The static shape of a scheduler program: everything a compiled call depends on. Image
    size, spp and batches are not in it (they are in the traced :class:`Job`), so one program
    per scene and setting serves every render: ``slots`` rows of the accumulator (the (batch,
    pixel) pairs one call can hold), ``batches`` rows of the call's table of batch keys (the
    batches one call can span), and ``paths``."""

    slots: int
    batches: int
    paths: PathSettings


class Job(NamedTuple):
    """What one scheduler call renders: the slots ``first .. first + count - 1`` of the render's
    ``(batch, pixel)`` pairs (slot ``batch * P + pixel``), ``spp`` samples each. Fields are
    Python numbers (a program of exactly that size) or () arrays (traced: one program for all)."""

    film: Film               # the image plane (P = film.num_pixels pixels)
    spp: jax.Array | int     # samples per pixel in a batch
    strata: Strata           # the strata of ``spp`` samples (used when the kernel is stratified)
    first: jax.Array | int   # the call's first slot
    count: jax.Array | int   # its number of slots (<= Kernel.slots)

    @property
    def total(self) -> jax.Array | int:
        """Samples in the call: ``count * spp`` (< 2^31)."""
        return self.count * self.spp


def exact_call(work: Work, film: Film, first_batch: jax.Array) -> tuple[Kernel, Job]:
    """The kernel and job of a scheduler call that holds exactly batches ``first_batch ..
    first_batch + G - 1`` (static sizes: the programs traced inside ``jit``/``grad``/``jvp``)."""
    num_pixels = film.num_pixels
    slots = work.num_batches * num_pixels
    total = slots * work.spp
    if total >= 2**31:
        raise ValueError("too many samples in one scheduler call (>= 2^31); use more, smaller groups")
    kernel = Kernel(slots, work.num_batches, dataclasses.replace(work.paths, lanes=min(work.lanes, total)))
    # the sizes enter as run-time values, as in the host driver's programs: with them as
    # constants XLA folds them into the arithmetic, and the two programs differed in the last
    # bits (measured at 16x12, 6 spp: a film divisor that is not a power of two)
    job = Job(film.traced(), jnp.int32(work.spp), Strata.of(work.spp).traced(),
              jnp.asarray(first_batch, jnp.int32) * num_pixels, jnp.int32(slots))
    return kernel, jax.lax.optimization_barrier(job)


def exact_total(kernel: Kernel, work: Work) -> int:
    """The (static) number of samples of an :func:`exact_call`."""
    return kernel.slots * work.spp


def _decode(sid: jax.Array, job: Job) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Sample ids (module docs) -> (slot in the call, batch, pixel, sample index ``j``)."""
    j = sid // job.count
    slot = sid - j * job.count
    at = job.first + slot
    batch = at // job.film.num_pixels
    return slot, batch, at - batch * job.film.num_pixels, j


def pixel_of(job: Job, slot: jax.Array) -> jax.Array:
    """The flat pixel index of slot ``slot`` of the call."""
    return (job.first + slot) % job.film.num_pixels


class _Refill(NamedTuple):
    st: PathState
    slot: jax.Array    # (L,) int32 the lane's (batch, pixel) slot within the call
    next: jax.Array    # () int32 next sample id


def strata_of(kernel: Kernel, job: Job) -> Strata | None:
    """The strata the call's paths use (None: independent samples)."""
    return job.strata if kernel.stratified else None


def call_keys(root: jax.Array, kernel: Kernel, job: Job) -> tuple[jax.Array, jax.Array]:
    """The call's first batch and the keys ``(kernel.batches, 2)`` of it and the batches after it
    (computed once per loop and gathered per lane: a ``fold_in`` per new sample instead cost
    ~5 % of a Cornell box render, ``experiments/bench_render.py``)."""
    first_batch = job.first // job.film.num_pixels
    return first_batch, batch_keys(root, first_batch + jnp.arange(kernel.batches, dtype=jnp.int32))


def start_samples(scene, keys, kernel: Kernel, job: Job, sid: jax.Array, on: jax.Array
                  ) -> tuple[jax.Array, PathState]:
    """The camera paths of sample ids ``sid`` (L,) (module docs), alive where ``on`` (L,): their
    slots in the call and their states. ``keys``: :func:`call_keys`."""
    slot, batch, pixel, j = _decode(sid, job)
    first_batch, table = keys
    sample_keys, stratum = sample_keys_and_strata(jnp.take(table, batch - first_batch, axis=0, mode="clip"),
                                                  pixel, j, job.spp if kernel.stratified else 1)
    return slot, start_paths(scene, sample_keys, pixel, on, j, stratum, strata_of(kernel, job), job.film)


def _refill(scene, keys, kernel: Kernel, job: Job, r: _Refill) -> tuple[_Refill, jax.Array]:
    """Give free lanes (not alive) the next sample ids; returns the new state and the lanes filled.
    ``keys``: :func:`call_keys`."""
    free = ~r.st.alive
    sid = r.next + jnp.cumsum(free.astype(jnp.int32)) - 1
    take = free & (sid < job.total)
    slot, fresh = start_samples(scene, keys, kernel, job, jnp.where(take, sid, 0), take)
    st = select_lanes(take, fresh, r.st)
    nxt = jnp.minimum(r.next + jnp.sum(free.astype(jnp.int32)), job.total)
    return _Refill(st, jnp.where(take, slot, r.slot), nxt), take


def _should_refill(st: PathState, nxt: jax.Array, total, lanes: int) -> jax.Array:
    n_free = jnp.sum((~st.alive).astype(jnp.int32))
    return (nxt < total) & ((4 * n_free >= lanes) | (n_free == lanes))


def _empty_state(lanes: int) -> PathState:
    z3 = jnp.zeros((lanes, 3), jnp.float32)
    zi = jnp.zeros((lanes,), jnp.int32)
    zb = jnp.zeros((lanes,), bool)
    zf = jnp.zeros((lanes,), jnp.float32)
    return PathState(z3, z3, z3, z3, zi, zi - 1, zf, zb, zb, jnp.zeros((lanes, 2), jnp.uint32), zi, zi, zi - 1, zf, zi,
                     zi, jnp.ones((lanes, 3), jnp.float32))


def _empty_refill(lanes: int) -> _Refill:
    return _Refill(_empty_state(lanes), jnp.zeros((lanes,), jnp.int32), jnp.int32(0))


def primal_images(scene, root: jax.Array, first_batch: jax.Array, work: Work) -> jax.Array:
    """Per-batch images ``(G, P, 3)``: batch ``first_batch + g`` of ``work.spp`` samples per pixel."""
    return primal_images_and_counts(scene, root, first_batch, work)[0]


class PrimalCarry(NamedTuple):
    """The primal scheduler's loop state: the lanes, the accumulated radiance ``(slots, 3)`` and
    the counts ``(4,)`` (see :func:`primal_images_and_counts`). A render can be advanced a few
    bounces at a time (:func:`primal_advance`) with the same result bit for bit."""

    r: _Refill
    acc: jax.Array
    counts: jax.Array
    samples: jax.Array  # (S, 3) radiance of each sample id, kept for the adjoint (S = 0: not kept)


def primal_start(kernel: Kernel, keep_samples: int = 0) -> PrimalCarry:
    """The state before the first bounce of a scheduler call; ``keep_samples`` = S > 0: also
    record the radiance of each of the call's S samples (:func:`primal_images_and_samples`)."""
    return PrimalCarry(_empty_refill(kernel.lanes), jnp.zeros((kernel.slots, 3), jnp.float32),
                       jnp.zeros((4,), jnp.int32), jnp.zeros((keep_samples, 3), jnp.float32))


def _sample_ids(r: _Refill, job: Job) -> jax.Array:
    """(L,) int32 the sample id of each lane's path (module docs)."""
    return r.st.sample * job.count + r.slot


def primal_running(job: Job, c: PrimalCarry) -> jax.Array:
    """() bool: samples are left to start or paths are still alive."""
    return jnp.any(c.r.st.alive) | (c.r.next < job.total)


def _primal_step(scene, keys, kernel: Kernel, job: Job, c: PrimalCarry) -> PrimalCarry:
    """One loop iteration: refill free lanes (when a quarter is free), trace one segment for
    every lane, add the radiance of the paths that ended to their slots."""
    r, acc, counts, samples = c
    r = jax.lax.cond(_should_refill(r.st, r.next, job.total, kernel.lanes),
                     lambda r: _refill(scene, keys, kernel, job, r)[0], lambda r: r, r)
    st, v = bounce(scene, r.st, kernel.max_depth, kernel.rr_depth, strata_of(kernel, job))
    finished = r.st.alive & ~st.alive
    acc = acc.at[r.slot].add(jnp.where(finished[:, None], st.radiance, 0.0))
    n_rays = jnp.sum(r.st.alive.astype(jnp.int32))
    n_shadow = jnp.sum(v.seg.shadow_ray.astype(jnp.int32))
    n_over = jnp.sum(v.seg.exceeded.astype(jnp.int32))
    counts = counts + jnp.stack([jnp.int32(1), n_rays, n_shadow, n_over])
    if samples.shape[0]:
        at = jnp.where(finished, _sample_ids(r, job), samples.shape[0])
        samples = samples.at[at].set(st.radiance, mode="drop")
    return PrimalCarry(r._replace(st=st), acc, counts, samples)


def primal_advance(scene, root: jax.Array, kernel: Kernel, job: Job, carry: PrimalCarry,
                   iterations: jax.Array) -> PrimalCarry:
    """Run at most ``iterations`` (a traced int32: no recompilation) more loop iterations of the
    scheduler call; the same iterations as :func:`primal_images_and_counts`, in the same order."""
    keys = call_keys(root, kernel, job)

    def cond(ci):
        c, i = ci
        return (i < iterations) & primal_running(job, c)

    return jax.lax.while_loop(cond, lambda ci: (_primal_step(scene, keys, kernel, job, ci[0]), ci[1] + 1),
                              (carry, jnp.int32(0)))[0]


def primal_slots(job: Job, carry: PrimalCarry) -> jax.Array:
    """The mean radiance ``(slots, 3)`` of each slot of a finished call (rows past ``job.count``
    are 0)."""
    return carry.acc / jnp.float32(job.spp)


def primal_samples_done(carry: PrimalCarry) -> jax.Array:
    """() int32 samples of the call finished so far (started minus still alive)."""
    return carry.r.next - jnp.sum(carry.r.st.alive.astype(jnp.int32))


def _primal_loop(scene, root, kernel: Kernel, job: Job, carry: PrimalCarry) -> PrimalCarry:
    keys = call_keys(root, kernel, job)
    return jax.lax.while_loop(lambda c: primal_running(job, c),
                              lambda c: _primal_step(scene, keys, kernel, job, c), carry)


def primal_images_and_counts(scene, root: jax.Array, first_batch: jax.Array, work: Work
                             ) -> tuple[jax.Array, jax.Array]:
    """:func:`primal_images` and the counts ``(4,)`` int32 of loop iterations, path segments traced
    (closest-hit rays), shadow rays (any-hit queries of next-event estimation) and samples
    stopped by the traversal bound (NaN in the image; see :class:`jaxpt.accel.Accel`)."""
    kernel, job = exact_call(work, scene.camera.film, first_batch)
    carry = _primal_loop(scene, root, kernel, job, primal_start(kernel))
    return primal_slots(job, carry).reshape(work.num_batches, scene.camera.num_pixels, 3), carry.counts


def primal_images_and_samples(scene, root: jax.Array, first_batch: jax.Array, work: Work
                              ) -> tuple[jax.Array, jax.Array]:
    """:func:`primal_images` and the radiance ``(S, 3)`` of each of the call's ``S`` samples (by
    sample id), which :func:`adjoint_gradients` can start its replay from."""
    kernel, job = exact_call(work, scene.camera.film, first_batch)
    carry = _primal_loop(scene, root, kernel, job, primal_start(kernel, keep_samples=exact_total(kernel, work)))
    return primal_slots(job, carry).reshape(work.num_batches, scene.camera.num_pixels, 3), carry.samples


class _Adjoint(NamedTuple):
    r: _Refill
    replay: jax.Array     # (L,) bool the lane is replaying its path (else: tracing it to find its radiance)
    remaining: jax.Array  # (L, 3) radiance still to come on the replayed path
    delta: jax.Array      # (L, 3) cotangent of the lane's pixel / spp
    alt_index: jax.Array  # (L, 3, K) int32 the table rows the first vertex with a 0 albedo channel read (-1 none)
    alt_weight: jax.Array  # (L, 3, K) their weights
    alt_tp: jax.Array     # (L, 3) throughput that skips that vertex's factor


def table_rows(scene) -> int:
    """Rows of the joint albedo table the adjoint differentiates: ``M`` albedos, then the ``T``
    texels when the scene has textures (see :mod:`jaxpt.textures`)."""
    return scene.albedo.shape[0] + (scene.texels.shape[0] if scene.textured else 0)


def emission_rows(scene, with_emission: bool) -> int:
    """Rows of the adjoint's emission gradients: one per emissive triangle (``Lights.slot``), then
    the emission textures' texels (``scene.emit_texels``) when the scene has them."""
    if not with_emission:
        return 0
    return scene.lights.count + (scene.emit_texels.shape[0] if scene.emission_textured else 0)


def _emission_gradient_rows(scene, index: jax.Array) -> jax.Array:
    """The adjoint's emission gradient rows (:func:`emission_rows`) of rows ``index`` of the joint
    emission table ``[emission (N, 3); emit_texels (E, 3)]``."""
    n = scene.emission.shape[0]
    slot = jnp.maximum(scene.lights.slot[jnp.clip(index, 0, n - 1)], 0)
    return jnp.where(index < n, slot, scene.lights.count + index - n)


def alpha_rows(scene, with_alpha: bool) -> int:
    """Rows of the adjoint's GGX roughness gradients: one per material (channel 0 holds it)."""
    return scene.albedo.shape[0] if with_alpha else 0


def media_rows(scene) -> int:
    """Rows of the adjoint's media gradients: each medium's albedo, then each medium's ``sigma_t``
    (none without media)."""
    return 2 * len(scene.media)


def gradient_rows(scene, with_emission: bool, with_alpha: bool) -> int:
    """All rows of the adjoint's joint-table gradient: :func:`table_rows`, then
    :func:`emission_rows`, :func:`alpha_rows` and :func:`media_rows`."""
    return table_rows(scene) + emission_rows(scene, with_emission) + alpha_rows(scene, with_alpha) + media_rows(scene)


def adjoint_gradients(scene, root: jax.Array, first_batch: jax.Array, work: Work,
                      cotangent: jax.Array, with_emission: bool = False, with_alpha: bool = False,
                      radiance: jax.Array | None = None, with_albedo: bool = True,
                      replay_samples: int = ExecutionOptions.kept_samples) -> jax.Array:
    """Path-replay adjoint: ``d <cotangent, primal_images> / d table`` per batch, ``(G, R, 3)``,
    w.r.t. the rows of the joint albedo table (:func:`table_rows`: the ``M`` albedos, then the
    texels of a textured scene), then, ``with_emission``, the emitted radiance of each of the ``K``
    emissive triangles (rows in ``scene.lights.tri`` order), then, ``with_alpha``, the GGX
    roughness of each of the ``M`` materials (in channel 0), then, in a scene with ``Q`` media, each
    medium's albedo and then each medium's ``sigma_t`` (``R = table_rows + K + M + 2 Q``).

    Each replayed vertex takes its derivative from the ``jax.vjp`` of :func:`shade` w.r.t. the
    parameters it read (:class:`Reads`): the cotangent of the radiance it adds is the lane's
    pixel cotangent ``delta``, that of the throughput it passes on is ``delta x R / throughput``
    (per channel), ``R`` being the radiance still to come, which is linear in it. The per-lane
    results go to the rows the vertex read: an albedo read as ``sum_k w_k row_k`` (bilinear
    weights) passes ``w_k`` times its cotangent to each row, emission to the emitter hit or
    light-sampled, roughness to the material.

    ``cotangent`` has the shape of :func:`primal_images`' output, ``(G, P, 3)``. ``radiance``: each
    sample's radiance ``(S, 3)`` from :func:`primal_images_and_samples` (same arguments); without
    it, that primal pass runs first for calls of up to ``replay_samples``
    (:attr:`jaxpt.options.ExecutionOptions.kept_samples`)
    samples (12 bytes a sample), and each lane replays its path once. Larger calls keep memory
    independent of spp instead: each lane traces its path (with the replay's vjp'd bounce, masked)
    and then replays it. ``with_albedo=False`` leaves the albedo and texel rows zero and skips
    their work (when only emission or roughness is differentiated).
    """
    kernel, job = exact_call(work, scene.camera.film, first_batch)
    total = exact_total(kernel, work)
    ct = jnp.reshape(cotangent, (work.num_batches * scene.camera.num_pixels, 3))
    return adjoint_call(scene, root, kernel, job, ct, work.num_batches, with_emission, with_alpha, radiance,
                        with_albedo, keep_samples=total if total <= replay_samples else 0)


def adjoint_call(scene, root: jax.Array, kernel: Kernel, job: Job, cotangent: jax.Array, num_batches: int,
                 with_emission: bool = False, with_alpha: bool = False, radiance: jax.Array | None = None,
                 with_albedo: bool = True, keep_samples: int = 0) -> jax.Array:
    """:func:`adjoint_gradients` of one scheduler call given by a kernel and a (possibly traced) job:
    ``cotangent`` ``(kernel.slots, 3)`` per slot of the call, the gradient ``(num_batches, R, 3)``
    per batch from the call's first batch (``num_batches`` static: the job's slots must lie in
    those batches). ``keep_samples`` = S > 0 and no ``radiance``: a primal pass first keeps the radiance
    of each sample (S >= the call's samples) and each lane replays its path once; 0: each lane
    traces its path, then replays it."""
    num_pixels, total, lanes = job.film.num_pixels, job.total, kernel.lanes
    if radiance is None and keep_samples:
        radiance = _primal_loop(jax.lax.stop_gradient(scene), root, kernel, job,
                                primal_start(kernel, keep_samples=keep_samples)).samples
    num_table = table_rows(scene)
    e_first = num_table
    a_first = e_first + emission_rows(scene, with_emission)
    m_first = a_first + alpha_rows(scene, with_alpha)
    num_rows = m_first + media_rows(scene)
    num_media = len(scene.media)
    k = 4 if scene.textured else 1
    scene = jax.tree_util.tree_map(jax.lax.stop_gradient, scene)
    ct = cotangent / jnp.float32(job.spp)
    z3 = jnp.zeros((lanes, 3), jnp.float32)
    init = _Adjoint(
        _empty_refill(lanes), jnp.zeros((lanes,), bool), z3, z3, jnp.full((lanes, 3, k), -1, jnp.int32),
        jnp.zeros((lanes, 3, k), jnp.float32), z3)
    grad = jnp.zeros((num_batches * num_rows * 3,), jnp.float32)
    channel = jnp.arange(3, dtype=jnp.int32)[None, :]
    keys = call_keys(root, kernel, job)
    first_batch = keys[0]

    def cond(carry):
        a, _ = carry
        return jnp.any(a.r.st.alive) | (a.r.next < total)

    def refill(a: _Adjoint) -> _Adjoint:
        r, take = _refill(scene, keys, kernel, job, a.r)
        if radiance is None:  # trace first, then replay
            return a._replace(r=r, replay=jnp.where(take, False, a.replay))
        return start_replay(a._replace(r=r), take, radiance[_sample_ids(r, job)])

    def start_replay(a: _Adjoint, on: jax.Array, radiance_of: jax.Array) -> _Adjoint:
        """Lanes ``on`` (L,) begin replaying the path of radiance ``radiance_of`` (L, 3): its pixel's
        cotangent, no vertex with a zero albedo channel yet."""
        o3 = on[:, None]
        return a._replace(replay=a.replay | on, remaining=jnp.where(o3, radiance_of, a.remaining),
                          delta=jnp.where(o3, ct[a.r.slot], a.delta),
                          alt_index=jnp.where(o3[:, :, None], -1, a.alt_index),
                          alt_weight=jnp.where(o3[:, :, None], 0.0, a.alt_weight),
                          alt_tp=jnp.where(o3, 0.0, a.alt_tp))

    def add_rows(grad, first: jax.Array, rows: jax.Array, values: jax.Array, on: jax.Array):
        """Add ``values`` (L, 3) to rows ``first + rows`` (L,) where ``on`` (L,)."""
        idx = ((first + jnp.maximum(rows, 0))[:, None] * 3 + channel).reshape(-1)
        return grad.at[idx].add(jnp.where(on[:, None], values, 0.0).reshape(-1))

    def add_reads(grad, first: jax.Array, rows: jax.Array, weight: jax.Array, values: jax.Array, on: jax.Array):
        """Add ``weight`` (L, K) x ``values`` (L, 3) to rows ``first + rows`` (L, K) where ``on`` (L,)."""
        idx = (first[:, None, None] + rows[:, :, None]) * 3 + channel[:, None, :]
        add = weight[:, :, None] * jnp.where(on[:, None], values, 0.0)[:, None, :]
        return grad.at[idx.reshape(-1)].add(add.reshape(-1))

    def body(carry):
        a, grad = carry
        a = jax.lax.cond(_should_refill(a.r.st, a.r.next, total, lanes), refill, lambda a: a, a)
        st = a.r.st
        new, v = bounce(scene, st, kernel.max_depth, kernel.rr_depth, strata_of(kernel, job), with_vjp=True)
        seg, reads, sh = v.seg, v.reads, v.shaded
        rep = a.replay & st.alive
        scat = (rep & new.alive)[:, None]
        remaining = a.remaining - sh.emitted - sh.nee
        ct_added = jnp.where(rep[:, None], a.delta, 0.0)
        ct_onward = jnp.where(scat, safe_div(a.delta * remaining, sh.throughput), 0.0)
        g = v.pull((ct_added, ct_added, ct_onward))[0]
        # the batch within the call (the job's slots lie in its first num_batches batches)
        base = jnp.clip((job.first + a.r.slot) // num_pixels - first_batch, 0, num_batches - 1) * num_rows
        # a scattering event in a medium reads the medium's albedo, not the surface's (media are
        # differentiated in forward mode, not here)
        on_surface = rep & ~seg.scatter if scene.has_media else rep
        # the albedo rows read (L, K) -> flat indices (L, K, 3); each gets its weight x the cotangent
        if with_albedo:
            grad = add_reads(grad, base, seg.texels.index, seg.texels.weight, g.albedo, on_surface)
        # zero albedo channels, where the throughput onward is 0 and ``R / throughput`` undefined:
        # after the first such vertex the lane carries the throughput that skips its factor and
        # adds what it gathers later to the rows that vertex read
        alt_on = (a.alt_index[:, :, 0] >= 0) & rep[:, None]
        g_alt = jnp.where(alt_on, a.delta * a.alt_tp * (sh.emission + reads.albedo * sh.light), 0.0)
        idx_alt = (base[:, None, None] + jnp.maximum(a.alt_index, 0)) * 3 + channel[:, :, None]
        grad = jax.lax.cond(jnp.any(alt_on), lambda g: g.at[idx_alt.reshape(-1)].add(
            (a.alt_weight * g_alt[:, :, None]).reshape(-1)), lambda g: g, grad)  # rare: skip the scatter
        alt_tp = jnp.where(alt_on & scat, a.alt_tp * reads.albedo * sh.factor * sh.inv_q[:, None], a.alt_tp)
        rows_read, weights_read = seg.texels.index, seg.texels.weight
        reads_rows = on_surface & with_albedo
        if num_media:  # a scattering event reads its medium's albedo row
            medium = jnp.maximum(seg.medium, 0)
            one = (jnp.arange(k) == 0)[None, :]
            rows_read = jnp.where(seg.scatter[:, None], jnp.where(one, m_first + medium[:, None], 0), rows_read)
            weights_read = jnp.where(seg.scatter[:, None], one.astype(jnp.float32), weights_read)
            reads_rows = reads_rows | (rep & seg.scatter)
        start = (scat & (a.alt_index[:, :, 0] < 0) & (reads.albedo == 0.0) & (st.throughput != 0.0)
                 & reads_rows[:, None])
        alt_tp = jnp.where(start, st.throughput * sh.factor * sh.inv_q[:, None], alt_tp)
        alt_index = jnp.where(start[:, :, None], rows_read[:, None, :], a.alt_index)
        alt_weight = jnp.where(start[:, :, None], weights_read[:, None, :], a.alt_weight)
        if with_emission and not scene.emission_textured:  # the emitter the ray hit, and the one light-sampled
            grad = add_rows(grad, base + e_first, seg.hit_slot, g.le_hit, rep & (seg.hit_slot >= 0))
            grad = add_rows(grad, base + e_first, seg.nee_slot, g.le_light, rep & (seg.nee_slot >= 0))
        elif with_emission:  # the same, through the texels (or constant rows) each read
            e = seg.emit_hit
            grad = add_reads(grad, base + e_first, _emission_gradient_rows(scene, e.index), e.weight, g.le_hit,
                             rep & (seg.hit_slot >= 0))
            if seg.emit_light is not None:
                e = seg.emit_light
                grad = add_reads(grad, base + e_first, _emission_gradient_rows(scene, e.index), e.weight, g.le_light,
                                 rep & (seg.nee_slot >= 0))
        if with_alpha:
            g_alpha = jnp.stack([g.alpha, jnp.zeros_like(g.alpha), jnp.zeros_like(g.alpha)], axis=1)
            grad = add_rows(grad, base + a_first, seg.surf.material, g_alpha, on_surface & seg.valid)
        if num_media:  # the medium's albedo at a scattering event, the extinction of the flight and of
            # the shadow ray (its optical depth is sum_k length_k sigma_k)
            grad = add_rows(grad, base + m_first, medium, g.albedo, rep & seg.scatter)
            grad = add_rows(grad, base + m_first + num_media, medium, g.sigma, rep & (seg.medium >= 0))
            every = jnp.broadcast_to(jnp.arange(num_media, dtype=jnp.int32), (lanes, num_media))
            grad = add_reads(grad, base + m_first + num_media, every, seg.shadow_len, g.shadow_tau, rep)

        a = _Adjoint(a.r._replace(st=new), a.replay, remaining, a.delta, alt_index, alt_weight, alt_tp)
        if radiance is not None:
            return a, grad
        # lanes whose tracing pass just ended start their replay from the camera
        ended = st.alive & ~new.alive & ~a.replay
        restart = start_paths(scene, new.key, pixel_of(job, a.r.slot), ended, new.sample, new.stratum,
                              strata_of(kernel, job), job.film)
        a = a._replace(r=a.r._replace(st=select_lanes(ended, restart, new)))
        return start_replay(a, ended, new.radiance), grad

    _, grad = jax.lax.while_loop(cond, body, (init, grad))
    return grad.reshape(num_batches, num_rows, 3)
