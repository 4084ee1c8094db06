"""HOST: the registry of ray-query backends and :func:`build_accel`, which picks and builds one.

A backend is one module that defines its :class:`jaxpt.accel.Accel` subclass and registers a
:class:`Backend` (its name, a HOST builder and an availability check). ``"auto"`` picks the
fastest backend that runs on the platform JAX uses: the CPU engine (``embree``) where it loads,
for every scene size (measured faster than brute force even on the 32-triangle Cornell box,
``docs/benchmarks.md``); elsewhere, or where it does not load (then with one warning on the
CPU), brute force up to :data:`BRUTEFORCE_MAX_TRIANGLES` triangles and the grid above.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxpt.diagnostics import warn

from ._grid_build import degenerate_mask, point_bounds
from ._interface import Accel

#: Without the CPU engine, ``"auto"`` uses brute force for at most this many triangles and the
#: grid above. Measured on XLA:CPU (``docs/benchmarks.md``): the brute-force loops beat the grid
#: up to ~150-250 triangles.
BRUTEFORCE_MAX_TRIANGLES = 128


class Soup(NamedTuple):
    """The triangles a backend is built over (HOST, numpy).

    ``vertices`` (N, 3, 3) float64 holding the float32 vertices the device sees ``[tri, vertex,
    xyz]``; ``degenerate`` (N,) bool (never hit); ``packed`` (N, 9) float64 ``v0, e1, e2`` rows,
    zero for degenerate triangles; ``lo``, ``hi`` (3,) the bounds of the non-degenerate
    triangles; ``scale`` their diagonal (world units)."""

    vertices: np.ndarray
    degenerate: np.ndarray
    packed: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    scale: float


def make_soup(triangles: np.ndarray) -> Soup:
    """HOST: a :class:`Soup` of ``triangles`` (N >= 1, 3, 3)."""
    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3) or len(tri) < 1:
        raise ValueError(f"triangles must be (N>=1, 3, 3), got {tri.shape}")
    t32 = tri.astype(np.float32).astype(np.float64)  # the vertices the device will see
    degen = degenerate_mask(t32)
    v0 = t32[:, 0]
    packed = np.concatenate([v0, t32[:, 1] - v0, t32[:, 2] - v0], axis=1)
    packed[degen] = 0.0
    valid = t32[~degen] if degen.any() else t32  # no copy in the common case
    lo, hi = point_bounds(valid.reshape(-1, 3) if len(valid) else np.zeros((1, 3)))
    return Soup(t32, degen, packed, lo, hi, float(np.linalg.norm(hi - lo)))


@dataclass(frozen=True)
class Backend:
    """A registered backend: ``build(soup, **options) -> Accel`` (HOST), the build ``options`` it
    takes (names), and ``unavailable()``: ``None`` where it can run on the current platform,
    else the reason (one line)."""

    name: str
    build: Callable[..., Accel]
    options: frozenset[str] = frozenset()
    unavailable: Callable[[], str | None] = lambda: None


#: The backends by name, in registration order.
REGISTRY: dict[str, Backend] = {}


def register(backend: Backend) -> Backend:
    """Add a backend to :data:`REGISTRY` (its name must be new)."""
    if backend.name in REGISTRY or backend.name == "auto":
        raise ValueError(f"accel backend {backend.name!r} is already registered")
    REGISTRY[backend.name] = backend
    return backend


def accel_names() -> tuple[str, ...]:
    """``"auto"`` and the registered backends' names (what ``--accel`` and
    :attr:`jaxpt.RenderOptions.accel` accept)."""
    return ("auto", *REGISTRY)


def available_accels() -> tuple[str, ...]:
    """The registered backends that can run here."""
    return tuple(name for name, b in REGISTRY.items() if b.unavailable() is None)


_warned: set[str] = set()


def resolve_kind(kind: str, num_triangles: int) -> str:
    """The backend ``kind`` names for ``num_triangles`` triangles (``"auto"``: see the module
    docs). A backend that cannot run here raises ``ValueError`` with its reason."""
    if kind == "auto":
        reason = REGISTRY["embree"].unavailable()
        if reason is None:
            return "embree"
        if jax.default_backend() == "cpu" and "embree" not in _warned:
            _warned.add("embree")
            warn(f"the Embree CPU engine is unavailable ({reason}); jaxpt uses brute force up to "
                 f"{BRUTEFORCE_MAX_TRIANGLES} triangles and the portable JAX grid above, which is slower")
        return "bruteforce" if num_triangles <= BRUTEFORCE_MAX_TRIANGLES else "grid"
    if kind not in REGISTRY:
        raise ValueError(f"unknown accel {kind!r}; supported: {', '.join(accel_names())}")
    reason = REGISTRY[kind].unavailable()
    if reason is not None:
        raise ValueError(f"accel {kind!r} is unavailable: {reason}")
    return kind


def build_accel(triangles: np.ndarray, *, kind: str = "auto", **options: Any) -> Accel:
    """HOST. Build a ray-query structure over ``triangles`` (N, 3, 3) float world-space vertices
    ``[tri, vertex, xyz]``, N >= 1, in the scene's triangle order.

    ``kind``: a registered backend (:func:`accel_names`) or ``"auto"``. ``options`` go to the
    backends that take them (the grid: ``resolution``, ``density``, ``grid``, ``traversal``; see
    :func:`jaxpt.accel.build_grid_accel`) and are ignored by the others, so that one call serves
    any ``kind``."""
    soup = make_soup(triangles)
    backend = REGISTRY[resolve_kind(kind, len(soup.vertices))]
    return backend.build(soup, **{k: v for k, v in options.items() if k in backend.options and v is not None})


__all__ = ["BRUTEFORCE_MAX_TRIANGLES", "REGISTRY", "Backend", "Soup", "accel_names",
           "available_accels", "build_accel", "make_soup", "register", "resolve_kind"]
