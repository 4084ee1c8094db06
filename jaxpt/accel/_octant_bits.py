"""HOST (numpy only): octant skip distances by bit-sliced dilation, the fast path of
`_grid_build.octant_distances` / `octant_table` (identical outputs; tested against the
separable uint8 passes there). 256^3 cells: 0.11 s for the packed table and 0.14 s for the 8
uint8 arrays, against ~1.0 s for the passes (2 threads).

Method
------
For an octant with signs ``(sx, sy, sz)``, let ``D_T`` be the set of cells whose box
``{0..T}^3`` (towards the octant) holds an occupied cell: ``D_0 = occ`` and
``D_{T+1} = S_x S_y S_z D_T`` with ``S_a X (c) = X(c) | X(c + s_a e_a)`` (the outside value
shifted in at the array edge). The distance is ``d = #{T < cap : c not in D_T}`` (the sets
grow with T), so bit ``b`` of ``d`` is the XOR of ``not D_T`` over ``T = j 2^b - 1``
(``j >= 1``): 1 or 2 XORs of a bit plane per step, no carries.

Bit layout: occ is packed along x into uint64 words, ``W = ceil(X / 64)`` words per row,
cell ``x = j W + w`` at bit ``j`` of word ``w`` ("strided"), stored as a contiguous
``(Z, W, Y)`` array. So a shift along z, y or x is one OR of the flat array with
itself at an offset (``W Y``, ``1``, ``Y``) plus a small fix-up of the edge (for x: the words
``w = W - 1`` take bit ``j + 1`` of word 0). Padding bits (``x >= X``) start as the outside
value; for +x they stay that, for -x they may pick up garbage that only flows to higher x.

The z-planes are processed in L2-sized slabs from the far end of the octant's z
direction; a slab needs only one plane of each D_t of the slab before it (no halo).

Output: the 32 result planes (8 octants x 4 bits) are bit-transposed in place, in L2-sized
z-chunks, with delta swaps (5 stages: 32 x 32 bit transposes give the int32 cells; for the
uint8 arrays 3 + 2 stages give elements of 4 consecutive cells' bytes), then a strided copy
puts the cells in (Z, Y, X) order.

Batches ``(..., Z, Y, X)`` are laid side by side along x, separated by ``1`` occupied column
(outside occupied) or ``cap - 1`` empty columns (outside empty), so one pass handles them
all.
"""

from __future__ import annotations

import numpy as np

from ._host_threads import host_map

#: Target words (uint64) per z-slab of one octant pass (its 4 slab buffers stay in L2).
SLAB_WORDS = 1 << 16
#: Target words (uint64) per plane and chunk of the output transposition (32 planes of
#: this stay in L2).
CHUNK_WORDS = 1 << 15

_U0 = np.uint64(0)
_ALL = np.uint64(0xFFFF_FFFF_FFFF_FFFF)
_TOP = np.uint64(1 << 63)
_ONE = np.uint64(1)
#: (row distance == bit shift, mask of the lower columns) of the 32x32 transpose stages.
_STAGES = [(16, 0x0000FFFF0000FFFF), (8, 0x00FF00FF00FF00FF), (4, 0x0F0F0F0F0F0F0F0F),
           (2, 0x3333333333333333), (1, 0x5555555555555555)]


def _pack(occ3: np.ndarray, outside: bool) -> np.ndarray:
    """(Z, Y, X) bool -> (Z, W, Y) uint64, cell x at bit x // W of word x % W (x padded to
    64 W with ``outside``)."""
    z, y, x = occ3.shape
    w = -(-x // 64)
    if x != 64 * w:
        full = np.full((z, y, 64 * w), outside, dtype=bool)
        full[..., :x] = occ3
        occ3 = full
    rows = occ3.reshape(z, y, 64, w).transpose(0, 3, 1, 2).copy()  # (Z, W, Y, 64 bits)
    return np.packbits(rows, axis=-1, bitorder="little").view(np.uint64)[..., 0]


def _shift(src: np.ndarray, dst: np.ndarray, axis: int, neg: bool, outside: bool,
           beyond: np.ndarray | None = None) -> None:
    """``dst = src | src`` shifted by one cell towards +axis (``neg``: -axis) in the packed
    (z, W, Y) layout; ``axis`` 0 = z (always +z: -z octants run on the reversed array; the
    last plane takes plane ``beyond`` if given, else the outside), 1 = x (the words), 2 = y."""
    _, nw, ny = src.shape
    f, g = src.reshape(-1), dst.reshape(-1)
    off = (nw * ny, ny, 1)[axis]
    if src.shape[axis] > 1:  # bulk: the flat array at an offset (edges fixed below)
        if neg:
            np.bitwise_or(f[off:], f[:-off], out=g[off:])
        else:
            np.bitwise_or(f[:-off], f[off:], out=g[:-off])
    if axis == 0:
        if beyond is not None:
            np.bitwise_or(src[-1], beyond, out=dst[-1])
        elif outside:
            dst[-1] = _ALL
        else:
            dst[-1] = src[-1]
    elif axis == 1:  # words W-1 (+x) / 0 (-x) take bit j+1 / j-1 of word 0 / W-1
        i, k, op, bit = (0, nw - 1, np.left_shift, _ONE) if neg else (nw - 1, 0, np.right_shift, _TOP)
        e = dst[:, i]
        op(src[:, k], _ONE, out=e)
        np.bitwise_or(e, src[:, i], out=e)
        if outside:
            np.bitwise_or(e, bit, out=e)
    else:
        i = 0 if neg else ny - 1
        if outside:
            dst[:, :, i] = _ALL
        else:
            dst[:, :, i] = src[:, :, i]


def _octant(bits: np.ndarray, signs: tuple[int, int, int], steps: int, outside: bool,
            out: np.ndarray, per: int) -> None:
    """Bits of ``d = #{T < steps : c not in D_T}`` of one octant (signs sx, sy, sz) into
    ``out`` (4, Z, W, Y) uint64 (bit b of d in ``out[b]``). The z-planes are done in slabs of
    ``per`` (L2-sized buffers) from the far end: a slab's last plane at level t needs only
    plane z1 of D_t, kept from the slab before (-z octants: on the z-reversed array)."""
    sx, sy, sz = signs
    nz = bits.shape[0]
    if sz:
        bits, out = bits[::-1], out[:, ::-1]
    per = min(per, nz)
    bufs = [np.empty((per,) + bits.shape[1:], np.uint64) for _ in range(2)]
    acc = np.empty((2, per) + bits.shape[1:], np.uint64)  # bits 0, 1 (bits 2, 3: in out)
    hist = [np.empty((max(steps, 1),) + bits.shape[1:], np.uint64) for _ in range(2)]  # D_t[z1]
    count = [steps >> b for b in range(4)]  # terms T = j 2^b - 1 < steps of bit b
    for z1 in range(nz, 0, -per):
        z0 = max(0, z1 - per)
        s = z1 - z0
        buf = [x[:s] for x in bufs]
        acc_s = [acc[0, :s], acc[1, :s], out[2, z0:z1], out[3, z0:z1]]
        cur = buf[0]
        np.copyto(cur, bits[z0:z1])
        for b in range(4):
            if count[b] == 0:
                acc_s[b][...] = _U0
        for t in range(steps):
            for b in range(4):
                if (t + 1) % (1 << b) == 0:
                    if t + 1 == 1 << b:  # first term: ~D if the number of terms is odd
                        if count[b] & 1:
                            np.invert(cur, out=acc_s[b])
                        else:
                            np.copyto(acc_s[b], cur)
                    else:
                        np.bitwise_xor(acc_s[b], cur, out=acc_s[b])
            if t + 1 == steps:
                break
            if z0 > 0:
                hist[1][t] = cur[0]
            for axis, neg in ((0, False), (2, sy), (1, sx)):
                dst = buf[1] if cur is buf[0] else buf[0]
                _shift(cur, dst, axis, bool(neg), outside, None if z1 == nz or axis else hist[0][t])
                cur = dst
        out[:2, z0:z1] = acc[:, :s]
        hist.reverse()


def _swap(a: np.ndarray, b: np.ndarray, j: int, mask: int, tmp: np.ndarray) -> None:
    """Delta swap in place: bits ``c + j`` of ``a`` <-> bits ``c`` of ``b`` for ``c`` in mask."""
    sj = np.uint64(j)
    np.right_shift(a, sj, out=tmp)
    np.bitwise_xor(tmp, b, out=tmp)
    np.bitwise_and(tmp, np.uint64(mask), out=tmp)
    np.bitwise_xor(b, tmp, out=b)
    np.left_shift(tmp, sj, out=tmp)
    np.bitwise_xor(a, tmp, out=a)


def _delta_swaps(rows: list[np.ndarray], stages: list[tuple[int, int]], tmp: np.ndarray) -> None:
    """In-place transpose stages over ``rows`` (same-shape uint64 arrays): for each (j, mask),
    rows k and k + j (k & j == 0) swap the bits ``c + j`` of row k and ``c`` of row k + j.
    All 5 stages over 32 rows transpose each 32 x 32 bit block (row r, bit c) -> (c, r)."""
    for j, m in stages:
        for k in range(len(rows)):
            if not k & j:
                _swap(rows[k], rows[k + j], j, m, tmp)


def _layout(occ: np.ndarray, cap: int, outside_empty: bool):
    """(bits (Z, W, Y) uint64, steps, unpack) for ``occ`` (..., Z, Y, X): the batch laid out
    along x; ``unpack`` maps a (Z, Y, 64 W) array of the combined layout to occ's shape."""
    *lead, nz, ny, nx = occ.shape
    nbatch = int(np.prod(lead)) if lead else 1
    outside = not outside_empty
    steps = cap if outside_empty else min(cap, nz, ny, nx)
    if nbatch == 1:
        occ3 = occ.reshape(nz, ny, nx)
        sep = 0
    else:
        sep = cap - 1 if outside_empty else 1
        comb = np.full((nz, ny, nbatch, nx + sep), outside, dtype=bool)
        comb[..., :nx] = occ.reshape(nbatch, nz, ny, nx).transpose(1, 2, 0, 3)
        occ3 = comb.reshape(nz, ny, nbatch * (nx + sep))

    def unpack(a: np.ndarray) -> np.ndarray:
        if nbatch == 1:
            return np.ascontiguousarray(a[..., :nx]).reshape(occ.shape)
        a = a[..., :nbatch * (nx + sep)].reshape(nz, ny, nbatch, nx + sep)[..., :nx]
        return np.ascontiguousarray(a.transpose(2, 0, 1, 3)).reshape(occ.shape)

    return _pack(np.asarray(occ3, dtype=bool), outside), steps, unpack


def _planes(bits: np.ndarray, steps: int, outside: bool) -> np.ndarray:
    """(32, Z, W, Y) uint64: plane ``4 o + b`` holds bit b of octant o's distance."""
    planes = np.empty((32,) + bits.shape, np.uint64)
    per = max(1, SLAB_WORDS // max(bits[0].size, 1))

    def run(o: int) -> None:
        _octant(bits, (o & 1, (o >> 1) & 1, o >> 2), steps, outside, planes[4 * o:4 * o + 4], per)

    host_map(run, list(range(8)))
    return planes


def _chunks(planes: np.ndarray, work) -> None:
    """``work(z0, z1)`` over z-chunks of ``planes`` (32, Z, W, Y) of about `CHUNK_WORDS` words
    per plane, on `host_map`."""
    nz = planes.shape[1]
    per = max(1, CHUNK_WORDS // max(planes[0, 0].size, 1))
    host_map(lambda z0: work(z0, min(z0 + per, nz)), list(range(0, nz, per)))


def supported(occ: np.ndarray, cap: int) -> bool:
    """Whether this module handles ``occ`` (..., Z, Y, X) with ``cap``: at least 3 axes, not
    empty, 4-bit distances (cap >= 1)."""
    return occ.ndim >= 3 and occ.size > 0 and 1 <= cap <= 15


def octant_table_bits(occ: np.ndarray, cap: int = 15, outside_empty: bool = True) -> np.ndarray:
    """`_grid_build.octant_table` (packed int32 octant distances of ``occ`` (..., Z, Y, X)
    bool, 4 bits per octant o at bit 4 o), without the 8 uint8 arrays (`supported` only)."""
    occ = np.asarray(occ, dtype=bool)
    bits, steps, unpack = _layout(occ, cap, outside_empty)
    planes = _planes(bits, steps, not outside_empty)
    nz, nw, ny = bits.shape
    table = np.empty((nz, ny, 2, 32, nw), np.uint32)  # [z, y, h, i, w]: x = (32 h + i) W + w
    src = planes.view(np.uint32).reshape(32, nz, nw, ny, 2)  # [i, z, w, y, h]

    def work(z0: int, z1: int) -> None:
        sub = planes[:, z0:z1]
        _delta_swaps(list(sub), _STAGES, np.empty_like(sub[0]))  # 32 x 32 bit transposes
        np.copyto(table[z0:z1], src[:, z0:z1].transpose(1, 3, 4, 0, 2))

    _chunks(planes, work)
    return unpack(table.reshape(nz, ny, 64 * nw)).view(np.int32)


def octant_distances_bits(occ: np.ndarray, cap: int = 15, outside_empty: bool = True) -> list[np.ndarray]:
    """`_grid_build.octant_distances`: 8 uint8 arrays of occ's shape, one per octant
    ``o = sx + 2 sy + 4 sz`` (`supported` only).

    Byte g of the table (octants 2g, 2g + 1) comes from the 8 planes 8g..8g+7. With
    ``2^e | W`` (e <= 2), the ``8 2^e`` rows (plane p, word u = w mod 2^e) are transposed
    (3 stages across the planes, e within each plane) into elements of 2^e bytes holding
    2^e consecutive cells, split into the two octants' nibbles in cache, and copied out."""
    occ = np.asarray(occ, dtype=bool)
    bits, steps, unpack = _layout(occ, cap, outside_empty)
    planes = _planes(bits, steps, not outside_empty)
    nz, nw, ny = bits.shape
    e = 2 if nw % 4 == 0 else (1 if nw % 2 == 0 else 0)
    u, nm, per_word = 1 << e, nw >> e, 8 >> e
    elem = (np.uint8, np.uint16, np.uint32)[e]
    across = [(j, m) for j, m in _STAGES if j < 8]  # rows p, p + j of the same word u
    within = [(j, m) for j, m in _STAGES if 8 <= j < 8 * u]  # words u, u + j / 8 of a plane
    outs = [np.empty((nz, ny, per_word, u, 8, nm), elem) for _ in range(8)]  # [z, y, k, u, p, m]
    low, four = np.uint64(0x0F0F0F0F0F0F0F0F), np.uint64(4)

    def work(z0: int, z1: int) -> None:
        sub = planes[:, z0:z1]
        tmp = np.empty_like(sub[0])
        hi = np.empty((8,) + sub.shape[1:], np.uint64)
        half = {j // 8: np.empty((z1 - z0, nm, u * 4 // j, j // 8, ny), np.uint64) for j, _ in within}
        for g in range(4):
            grp = sub[8 * g:8 * g + 8]
            _delta_swaps(list(grp), across, tmp)
            for j, m in within:  # rows p + 8 u, p + 8 (u + j / 8): words of one plane
                q = j // 8
                for p in range(8):
                    v = grp[p].reshape(z1 - z0, nm, u // (2 * q), 2, q, ny)
                    _swap(v[:, :, :, 0], v[:, :, :, 1], j, m, half[q])
            np.right_shift(grp, four, out=hi)
            np.bitwise_and(hi, low, out=hi)
            np.bitwise_and(grp, low, out=grp)
            for o, src in ((2 * g, grp), (2 * g + 1, hi)):
                src = src.view(elem).reshape(8, z1 - z0, nm, u, ny, per_word)  # [p, z, m, u, y, k]
                np.copyto(outs[o][z0:z1], src.transpose(1, 4, 5, 3, 0, 2))

    _chunks(planes, work)
    # x = j W + w with j = p + 8 u' + 8 2^e k and w = 2^e m + u
    return [unpack(d.view(np.uint8).reshape(nz, ny, 64 * nw)) for d in outs]
