"""Ray queries: one traversal interface over several backends.

The interface (`_interface`, its contract in the module docs there): :class:`Rays` in,
:func:`closest_hit` -> :class:`Hit` and :func:`any_hit` -> blocked, over an :class:`Accel`.
The backends, one module each, registered by name (`_registry`: :func:`build_accel`,
:data:`REGISTRY`; ``"auto"`` picks one for the platform):

* ``bruteforce`` (`_bruteforce`): every ray against every triangle in JAX; small scenes, and
  the reference the others are tested against;
* ``grid`` (`_grid`, `_traverse`): a uniform grid with empty-space skipping and sub-grids,
  traversed in JAX; the portable backend (GPU, TPU);
* ``embree`` (`_embree`): Embree 4's BVH through an XLA FFI handler; the CPU engine.

Tunables of the grid: `_config` (`GridConfig` for the build, `TraversalConfig` for the
traversal: frozen records passed in). HOST (numpy): the builds. DEVICE (jax): the queries.
"""

from . import _bruteforce, _embree, _grid  # noqa: F401  (each registers its backend)
from ._config import GridConfig, TraversalConfig
from ._grid import GridAccel, traversal_steps
from ._interface import Accel, Hit, Rays, any_hit, closest_hit
from ._registry import (
    BRUTEFORCE_MAX_TRIANGLES,
    REGISTRY,
    accel_names,
    available_accels,
    build_accel,
    resolve_kind,
)

__all__ = ["BRUTEFORCE_MAX_TRIANGLES", "REGISTRY", "Accel", "GridAccel", "GridConfig", "Hit", "Rays",
           "TraversalConfig", "accel_names", "any_hit", "available_accels", "build_accel", "closest_hit",
           "resolve_kind", "traversal_steps"]
