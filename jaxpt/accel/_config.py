"""The tunables of the acceleration structure, as frozen records passed in (no module state).

:class:`GridConfig` steers the HOST build (`_grid_build`, `_two_level`): a change builds another
structure. :class:`TraversalConfig` steers the DEVICE traversal (`_traverse`): it is a static
field of :class:`jaxpt.accel.Accel`, so a change compiles other programs, never other hits.
Both are validated when made. The defaults are the measured choices; the measurements are in
``docs/benchmarks.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from jaxpt.errors import is_number


def _check(record: object, positive: tuple[str, ...], integers: tuple[str, ...],
           non_negative: tuple[str, ...] = ()) -> None:
    """Raise ``ValueError`` naming the field unless the ``positive`` fields are > 0, the
    ``non_negative`` ones >= 0 and the ``integers`` fields are ints."""
    for f in fields(record):  # type: ignore[arg-type]
        v = getattr(record, f.name)
        if f.name in integers and (isinstance(v, bool) or not isinstance(v, int)):
            raise ValueError(f"{type(record).__name__}.{f.name}: expected an integer, got {v!r}")
        if f.name in positive and not (is_number(v) and v > 0):
            raise ValueError(f"{type(record).__name__}.{f.name}: must be > 0, got {v!r}")
        if f.name in non_negative and not (is_number(v) and v >= 0):
            raise ValueError(f"{type(record).__name__}.{f.name}: must be >= 0, got {v!r}")


@dataclass(frozen=True)
class GridConfig:
    """How the host builds the grid (world units are the scene's; counts per axis or per triangle).

    ``density``: top-grid cells per triangle (cubic-ish cells), at most ``max_res`` per axis;
    lowered (x0.7) while the estimated (cell, triangle) pairs exceed ``entry_budget_per_tri`` per
    triangle, which also bounds the pairs of the sub-grids. ``refine``: give dense top cells
    sub-grids: a cell with more than ``dense_min`` triangles gets about ``target_per_cell``
    triangles per non-empty sub-cell, at most ``2**max_lg`` sub-cells per axis (0: no sub-grids) and
    ``max_sub_cells`` in all, and only if the dense cells hold ``refine_min_share`` of all pairs.
    ``octants``: store directional (octant) skip distances of empty cells. ``top_block``: log2 of
    the brick size of the blocked top-cell layout (0: x-major).
    """

    density: float = 16.0
    max_res: int = 256
    entry_budget_per_tri: float = 20.0
    refine: bool = True
    dense_min: int = 32
    target_per_cell: float = 4.0
    max_lg: int = 3
    refine_min_share: float = 0.1
    max_sub_cells: int = 1 << 24
    octants: bool = True
    top_block: int = 2

    def __post_init__(self) -> None:
        _check(self, ("density", "max_res", "entry_budget_per_tri", "target_per_cell", "max_sub_cells"),
               ("max_res", "dense_min", "max_lg", "max_sub_cells", "top_block"),
               ("dense_min", "max_lg", "refine_min_share", "top_block"))


@dataclass(frozen=True)
class TraversalConfig:
    """How the device traverses the grid (persistent lanes; see `_traverse`).

    ``ray_chunk``: lanes in flight on the CPU, a quarter of the query's rays but at least this
    (all rays if fewer) and at most ``ray_chunk_max``; ``ray_chunk_accelerator`` on other
    backends. ``stream_steps``: traversal steps between refills of finished lanes. The tail:
    once no rays wait, the running lanes are compacted into a loop ``tail_shrink`` times narrower
    whenever fewer than ``1/tail_shrink`` of them are active, down to ``tail_min_lanes``.
    ``tris_per_step``: triangles tested per step and lane in the wide loops, and
    ``tail_tris_per_step`` in loops of at most ``tail_wide`` lanes (latency-bound there).
    ``materialize``: pin shared per-step values into one fusion each (`_traverse._materialize`).
    """

    ray_chunk: int = 4096
    ray_chunk_max: int = 1 << 15
    ray_chunk_accelerator: int = 1 << 18
    stream_steps: int = 8
    tail_shrink: int = 4
    tail_min_lanes: int = 64
    tris_per_step: int = 1
    tail_wide: int = 256
    tail_tris_per_step: int = 4
    materialize: bool = True

    def __post_init__(self) -> None:
        counts = tuple(f.name for f in fields(self) if f.name != "materialize")
        _check(self, counts, counts)
        if self.tail_shrink < 2:
            raise ValueError(f"TraversalConfig.tail_shrink: must be >= 2, got {self.tail_shrink}")


#: The defaults (the measured choices).
DEFAULT_GRID = GridConfig()
DEFAULT_TRAVERSAL = TraversalConfig()

__all__ = ["DEFAULT_GRID", "DEFAULT_TRAVERSAL", "GridConfig", "TraversalConfig"]
