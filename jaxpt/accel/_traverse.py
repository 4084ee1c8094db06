"""DEVICE: the ``grid`` backend's closest-hit / any-hit traversal (over a `GridAccel`).

A 3D-DDA over *regions* with one flat step function per lane (see `_two_level` for the
tables). A region is an axis-aligned box of cells of the fine lattice: a leaf top cell with its
triangle list, an empty cube of top cells (a jump), or a cell of a dense top cell's sub-grid (or
an empty cube inside that sub-grid). Each step tests one triangle of the current list; once the
list is exhausted the ray stops if its best hit lies before the region's exit t (a hit found in
a cell may lie in a later cell: then traversal goes on), else moves to the fine cell just past
the exit face, looks up that cell's region and goes on; leaving the grid ends it. Rays starting
outside are first clipped to the grid box. Region boundaries are recomputed from integer
indices and the origin at every step (no tDelta accumulation); axes whose direction component
is (numerically) zero never step and have boundary t = +inf, so there is no inf*0 NaN. On the
axes other than the exit axis the next cell is the exit point's cell clamped into the region,
so one-cell regions step exactly like Amanatides–Woo, and float32 round-off only matters within
the binning pad of a face.

Scheduling: a vmapped while_loop runs until its slowest lane ends, and on meshes the per-ray
work is heavy-tailed (a 328k-triangle sphere: 12 steps mean, p99 83, max 234 for camera rays,
the slowest ones graze the silhouette). So the grid uses persistent lanes: ``ray_chunk`` rays
are in flight; every ``stream_steps`` steps the finished lanes write their result and take the
next rays of the queue, which holds only the rays that meet the grid box; once the queue is
empty the running lanes are compacted into narrower loops (the tail). The tunables are
:class:`jaxpt.accel.TraversalConfig`, the static ``GridAccel.traversal``.

The measurements behind these choices (lanes, tail compaction, table layout) are in
``docs/benchmarks.md``.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array, lax

from ._interface import Rays
from ._triangle import finish_hit, intersect
from ._two_level import REFINED

if TYPE_CHECKING:
    from ._grid import GridAccel

_INF = float("inf")


# ---------------------------------------------------------------------------------------------
# grid: elementwise per-lane setup / step on (W,) arrays


class _Ray(NamedTuple):
    """Per-lane ray constants, each (W,): origin, direction, 1/direction (0 on axes that never
    move), tmax, skip id, and 4 * the direction's octant (bit offset of its skip distance in
    a cell row, see `_two_level`)."""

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
    octs: Array


class _Walk(NamedTuple):
    """Per-lane traversal state, each (W,). The current region (a leaf cell, an empty cube or
    a sub-grid cell, see `_two_level`) is an axis-aligned box of fine cells, stored as a fine
    cell ``(fx, fy, fz)`` inside it and ``code`` (`_code`: its cell size ``2**scale`` and how
    far it reaches towards the ray and behind it), float32 holding exact integers (see
    `_materialize`). Then the t at which the ray leaves the region per axis, the entry cursor
    [k, kend) into its triangle list, done flag, best hit so far and the pending candidates
    tested by the previous step (folded into best at the start of the next one)."""

    fx: Array
    fy: Array
    fz: Array
    code: Array
    tmx: Array
    tmy: Array
    tmz: Array
    k: Array
    kend: Array
    done: Array
    best_t: Array
    best_id: Array
    steps: Array  # int32 steps taken; ``GridAccel.max_steps + 1`` marks a ray stopped by the bound
    cand_t: tuple[Array, ...]  # pending candidates, one per triangle tested a step (+inf: none)
    cand_id: tuple[Array, ...]


def _make_rays(o: Array, d: Array, tmax: Array, skip: Array) -> _Ray:
    """(R,) ray table. Direction components below 1e-12 max|d| count as exactly zero for the
    DDA (the ray never leaves its slab on that axis); rays with max|d| < 1e-20 miss."""
    dmax = jnp.max(jnp.abs(d), axis=-1, keepdims=True)
    zero = jnp.abs(d) <= 1e-12 * dmax
    iv = jnp.where(zero, 0.0, 1.0 / jnp.where(zero, 1.0, d))
    bad = ~(jnp.all(jnp.isfinite(o), -1) & jnp.all(jnp.isfinite(d), -1) & (dmax[..., 0] >= 1e-20))
    neg = (iv < 0).astype(jnp.int32)
    octs = 4 * (neg[..., 0] + 2 * neg[..., 1] + 4 * neg[..., 2])
    return _Ray(o[..., 0], o[..., 1], o[..., 2], d[..., 0], d[..., 1], d[..., 2],
                iv[..., 0], iv[..., 1], iv[..., 2], jnp.where(bad, -1.0, tmax), skip, octs)


def _runtime_one(acc: GridAccel) -> Array:
    """float32 1.0 that XLA cannot constant-fold (derived from a parameter)."""
    return (acc.cell_size[0] > -1.0).astype(jnp.float32)


def _materialize(x: Array, one: Array | None) -> Array:
    """int32 ``x`` (|x| < 2**24) as an exact float32, computed ONCE. XLA:CPU's fusion
    duplicates cheap elementwise producers into every consumer (measured: the three cell moves
    of a step were evaluated in 8 fusions, the region decoding in 6), but never a
    floating-point divide (an "expensive" op): dividing by a runtime 1.0 pins x into one
    fusion."""
    x = x.astype(jnp.float32)
    return x if one is None else x / one


def _fine(acc: GridAccel) -> tuple[Array, Array]:
    """Fine-lattice cell size and its inverse (3,): the top cell scaled by 2**-sub_shift
    (exact in float32, so fine planes at multiples of 2**sub_shift are the top planes)."""
    f = float(1 << acc.sub_shift)
    return acc.cell_size * (1.0 / f), acc.inv_cell_size * f


#: Reach (cells) of a region, capped so that a `_code` fits the 24 bits float32 holds exactly.
_REACH_CAP = 1023


def _code(scale: Array | int, far: Array, near: Array) -> Array:
    """int32 region code: scale (3 bits), far and near (10 bits each, <= _REACH_CAP)."""
    return scale | (far << 3) | (near << 13)


def _region(f: Array, code: Array, iv: Array) -> tuple[Array, Array]:
    """Inclusive fine-index range [lo, hi] along one axis of the region (code) containing
    fine cell f: the region cell around f, extended by ``far`` cells towards the ray and
    ``near`` cells behind it."""
    scale, far, near = code & 7, (code >> 3) & _REACH_CAP, code >> 13
    back = jnp.where(iv < 0, far, near)
    fwd = jnp.where(iv < 0, near, far)
    cell = f >> scale
    return (cell - back) << scale, ((cell + fwd + 1) << scale) - 1


def _bounds(acc: GridAccel, r: _Ray, f: list, code: Array) -> tuple[Array, Array, Array]:
    """t at which the ray leaves the region (fine cell f (3 int32), code int32) per axis
    (inf on axes that never move)."""
    out = []
    cs = _fine(acc)[0]
    for a, (fa, o, iv) in enumerate(zip(f, (r.ox, r.oy, r.oz), (r.ivx, r.ivy, r.ivz), strict=True)):
        lo, hi = _region(fa, code, iv)
        far = jnp.where(iv > 0, hi + 1, lo)
        edge = acc.grid_lo[a] + far.astype(jnp.float32) * cs[a]
        out.append(jnp.where(iv == 0.0, _INF, (edge - o) * iv))
    return tuple(out)


def _reach(a: Array, b: Array, r: _Ray) -> tuple[Array, Array]:
    """(far, near) of the region of a cell with row (a, b): how many cells it reaches
    towards the ray and behind it. A leaf / non-empty cell (b > 0): (0, 0). An empty cell:
    the larger of the symmetric cube (chessboard distance d = -b: d - 1 both ways) and the cube
    towards the ray's octant (ds = 4 bits of a: ds - 1 forward, 0 behind)."""
    d = jnp.where(b > 0, 1, jnp.minimum(-b, _REACH_CAP + 1))
    ds = jnp.where(b > 0, 1, (a >> r.octs) & 15)
    return jnp.maximum(d, ds) - 1, jnp.where(d >= ds, d - 1, 0)


def _locate(acc: GridAccel, r: _Ray, f: list):
    """Region containing fine cell f (3 int32, inside the lattice) for rays r: its code
    (int32) and entry range (k, kend), from one top row and, in refined cells, one sub-grid
    row."""
    nx, ny, nz = acc.res
    sh = acc.sub_shift
    top = [jnp.clip(c >> sh, 0, n - 1) for c, n in zip(f, (nx, ny, nz), strict=True)]
    lb = acc.top_block  # blocked layout, see two_level.blocked_rows
    bmask = (1 << lb) - 1
    nbx, nby = -(-nx // (1 << lb)), -(-ny // (1 << lb))
    brick = ((top[2] >> lb) * nby + (top[1] >> lb)) * nbx + (top[0] >> lb)
    local = (((top[2] & bmask) << lb) + (top[1] & bmask) << lb) + (top[0] & bmask)
    row = jnp.take(acc.cell_info, (brick << (3 * lb)) + local, axis=0, mode="clip")
    a, b = row[..., 0], row[..., 1]
    far, near = _reach(a, b, r)
    # only a leaf row (b > 0) holds an entry range; an empty row's ``a`` holds its octant bits,
    # which may be any int32 (an octant word near 2**31 - 1 once made ``k + 1`` overflow and a
    # ray test ~2**32 "entries": the spin of issue 11), so other rows get the empty range [0, 0)
    k = jnp.where(b > 0, a, 0)
    kend = k + jnp.maximum(b, 0)
    if sh == 0:
        return _code(0, far, near), k, kend
    refined = b <= REFINED
    lg = REFINED - b  # valid where refined
    cshift = sh - lg  # a sub-cell spans 2**cshift fine cells per axis
    m = 1 << lg
    loc = [(c & ((1 << sh) - 1)) >> cshift for c in f]
    idx = jnp.where(refined, a + loc[0] + m * (loc[1] + m * loc[2]), 0)
    srow = jnp.take(acc.sub_info, idx, axis=0, mode="clip")
    sa, sb = srow[..., 0], srow[..., 1]
    sfar, snear = _reach(sa, sb, r)
    code = jnp.where(refined, _code(cshift, sfar, snear), _code(sh, far, near))
    sk = jnp.where(sb > 0, sa, 0)  # as above: only a leaf row holds an entry range
    k = jnp.where(refined, sk, k)
    kend = jnp.where(refined, sk + jnp.maximum(sb, 0), kend)
    return code, k, kend


def _clip(acc: GridAccel, r: _Ray) -> tuple[Array, Array]:
    """(ok, t_start): whether each ray meets the grid box before tmax (and is valid), and
    where it enters (0 for rays starting inside)."""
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
    return ok, jnp.where(ok, t_in, 0.0)


def _fresh(bt: Array, bi: Array, per: int) -> tuple[tuple, tuple]:
    return (jnp.full_like(bt, _INF),) * per, (jnp.full_like(bi, -1),) * per


def _setup(acc: GridAccel, r: _Ray, per: int) -> _Walk:
    """Clip each ray to the grid box and locate its first region (rays starting inside start
    at t = 0). Rays that miss the box, start beyond tmax or are invalid are done at once."""
    os_ = (r.ox, r.oy, r.oz)
    ok, ts = _clip(acc, r)
    inv_f = _fine(acc)[1]
    f = []
    for a, dd in enumerate((r.dx, r.dy, r.dz)):
        c = jnp.floor((os_[a] + ts * dd - acc.grid_lo[a]) * inv_f[a])
        c = jnp.where(ok & jnp.isfinite(c), c, 0.0)
        f.append(jnp.clip(c, 0, (acc.res[a] << acc.sub_shift) - 1).astype(jnp.int32))
    code, k, kend = _locate(acc, r, f)
    best_id = jnp.full_like(k, -1)
    return _Walk(*(c.astype(jnp.float32) for c in f), code.astype(jnp.float32),
                 *_bounds(acc, r, f, code), k, kend, ~ok, r.tmax, best_id, jnp.zeros_like(k),
                 *_fresh(r.tmax, best_id, per))


def _step(acc: GridAccel, r: _Ray, w: _Walk, any_mode: bool) -> _Walk:
    """One traversal step for every lane; a no-op on lanes that are done.

    1. fold the previous step's candidates into the best hit; 2. if the region's list is
    exhausted, stop when the best hit lies before the region's exit (or any hit, for
    any-hit), else move to the fine cell just past the exit face (on the other axes: the
    exit point's cell, clamped into the region, so a one-cell region moves exactly one cell
    like a plain DDA) and look up its region; leaving the grid ends the ray; 3. test the next
    ``len(w.cand_t)`` triangles of the current list.
    Software-pipelined (2. and 3. never see the current step's Möller–Trumbore result) so the
    triangle arithmetic stays in ONE XLA fusion: XLA:CPU otherwise duplicates it into every
    loop-carried output that depends on it (measured ~2x slower).
    """
    best_t, best_id = _result(w)
    done = w.done | (best_id >= 0) if any_mode else w.done
    # the iteration bound (see `GridAccel.max_steps`): a ray that reaches it stops, flagged
    steps = w.steps + (~done).astype(jnp.int32)
    over = ~done & (steps > acc.max_steps)
    steps = jnp.where(over, acc.max_steps + 1, steps)
    done = done | over

    exhausted = w.k >= w.kend
    t_exit = jnp.minimum(jnp.minimum(w.tmx, w.tmy), w.tmz)
    finish = exhausted & (best_t <= t_exit)
    adv = exhausted & ~finish & ~done
    ax = (w.tmx <= w.tmy) & (w.tmx <= w.tmz)
    ay = ~ax & (w.tmy <= w.tmz)
    az = ~ax & ~ay
    te = jnp.where(adv, t_exit, 0.0)
    inv_f = _fine(acc)[1]
    code = w.code.astype(jnp.int32)
    one = _runtime_one(acc) if acc.traversal.materialize else None  # None: not pinned

    def move(a, f, on_axis, o, dd, iv):
        fi = f.astype(jnp.int32)
        lo, hi = _region(fi, code, iv)
        nxt = jnp.where(iv > 0, hi + 1, lo - 1)
        p = jnp.floor((o + te * dd - acc.grid_lo[a]) * inv_f[a])
        p = jnp.clip(p, lo.astype(jnp.float32), hi.astype(jnp.float32)).astype(jnp.int32)
        return _materialize(jnp.where(adv, jnp.where(on_axis, nxt, p), fi), one)

    ff = [move(0, w.fx, ax, r.ox, r.dx, r.ivx), move(1, w.fy, ay, r.oy, r.dy, r.ivy),
          move(2, w.fz, az, r.oz, r.dz, r.ivz)]
    f = [c.astype(jnp.int32) for c in ff]
    sh = acc.sub_shift
    out = jnp.zeros_like(adv)
    for c, n in zip(f, acc.res, strict=True):
        out = out | (c < 0) | (c >= n << sh)
    ncode, ks, ke = _locate(acc, r, f)
    code_f = _materialize(jnp.where(adv, ncode, code), one)
    code = code_f.astype(jnp.int32)
    k = jnp.where(adv, ks, w.k)
    kend = jnp.where(adv, ke, w.kend)
    done = done | finish | (adv & out)

    per = len(w.cand_t)
    kmax = acc.entry_tris.shape[0] - 1
    if per == 1:
        rows = jnp.take(acc.entry_tris, jnp.minimum(k, kmax), axis=0, mode="clip")[:, None, :]
    else:  # one gather of `per` consecutive rows
        idx = jnp.minimum(k[:, None] + jnp.arange(per, dtype=k.dtype)[None, :], kmax)
        rows = jnp.take(acc.entry_tris, idx, axis=0, mode="clip")
    cand_t, cand_id = [], []
    for j in range(per):
        row = rows[:, j]
        has = (k + j < kend) & ~done
        tid = lax.bitcast_convert_type(row[:, 9], jnp.int32)
        t, _, _, hit = intersect(r.ox, r.oy, r.oz, r.dx, r.dy, r.dz, *(row[:, c] for c in range(9)))
        valid = has & hit & (t > 0.0) & (t < best_t) & (tid != r.skip)
        cand_t.append(jnp.where(valid, t, _INF))
        cand_id.append(tid)
    k = jnp.where(done, k, k + jnp.clip(kend - k, 0, per))  # never past kend, never overflows
    return _Walk(*ff, code_f, *_bounds(acc, r, f, code), k, kend, done, best_t, best_id, steps,
                 tuple(cand_t), tuple(cand_id))


def _result(w: _Walk) -> tuple[Array, Array]:
    """Best hit with the pending candidates folded in: (t, triangle id)."""
    best_t, best_id = w.best_t, w.best_id
    for ct, ci in zip(w.cand_t, w.cand_id, strict=True):
        better = ct < best_t
        best_t = jnp.where(better, ct, best_t)
        best_id = jnp.where(better, ci, best_id)
    return best_t, best_id


def _idle_walk(lanes: int, per: int) -> _Walk:
    zi = jnp.zeros((lanes,), jnp.int32)
    zf = jnp.zeros((lanes,), jnp.float32)
    return _Walk(zf, zf, zf, zf, zf, zf, zf, zi, zi, jnp.ones((lanes,), bool), zf, zi - 1, zi,
                 *_fresh(zf, zi, per))


#: ``best_id`` of a ray stopped by the iteration bound (`GridAccel.max_steps`).
EXCEEDED = -2


def _grid_stream(acc: GridAccel, rays: _Ray, any_mode: bool, lanes: int, steps: int, record_steps: bool = False):
    """Persistent lanes: ``lanes`` rays in flight; every ``steps`` steps, finished lanes write
    their result and take the next rays of the queue. Unlike fixed chunks, a slow ray only
    holds up its own lane (chunk-max / mean iterations was 8-13x on a 65k-triangle torus).
    The queue holds only the rays that meet the grid box (the others miss without taking a
    lane). Once it is empty, the lanes still running are compacted into narrower loops
    (``tail_shrink``x fewer lanes each time fewer than that fraction is active, down to
    ``tail_min_lanes``; ``acc.traversal``), so the heavy tail does not run at full width.

    Returns (best t (n,), best id (n,): -1 miss, `EXCEEDED` for a ray stopped by the bound,
    steps per ray (n,) int32 if ``record_steps``, else None)."""
    cfg = acc.traversal
    n = rays.ox.shape[0]
    live = _clip(acc, rays)[0]
    n_live = jnp.sum(live.astype(jnp.int32))
    queue = jnp.zeros((n,), jnp.int32).at[jnp.where(live, jnp.cumsum(live) - 1, n)].set(
        jnp.arange(n, dtype=jnp.int32), mode="drop")
    init = (_Ray(*(jnp.zeros((lanes,), x.dtype) for x in rays)), _idle_walk(lanes, cfg.tris_per_step),
            jnp.full((lanes,), n, jnp.int32), jnp.int32(0),
            (jnp.full((n,), _INF, jnp.float32), jnp.full((n,), -1, jnp.int32))
            + ((jnp.zeros((n,), jnp.int32),) if record_steps else ()))

    def write(w, rid, out):
        fin_t, fin_id = _result(w)
        fin_id = jnp.where(w.steps > acc.max_steps, EXCEEDED, fin_id)
        widx = jnp.where(w.done & (rid < n), rid, n)
        vals = (fin_t, fin_id, w.steps)[:len(out)]
        return tuple(o.at[widx].set(v, mode="drop") for o, v in zip(out, vals, strict=True))

    def refill(c):
        r, w, rid, nxt, out = c
        out = write(w, rid, out)
        need = w.done
        new = nxt + jnp.cumsum(need.astype(jnp.int32)) - 1
        got = need & (new < n_live)
        gidx = jnp.take(queue, jnp.where(got, new, 0), mode="clip")
        r_new = _Ray(*(jnp.take(x, gidx, mode="clip") for x in rays))
        w_new = _setup(acc, r_new, cfg.tris_per_step)
        w_new = w_new._replace(done=w_new.done | ~got)
        r = jax.tree.map(lambda a, b: jnp.where(need, a, b), r_new, r)
        w = jax.tree.map(lambda a, b: jnp.where(need, a, b), w_new, w)
        rid = jnp.where(got, gidx, jnp.where(need, n, rid))
        nxt = nxt + jnp.sum(got.astype(jnp.int32))
        return r, w, rid, nxt, out

    def run(r, w):
        return lax.fori_loop(0, steps, lambda _, w: _step(acc, r, w, any_mode), w)

    def body(c):
        r, w, rid, nxt, out = refill(c)
        return r, run(r, w), rid, nxt, out

    r, w, rid, _, out = lax.while_loop(lambda c: c[3] < n_live, body, init)
    width = lanes
    while True:
        nxt_width = width // cfg.tail_shrink
        last = nxt_width < cfg.tail_min_lanes
        limit = 0 if last else nxt_width

        def tail_cond(c, limit=limit):
            return jnp.sum((~c[1].done).astype(jnp.int32)) > limit

        def tail_body(c):
            r, w, rid = c
            return r, run(r, w), rid

        r, w, rid = lax.while_loop(tail_cond, tail_body, (r, w, rid))
        out = write(w, rid, out)
        if last:
            return out[0], out[1], (out[2] if record_steps else None)
        active = ~w.done
        (sel,) = jnp.nonzero(active, size=nxt_width, fill_value=0)
        got = jnp.arange(nxt_width) < jnp.sum(active.astype(jnp.int32))
        r = jax.tree.map(lambda x, sel=sel: x[sel], r)
        w = jax.tree.map(lambda x, sel=sel: x[sel], w)
        # narrow loops are latency-bound: there, test tail_tris_per_step triangles a step
        per = cfg.tris_per_step if nxt_width > cfg.tail_wide else cfg.tail_tris_per_step
        bt, bi = _result(w)
        w = w._replace(done=w.done | ~got, best_t=bt, best_id=bi)
        w = w._replace(cand_t=_fresh(bt, bi, per)[0], cand_id=_fresh(bt, bi, per)[1])
        rid = jnp.where(got, rid[sel], n)
        width = nxt_width


def _grid(acc: GridAccel, o, d, tmax, skip, any_mode: bool, record_steps: bool = False):
    rays = _make_rays(o, d, tmax, skip)
    n, cfg = o.shape[0], acc.traversal
    if jax.default_backend() == "cpu":
        lanes = min(n, max(cfg.ray_chunk, min(cfg.ray_chunk_max, n // 4)))
    else:  # GPUs need far wider loops to be busy (not tuned: no GPU was available)
        lanes = min(n, cfg.ray_chunk_accelerator)
    lanes = max(1, lanes)
    best_t, best_id, steps = _grid_stream(acc, rays, any_mode, lanes, cfg.stream_steps, record_steps)
    exceeded = best_id == EXCEEDED
    result = (best_id >= 0, exceeded) if any_mode else finish_hit(acc.tris, o, d, best_t, best_id, exceeded)
    return (steps, result) if record_steps else result


# ---------------------------------------------------------------------------------------------
# entry points of the backend


@functools.partial(jax.jit, static_argnames="any_mode")
def query(acc: GridAccel, rays: Rays, any_mode: bool):
    """closest hit: a `Hit`; any hit: (blocked (R,) bool, exceeded (R,) bool)."""
    tmax = jnp.where(rays.active, rays.tmax, -1.0)  # the traversal queues only rays with tmax > 0
    return _grid(acc, rays.origin, rays.direction, tmax, rays.skip, any_mode)


@functools.partial(jax.jit, static_argnames="any_mode")
def steps(acc: GridAccel, rays: Rays, any_mode: bool):
    """The steps (R,) int32 of every ray, and the query's result (see `jaxpt.accel.traversal_steps`)."""
    tmax = jnp.where(rays.active, rays.tmax, -1.0)
    return _grid(acc, rays.origin, rays.direction, tmax, rays.skip, any_mode, record_steps=True)
