"""Render options: the settings of a render that are not the scene, in one frozen record.

:class:`RenderOptions` holds the estimator (``integrator``), the path depths, the sampler, the
photon-mapping settings and the scheduler's ``lanes`` and ``group``. It is validated once, when it
is made (``RenderOptions(...)`` or :meth:`RenderOptions.replace`), and raises
:class:`jaxpt.RenderSettingsError` naming the field, e.g. ``max_depth: must be -1 (unbounded) or
>= 0, got -3``. A scene carries the options its file states (:attr:`jaxpt.Scene.options`; the
scene loader reports the same messages as :class:`jaxpt.SceneError`, prefixed with the file and
``integrator.``); the keywords of :func:`jaxpt.render` override them for one render.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, no_type_check

from jaxpt.errors import RenderSettingsError, is_number

#: The estimators: ``"mis"`` (light and BSDF sampling, power heuristic), ``"nee"`` (light sampling),
#: ``"path"`` (BSDF sampling only) and ``"sppm"`` (stochastic progressive photon mapping).
INTEGRATORS = ("mis", "nee", "path", "sppm")
DEFAULT_INTEGRATOR = "mis"
#: Where photon mapping's direct light at the visible points comes from: light sampling or photons.
DIRECT_MODES = ("nee", "photons")
#: The samplers (:mod:`jaxpt.sampling`): stratified film positions and first bounces, or plain uniforms.
SAMPLERS = ("stratified", "independent")
#: The solvers of :func:`jaxpt.fit`: Levenberg-Marquardt, Gauss-Newton, BFGS (optimistix) and Adam.
SOLVERS = ("lm", "gn", "bfgs", "adam")


def check_integer(value: Any, name: str, low: int = 1, rule: str = "must be a positive integer") -> int:
    """``value`` (a number, or a 0-d NumPy/JAX integer) as an int >= ``low``; else
    :class:`RenderSettingsError` ``"<name>: <rule>, got ..."``."""
    if not (is_number(value) and int(value) == value and value >= low):
        raise RenderSettingsError(f"{name}: {rule}, got {value!r}")
    return int(value)


def _optional_count(value: Any, name: str) -> int | None:
    """``None`` (automatic), or ``value`` as a positive int (:func:`check_integer`)."""
    return None if value is None else check_integer(value, name)


def _replace(record: Any, overrides: dict[str, Any]) -> Any:
    """``record`` with the fields in ``overrides`` changed (``None`` keeps a field), validated
    when made; a name that is not a field raises :class:`RenderSettingsError`."""
    names = {f.name for f in dataclasses.fields(record)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise RenderSettingsError(f"{type(record).__name__}: unknown field(s) {', '.join(unknown)}; "
                                  f"fields: {', '.join(sorted(names))}")
    changed = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(record, **changed) if changed else record


def _choice(value: Any, name: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise RenderSettingsError(f"{name}: unknown {name} {value!r}; supported: {', '.join(choices)}")
    return str(value)


@no_type_check  # validates its own fields, with the messages users see (not a type checker's)
@dataclass(frozen=True)
class SPPMOptions:
    """Photon-mapping settings (integrator ``"sppm"``), see :mod:`jaxpt.rendering.sppm`.

    ``iterations`` (camera samples per pixel), ``photons`` per iteration (``None``: the pixel
    count, at least 16,384), initial gather ``radius`` in world units (``None``: 1/100 of the
    scene's bounding-box diagonal), radius reduction ``alpha`` in (0, 1], and where direct light at
    the visible points comes from: ``"nee"`` (light sampling) or ``"photons"``. Validated when made.
    """

    iterations: int = 64
    photons: int | None = None
    radius: float | None = None
    alpha: float = 2.0 / 3.0
    direct: str = "nee"

    def __post_init__(self) -> None:
        fields = {"iterations": check_integer(self.iterations, "iterations"),
                  "photons": _optional_count(self.photons, "photons")}
        r = self.radius
        if r is not None and not (is_number(r) and r > 0):
            raise RenderSettingsError(f"radius: must be a positive finite number (world units), got {r!r}")
        a = self.alpha
        if not (is_number(a) and 0.0 < a <= 1.0):
            raise RenderSettingsError(f"alpha: must be in (0, 1], got {a!r}")
        if self.direct not in DIRECT_MODES:
            raise RenderSettingsError(f"direct: must be one of {', '.join(map(repr, DIRECT_MODES))}, "
                                      f"got {self.direct!r}")
        fields.update(radius=None if r is None else float(r), alpha=float(a), direct=str(self.direct))
        for name, value in fields.items():  # normalised: 3.0 -> 3, so equal options hash equal
            object.__setattr__(self, name, value)

    def replace(self, **overrides: Any) -> SPPMOptions:
        """These options with the given fields changed (``None`` keeps a field), validated."""
        return _replace(self, overrides)


@no_type_check  # validates its own fields, with the messages users see
@dataclass(frozen=True)
class RenderOptions:
    """How to render a scene (static: a change compiles other programs).

    ``integrator``: one of :data:`INTEGRATORS`. ``max_depth``: the most path segments (-1 =
    unbounded, 1 = emitters seen directly, 2 = direct lighting). ``rr_depth``: Russian roulette
    starts at this segment (>= 1). ``sampler``: ``"stratified"`` (film positions and first bounces
    stratified within each batch) or ``"independent"``. ``sppm``: :class:`SPPMOptions`.
    ``accel``: the ray-query backend the scene is built with (:func:`jaxpt.accel.accel_names`:
    ``"auto"``, ``"bruteforce"``, ``"grid"``, ``"embree"``; see :mod:`jaxpt.accel`; a change
    rebuilds the scene's structure, :meth:`jaxpt.Scene.with_options`).
    ``lanes``: paths in flight per scheduler call of the path integrators (memory ~ lanes x 200
    bytes; ``None``: 8192 on the CPU, 2^18 on accelerators; photon mapping has its own photon
    lanes, :func:`jaxpt.render_sppm`). ``group``: batches per scheduler call (``None``: as many as
    memory allows, see :func:`jaxpt.rendering.core.plan_render`). ``hide_emitters``: emitters seen
    directly from the camera (the first path segment: emitting surfaces and the environment) add
    no radiance, as Mitsuba's ``hide_emitters``; they still light the scene.
    """

    integrator: str = DEFAULT_INTEGRATOR
    max_depth: int = -1
    rr_depth: int = 5
    sampler: str = "stratified"
    sppm: SPPMOptions = SPPMOptions()
    lanes: int | None = None
    group: int | None = None
    accel: str = "auto"
    hide_emitters: bool = False

    def __post_init__(self) -> None:
        from jaxpt.accel import accel_names

        if not isinstance(self.hide_emitters, bool):
            raise RenderSettingsError(f"hide_emitters: expected true or false, got {self.hide_emitters!r}")
        fields = {
            "accel": _choice(self.accel, "accel", accel_names()),
            "integrator": _choice(self.integrator, "integrator", INTEGRATORS),
            "max_depth": check_integer(self.max_depth, "max_depth", -1, "must be -1 (unbounded) or >= 0"),
            "rr_depth": check_integer(self.rr_depth, "rr_depth", 1, "must be >= 1"),
            "sampler": _choice(self.sampler, "sampler", SAMPLERS),
            "lanes": _optional_count(self.lanes, "lanes"),
            "group": _optional_count(self.group, "group"),
        }
        if not isinstance(self.sppm, SPPMOptions):
            raise RenderSettingsError(f"sppm: expected SPPMOptions, got {type(self.sppm).__name__}")
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    def replace(self, **overrides: Any) -> RenderOptions:
        """These options with the given fields changed (``None`` keeps a field: to reset ``lanes``
        or ``group`` to automatic, make a new record), validated; an unknown field name raises."""
        return _replace(self, overrides)


__all__ = ["DEFAULT_INTEGRATOR", "DIRECT_MODES", "INTEGRATORS", "RenderOptions", "SPPMOptions", "check_integer"]
