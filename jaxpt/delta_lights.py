"""Delta lights: point, spot and directional emitters (Mitsuba 3's ``point``, ``spot`` and
``directional``; glTF's ``KHR_lights_punctual``).

A delta light has no area, so no ray can hit it: it is reached only by next-event estimation.
Its light samples are deterministic given the light (one direction, one distance) and carry no
MIS weight (weight 1: no BSDF sample could have found them). The ``path`` integrator (BSDF
sampling only) and photon mapping (``sppm``, whose photons leave area and environment emitters
only) would render without them, so a scene with delta lights refuses both.

Scene file (top level; a list, in any order)::

    "lights": [
      {"type": "point", "position": [x, y, z], "intensity": [r, g, b]},
      {"type": "spot", "position": [x, y, z], "target": [x, y, z], "intensity": [r, g, b],
       "cutoff_angle": 20, "beam_width": 15, "falloff": "linear"},
      {"type": "directional", "direction": [x, y, z], "irradiance": [r, g, b]}
    ]

Units and conventions (linear RGB, world units):

* ``point``: ``intensity`` is radiant intensity (power per unit solid angle, the same in every
  direction). A point ``x`` at distance ``r`` receives irradiance ``intensity / r^2`` on a surface
  facing the light.
* ``spot``: a point light whose intensity is ``intensity * falloff(theta)``, ``theta`` the angle
  between the spot's axis (``direction``, or from ``position`` towards ``target``) and the
  direction to ``x``. ``cutoff_angle`` (degrees, default 20) is where it goes black;
  ``beam_width`` (degrees, default 3/4 of the cutoff) is where it starts to fall off. Profiles:
  ``"linear"`` (Mitsuba's ``spot``: 1 inside the beam, then linear in the angle down to 0 at the
  cutoff) and ``"smooth"`` (glTF's recommended profile: ``t^2`` with ``t`` the clamped linear
  step in ``cos(theta)`` from the cutoff (0) to the beam (1)).
* ``directional``: light arriving along ``direction`` (the way it travels, e.g. ``[0, -1, 0]``
  shines straight down) with ``irradiance`` on a surface perpendicular to it, from infinitely far
  away: shadow rays run to infinity.

Light selection: a light sample picks the delta lights with probability ``select`` (1 when the
scene has no other emitter, else 1/2), then one of them by its power (``point`` ``4 pi I``;
``spot`` ``2 pi (1 - cos m) I`` with ``m`` halfway between beam and cutoff; ``directional``
``pi R^2 E`` with ``R`` the scene's bounding radius; ``I``, ``E`` the channel means). Any
positive choice is unbiased; this one spends samples where the light is.

The estimator: for a delta light chosen with probability ``p``, the contribution of a light
sample is ``f * intensity * falloff / (r^2 p)`` (point, spot) or ``f * irradiance / p``
(directional), ``f`` the BSDF times the cosine at ``x``. :func:`sample` returns that divisor as
the sample's "pdf" (``p r^2 / falloff``, or ``p``; 0 where the spot is black), so the path
tracer's ``emission * f / pdf`` is the estimator unchanged. A light's intensity (irradiance) is the
parameter ``"<name>.intensity"`` (``"<name>.irradiance"``), (3,), of :meth:`jaxpt.Scene.params`
(:meth:`DeltaLights.param_names`): it differentiates in forward and naive modes; the path-replay
adjoint refuses it.

Host side: :class:`DeltaLightSpec`, :func:`parse_lights`, :func:`build_delta_lights` (numpy).
Device side: :func:`sample` (jax, batched over (L, 3)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jaxpt.errors import SceneError
from jaxpt.vector import dot3

#: The kinds of delta light, in the order of their ids (:attr:`DeltaLights.kind`).
DELTA_LIGHT_TYPES = ("point", "spot", "directional")
#: The spot light profiles (see the module docs).
SPOT_FALLOFFS = ("linear", "smooth")
SPOT_CUTOFF_DEFAULT = 20.0  # degrees, Mitsuba's default
#: The field of a delta light that is its differentiable parameter, by type.
VALUE_PARAMS = {"point": "intensity", "spot": "intensity", "directional": "irradiance"}
_KEYS = {"point": {"type", "name", "position", "intensity"},
         "spot": {"type", "name", "position", "target", "direction", "intensity", "cutoff_angle", "beam_width",
                  "falloff"},
         "directional": {"type", "name", "direction", "irradiance"}}


@dataclass(frozen=True)
class DeltaLightSpec:
    """One validated delta light (host side; see the module docs for units).

    ``type`` of :data:`DELTA_LIGHT_TYPES`; ``value`` (3,) the intensity (point, spot) or
    irradiance (directional); ``position`` (3,) (point, spot); ``direction`` (3,) unit: the spot's
    axis, or the way a directional light travels; ``cutoff``, ``beam`` the spot's angles (radians);
    ``falloff`` of :data:`SPOT_FALLOFFS`; ``name`` for messages."""

    type: str
    value: tuple[float, float, float]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    cutoff: float = math.radians(SPOT_CUTOFF_DEFAULT)
    beam: float = math.radians(0.75 * SPOT_CUTOFF_DEFAULT)
    falloff: str = "linear"
    name: str = ""

    def __post_init__(self) -> None:
        where = f"light {self.name!r}" if self.name else f"a {self.type} light"
        if self.type not in DELTA_LIGHT_TYPES:
            raise SceneError(f"{where}: unknown type {self.type!r}; supported: {', '.join(DELTA_LIGHT_TYPES)}")
        if len(self.value) != 3 or not all(math.isfinite(v) and v >= 0 for v in self.value):
            raise SceneError(f"{where}: its {'irradiance' if self.type == 'directional' else 'intensity'} must "
                             f"be three finite numbers >= 0, got {list(self.value)}")
        if not all(math.isfinite(v) for v in (*self.position, *self.direction)):
            raise SceneError(f"{where}: position and direction must be finite")
        if abs(float(np.linalg.norm(self.direction)) - 1.0) > 1e-5:
            raise SceneError(f"{where}: direction must be a unit vector, got {list(self.direction)}")
        if self.type == "spot":
            if not 0.0 < self.cutoff < math.pi:
                raise SceneError(f"{where}: cutoff_angle must be in (0, 180) degrees, got "
                                 f"{math.degrees(self.cutoff):g}")
            if not 0.0 <= self.beam <= self.cutoff:
                raise SceneError(f"{where}: beam_width must be in [0, cutoff_angle], got "
                                 f"{math.degrees(self.beam):g} (cutoff {math.degrees(self.cutoff):g})")
            if self.falloff not in SPOT_FALLOFFS:
                raise SceneError(f"{where}: falloff must be one of {', '.join(SPOT_FALLOFFS)}, got {self.falloff!r}")


def _unit(v: Any, src: str, where: str) -> tuple[float, float, float]:
    from jaxpt.scene.fields import read_vector

    d = np.asarray(read_vector(v, 3, src, where), np.float64)
    norm = float(np.linalg.norm(d))
    if norm == 0.0:
        raise SceneError(f"{src}: {where}: must not be zero")
    return tuple(float(x) for x in d / norm)


def parse_lights(value: Any, src: str) -> list[DeltaLightSpec]:
    """Validate the scene file's ``"lights"`` list (see the module docs); errors name the entry."""
    from jaxpt.scene.fields import check_fields, read_number, read_vector

    if not isinstance(value, list):
        raise SceneError(f"{src}: lights: expected a list of point, spot or directional lights")
    out = []
    for i, light in enumerate(value):
        where = f"lights[{i}]"
        kind = light.get("type") if isinstance(light, dict) else None
        if kind not in DELTA_LIGHT_TYPES:
            raise SceneError(f"{src}: {where}.type: expected one of {', '.join(DELTA_LIGHT_TYPES)}, got {kind!r} "
                             "(area lights are meshes with an 'emission', see 'meshes')")
        required = {"point": ("position", "intensity"), "spot": ("position", "intensity"),
                    "directional": ("direction", "irradiance")}[kind]
        check_fields(light, _KEYS[kind], src, where, required=required)
        name = str(light.get("name", f"{kind}_{i}"))
        amount = "irradiance" if kind == "directional" else "intensity"
        spec: dict[str, Any] = {"type": kind, "name": name,
                                "value": tuple(read_vector(light[amount], 3, src, f"{where}.{amount}", lo=0.0))}
        if kind != "directional":
            spec["position"] = tuple(read_vector(light["position"], 3, src, f"{where}.position"))
        if kind == "directional":
            spec["direction"] = _unit(light["direction"], src, f"{where}.direction")
        elif kind == "spot":
            if ("target" in light) == ("direction" in light):
                raise SceneError(f"{src}: {where}: a spot light takes either 'target' or 'direction'")
            if "target" in light:
                axis = np.subtract(read_vector(light["target"], 3, src, f"{where}.target"), spec["position"])
                spec["direction"] = _unit(axis.tolist(), src, f"{where}.target - position")
            else:
                spec["direction"] = _unit(light["direction"], src, f"{where}.direction")
            cutoff = read_number(light.get("cutoff_angle", SPOT_CUTOFF_DEFAULT), src, f"{where}.cutoff_angle")
            beam = read_number(light.get("beam_width", 0.75 * cutoff), src, f"{where}.beam_width")
            spec.update(cutoff=math.radians(cutoff), beam=math.radians(beam), falloff=light.get("falloff", "linear"))
        try:
            out.append(DeltaLightSpec(**spec))
        except SceneError as exc:
            raise SceneError(f"{src}: {where}: {exc}") from None
    return out


class DeltaLights(eqx.Module):
    """The delta lights of a scene (device pytree; P >= 1 rows, one dummy row of zero intensity
    when the scene has none, ``count`` 0).

      position   (P, 3) world position (point, spot)
      axis       (P, 3) unit: the spot's axis, or the way a directional light travels
      value      (P, 3) linear RGB intensity (point, spot) or irradiance (directional)
      kind       (P,) int32 index into :data:`DELTA_LIGHT_TYPES`
      cutoff, beam (P,) the spot's angles (radians); cos_cutoff, cos_beam (P,) their cosines
      smooth     (P,) bool the spot has glTF's smooth profile (else Mitsuba's linear one)
      cdf        (P,) cumulative selection probability among the delta lights, cdf[-1] = 1
      select     () probability that a light sample picks a delta light (0 without any)
    Static: ``count`` (how many), ``names`` (unique: a repeated name gets ``_1``, ``_2`` ...) and
    ``types`` (``"point"``, ``"spot"``, ``"directional"``). Each light's ``value`` is the
    differentiable parameter ``"<name>.intensity"`` (point, spot) or ``"<name>.irradiance"``
    (directional) of :meth:`jaxpt.Scene.params` (:meth:`param_names`).
    """

    position: Float[Array, "P 3"]
    axis: Float[Array, "P 3"]
    value: Float[Array, "P 3"]
    kind: Int[Array, " P"]
    cutoff: Float[Array, " P"]
    beam: Float[Array, " P"]
    cos_cutoff: Float[Array, " P"]
    cos_beam: Float[Array, " P"]
    smooth: jax.Array
    cdf: Float[Array, " P"]
    select: Float[Array, ""]
    count: int = eqx.field(static=True, default=0)
    names: tuple[str, ...] = eqx.field(static=True, default=())
    types: tuple[str, ...] = eqx.field(static=True, default=())

    def param_names(self) -> tuple[str, ...]:
        """The parameter name of each light's ``value`` row: ``"<name>.intensity"`` or
        ``"<name>.irradiance"`` (:data:`VALUE_PARAMS`)."""
        return tuple(f"{n}.{VALUE_PARAMS[t]}" for n, t in zip(self.names, self.types))


def light_power(spec: DeltaLightSpec, radius: float) -> float:
    """The selection weight of a light (see the module docs): its power, channel mean; ``radius``
    the scene's bounding radius (world units)."""
    mean = float(np.mean(spec.value))
    if spec.type == "point":
        return 4.0 * math.pi * mean
    if spec.type == "spot":
        return 2.0 * math.pi * (1.0 - math.cos(0.5 * (spec.cutoff + spec.beam))) * mean
    return math.pi * radius**2 * mean


def build_delta_lights(specs: list[DeltaLightSpec], has_other_emitters: bool, radius: float) -> DeltaLights:
    """HOST: the device table of ``specs``; ``has_other_emitters``: the scene also has emissive
    triangles or an environment (then ``select`` is 1/2); ``radius`` its bounding radius."""
    rows = specs or [DeltaLightSpec("point", (0.0, 0.0, 0.0))]
    power = np.array([light_power(s, radius) for s in rows], np.float64)
    total = power.sum()
    p = power / total if total > 0 else np.full(len(rows), 1.0 / len(rows))
    cdf = np.cumsum(p)
    cdf[-1] = 1.0
    select = 0.0 if not specs else (0.5 if has_other_emitters else 1.0)
    f32 = lambda a: jnp.asarray(np.asarray(a, np.float64), jnp.float32)
    return DeltaLights(
        position=f32([s.position for s in rows]), axis=f32([s.direction for s in rows]),
        value=f32([s.value for s in rows]), kind=jnp.asarray([DELTA_LIGHT_TYPES.index(s.type) for s in rows], jnp.int32),
        cutoff=f32([s.cutoff for s in rows]), beam=f32([s.beam for s in rows]),
        cos_cutoff=f32([math.cos(s.cutoff) for s in rows]), cos_beam=f32([math.cos(s.beam) for s in rows]),
        smooth=jnp.asarray([s.falloff == "smooth" for s in rows]), cdf=f32(cdf), select=jnp.float32(select),
        count=len(specs), names=_unique_names([s.name or s.type for s in specs]), types=tuple(s.type for s in specs))


def _unique_names(names: list[str]) -> tuple[str, ...]:
    """``names`` with each repeat given the first free suffix ``_1``, ``_2`` ... (parameter names
    must be unique)."""
    taken, out = set(names), []
    for i, name in enumerate(names):
        if name in names[:i]:
            k = 1
            while f"{name}_{k}" in taken:
                k += 1
            name = f"{name}_{k}"
            taken.add(name)
        out.append(name)
    return tuple(out)


def spot_falloff(lights: DeltaLights, i: Int[Array, " L"], cos_theta: Float[Array, " L"]) -> Float[Array, " L"]:
    """The spot profile of light ``i`` at ``cos_theta`` (the cosine between its axis and the
    direction from the light), in [0, 1]; 1 for lights that are not spots."""
    cos_cut, cos_beam = lights.cos_cutoff[i], lights.cos_beam[i]
    cutoff, beam = lights.cutoff[i], lights.beam[i]
    angle = jnp.arccos(jnp.clip(cos_theta, -1.0, 1.0))
    linear = jnp.where(cos_theta >= cos_beam, 1.0, (cutoff - angle) / jnp.maximum(cutoff - beam, 1e-12))
    t = jnp.clip((cos_theta - cos_cut) / jnp.maximum(cos_beam - cos_cut, 1e-12), 0.0, 1.0)
    profile = jnp.where(lights.smooth[i], t * t, linear)
    spot = jnp.where(cos_theta > cos_cut, jnp.clip(profile, 0.0, 1.0), 0.0)
    return jnp.where(lights.kind[i] == DELTA_LIGHT_TYPES.index("spot"), spot, 1.0)


def sample(lights: DeltaLights, x: Float[Array, "L 3"], u0: Float[Array, " L"]):
    """A light sample of the delta lights from points ``x`` (L, 3), the light chosen with the
    uniforms ``u0`` (L,) by ``lights.cdf``.

    Returns ``(direction (L, 3) unit towards the light, distance (L,) (inf for directional),
    divisor (L,), intensity (L, 3), index (L,) int32)``: the contribution is ``f * intensity /
    divisor`` (module docs; ``divisor`` includes the choice of the light among the delta lights
    but not ``select``), and ``divisor`` is 0 where a spot is black (no sample)."""
    i = jnp.minimum(jnp.searchsorted(lights.cdf, u0, side="right"), lights.cdf.shape[0] - 1)
    p = lights.cdf[i] - jnp.where(i > 0, lights.cdf[jnp.maximum(i - 1, 0)], 0.0)
    directional = lights.kind[i] == DELTA_LIGHT_TYPES.index("directional")
    d = lights.position[i] - x
    r2 = dot3(d, d)
    dist = jnp.sqrt(r2)
    w = jnp.where(directional[:, None], -lights.axis[i], d / jnp.maximum(dist, 1e-30)[:, None])
    falloff = spot_falloff(lights, i, -dot3(lights.axis[i], w))
    divisor = jnp.where(directional, p, jnp.where(falloff > 0.0, p * r2 / jnp.where(falloff > 0.0, falloff, 1.0), 0.0))
    return w, jnp.where(directional, jnp.inf, dist), divisor, lights.value[i], i
