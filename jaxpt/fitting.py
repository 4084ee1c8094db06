"""Inverse rendering: fit albedos (constants and textures), emission and GGX roughness to target
images with optimistix / optax.

The parameters are named as in :meth:`jaxpt.Scene.params` (``"red.albedo"``, a texture
``"back.albedo"``); those not named keep their scene values. LM, GN and BFGS fit their logits
(``albedo = sigmoid(y)``, so albedos stay in (0, 1)); Adam steps on the albedos and clips them to
[0, 1] (projected Adam, as in Mitsuba 3's tutorials). The objective is
``0.5 * sum_t sum_pixels w_t (render_t - target_t)^2`` over one or more targets, each optionally seen
by its own camera and weighted per pixel (default ``w = 1``; e.g. 0 on pixels that see an emitter
directly, whose box-filter noise does not depend on the albedos but dominates the residual), plus an
optional smoothness prior on textures (``smoothness``). Solvers:

* ``"lm"`` (Levenberg-Marquardt) and ``"gn"`` (Gauss-Newton): ``optimistix.least_squares`` with a
  forward-mode Jacobian (the renderer in ``grad_mode="forward"``); few parameters.
* ``"bfgs"``: ``optimistix.minimise`` with BFGS; ``"adam"``: ``optimistix.OptaxMinimiser(optax.adam)``
  (projected to [0, 1]); both reverse mode through the path-replay adjoint (``grad_mode="adjoint"``);
  many parameters (textures: Adam with ``fresh_noise=True``).

``fresh_noise=False`` (default) renders every evaluation with the same seed: a deterministic objective,
as LM, GN and BFGS need. ``fresh_noise=True`` (only for ``"adam"``) draws new samples at every step:
stochastic gradient descent on the expected image's squared error; it runs an optax loop whose step
``i`` renders the residuals with seed ``seed + i`` and replays independent paths (seed ``seed + i +
2^30``) for their gradient, as Mitsuba's ``mi.render(..., seed_grad=...)`` does: with the same
samples for both, the step would also descend on the image's variance (biased albedos).

Each solve is traced and compiled once (no retracing per step); a progress bar shows the loss.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpt.camera import Camera
from jaxpt.errors import FitError
from jaxpt.fit_uncertainty import FitUncertainty, format_with_error, sandwich_stderr
from jaxpt.fit_uncertainty import none as no_uncertainty
from jaxpt.materials import ALPHA_MIN
from jaxpt.options import SOLVERS
from jaxpt.rendering import adjoint_flags, adjoint_param_names, render
from jaxpt.rendering.core import scene_tables, table_vjp
from jaxpt.scene import Scene

#: With ``fresh_noise``, step i renders its residuals with seed + i and its gradient with
#: seed + i + GRADIENT_SEED_OFFSET (independent samples: an unbiased gradient of the expected loss).
GRADIENT_SEED_OFFSET = 1 << 30


@dataclass(frozen=True, eq=False)
class Target:
    """A target image ``(H, W, 3)`` linear RGB, seen by ``camera`` (default: the scene's), with
    optional per-pixel weights ``(H, W)`` or ``(H, W, 3)`` >= 0 on its squared residuals, and the
    optional per-pixel standard error ``(H, W, 3)`` of the image when it is an estimate (a render,
    a reference), which the fit's standard errors propagate (``None``: exact)."""

    image: Any
    camera: Camera | None = None
    weights: Any = None
    stderr: Any = None


@dataclass(frozen=True, eq=False, repr=False)
class FitResult:
    """Fitted albedos (per material name, a texture as its mean, and as the full ``(M, 3)``
    table), the final loss, the loss at every objective evaluation (``history``), the mean value
    of each fitted parameter before every step of the fresh-noise loop or at the evaluations
    (``trajectory``, (n, k, 3) for the k fitted parameters; for the optimistix solvers the last
    row and loss are the solution's, after any trial steps the solver rejected), the fitted
    materials' names, the
    optimistix solution (``None`` for the stochastic loop), its status, the step count, seconds,
    the fitted ``params`` (name -> value, e.g. ``(H, W, 3)`` for a texture), and ``uncertainty``:
    their standard errors (:class:`jaxpt.fit_uncertainty.FitUncertainty`; ``stderr`` is its
    name -> array) with ``verdict``, one line on them against the fit's ``tolerance``."""

    albedo: dict[str, list[float]]
    albedo_table: np.ndarray
    loss: float
    history: list[float]
    trajectory: np.ndarray
    materials: tuple[str, ...]
    status: str
    steps: int
    seconds: float
    solution: Any = None
    extra: dict = field(default_factory=dict)
    params: dict[str, np.ndarray] = field(default_factory=dict)
    uncertainty: FitUncertainty | None = None
    tolerance: float | None = None

    @property
    def stderr(self) -> dict[str, np.ndarray] | None:
        """Standard error of each fitted parameter (name -> array of its shape), or ``None``."""
        return None if self.uncertainty is None else self.uncertainty.stderr

    @property
    def verdict(self) -> str:
        """The solver's status and one line on the error bars against ``tolerance``."""
        if self.uncertainty is None:
            return self.status
        return f"{self.status}; {self.uncertainty.verdict(self.tolerance)}"

    def __repr__(self) -> str:
        """A summary: status, steps, loss, the fitted albedos (not the optimistix solution)."""
        se = self.stderr or {}
        fitted = ", ".join(f"{m!r}: [{', '.join(format_with_error(x, e) for x, e in zip(self.albedo[m], _errors(se, m)))}]"
                           for m in self.materials if m in self.albedo)
        others = len(self.albedo) - len(self.materials)
        return (f"FitResult(status={self.status!r}, steps={self.steps}, loss={self.loss:.6g}, "
                f"albedo={{{fitted}}}" + (f" (+{others} unfitted)" if others > 0 else "")
                + f", evaluations={len(self.history)}, seconds={self.seconds:.1f})")

    __str__ = __repr__


def _errors(stderr: dict[str, np.ndarray], material: str) -> list[float | None]:
    e = stderr.get(f"{material}.albedo")
    return [None] * 3 if e is None or np.ndim(e) != 1 else [float(v) for v in e]


def _logit(x):
    x = jnp.clip(x, 1e-4, 1 - 1e-4)
    return jnp.log(x) - jnp.log1p(-x)


class _Kind(NamedTuple):
    """A kind of parameter: its bounds, and the bijection onto them that LM, GN and BFGS fit through."""

    lo: float
    hi: float
    to_value: Callable[[jax.Array], jax.Array]
    from_value: Callable[[jax.Array], jax.Array]


_ALBEDO = _Kind(0.0, 1.0, jax.nn.sigmoid, _logit)
_RADIANCE = _Kind(0.0, math.inf, jnp.exp, jnp.log)  # emission, environment radiance
_ALPHA = _Kind(ALPHA_MIN, math.inf, lambda y: ALPHA_MIN + jnp.exp(y), lambda x: jnp.log(x - ALPHA_MIN))


def _kind(name: str) -> _Kind:
    if name.endswith(".albedo"):
        return _ALBEDO
    return _ALPHA if name.endswith(".alpha") else _RADIANCE


def _check_targets(scene: Scene, targets: Sequence) -> tuple[list[tuple[Scene, jax.Array, jax.Array]], list]:
    """Per target ``(scene with its camera, image, sqrt(weights))``, and per target its variance
    ``(H, W, 3)`` (stderr squared) or ``None`` (exact)."""
    if not targets:
        raise FitError("fit: no target images given")
    out, variances = [], []
    for i, t in enumerate(targets):
        tgt = t if isinstance(t, Target) else Target(t)
        s = scene if tgt.camera is None else scene.with_camera(tgt.camera)
        img = np.asarray(tgt.image, np.float32)
        want = (s.camera.height, s.camera.width, 3)
        if img.shape != want:
            raise FitError(f"fit: target {i} has shape {img.shape}, but its camera renders {want} "
                           "(use --width/--height or a camera of the target's size)")
        if not np.all(np.isfinite(img)):
            raise FitError(f"fit: target {i} has non-finite values")
        w = np.ones(want, np.float32) if tgt.weights is None else np.asarray(tgt.weights, np.float32)
        if w.shape == want[:2]:
            w = np.repeat(w[..., None], 3, axis=-1)
        if w.shape != want or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise FitError(f"fit: target {i} weights must be finite, >= 0 and of shape {want[:2]} or {want}")
        out.append((s, jnp.asarray(img), jnp.sqrt(jnp.asarray(w))))
        se = None if tgt.stderr is None else np.asarray(tgt.stderr, np.float64)
        if se is not None and (se.shape != want or not np.all(np.isfinite(se)) or np.any(se < 0)):
            raise FitError(f"fit: target {i} stderr must be finite, >= 0 and of shape {want}")
        variances.append(None if se is None or not np.any(se > 0) else np.square(se))
    return out, variances


def parameter_names(scene: Scene, names: Sequence[str]) -> tuple[str, ...]:
    """Full parameter names (:meth:`jaxpt.Scene.params`) of ``names``: a material name ``red``
    means ``red.albedo``. Raises :class:`FitError` for an unknown or repeated name."""
    known = scene.param_names()
    out = []
    for name in names:
        full = name if "." in name else f"{name}.albedo"
        if full not in known:
            if "." not in name:
                raise FitError(f"fit: unknown material {name!r}; the scene has {', '.join(scene.material_names)}")
            raise FitError(f"fit: unknown parameter {name!r}; the scene's parameters: {', '.join(known)}")
        out.append(full)
    if len(set(out)) != len(out):
        raise FitError("fit: a parameter is named twice")
    return tuple(out)


def _start_values(scene: Scene, names: tuple[str, ...], start: Any) -> dict[str, jax.Array]:
    """The initial parameter values: the scene's, or ``start`` (a scalar, (3,), (k, 3) for the k
    parameters, or a dict name -> value) broadcast to each parameter's shape."""
    current = scene.params()
    if start is None:
        return {n: current[n] for n in names}
    if isinstance(start, dict):
        unknown = sorted(set(start) - set(names))
        if unknown:
            raise FitError(f"fit: start for parameter(s) not fitted: {', '.join(unknown)}")
        return {n: _broadcast(start.get(n, current[n]), current[n].shape, n) for n in names}
    a = jnp.asarray(start, jnp.float32)
    if a.ndim == 2:
        if a.shape != (len(names), 3):
            raise FitError(f"fit: start of shape {a.shape}; expected a scalar, (3,) or ({len(names)}, 3)")
        return {n: _broadcast(a[i], current[n].shape, n) for i, n in enumerate(names)}
    return {n: _broadcast(a, current[n].shape, n) for n in names}


def _broadcast(value, shape: tuple, name: str) -> jax.Array:
    a = jnp.asarray(value, jnp.float32)
    try:
        return jnp.broadcast_to(a, shape)
    except ValueError:
        raise FitError(f"fit: start value of shape {a.shape} does not fit {name} of shape {shape} "
                       "(give a dict name -> value)") from None


def _summary(value: np.ndarray) -> np.ndarray:
    """(3,) per-channel mean of a parameter value (a scalar, e.g. a roughness, in every channel)."""
    return np.full(3, float(value)) if np.ndim(value) == 0 else value.reshape(-1, 3).mean(axis=0)


def smoothness_residuals(params: dict[str, jax.Array]) -> jax.Array:
    """Differences of neighbouring texels (both axes) of every texture-shaped parameter
    ``(H, W, 3)``, flattened: ``0.5 sum r^2`` is the smoothness prior's energy per unit weight."""
    parts = [jnp.zeros((0,), jnp.float32)]
    for value in params.values():
        if value.ndim == 3:
            parts += [(value[1:] - value[:-1]).ravel(), (value[:, 1:] - value[:, :-1]).ravel()]
    return jnp.concatenate(parts)


def _project(bounds: dict[str, tuple[float, float]]):
    """An optax transformation that keeps each named parameter in its ``[lo, hi]`` (projected
    gradient steps)."""
    import optax

    def update(updates, state, params):
        new = {n: jnp.clip(params[n] + u, *bounds[n]) - params[n] for n, u in updates.items()}
        return new, state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def _values_of(y: dict[str, jax.Array], bounded: bool) -> dict[str, jax.Array]:
    """The parameter values of the solver's unknowns ``y`` (bounded: through each kind's map)."""
    return {n: _kind(n).to_value(v) for n, v in y.items()} if bounded else y


#: The recorders of the fits in progress (innermost last): the objective's evaluations reach the
#: current fit's through :func:`_record_evaluation`, a module-level function, so that the compiled
#: objective does not depend on which fit it serves.
_RECORDERS: list[Callable[[Any, Any], None]] = []


def _record_evaluation(loss: Any, y: Any) -> None:
    """HOST (a ``jax.debug.callback``): hand one objective evaluation to the current fit."""
    if _RECORDERS:
        _RECORDERS[-1](loss, y)


class _Objective(eqx.Module):
    """The fixed-seed objective of :func:`fit` as a pytree: the scenes and targets are its array
    leaves and the settings static fields, so that optimistix (which compiles its solve with
    ``fn`` as an argument) reuses one compiled solve for every fit of the same shapes and
    settings, whatever the data and the seed (a closure made per fit compiled each fit anew,
    about 3.5 s for the Cornell box). ``__call__(y, seed)`` returns the residuals, or with
    ``scalar`` half their squared norm, and records the evaluation."""

    pairs: tuple  # (scene, target image (H, W, 3), weights (H, W, 1) or (H, W, 3)) per target
    spp: int = eqx.field(static=True)
    batches: int = eqx.field(static=True)
    grad_mode: str = eqx.field(static=True)
    decorrelate: bool = eqx.field(static=True)
    bounded: bool = eqx.field(static=True)
    smoothness: float = eqx.field(static=True)
    scalar: bool = eqx.field(static=True)

    def residuals(self, y: dict[str, jax.Array], seed: Any) -> jax.Array:
        """The weighted residuals of every target (and the smoothness prior), flattened."""
        values = _values_of(y, self.bounded)
        res = []
        for s, img, sw in self.pairs:
            if self.decorrelate:  # the value at seed, the derivative from independent samples
                value = render(s.with_params(jax.lax.stop_gradient(values)), self.spp, seed, batches=self.batches,
                               progress=False)
                slope = render(s.with_params(values), self.spp, seed + GRADIENT_SEED_OFFSET, batches=self.batches,
                               grad_mode=self.grad_mode, progress=False)
                image = value + (slope - jax.lax.stop_gradient(slope))
            else:
                image = render(s.with_params(values), self.spp, seed, batches=self.batches,
                               grad_mode=self.grad_mode, progress=False)
            res.append(sw * (image - img))
        if self.smoothness > 0:
            res.append(math.sqrt(self.smoothness) * smoothness_residuals(values))
        return jnp.concatenate([r.ravel() for r in res])

    def __call__(self, y: dict[str, jax.Array], seed: Any) -> jax.Array:
        r = self.residuals(y, seed)
        loss = 0.5 * jnp.sum(jax.lax.stop_gradient(r) ** 2)
        jax.debug.callback(_record_evaluation, loss, jax.lax.stop_gradient(y))
        return 0.5 * jnp.sum(r**2) if self.scalar else r


def fit(scene: Scene, targets: Sequence, materials: Sequence[str] | None = None, *,
        params: Sequence[str] | None = None, solver: str = "lm", spp: int = 16, seed: int = 0, steps: int = 50,
        start: Any = None, fresh_noise: bool = False, learning_rate: float = 0.05, rtol: float = 1e-4,
        atol: float = 1e-6, batches: int = 1, smoothness: float = 0.0,
        callback: Callable[[int, dict[str, np.ndarray]], None] | None = None,
        progress: bool | None = None, uncertainty: bool = True, tolerance: float | None = None,
        decorrelate: bool | None = None) -> FitResult:
    """Fit scene parameters so that renders of ``scene`` match ``targets``.

    ``params``: parameter names of :meth:`jaxpt.Scene.params` (``"red.albedo"``, or a texture
    ``"back.albedo"``); ``materials``: material names, short for their albedos (give one of the
    two). ``targets``: images ``(H, W, 3)`` or :class:`Target` (image + camera: several views).
    ``start``: initial value, a scalar / (3,) / (k, 3) for the k parameters or a dict name ->
    value (default: the scene's values). ``spp`` samples per pixel per objective evaluation,
    ``steps`` the most solver steps. ``smoothness`` ``lambda >= 0`` adds ``lambda / 2`` times the
    sum of squared differences of neighbouring texels of every fitted texture to the loss.
    ``callback(step, values)`` is called with the parameter values (numpy) after every step of
    the stochastic loop, or at every objective evaluation of the optimistix solvers.

    Decorrelation: a fixed-seed objective whose residuals and derivatives come from the same
    samples is minimised at a biased point: its gradient also holds the gradient of the render's
    variance (``J^T n`` has a nonzero mean), which pulls each albedo towards less noise (measured:
    the red wall's red albedo 0.53 +- 0.007 against the true 0.570, Cornell box 32x32, 16 spp, 6
    seeds). With ``decorrelate`` (default for lm and gn), the residuals keep the samples of
    ``seed`` and their Jacobian is taken from independent ones (``seed + 2^30``): the solvers then
    solve ``J_B^T W (I_A(x) - T) = 0``, whose solution is unbiased to first order (measured: 0.5707
    +- 0.003 in the same runs), for 1.4x the time of a whole fit (the same runs). bfgs and adam (without
    ``fresh_noise``) default to the plain fixed-seed loss: their line searches and steps need a value
    and a gradient of the same function; that loss's bias shrinks as ``1 / spp``.

    Error bars: with ``uncertainty`` (default), the result carries each fitted parameter's
    standard error (:mod:`jaxpt.fit_uncertainty`: the Gauss-Newton sandwich covariance at the
    solution, from the targets' ``stderr`` and the fit's own Monte Carlo noise at ``spp``; one
    forward-mode Jacobian and one 16-batch render more; not for ``fresh_noise`` fits or more than
    :data:`jaxpt.fit_uncertainty.MAX_UNKNOWNS` unknowns). With ``tolerance``, ``result.verdict``
    says whether the largest standard error is within it, and if not, the spp that would be.

    Parametrisation: LM, GN and BFGS fit logits (``albedo = sigmoid(y)``, inside (0, 1)), log
    radiances (``"<emitter>.emission"``, a medium's ``"<medium>.sigma_t"``, and
    ``environment.radiance`` with LM/GN only: forward mode) and log roughness above the floor (``"<material>.alpha" = 1e-4 + exp(y)``); Adam steps on
    the values themselves and clips albedos to [0, 1], emission to [0, inf) and roughness to
    [1e-4, inf) after every step (projected Adam, as Mitsuba 3's optimisation tutorials do), so it
    moves at ``learning_rate`` per step from any start.
    Returns a :class:`FitResult`.
    """
    import optax
    import optimistix as optx
    from tqdm.auto import tqdm

    if solver not in SOLVERS:
        raise FitError(f"fit: unknown solver {solver!r}; choose from {', '.join(SOLVERS)}")
    if (materials is None) == (params is None):
        raise FitError("fit: give the parameters to fit, either as materials (names) or as params "
                       "(e.g. red.albedo)" + ("" if materials is None else ", not both"))
    names = parameter_names(scene, materials if params is None else params)
    if not names:
        raise FitError("fit: no parameters to fit")
    if fresh_noise and solver != "adam":
        raise FitError("fit: fresh_noise needs a stochastic first-order solver (adam); lm, gn and bfgs "
                       "need a deterministic objective")
    if not (isinstance(smoothness, (int, float)) and math.isfinite(smoothness) and smoothness >= 0):
        raise FitError(f"fit: smoothness must be a finite number >= 0, got {smoothness!r}")
    forward_only = [n for n in names if n not in adjoint_param_names(scene)]
    if forward_only and solver not in ("lm", "gn"):
        raise FitError(f"fit: {', '.join(forward_only)} differentiates in forward mode only (the path-replay "
                       "adjoint is for the materials' albedos and roughness and the emission): use solver lm or gn")
    flags = adjoint_flags(names)
    pairs, target_variances = _check_targets(scene, targets)
    if tolerance is not None and not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance)
                                      and tolerance > 0):
        raise FitError(f"fit: tolerance must be a positive finite number, got {tolerance!r}")
    x0 = _start_values(scene, names, start)
    bounded = solver != "adam"  # lm/gn/bfgs fit y with value = to_value(y), strictly inside the bounds
    for n, value in x0.items():
        kind = _kind(n)
        if bounded:
            ok, what = (value > kind.lo) & (value < kind.hi), f"strictly inside ({kind.lo:g}, {kind.hi:g})"
        else:
            ok, what = (value >= kind.lo) & (value <= kind.hi), f"in [{kind.lo:g}, {kind.hi:g}]"
        if not bool(jnp.all(ok)):
            raise FitError(f"fit: start values of {n} must be {what}")
    y0 = {n: _kind(n).from_value(v) for n, v in x0.items()} if bounded else dict(x0)
    grad_mode = "forward" if solver in ("lm", "gn") else "adjoint"
    decorrelate = (solver in ("lm", "gn") and not fresh_noise) if decorrelate is None else bool(decorrelate)

    def values_of(y):
        return _values_of(y, bounded)

    objective = _Objective(tuple(pairs), spp, batches, grad_mode, decorrelate, bounded, float(smoothness),
                           scalar=solver in ("bfgs", "adam"))
    residuals = objective.residuals

    history: list[float] = []
    trajectory: list[np.ndarray] = []
    # the stochastic loop counts steps; optimistix solvers count objective evaluations
    bar = tqdm(total=steps if fresh_noise else None, desc=f"fit ({solver})",
               unit="step" if fresh_noise else "eval",
               disable=not (progress if progress is not None else True), leave=False)

    def record(loss, y):
        values = {n: np.asarray(v) for n, v in values_of(y).items()}
        history.append(float(loss))
        trajectory.append(np.stack([_summary(values[n]) for n in names]))  # y's dicts come back key-sorted
        bar.set_postfix(loss=f"{float(loss):.4g}")
        if callback is not None:
            callback(len(history) - 1, values)
        if not fresh_noise:
            bar.update(1)

    t0 = time.perf_counter()
    solution = None
    adam = optax.chain(optax.adam(learning_rate), _project({n: (_kind(n).lo, _kind(n).hi) for n in names}))
    if fresh_noise:
        @jax.jit
        def step(y, state, seed_):
            # the residuals of step i at seed + i, their gradient by the adjoint at seed + i + 2^30:
            # decorrelated, so the step follows the gradient of the expected image's squared error
            # (the same seed for both would add the gradient of the image variance, a bias)
            values = jax.lax.stop_gradient(values_of(y))
            g_tables = jax.tree_util.tree_map(jnp.zeros_like, scene_tables(scene))
            loss = jnp.float32(0.0)
            for s, img, sw in pairs:
                sv = s.with_params(values)
                r = sw * (render(sv, spp, seed_, batches=batches, progress=False) - img)
                loss = loss + 0.5 * jnp.sum(r**2)
                g = table_vjp(sv, sw * r, spp, seed_ + GRADIENT_SEED_OFFSET, batches=batches, **flags)
                g_tables = jax.tree_util.tree_map(jnp.add, g_tables, g)
            _, pull = jax.vjp(lambda y: scene.param_tables(values_of(y)), y)
            g = pull(tuple(g_tables))[0]
            if smoothness > 0:
                prior = lambda y: 0.5 * smoothness * jnp.sum(smoothness_residuals(values_of(y)) ** 2)
                p_val, p_grad = jax.value_and_grad(prior)(y)
                loss = loss + p_val
                g = jax.tree_util.tree_map(jnp.add, g, p_grad)
            with jax.numpy_dtype_promotion("standard"):  # optax's Adam mixes its int32 step count with floats
                updates, state = adam.update(g, state, y)
            return optax.apply_updates(y, updates), state, loss

        y, state = y0, adam.init(y0)
        for i in range(steps):
            y_prev = y
            y, state, loss = step(y, state, jnp.int32(seed + i))
            record(loss, y_prev)
            bar.update(1)
        n_steps, status = steps, "max_steps (stochastic)"
    else:
        seed_arg = jnp.int32(seed)  # an argument of the compiled solve, not a constant in it
        _RECORDERS.append(record)
        try:
            if solver == "lm":
                sol = optx.least_squares(objective, optx.LevenbergMarquardt(rtol=rtol, atol=atol), y0, seed_arg,
                                         max_steps=steps, throw=False)
            elif solver == "gn":
                sol = optx.least_squares(objective, optx.GaussNewton(rtol=rtol, atol=atol), y0, seed_arg,
                                         max_steps=steps, throw=False)
            elif solver == "bfgs":
                sol = optx.minimise(objective, optx.BFGS(rtol=rtol, atol=atol), y0, seed_arg, max_steps=steps,
                                    throw=False)
            else:
                with jax.numpy_dtype_promotion("standard"):  # optax's Adam mixes its int32 step count with floats
                    sol = optx.minimise(objective, optx.OptaxMinimiser(adam, rtol=rtol, atol=atol), y0, seed_arg,
                                        max_steps=steps, throw=False)
        finally:
            _RECORDERS.pop()
        y = sol.value
        n_steps = int(sol.stats["num_steps"])
        status = _status(sol.result)
        solution = sol
    bar.close()
    fitted = scene.with_params(values_of(y))
    final = float(0.5 * jnp.sum(residuals(y, seed) ** 2))
    fitted_row = np.stack([_summary(np.asarray(values_of(y)[n])) for n in names])
    if not fresh_noise and (not trajectory or not np.array_equal(trajectory[-1], fitted_row)):
        # optimistix's last evaluation can be a trial step it rejected (Levenberg-Marquardt
        # shrinks its trust region and returns the point before): end on the solution
        history.append(final)
        trajectory.append(fitted_row)
    if not uncertainty:
        errors = no_uncertainty("not requested (uncertainty=False)", spp)
    elif fresh_noise:
        errors = no_uncertainty("a fresh-noise fit ends at one noisy iterate of a stochastic loop, whose "
                                "spread the Gauss-Newton covariance of a fixed-seed objective does not give", spp)
    else:
        prior = (lambda v: math.sqrt(smoothness) * smoothness_residuals(v)) if smoothness > 0 else None
        errors = sandwich_stderr(pairs, target_variances, values_of(y), spp=spp, seed=seed, batches=batches,
                                 prior=prior, jacobian_seed=seed + GRADIENT_SEED_OFFSET if decorrelate else seed)
    return FitResult(
        albedo=fitted.albedo_dict(), albedo_table=np.asarray(fitted.albedo), loss=final, history=history,
        trajectory=np.asarray(trajectory).reshape(-1, len(names), 3),
        materials=tuple(n.removesuffix(".albedo") for n in names), status=status, steps=n_steps,
        seconds=time.perf_counter() - t0, solution=solution,
        params={n: np.asarray(v) for n, v in values_of(y).items()}, uncertainty=errors, tolerance=tolerance,
    )


def _status(result) -> str:
    import optimistix as optx

    if result == optx.RESULTS.successful:
        return "successful"
    if result == optx.RESULTS.nonlinear_max_steps_reached:
        return "max_steps_reached"
    return "failed: " + str(optx.RESULTS[result])
