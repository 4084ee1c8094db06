"""DEVICE: 3-vector helpers over the last axis, written per component, and a guarded division.

XLA:CPU (jax 0.10) turns ``jnp.sum(a * b, axis=-1)`` over a trailing axis of 3 into a separate
reduction kernel (a YNNPACK fusion) that reads and writes its operands once more, where the
per-component form fuses into the surrounding elementwise code: measured on one MIS bounce of
8192 lanes in the Cornell box, the reductions were ~0.3-0.5 ms of ~2 ms.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def dot3(a: Array, b: Array) -> Array:
    """``sum(a * b, axis=-1)`` for (..., 3) operands (broadcasting), shape (...)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def max3(a: Array) -> Array:
    """``max(a, axis=-1)`` for (..., 3), shape (...)."""
    return jnp.maximum(jnp.maximum(a[..., 0], a[..., 1]), a[..., 2])


def safe_div(a: Array, b: Array) -> Array:
    """``a / b`` where ``b != 0``, else 0 (elementwise; the double ``where`` keeps gradients finite)."""
    ok = b != 0.0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)
