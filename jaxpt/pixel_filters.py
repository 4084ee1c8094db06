"""Pixel reconstruction filters, sampled by importance (host: the filter and its CDF table;
device: :func:`film_position`).

A pixel's value is the filter-weighted average of the image plane's radiance around the pixel
centre,

    I(p) = integral f(x - p) L(x) dx / integral f(x - p) dx,

both integrals over the film (``x`` in pixel units). jaxpt estimates it by drawing each sample's
film position from the normalised filter itself, restricted to the film, so that every sample has
weight 1 and belongs to one pixel: the per-pixel estimates stay independent and their standard
errors stay valid. This is the same expectation as Mitsuba 3's splatting ``hdrfilm`` (with its
default ``sample_border=false``, which also keeps samples on the film), not its ratio estimator.

Filters are separable, ``f(x, y) = f(x) f(y)``, with Mitsuba 3's profiles and defaults:

* ``box`` (radius 0.5): uniform over the pixel, the default (exactly the sampling of earlier
  versions: ``col + xi``);
* ``tent`` (``radius`` 1): ``max(0, 1 - |t| / radius)``;
* ``gaussian`` (``stddev`` 0.5, radius 4 stddev): ``max(0, exp(-t^2 / (2 stddev^2)) -
  exp(-radius^2 / (2 stddev^2)))``.

Other than the unit box, a filter is sampled by inverting its CDF, tabulated on the host at
:data:`TABLE_SIZE` points (a piecewise-linear CDF: the sampled profile is the filter to within
its second derivative times (radius / TABLE_SIZE)^2). Filters with negative lobes (Mitchell,
Lanczos) cannot be importance sampled with weight 1 and are not offered.

Adding a filter: a subclass of :class:`PixelFilter` with ``kind``, its parameters and
``profile``, registered with :func:`register`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxpt.errors import SceneError, is_number

__all__ = ["BOX", "FILTERS", "PixelFilter", "film_position", "filter_parameters", "parse_filter", "register"]

#: Points of the tabulated CDF of a filter (over [-radius, radius]).
TABLE_SIZE = 4097


@dataclass(frozen=True)
class PixelFilter:
    """A separable pixel filter (hashable: a static field of :class:`jaxpt.camera.Camera`)."""

    kind: ClassVar[str]
    #: Half-width of the support, pixels (a field or a property of each filter).
    radius: ClassVar[float]

    def profile(self, t: np.ndarray) -> np.ndarray:
        """HOST: the unnormalised 1D filter at offsets ``t`` (pixels), >= 0."""
        raise NotImplementedError

    @property
    def unit_box(self) -> bool:
        return False

    def describe(self) -> str:
        """E.g. ``gaussian (stddev 0.5)``; the unit box is ``box``."""
        if self.unit_box:
            return "box"
        params = ", ".join(f"{f.name} {getattr(self, f.name):g}" for f in dataclasses.fields(self))
        return f"{self.kind} ({params})"


FILTERS: dict[str, type[PixelFilter]] = {}


def register(cls: type[PixelFilter]) -> type[PixelFilter]:
    """Class decorator: make a filter available by its ``kind`` (scene files, :func:`parse_filter`)."""
    FILTERS[cls.kind] = cls
    return cls


@register
@dataclass(frozen=True)
class BoxFilter(PixelFilter):
    kind: ClassVar[str] = "box"
    radius: float = 0.5  # type: ignore[misc]

    @property
    def unit_box(self) -> bool:
        return self.radius == 0.5

    def profile(self, t: np.ndarray) -> np.ndarray:
        return (np.abs(t) <= self.radius).astype(np.float64)


@register
@dataclass(frozen=True)
class TentFilter(PixelFilter):
    kind: ClassVar[str] = "tent"
    radius: float = 1.0  # type: ignore[misc]

    def profile(self, t: np.ndarray) -> np.ndarray:
        return np.maximum(0.0, 1.0 - np.abs(t) / self.radius)


@register
@dataclass(frozen=True)
class GaussianFilter(PixelFilter):
    kind: ClassVar[str] = "gaussian"
    stddev: float = 0.5

    @property
    def radius(self) -> float:  # type: ignore[override]
        return 4.0 * self.stddev

    def profile(self, t: np.ndarray) -> np.ndarray:
        a = -0.5 / self.stddev**2
        return np.maximum(0.0, np.exp(a * t * t) - math.exp(a * self.radius**2))


#: The default filter: uniform over the pixel.
BOX = BoxFilter()
#: Largest radius accepted (pixels): a wider filter is almost surely a unit mistake.
MAX_RADIUS = 16.0


def filter_parameters(kind: str) -> tuple[str, ...]:
    """The parameters a filter of ``kind`` takes in a scene file (its fields)."""
    return tuple(f.name for f in dataclasses.fields(FILTERS[kind]))


def parse_filter(spec: Any, where: str) -> PixelFilter:
    """A filter from a scene file's ``"filter"``: a kind (``"tent"``) or ``{"type": kind,
    param: value}``; raises :class:`SceneError` naming ``where``."""
    if isinstance(spec, str):
        spec = {"type": spec}
    if not isinstance(spec, dict) or not isinstance(spec.get("type"), str):
        raise SceneError(f'{where}: expected a filter kind or {{"type": kind, ...}}, got {spec!r}')
    kind = spec["type"]
    if kind not in FILTERS:
        raise SceneError(f"{where}.type: unknown pixel filter {kind!r}; jaxpt has {', '.join(FILTERS)} "
                         "(filters with negative lobes, such as mitchell or lanczos, cannot be sampled with "
                         "weight 1)")
    params = filter_parameters(kind)
    extra = sorted(set(spec) - {"type"} - set(params))
    if extra:
        raise SceneError(f"{where}: unknown key(s) {', '.join(extra)} for a {kind} filter; it takes "
                         f"{', '.join(params) or 'none'}")
    values = {}
    for name in params:
        if name in spec:
            v = spec[name]
            if not (is_number(v) and 0 < v and math.isfinite(v)):
                raise SceneError(f"{where}.{name}: must be a number > 0, got {v!r}")
            values[name] = float(v)
    filt = FILTERS[kind](**values)
    if filt.radius > MAX_RADIUS:
        raise SceneError(f"{where}: the filter reaches {filt.radius:g} pixels; at most {MAX_RADIUS:g}")
    return filt


@functools.cache
def _cdf_table(filt: PixelFilter) -> tuple[np.ndarray, np.ndarray]:
    """HOST: ``(t, F)``, (TABLE_SIZE,) float32 each: offsets over [-radius, radius] and the
    normalised CDF of the filter there (trapezoid rule on a grid 16 times finer)."""
    r = filt.radius
    fine = np.linspace(-r, r, 16 * (TABLE_SIZE - 1) + 1)
    f = filt.profile(fine)
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(fine))])
    cdf = cdf[::16] / cdf[-1]
    return fine[::16].astype(np.float32), cdf.astype(np.float32)


def film_position(filt: PixelFilter, xi: Float[Array, " R"], index: Float[Array, " R"],
                  size: Array | int) -> Float[Array, " R"]:
    """DEVICE: film positions (pixel units, in ``[0, size]``) along one axis for pixels ``index``
    (their left/top edge), from uniform numbers ``xi`` in [0, 1): drawn from the filter centred on
    the pixel, restricted to the film."""
    if filt.unit_box:
        return index + xi
    t, cdf = (jnp.asarray(a) for a in _cdf_table(filt))
    centre = index + 0.5
    lo = jnp.maximum(-filt.radius, -centre)
    hi = jnp.minimum(filt.radius, jnp.float32(size) - centre)
    f_lo, f_hi = jnp.interp(lo, t, cdf), jnp.interp(hi, t, cdf)
    offset = jnp.interp(f_lo + xi * (f_hi - f_lo), cdf, t)
    return centre + jnp.clip(offset, lo, hi)
