"""Acceleration structure and ray–triangle queries.

Tunables: `_config` (`GridConfig` for the build, `TraversalConfig` for the traversal: frozen
records passed in). HOST (numpy): `build_accel` (via `_grid_build`: the uniform grid, and `_two_level`: skip
distances, sub-grids of dense cells, the device tables). DEVICE (jax): `closest_hit`,
`any_hit`, `traversal_steps` (via `_traverse` and the SoA Möller–Trumbore in `_triangle`).
"""

from ._config import GridConfig, TraversalConfig
from ._structure import BRUTEFORCE_MAX_TRIANGLES, Accel, Hit, build_accel
from ._traverse import any_hit, closest_hit, traversal_steps

__all__ = ["BRUTEFORCE_MAX_TRIANGLES", "Accel", "GridConfig", "Hit", "TraversalConfig", "any_hit", "build_accel",
           "closest_hit", "traversal_steps"]
