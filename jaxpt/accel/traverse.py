"""DEVICE: batched closest-hit / any-hit ray queries over an `Accel`.

* ``bruteforce`` (small scenes): closest hit is a ``fori_loop`` over the triangles with a
  running (t, id) minimum, elementwise over the rays; any hit is an (N, R) SoA broadcast
  reduced over the triangle axis.
* ``grid``: Amanatides–Woo 3D-DDA with one flat step function per lane: each step tests one
  triangle of the current cell; once the cell is exhausted the ray stops if its best hit lies
  before the cell's exit t (a hit found in a cell may lie in a later cell: then traversal goes
  on), else steps to the next cell; leaving the grid ends it. Rays starting outside are first
  clipped to the grid box. Cell boundaries are recomputed from the cell index and the origin
  at every step (no tDelta accumulation); axes whose direction component is (numerically)
  zero never step and have boundary t = +inf, so there is no inf*0 NaN.

Scheduling (measured on XLA:CPU, see experiments/bench_accel.py): a vmapped while_loop runs
until its slowest lane ends, and on meshes the per-ray work is heavy-tailed (on a 65k-triangle
torus the slowest ray of a 4096-ray chunk took 8-13x the mean number of steps). So the grid
uses persistent lanes ("stream"): ``RAY_CHUNK`` rays are in flight; every ``STREAM_STEPS``
steps the finished lanes write their result and take the next rays of the queue (3-6x faster
than ``lax.map`` over fixed chunks, which is kept as ``GRID_SCHEDULE = "chunked"``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array, lax

from .structure import Accel, Hit
from .triangle import intersect

# Tuned with ``experiments/bench_accel.py --sweep`` on a 2-core XLA:CPU machine shared with
# other jobs (jax 0.10.2; run-to-run noise up to ~2x, so only large differences count). Torus,
# 131k triangles, M rays/s incoherent / camera:
#: Grid: rays in flight (lanes of the persistent-lane loop, or the chunk of "chunked"):
#: 1024: 0.48 / 1.51, 2048: 0.55 / 1.88, 4096: 0.56 / 1.42, 8192: 0.41 / 1.14.
RAY_CHUNK = 4096
#: Grid: traversal steps between refills of finished lanes: 4: 0.56 / 1.66, 8: 0.56 / 1.42,
#: 16: 0.64 / 1.40 (alike).
STREAM_STEPS = 8
#: Grid tail: once the queue is empty, the running lanes are compacted into a loop this many
#: times narrower whenever fewer than 1/TAIL_SHRINK of them are active ...
TAIL_SHRINK = 4
#: ... down to this many lanes.
TAIL_MIN_LANES = 64
#: Grid: triangles tested per traversal step and lane (2: 0.24 / 1.31; 3 and 4 slower still).
TRIS_PER_STEP = 1

_INF = float("inf")


def _chunked(fn: Callable, chunk: int, *args: Array):
    """Apply ``fn`` (batched over axis 0) in ``lax.map`` chunks of ``chunk`` rows; pads the
    tail with zeros (zero direction -> no hit)."""
    r = args[0].shape[0]
    if r <= chunk:
        return fn(*args)
    nc = math.ceil(r / chunk)
    pad = nc * chunk - r
    xs = tuple(
        jnp.pad(a, [(0, pad)] + [(0, 0)] * (a.ndim - 1)).reshape((nc, chunk) + a.shape[1:])
        for a in args
    )
    out = lax.map(lambda x: fn(*x), xs)
    return jax.tree.map(lambda y: y.reshape((nc * chunk,) + y.shape[2:])[:r], out)


def _prep(accel: Accel, origins, directions, tmax, skip_tri):
    """Cast and wrap everything in stop_gradient OUTSIDE the jitted kernels: under jax.grad /
    jax.jvp the kernels then see symbolic-zero tangents only, so they are not differentiated
    and reuse the executable compiled for plain calls."""
    accel = jax.tree.map(lax.stop_gradient, accel)
    o = lax.stop_gradient(jnp.asarray(origins, jnp.float32))
    d = lax.stop_gradient(jnp.asarray(directions, jnp.float32))
    tm = lax.stop_gradient(jnp.asarray(tmax, jnp.float32))
    tm = jnp.broadcast_to(tm, o.shape[:1])
    sk = jnp.broadcast_to(jnp.asarray(skip_tri, jnp.int32), o.shape[:1])
    return accel, o, d, tm, sk


# ---------------------------------------------------------------------------------------------
# brute force


def _mt_one(acc: Accel, o: Array, d: Array, tid: Array):
    """Möller–Trumbore of rays o, d (..., 3) against triangle ids tid (...) (gathered)."""
    cols = [jnp.take(acc.tris[j], tid, mode="clip") for j in range(9)]
    return intersect(o[..., 0], o[..., 1], o[..., 2], d[..., 0], d[..., 1], d[..., 2], *cols)


def _finish_hit(acc: Accel, o, d, best_t, best_id) -> Hit:
    """Recompute (u, v) for the chosen triangle (keeps u, v out of the hot loops)."""
    hit = best_id >= 0
    _, u, v, _ = _mt_one(acc, o, d, jnp.maximum(best_id, 0))
    return Hit(
        t=jnp.where(hit, best_t, _INF),
        tri=jnp.where(hit, best_id, -1).astype(jnp.int32),
        u=jnp.where(hit, u, 0.0),
        v=jnp.where(hit, v, 0.0),
    )


def _brute_closest(acc: Accel, o, d, tmax, skip):
    """Closest hit: a fori_loop over the triangles keeping a running (t, id) minimum, every
    step elementwise over the rays (faster on XLA:CPU than an (R, N) array + argmin, which
    evaluates the MT arithmetic once per reduction)."""
    ox, oy, oz, dx, dy, dz = o[:, 0], o[:, 1], o[:, 2], d[:, 0], d[:, 1], d[:, 2]

    def body(j, c):
        bt, bi = c
        t, _, _, ok = intersect(ox, oy, oz, dx, dy, dz, *(acc.tris[k, j] for k in range(9)))
        valid = ok & (t > 0.0) & (t < bt) & (j != skip)
        return jnp.where(valid, t, bt), jnp.where(valid, j, bi)

    init = (tmax, jnp.full(tmax.shape, -1, jnp.int32))
    bt, bi = lax.fori_loop(0, acc.num_triangles, body, init, unroll=4)
    return _finish_hit(acc, o, d, jnp.where(bi >= 0, bt, _INF), bi)


def _brute_any(acc: Accel, o, d, tmax, skip):
    """Any hit: (N, R) SoA broadcast reduced over the leading (triangle) axis (no early exit:
    a fused reduction is faster here than a loop that could stop)."""
    cols = [acc.tris[k][:, None] for k in range(9)]
    t, _, _, ok = intersect(o[None, :, 0], o[None, :, 1], o[None, :, 2],
                            d[None, :, 0], d[None, :, 1], d[None, :, 2], *cols)
    ids = jnp.arange(acc.num_triangles, dtype=jnp.int32)[:, None]
    valid = ok & (t > 0.0) & (t < tmax[None, :]) & (ids != skip[None, :])
    return jnp.any(valid, axis=0)


# ---------------------------------------------------------------------------------------------
# grid: elementwise per-lane setup / step on (W,) arrays


class _Ray(NamedTuple):
    """Per-lane ray constants, each (W,): origin, direction, 1/direction (0 on axes that never
    move), tmax, skip id."""

    ox: Array
    oy: Array
    oz: Array
    dx: Array
    dy: Array
    dz: Array
    ivx: Array
    ivy: Array
    ivz: Array
    tmax: Array
    skip: Array


class _Walk(NamedTuple):
    """Per-lane traversal state, each (W,): cell, radius ``rad`` of the current region (the
    cube of ``rad - 1`` cells around the cell: empty when ``rad > 1``), t at which the ray
    leaves the region per axis, entry cursor [k, kend) into the cell's entries, done flag,
    best hit so far and the pending candidates tested by the previous step (folded into best
    at the start of the next one)."""

    ix: Array
    iy: Array
    iz: Array
    rad: Array
    tmx: Array
    tmy: Array
    tmz: Array
    k: Array
    kend: Array
    done: Array
    best_t: Array
    best_id: Array
    cand_t: tuple[Array, ...]  # TRIS_PER_STEP pending candidates (t, +inf if none)
    cand_id: tuple[Array, ...]


def _make_rays(o: Array, d: Array, tmax: Array, skip: Array) -> _Ray:
    """(R,) ray table. Direction components below 1e-12 max|d| count as exactly zero for the
    DDA (the ray never leaves its slab on that axis); rays with max|d| < 1e-20 miss."""
    dmax = jnp.max(jnp.abs(d), axis=-1, keepdims=True)
    zero = jnp.abs(d) <= 1e-12 * dmax
    iv = jnp.where(zero, 0.0, 1.0 / jnp.where(zero, 1.0, d))
    bad = ~(jnp.all(jnp.isfinite(o), -1) & jnp.all(jnp.isfinite(d), -1) & (dmax[..., 0] >= 1e-20))
    return _Ray(o[..., 0], o[..., 1], o[..., 2], d[..., 0], d[..., 1], d[..., 2],
                iv[..., 0], iv[..., 1], iv[..., 2], jnp.where(bad, -1.0, tmax), skip)


def _bound(acc: Accel, a: int, i: Array, rad: Array, o: Array, iv: Array) -> Array:
    """t at which the ray leaves, along axis a, the region of radius ``rad`` around cell index
    i (the cube of ``rad - 1`` cells; rad == 1: the cell itself); inf on axes that never move."""
    far = jnp.where(iv > 0, i + rad, i - rad + 1)
    edge = acc.grid_lo[a] + far.astype(jnp.float32) * acc.cell_size[a]
    return jnp.where(iv == 0.0, _INF, (edge - o) * iv)


def _cell_info(acc: Accel, ix: Array, iy: Array, iz: Array) -> tuple[Array, Array, Array]:
    """(k, kend, rad) of a cell from one row of ``cell_info``."""
    nx, ny, nz = acc.res
    c = jnp.clip(ix + nx * (iy + ny * iz), 0, nx * ny * nz - 1)
    row = jnp.take(acc.cell_info, c, axis=0, mode="clip")
    start, cnt = row[..., 0], row[..., 1]
    return start, start + jnp.maximum(cnt, 0), jnp.where(cnt < 0, -cnt, 1)


def _bounds(acc: Accel, r: _Ray, ix, iy, iz, rad):
    return (_bound(acc, 0, ix, rad, r.ox, r.ivx), _bound(acc, 1, iy, rad, r.oy, r.ivy),
            _bound(acc, 2, iz, rad, r.oz, r.ivz))


def _setup(acc: Accel, r: _Ray) -> _Walk:
    """Clip each ray to the grid box and locate its first cell (rays starting inside start
    at t = 0). Rays that miss the box, start beyond tmax or are invalid are done at once."""
    os_, ivs = (r.ox, r.oy, r.oz), (r.ivx, r.ivy, r.ivz)
    t_in = jnp.zeros_like(r.ox)
    t_out = jnp.full_like(r.ox, _INF)
    for a in range(3):
        lo, hi, o, iv = acc.grid_lo[a], acc.grid_hi[a], os_[a], ivs[a]
        t0 = (lo - o) * iv
        t1 = (hi - o) * iv
        inside = (o >= lo) & (o <= hi)
        z = iv == 0.0
        t_in = jnp.maximum(t_in, jnp.where(z, jnp.where(inside, -_INF, _INF), jnp.minimum(t0, t1)))
        t_out = jnp.minimum(t_out, jnp.where(z, jnp.where(inside, _INF, -_INF), jnp.maximum(t0, t1)))
    ok = (t_in <= t_out) & (t_in < r.tmax)
    ts = jnp.where(ok, t_in, 0.0)
    cells = []
    for a, dd in enumerate((r.dx, r.dy, r.dz)):
        c = jnp.floor((os_[a] + ts * dd - acc.grid_lo[a]) * acc.inv_cell_size[a])
        c = jnp.where(ok & jnp.isfinite(c), c, 0.0)
        cells.append(jnp.clip(c, 0, acc.res[a] - 1).astype(jnp.int32))
    ix, iy, iz = cells
    k, kend, rad = _cell_info(acc, ix, iy, iz)
    return _Walk(
        ix, iy, iz, rad, *_bounds(acc, r, ix, iy, iz, rad),
        k, kend, ~ok, r.tmax, jnp.full_like(ix, -1),
        (jnp.full_like(r.ox, _INF),) * TRIS_PER_STEP, (jnp.full_like(ix, -1),) * TRIS_PER_STEP,
    )


def _step(acc: Accel, r: _Ray, w: _Walk, any_mode: bool) -> _Walk:
    """One traversal step for every lane; a no-op on lanes that are done.

    1. fold the previous step's candidate into the best hit; 2. if the cell is exhausted, stop
    when the best hit lies before the region's exit (or any hit, for any-hit), else move to
    the next cell: the exit axis moves by ``rad`` cells (1 for a plain DDA step), the others
    to the cell of the exit point (clamped into the region, so a plain step never moves
    them); leaving the grid ends the ray; 3. test one triangle of the current cell.
    Software-pipelined (2. and 3. never see the current step's Möller–Trumbore result) so the
    triangle arithmetic stays in ONE XLA fusion: XLA:CPU otherwise duplicates it into every
    loop-carried output that depends on it (measured ~2x slower).
    """
    nx, ny, nz = acc.res
    best_t, best_id = _result(w)
    done = w.done | (best_id >= 0) if any_mode else w.done

    exhausted = w.k >= w.kend
    t_exit = jnp.minimum(jnp.minimum(w.tmx, w.tmy), w.tmz)
    finish = exhausted & (best_t <= t_exit)
    adv = exhausted & ~finish & ~done
    ax = (w.tmx <= w.tmy) & (w.tmx <= w.tmz)
    ay = ~ax & (w.tmy <= w.tmz)
    az = ~ax & ~ay
    rm1 = w.rad - 1
    te = jnp.where(adv, t_exit, 0.0)

    def move(a, i, on_axis, o, dd, iv):
        jump = jnp.where(iv > 0, i + w.rad, i - w.rad)
        p = jnp.floor((o + te * dd - acc.grid_lo[a]) * acc.inv_cell_size[a])
        p = jnp.clip(p, (i - rm1).astype(jnp.float32), (i + rm1).astype(jnp.float32))
        return jnp.where(adv, jnp.where(on_axis, jump, p.astype(jnp.int32)), i)

    ix = move(0, w.ix, ax, r.ox, r.dx, r.ivx)
    iy = move(1, w.iy, ay, r.oy, r.dy, r.ivy)
    iz = move(2, w.iz, az, r.oz, r.dz, r.ivz)
    out = (ix < 0) | (ix >= nx) | (iy < 0) | (iy >= ny) | (iz < 0) | (iz >= nz)
    ks, ke, rd = _cell_info(acc, ix, iy, iz)
    k = jnp.where(adv, ks, w.k)
    kend = jnp.where(adv, ke, w.kend)
    rad = jnp.where(adv, rd, w.rad)
    done = done | finish | (adv & out)

    cand_t, cand_id = [], []
    kmax = acc.entry_tris.shape[0] - 1
    for j in range(TRIS_PER_STEP):
        has = (k + j < kend) & ~done
        row = jnp.take(acc.entry_tris, jnp.minimum(k + j, kmax), axis=0, mode="clip")
        tid = lax.bitcast_convert_type(row[:, 9], jnp.int32)
        t, _, _, hit = intersect(r.ox, r.oy, r.oz, r.dx, r.dy, r.dz, *(row[:, c] for c in range(9)))
        valid = has & hit & (t > 0.0) & (t < best_t) & (tid != r.skip)
        cand_t.append(jnp.where(valid, t, _INF))
        cand_id.append(tid)
    k = jnp.where(done, k, jnp.minimum(k + TRIS_PER_STEP, jnp.maximum(kend, k)))
    return _Walk(
        ix, iy, iz, rad, *_bounds(acc, r, ix, iy, iz, rad),
        k, kend, done, best_t, best_id, tuple(cand_t), tuple(cand_id),
    )


def _result(w: _Walk) -> tuple[Array, Array]:
    """Best hit with the pending candidates folded in: (t, triangle id)."""
    best_t, best_id = w.best_t, w.best_id
    for ct, ci in zip(w.cand_t, w.cand_id, strict=True):
        better = ct < best_t
        best_t = jnp.where(better, ct, best_t)
        best_id = jnp.where(better, ci, best_id)
    return best_t, best_id


def _idle_walk(lanes: int) -> _Walk:
    zi = jnp.zeros((lanes,), jnp.int32)
    zf = jnp.zeros((lanes,), jnp.float32)
    return _Walk(zi, zi, zi, zi + 1, zf, zf, zf, zi, zi, jnp.ones((lanes,), bool), zf, zi - 1,
                 (zf + _INF,) * TRIS_PER_STEP, (zi - 1,) * TRIS_PER_STEP)


def _grid_stream(acc: Accel, rays: _Ray, any_mode: bool, lanes: int, steps: int):
    """Persistent lanes: ``lanes`` rays in flight; every ``steps`` steps, finished lanes write
    their result and take the next rays of the queue. Unlike fixed chunks, a slow ray only
    holds up its own lane (chunk-max / mean iterations was 8-13x on a 65k-triangle torus).
    Once the queue is empty the lanes still running are compacted into narrower loops
    (``TAIL_SHRINK``x fewer lanes each time fewer than that fraction is active, down to
    ``TAIL_MIN_LANES``), so the heavy tail does not run at full width."""
    n = rays.ox.shape[0]
    init = (_Ray(*(jnp.zeros((lanes,), x.dtype) for x in rays)), _idle_walk(lanes),
            jnp.full((lanes,), n, jnp.int32), jnp.int32(0),
            jnp.full((n,), _INF, jnp.float32), jnp.full((n,), -1, jnp.int32))

    def write(w, rid, out_t, out_id):
        fin_t, fin_id = _result(w)
        widx = jnp.where(w.done & (rid < n), rid, n)
        return out_t.at[widx].set(fin_t, mode="drop"), out_id.at[widx].set(fin_id, mode="drop")

    def refill(c):
        r, w, rid, nxt, out_t, out_id = c
        out_t, out_id = write(w, rid, out_t, out_id)
        need = w.done
        new = nxt + jnp.cumsum(need.astype(jnp.int32)) - 1
        got = need & (new < n)
        gidx = jnp.where(got, new, 0)
        r_new = _Ray(*(jnp.take(x, gidx, mode="clip") for x in rays))
        w_new = _setup(acc, r_new)
        w_new = w_new._replace(done=w_new.done | ~got)
        r = jax.tree.map(lambda a, b: jnp.where(need, a, b), r_new, r)
        w = jax.tree.map(lambda a, b: jnp.where(need, a, b), w_new, w)
        rid = jnp.where(got, new, jnp.where(need, n, rid))
        nxt = nxt + jnp.sum(got.astype(jnp.int32))
        return r, w, rid, nxt, out_t, out_id

    def run(r, w):
        return lax.fori_loop(0, steps, lambda _, w: _step(acc, r, w, any_mode), w)

    def body(c):
        r, w, rid, nxt, out_t, out_id = refill(c)
        return r, run(r, w), rid, nxt, out_t, out_id

    r, w, rid, _, out_t, out_id = lax.while_loop(lambda c: c[3] < n, body, init)
    width = lanes
    while True:
        nxt_width = width // TAIL_SHRINK
        last = nxt_width < TAIL_MIN_LANES
        limit = 0 if last else nxt_width

        def tail_cond(c, limit=limit):
            return jnp.sum((~c[1].done).astype(jnp.int32)) > limit

        def tail_body(c):
            r, w, rid = c
            return r, run(r, w), rid

        r, w, rid = lax.while_loop(tail_cond, tail_body, (r, w, rid))
        out_t, out_id = write(w, rid, out_t, out_id)
        if last:
            return out_t, out_id
        active = ~w.done
        (sel,) = jnp.nonzero(active, size=nxt_width, fill_value=0)
        got = jnp.arange(nxt_width) < jnp.sum(active.astype(jnp.int32))
        r = jax.tree.map(lambda x, sel=sel: x[sel], r)
        w = jax.tree.map(lambda x, sel=sel: x[sel], w)
        w = w._replace(done=w.done | ~got)
        rid = jnp.where(got, rid[sel], n)
        width = nxt_width


def _grid(acc: Accel, o, d, tmax, skip, any_mode: bool):
    rays = _make_rays(o, d, tmax, skip)
    r = o.shape[0]
    lanes = max(1, min(RAY_CHUNK, r))
    best_t, best_id = _grid_stream(acc, rays, any_mode, lanes, STREAM_STEPS)
    if any_mode:
        return best_id >= 0
    return _finish_hit(acc, o, d, best_t, best_id)


# ---------------------------------------------------------------------------------------------
# public API


@functools.partial(jax.jit, static_argnames="any_mode")
def _query(acc: Accel, o: Array, d: Array, tm: Array, sk: Array, any_mode: bool):
    if acc.kind == "bruteforce":
        # no lax.map chunking here: it made these fused loops 2-7x slower on XLA:CPU, and the
        # (N, R) intermediates are fused away (memory stays O(R))
        return (_brute_any if any_mode else _brute_closest)(acc, o, d, tm, sk)
    if acc.kind == "grid":
        return _grid(acc, o, d, tm, sk, any_mode)
    raise ValueError(f"unknown accel kind {acc.kind!r}")


def closest_hit(accel: Accel, origins: Array, directions: Array, tmax: Array, skip_tri: Array) -> Hit:
    """DEVICE, batched closest hit.

    origins, directions (R, 3) float32 (directions need not be unit; t is in units of
    |direction|), tmax (R,) float32 (``jnp.inf`` = unbounded), skip_tri (R,) int32 triangle
    id to ignore (self-intersection) or -1. Accepts hits with ``0 < t < tmax``; triangles are
    two-sided. Non-finite or zero-length rays miss. Inputs are wrapped in ``stop_gradient``.
    Returns a `Hit` of (R,) arrays.
    """
    return _query(*_prep(accel, origins, directions, tmax, skip_tri), any_mode=False)


def any_hit(accel: Accel, origins: Array, directions: Array, tmax: Array, skip_tri: Array) -> Array:
    """DEVICE, batched occlusion test: (R,) bool, True if any triangle other than skip_tri is
    hit with ``0 < t < tmax``. Same inputs as `closest_hit`; each ray stops at its first hit."""
    return _query(*_prep(accel, origins, directions, tmax, skip_tri), any_mode=True)
