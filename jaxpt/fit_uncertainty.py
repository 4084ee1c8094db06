"""Standard errors of fitted parameters: the Gauss-Newton (sandwich) covariance at the solution.

A least-squares fit minimises ``0.5 sum_p w_p (I_p(x) - T_p)^2`` over the parameters ``x``, where
``I(x)`` is a Monte Carlo render at a fixed seed and ``T`` the target. Both carry noise: the
target's own (its per-pixel standard error ``s_T``, when the target is an estimate) and the fit's
renders' (a fixed realisation at the fit's ``spp``; per-pixel variance ``sigma^2 / spp``, with
``sigma^2`` the variance of one path sample). Linearising the residuals at the solution ``x*``
with the Jacobian ``J = d(sqrt(w) I)/dx`` gives the covariance of ``x*`` about the parameters that
the expected render would fit:

    A = J^T J                     (plus the smoothness prior's J_s^T J_s, which has no noise)
    B = J^T diag(w (sigma^2 / spp + s_T^2)) J
    cov = A^-1 B A^-1

The standard errors are ``sqrt(diag(cov))`` in the parameters' own units (an albedo, a
radiance, a roughness), not in the solvers' logits. They are first order: right when the
residuals are near-linear over a few standard errors (albedos, emission, roughness away from its
floor), and they state the noise of the estimate, not a model error (a parameter the images do
not constrain gets ``inf``). ``sigma^2`` is measured by a render of 16 independent batches of the
fit's spp at the solution, at a seed apart from the fit's; the Jacobian is forward mode at the
seed the fit took its derivatives at (``jacobian_seed``: with :func:`jaxpt.fit`'s ``decorrelate``,
independent of the samples of the residuals' values).

Because the two noise terms are kept apart, the spp that would bring every standard error under
a tolerance follows: the render term scales as ``1 / spp``, the target's does not.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

#: Fits with more unknowns than this (scalars: a texture has 3 per texel) get no standard
#: errors: the dense Jacobian and its K x K normal matrix would cost more than the fit.
MAX_UNKNOWNS = 48
#: Independent batches of the fit's spp rendered at the solution to measure the render noise.
NOISE_BATCHES = 16
#: The noise render's seed is the fit's seed plus this (independent of the fit's samples).
NOISE_SEED_OFFSET = 1 << 29

METHOD = ("Gauss-Newton (sandwich) covariance at the solution, propagating the target's per-pixel "
          "standard errors and the fit's own Monte Carlo noise")


@dataclass(frozen=True)
class FitUncertainty:
    """Standard errors of a fit. ``stderr``: parameter name -> array of the parameter's shape
    (``None`` where none were computed, with ``note`` saying why); ``render_stderr`` and
    ``target_stderr``: the parts due to the fit's renders and to the target (``stderr^2`` is
    their sum of squares); ``spp``: the fit's spp; ``note``: how they were computed."""

    stderr: dict[str, np.ndarray] | None
    render_stderr: dict[str, np.ndarray] | None
    target_stderr: dict[str, np.ndarray] | None
    spp: int
    note: str

    def largest(self) -> float:
        """The largest standard error over all fitted values (``nan`` if none)."""
        if not self.stderr:
            return math.nan
        return float(max(np.max(v) for v in self.stderr.values()))

    def spp_for(self, tolerance: float) -> int | None:
        """The least spp at which every standard error is at most ``tolerance`` (the render part
        shrinks as ``1 / sqrt(spp)``); ``None`` where the target's own noise alone exceeds it."""
        if not self.stderr:
            return None
        need = self.spp
        for name, render in self.render_stderr.items():
            target = self.target_stderr[name]
            room = tolerance**2 - np.square(target)
            if np.any(room <= 0):
                return None
            need = max(need, math.ceil(self.spp * float(np.max(np.square(render) / room))))
        return need

    def verdict(self, tolerance: float | None) -> str:
        """One line: the largest standard error against ``tolerance``, and what would meet it."""
        if self.stderr is None:
            return f"no standard errors: {self.note}"
        big = self.largest()
        if tolerance is None or big <= tolerance:
            tail = "" if tolerance is None else f" (within the tolerance {tolerance:g})"
            return f"largest standard error {big:.3g}{tail}"
        need = self.spp_for(tolerance)
        fix = (f"about {need} spp (now {self.spp}) would bring them under it" if need is not None else
               "the target's own noise alone exceeds it: a less noisy target is needed")
        return f"error bars too wide: largest standard error {big:.3g} > tolerance {tolerance:g}; {fix}"


def none(reason: str, spp: int) -> FitUncertainty:
    """A :class:`FitUncertainty` without standard errors, saying why."""
    return FitUncertainty(None, None, None, spp, reason)


def format_with_error(value: float, stderr: float | None) -> str:
    """``value +- stderr`` (4 decimals), or the value alone where there is no standard error."""
    return f"{value:.4f}" if stderr is None else f"{value:.4f} +- {stderr:.4f}"


def sandwich_stderr(pairs: list, target_variances: list, values: dict[str, jax.Array], *, spp: int, seed: int,
                    batches: int, prior: Callable[[dict[str, jax.Array]], jax.Array] | None = None,
                    jacobian_seed: int | None = None) -> FitUncertainty:
    """The standard errors (module docs) of the fitted ``values`` (name -> array, value units).

    ``pairs``: ``(scene with the target's camera, target image, sqrt(weights))`` per target, as the
    fit uses them; ``target_variances``: per target an ``(H, W, 3)`` variance of the target (its
    stderr squared) or ``None`` (exact); ``spp``, ``seed``, ``batches``: the fit's render settings;
    ``prior``: the noise-free residuals of a prior (the fit's smoothness term), or ``None``."""
    from jaxpt.rendering import render

    names = tuple(values)
    shapes = {n: np.shape(values[n]) for n in names}
    sizes = [int(np.prod(shapes[n])) for n in names]
    offsets = np.cumsum(sizes)[:-1]
    k = sum(sizes)
    if k > MAX_UNKNOWNS:
        return none(f"{k} unknowns (textures) exceed the {MAX_UNKNOWNS} for which the dense Jacobian is "
                    "computed", spp)
    x0 = jnp.concatenate([jnp.ravel(values[n]).astype(jnp.float32) for n in names])

    def by_name(flat, split=np.split):
        """A flat vector (K,) back to name -> array of each parameter's shape."""
        return {n: p.reshape(shapes[n]) for n, p in zip(names, split(flat, offsets))}

    def unflatten(x):
        return by_name(x, jnp.split)

    a = np.zeros((k, k))
    b_render = np.zeros((k, k))
    b_target = np.zeros((k, k))
    j_seed = seed if jacobian_seed is None else jacobian_seed
    for (s, _, sw), t_var in zip(pairs, target_variances):
        model = lambda x, s=s, sw=sw: (sw * render(s.with_params(unflatten(x)), spp, j_seed, batches=batches,
                                                   grad_mode="forward", progress=False)).ravel()
        jac = np.asarray(jax.jacfwd(model)(x0), np.float64)  # (P, K) of the weighted residuals
        fitted = s.with_params(unflatten(x0))
        noise = render(fitted, NOISE_BATCHES * spp, seed + NOISE_SEED_OFFSET, batches=NOISE_BATCHES,
                       return_stderr=True, progress=False)
        # stderr of a 16 x spp mean, squared and times 16: the variance of one spp-sample render
        var_render = (NOISE_BATCHES * np.square(np.asarray(noise.stderr, np.float64))).ravel()
        w = np.square(np.asarray(sw, np.float64)).ravel()
        a += jac.T @ jac
        b_render += jac.T @ ((w * var_render)[:, None] * jac)
        if t_var is not None:
            b_target += jac.T @ ((w * np.asarray(t_var, np.float64).ravel())[:, None] * jac)
    if prior is not None:
        js = np.asarray(jax.jacfwd(lambda x: prior(unflatten(x)))(x0))
        a += js.T @ js
    unconstrained = np.diag(a) <= 1e-12 * max(float(np.max(np.diag(a))), 1e-30)
    a_inv = np.linalg.pinv(a)
    parts = {}
    for label, b in (("render", b_render), ("target", b_target)):
        var = np.maximum(np.diag(a_inv @ b @ a_inv), 0.0)
        var[unconstrained] = np.inf
        parts[label] = np.sqrt(var)
    total = np.sqrt(np.square(parts["render"]) + np.square(parts["target"]))

    exact = all(v is None for v in target_variances)
    note = (f"{METHOD} (spp {spp}, render noise from {NOISE_BATCHES} batches at the solution"
            + ("; the targets were given without standard errors and count as exact)" if exact else ")"))
    return FitUncertainty(by_name(total), by_name(parts["render"]), by_name(parts["target"]), spp, note)
