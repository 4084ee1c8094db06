"""Exceptions raised for bad user input."""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np


class SceneError(ValueError):
    """A scene file, mesh or scene value is invalid.

    The message names the file and the offending field, e.g.
    ``scene.json: materials.red.albedo[1]: must be finite, got nan``.
    """


class RenderSettingsError(ValueError):
    """Render settings (spp, batches, depth, resolution ...) are invalid."""


class FitError(ValueError):
    """Fit inputs (targets, materials, solver) are invalid."""


class TraversalBoundError(RuntimeError):
    """A render produced NaN samples: a ray was stopped by the traversal's iteration bound
    (``Accel.max_steps``, which holds by construction, so this is a bug to report with the
    scene), or a value overflowed. Raised instead of returning a silently wrong image."""



def check_keys(obj: Any, allowed: set[str], where: str, required: tuple[str, ...] = ()) -> None:
    """Raise :class:`SceneError` prefixed with ``where`` unless ``obj`` is a dict whose keys are in
    ``allowed`` and include ``required``."""
    if not isinstance(obj, dict):
        raise SceneError(f"{where}: expected an object, got {type(obj).__name__}")
    unknown = sorted(set(obj) - allowed)
    if unknown:
        raise SceneError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; "
                         f"allowed: {', '.join(sorted(allowed))}")
    for key in required:
        if key not in obj:
            raise SceneError(f"{where}: missing required key {key!r}")


def is_number(x: Any) -> bool:
    """Whether ``x`` is a finite real number: a Python or NumPy scalar, or a concrete 0-d NumPy
    or JAX array (not a bool, not a traced value)."""
    if not isinstance(x, numbers.Real) and getattr(x, "shape", None) == () and hasattr(x, "dtype"):
        try:
            x = np.asarray(x).item()
        except TypeError:  # a tracer: no concrete value
            return False
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_)) and math.isfinite(x)
