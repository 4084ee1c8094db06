"""Gradients of image losses w.r.t. material albedos, with standard errors.

``render_and_grad(scene, loss, spp, seed)`` renders the image, evaluates ``loss(image)`` and its
cotangent ``d loss / d image``, then runs the path-replay adjoint in independent batches to get
``d loss / d albedo`` ``(M, 3)`` and its standard error. Memory does not grow with spp (batches are
accumulated) nor with path length (path replay). ``grad_seed=None`` replays the primal's own paths
(correlated: the exact derivative of the rendered loss); another seed gives a decorrelated estimate,
which for nonlinear losses removes the correlation between the primal and the adjoint noise.

This module's :func:`render_and_grad` differentiates the albedos; the other parameters of
:meth:`jaxpt.Scene.params` (textures, emission, GGX roughness, media) have their gradients from
:func:`jaxpt.param_gradient_batches`. Geometry, visibility and the camera are not differentiated:
the ray queries run without gradients (as in Mitsuba's ``prb`` without reparameterisation).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from jaxpt.rendering import albedo_gradient_batches, batch_stderr, render
from jaxpt.scene import Scene


class GradResult(NamedTuple):
    """``loss`` (float), ``grad`` and ``stderr`` ``(M, 3)`` (rows = ``scene.material_names``),
    the primal ``image`` ``(H, W, 3)`` and the number of batches."""

    loss: float
    grad: np.ndarray
    stderr: np.ndarray
    image: np.ndarray
    batches: int

    def __repr__(self) -> str:
        """A summary: the loss, the gradient and stderr tables, the image's shape (not its pixels)."""
        def table(x) -> str:
            return np.array2string(np.asarray(x), precision=4, threshold=30, separator=", ").replace("\n", "")

        return (f"GradResult(loss={self.loss:.6g}, batches={self.batches}, grad={table(self.grad)}, "
                f"stderr={table(self.stderr)}, image=<{'x'.join(map(str, np.shape(self.image)))} array>)")

    __str__ = __repr__

    def as_dict(self, names: tuple[str, ...]) -> dict:
        """``{"loss", "grad": {material: [dR, dG, dB]}, "stderr": {material: [...]}}`` (JSON-ready)."""
        return {"loss": float(self.loss),
                "grad": {n: [float(x) for x in self.grad[i]] for i, n in enumerate(names)},
                "stderr": {n: [float(x) for x in self.stderr[i]] for i, n in enumerate(names)}}


def sum_loss(image: jax.Array) -> jax.Array:
    """Sum of all pixel values over the three channels."""
    return jnp.sum(image)


def l2_loss(target: ArrayLike) -> Callable[[jax.Array], jax.Array]:
    """``0.5 * sum (image - target)^2``."""
    target = jnp.asarray(target, jnp.float32)
    return lambda image: 0.5 * jnp.sum((image - target) ** 2)


def render_and_grad(scene: Scene, loss: Callable[[jax.Array], jax.Array] = sum_loss, spp: int = 64,
                    seed: int = 0, *, grad_seed: int | None = None, batches: int | None = None,
                    max_depth: int | None = None, rr_depth: int | None = None, lanes: int | None = None,
                    progress: bool | None = None) -> GradResult:
    """Render, evaluate ``loss(image)`` and estimate ``d loss / d albedo`` with its standard error.

    The standard error is the spread of the per-batch adjoints (the cotangent is held at the full
    image's value). See the module docs for ``grad_seed``.
    """
    image = render(scene, spp, seed, batches=batches, max_depth=max_depth, rr_depth=rr_depth, lanes=lanes,
                   progress=progress)
    value, cotangent = jax.value_and_grad(loss)(image)
    per_batch = albedo_gradient_batches(scene, cotangent, spp, seed if grad_seed is None else grad_seed,
                                        batches=batches, max_depth=max_depth, rr_depth=rr_depth,
                                        lanes=lanes, progress=progress)
    return GradResult(float(value), np.asarray(per_batch.mean(axis=0)), np.asarray(batch_stderr(per_batch)),
                      np.asarray(image), int(per_batch.shape[0]))
