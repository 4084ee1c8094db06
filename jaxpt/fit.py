"""Inverse rendering: fit material albedos to target images with optimistix.

The parameters are the logits of the chosen materials' albedos (``albedo = sigmoid(y)``, so albedos
stay in (0, 1)); materials not named keep their scene values. The objective is
``0.5 * sum_t sum_pixels w_t (render_t - target_t)^2`` over one or more targets, each optionally seen
by its own camera and weighted per pixel (default ``w = 1``; e.g. 0 on pixels that see an emitter
directly, whose box-filter noise does not depend on the albedos but dominates the residual). Solvers:

* ``"lm"`` (Levenberg-Marquardt) and ``"gn"`` (Gauss-Newton): ``optimistix.least_squares`` with a
  forward-mode Jacobian (the renderer in ``grad_mode="forward"``); few parameters.
* ``"bfgs"``: ``optimistix.minimise`` with BFGS; ``"adam"``: ``optimistix.OptaxMinimiser(optax.adam)``;
  both reverse mode through the path-replay adjoint (``grad_mode="adjoint"``); many parameters.

``fresh_noise=False`` (default) renders every evaluation with the same seed: a deterministic objective,
as LM, GN and BFGS need. ``fresh_noise=True`` (only for ``"adam"``) draws new samples at every step:
stochastic gradient descent on the expected loss; it runs an optax loop with a new seed per step
(the primal and the gradient of a step then share that seed).

Each solve is traced and compiled once (no retracing per step); a progress bar shows the loss.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxpt.camera import Camera
from jaxpt.errors import FitError
from jaxpt.render import render
from jaxpt.scene import Scene

SOLVERS = ("lm", "gn", "bfgs", "adam")


@dataclass
class Target:
    """A target image ``(H, W, 3)`` linear RGB, seen by ``camera`` (default: the scene's), with
    optional per-pixel weights ``(H, W)`` or ``(H, W, 3)`` >= 0 on its squared residuals."""

    image: Any
    camera: Camera | None = None
    weights: Any = None


@dataclass(repr=False)
class FitResult:
    """Fitted albedos (per material name and as the full ``(M, 3)`` table), the final loss,
    the loss at every objective evaluation (``history``), the albedos after every step of the
    optax loop or at the evaluations (``trajectory``, (n, k, 3) for the k fitted materials),
    the optimistix solution (``None`` for the stochastic loop), its status, the step count, seconds."""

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

    def __repr__(self) -> str:
        """A summary: status, steps, loss, the fitted albedos (not the optimistix solution)."""
        fitted = ", ".join(f"{m!r}: [{', '.join(f'{x:.4f}' for x in self.albedo[m])}]"
                           for m in self.materials if m in self.albedo)
        others = len(self.albedo) - len(self.materials)
        return (f"FitResult(status={self.status!r}, steps={self.steps}, loss={self.loss:.6g}, "
                f"albedo={{{fitted}}}" + (f" (+{others} unfitted)" if others > 0 else "")
                + f", evaluations={len(self.history)}, seconds={self.seconds:.1f})")

    __str__ = __repr__


def _logit(x):
    x = jnp.clip(x, 1e-4, 1 - 1e-4)
    return jnp.log(x) - jnp.log1p(-x)


def _check_targets(scene: Scene, targets: Sequence) -> list[tuple[Scene, jax.Array, jax.Array]]:
    if not targets:
        raise FitError("fit: no target images given")
    out = []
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
    return out


def fit(scene: Scene, targets: Sequence, materials: Sequence[str], *, solver: str = "lm",
        spp: int = 16, seed: int = 0, steps: int = 50, start: Any = None, fresh_noise: bool = False,
        learning_rate: float = 0.05, rtol: float = 1e-4, atol: float = 1e-6, batches: int = 1,
        progress: bool | None = None) -> FitResult:
    """Fit the albedos of ``materials`` so that renders of ``scene`` match ``targets``.

    ``targets``: images ``(H, W, 3)`` or :class:`Target` (image + camera). ``start``: initial albedo,
    a scalar / (3,) / (k, 3) for the k materials (default: their scene values). ``spp`` samples per
    pixel per objective evaluation, ``steps`` the most solver steps. Returns a :class:`FitResult`.
    """
    import optax
    import optimistix as optx
    from tqdm.auto import tqdm

    if solver not in SOLVERS:
        raise FitError(f"fit: unknown solver {solver!r}; choose from {', '.join(SOLVERS)}")
    if not materials:
        raise FitError("fit: no materials to fit")
    idx = []
    for name in materials:
        if name not in scene.material_names:
            raise FitError(f"fit: unknown material {name!r}; the scene has {', '.join(scene.material_names)}")
        idx.append(scene.material_names.index(name))
        if scene.textures and scene.textures[idx[-1]] is not None:
            raise FitError(f"fit: material {name!r} has an albedo texture; jaxpt.fit fits constant albedos "
                           "only (for textures use jaxpt.param_gradient_batches or jax.grad of jaxpt.render "
                           "w.r.t. scene.params() with an optimiser of your choice)")
    if len(set(idx)) != len(idx):
        raise FitError("fit: a material is named twice")
    if fresh_noise and solver != "adam":
        raise FitError("fit: fresh_noise needs a stochastic first-order solver (adam); lm, gn and bfgs "
                       "need a deterministic objective")
    pairs = _check_targets(scene, targets)
    idx_arr = jnp.asarray(idx)
    k = len(idx)
    a0 = scene.albedo[idx_arr] if start is None else jnp.broadcast_to(jnp.asarray(start, jnp.float32), (k, 3))
    if not bool(jnp.all((a0 > 0) & (a0 < 1))):
        raise FitError("fit: start albedos must lie strictly inside (0, 1)")
    y0 = _logit(a0)
    grad_mode = "forward" if solver in ("lm", "gn") else "adjoint"

    def albedo_of(y):
        return scene.albedo.at[idx_arr].set(jax.nn.sigmoid(y))

    def residuals(y, seed_):
        table = albedo_of(y)
        res = [sw * (render(s.with_albedo(table), spp, seed_, batches=batches, grad_mode=grad_mode,
                            progress=False) - img) for s, img, sw in pairs]
        return jnp.concatenate([r.ravel() for r in res])

    history: list[float] = []
    trajectory: list[np.ndarray] = []
    # the stochastic loop counts steps; optimistix solvers count objective evaluations
    bar = tqdm(total=steps if fresh_noise else None, desc=f"fit ({solver})",
               unit="step" if fresh_noise else "eval",
               disable=not (progress if progress is not None else True), leave=False)

    def record(loss, y):
        history.append(float(loss))
        trajectory.append(np.asarray(jax.nn.sigmoid(y)))
        bar.set_postfix(loss=f"{float(loss):.4g}")
        if not fresh_noise:
            bar.update(1)

    t0 = time.perf_counter()
    solution = None
    if fresh_noise:
        opt = optax.adam(learning_rate)

        @jax.jit
        def step(y, state, seed_):
            loss, g = jax.value_and_grad(lambda y: 0.5 * jnp.sum(residuals(y, seed_) ** 2))(y)
            updates, state = opt.update(g, state, y)
            return optax.apply_updates(y, updates), state, loss

        y, state = y0, opt.init(y0)
        for i in range(steps):
            y_prev = y
            y, state, loss = step(y, state, jnp.int32(seed + i))
            record(loss, y_prev)
            bar.update(1)
        n_steps, status = steps, "max_steps (stochastic)"
    else:
        def objective_lsq(y, _):
            r = residuals(y, seed)
            jax.debug.callback(record, 0.5 * jnp.sum(jax.lax.stop_gradient(r) ** 2), jax.lax.stop_gradient(y))
            return r

        def objective_scalar(y, _):
            r = residuals(y, seed)
            loss = 0.5 * jnp.sum(r**2)
            jax.debug.callback(record, jax.lax.stop_gradient(loss), jax.lax.stop_gradient(y))
            return loss

        if solver == "lm":
            sol = optx.least_squares(objective_lsq, optx.LevenbergMarquardt(rtol=rtol, atol=atol), y0,
                                     max_steps=steps, throw=False)
        elif solver == "gn":
            sol = optx.least_squares(objective_lsq, optx.GaussNewton(rtol=rtol, atol=atol), y0,
                                     max_steps=steps, throw=False)
        elif solver == "bfgs":
            sol = optx.minimise(objective_scalar, optx.BFGS(rtol=rtol, atol=atol), y0, max_steps=steps,
                                throw=False)
        else:
            sol = optx.minimise(objective_scalar, optx.OptaxMinimiser(optax.adam(learning_rate), rtol=rtol,
                                                                      atol=atol),
                                y0, max_steps=steps, throw=False)
        y = sol.value
        n_steps = int(sol.stats["num_steps"])
        status = _status(sol.result)
        solution = sol
    bar.close()
    table = np.asarray(albedo_of(y))
    final = float(0.5 * jnp.sum(residuals(y, seed) ** 2))
    return FitResult(
        albedo={n: table[i].tolist() for i, n in enumerate(scene.material_names)},
        albedo_table=table, loss=final, history=history,
        trajectory=np.asarray(trajectory).reshape(-1, k, 3), materials=tuple(materials),
        status=status, steps=n_steps, seconds=time.perf_counter() - t0, solution=solution,
    )


def _status(result) -> str:
    import optimistix as optx

    if result == optx.RESULTS.successful:
        return "successful"
    if result == optx.RESULTS.nonlinear_max_steps_reached:
        return "max_steps_reached"
    return "failed: " + str(optx.RESULTS[result])


def plot_fit(result: FitResult, targets: Sequence, start_images: Sequence, fit_images: Sequence,
             path, true_albedo: dict[str, Sequence[float]] | None = None) -> None:
    """Save a figure: loss curve, albedo trajectories (with true values if known), and per target
    the target / start / fit / |fit - target| images (sRGB previews)."""
    from matplotlib.figure import Figure

    from jaxpt.io import srgb_encode

    n = len(targets)
    fig = Figure(figsize=(13, 3.2 * (n + 1)))
    ax = fig.add_subplot(n + 1, 2, 1)
    ax.semilogy(np.maximum(result.history, 1e-30))
    ax.set_xlabel("objective evaluation")
    ax.set_ylabel("loss")
    ax.set_title(f"loss ({result.status}, {result.steps} steps)")
    ax = fig.add_subplot(n + 1, 2, 2)
    colors = ("tab:red", "tab:green", "tab:blue")
    for j, name in enumerate(result.materials):
        for c in range(3):
            style = ("-", "--", ":")[j % 3]
            ax.plot(result.trajectory[:, j, c], style, color=colors[c], label=f"{name} {'RGB'[c]}")
            if true_albedo and name in true_albedo:
                ax.axhline(true_albedo[name][c], color=colors[c], lw=0.6, ls=style, alpha=0.6)
    ax.set_ylim(0, 1)
    ax.set_xlabel("objective evaluation")
    ax.set_title("albedo (thin lines: true values)")
    ax.legend(fontsize=6, ncol=3)
    for i in range(n):
        tgt = np.asarray(targets[i].image if isinstance(targets[i], Target) else targets[i])
        panels = [("target", tgt), ("start", start_images[i]), ("fit", fit_images[i])]
        for j, (title, img) in enumerate(panels):
            a = fig.add_subplot(n + 1, 4, 4 * (i + 1) + j + 1)
            a.imshow(srgb_encode(np.asarray(img)))
            a.set_title(title)
            a.axis("off")
        a = fig.add_subplot(n + 1, 4, 4 * (i + 1) + 4)
        im = a.imshow(np.abs(np.asarray(fit_images[i]) - tgt).mean(-1), cmap="magma")
        a.set_title("|fit - target| (mean RGB)")
        a.axis("off")
        fig.colorbar(im, ax=a, fraction=0.046)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
