"""Render options: the settings of a render that are not the scene, in one frozen record.

:class:`RenderOptions` holds the estimator (``integrator``), the path depths, the sampler, the
photon-mapping settings, the scheduler's ``lanes`` and ``group``, and the memory and scheduling
knobs that do not change the image (:class:`ExecutionOptions`). It is validated once, when it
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
class ExecutionOptions:
    """How the renderer runs, never what it computes: the memory and scheduling knobs of the
    scheduler and the host driver, in one record that is passed (``RenderOptions.execution``), not
    patched. Every setting gives the same image for the same seed, bit for bit or (where a batch
    is cut into more pieces, or a call holds other batches) to float rounding.

    ``lanes_cpu``, ``lanes_accelerator``: paths in flight per scheduler call when
    ``RenderOptions.lanes`` is ``None``, on XLA:CPU and on other platforms (GPU: wide loops).
    ``samples_per_call``: a call of grouped batches holds at most this many samples (or one batch).
    ``driver_slots``: rows of the host driver's accumulator, the ``(batch, pixel)`` pairs one of its
    calls holds (12 bytes each); a batch of more pixels is cut into pieces. ``driver_batches``: the
    most batches one driver call spans (its table of batch keys). ``kept_samples``: reverse mode
    keeps each sample's radiance from the forward pass (12 bytes a sample) for renders, and for the
    driver's gradient calls, of at most this many samples; larger ones trace each path again, so
    memory stays independent of spp. ``advance_seconds``: the target wall time of one driver
    advance (the progress bar updates this often). ``adjoint_gradient_bytes``,
    ``max_adjoint_batches``: a driver gradient call holds the gradients of at most this many bytes
    (``G x K x 3`` float32) and batches. Photon mapping: ``photon_lanes`` photon paths in flight
    per iteration (when ``lanes`` is not given), ``photon_buffer_per_lane`` deposit slots per lane
    gathered at a time, and ``min_pixel_pool``, the fewest rows of the pixel pool a host-driven
    render runs in (:func:`jaxpt.rendering.sppm.pixel_pool`). The programs of the host driver
    depend on these numbers, not on the image size or spp.
    """

    lanes_cpu: int = 8192
    lanes_accelerator: int = 1 << 18
    samples_per_call: int = 1 << 20
    driver_slots: int = 1 << 18
    driver_batches: int = 1024
    kept_samples: int = 1 << 22
    advance_seconds: float = 0.5
    adjoint_gradient_bytes: int = 1 << 26
    max_adjoint_batches: int = 64
    photon_lanes: int = 8192
    photon_buffer_per_lane: int = 4
    min_pixel_pool: int = 1024

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "advance_seconds":
                if not (is_number(value) and value > 0):
                    raise RenderSettingsError(f"advance_seconds: must be a positive number, got {value!r}")
                object.__setattr__(self, f.name, float(value))
            else:
                object.__setattr__(self, f.name, check_integer(value, f.name))

    def lanes_on(self, platform: str) -> int:
        """The default lane count on ``platform`` (``"cpu"``, ``"gpu"``, ``"tpu"`` ...)."""
        return self.lanes_cpu if platform == "cpu" else self.lanes_accelerator

    def replace(self, **overrides: Any) -> ExecutionOptions:
        """These settings with the given fields changed (``None`` keeps a field), validated."""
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
    no radiance, as Mitsuba's ``hide_emitters``; they still light the scene. ``execution``:
    :class:`ExecutionOptions`, the memory and scheduling knobs that do not change the image.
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
    execution: ExecutionOptions = ExecutionOptions()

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
        if not isinstance(self.execution, ExecutionOptions):
            raise RenderSettingsError(f"execution: expected ExecutionOptions, got {type(self.execution).__name__}")
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    def replace(self, **overrides: Any) -> RenderOptions:
        """These options with the given fields changed (``None`` keeps a field: to reset ``lanes``
        or ``group`` to automatic, make a new record), validated; an unknown field name raises."""
        return _replace(self, overrides)


__all__ = ["DEFAULT_INTEGRATOR", "DIRECT_MODES", "INTEGRATORS", "ExecutionOptions", "RenderOptions", "SPPMOptions",
           "check_integer"]
