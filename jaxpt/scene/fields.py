"""Reading the fields of a scene dictionary, with one-line errors that name the file and the field.

Every reader takes ``src`` (the file, for messages) and ``path`` (the field, e.g. ``meshes[2].emission``)
and raises :class:`jaxpt.SceneError` as ``"<src>: <path>: <what is wrong>"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from jaxpt.errors import RenderSettingsError, SceneError, check_keys
from jaxpt.options import RenderOptions


def field_path(src: str, path: str) -> str:
    """``"<src>: <path>"``, the prefix of every message."""
    return f"{src}: {path}"


def read_vector(value: Any, n: int, src: str, path: str, *, lo: float | None = None,
                hi: float | None = None) -> list[float]:
    """``n`` finite numbers (a list or tuple; bools refused), each within ``[lo, hi]`` where given."""
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise SceneError(f"{field_path(src, path)}: expected a list of {n} numbers, got {value!r}")
    out = []
    for i, x in enumerate(value):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise SceneError(f"{field_path(src, path)}[{i}]: expected a number, got {x!r}")
        x = float(x)
        if not math.isfinite(x):
            raise SceneError(f"{field_path(src, path)}[{i}]: must be finite, got {x}")
        if lo is not None and x < lo:
            raise SceneError(f"{field_path(src, path)}[{i}]: must be >= {lo}, got {x}")
        if hi is not None and x > hi:
            raise SceneError(f"{field_path(src, path)}[{i}]: must be <= {hi}, got {x}")
        out.append(x)
    return out


def read_number(value: Any, src: str, path: str) -> float:
    """One finite number (a bool is not one)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{field_path(src, path)}: expected a finite number, got {value!r}")
    return float(value)


def read_integer(value: Any, src: str, path: str) -> int:
    """One integer (``2.0`` passes, ``2.5`` and bools do not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
        raise SceneError(f"{field_path(src, path)}: expected an integer, got {value!r}")
    return int(value)


def check_fields(obj: Any, allowed: set[str], src: str, path: str, required: tuple[str, ...] = ()) -> None:
    """``obj`` is an object with no key outside ``allowed`` and every key of ``required``
    (:func:`jaxpt.errors.check_keys`)."""
    check_keys(obj, allowed, field_path(src, path), required)



def format_vector(v) -> str:
    """A vector for a message: ``[1, 0.5, 2]`` (4 significant digits)."""
    return "[" + ", ".join(f"{float(x):.4g}" for x in v) + "]"

def checked_options(src: str, make: Callable[[], RenderOptions]) -> RenderOptions:
    """``make()``, a :class:`RenderOptions` (validated when made), with its
    :class:`RenderSettingsError` raised as :class:`SceneError` naming ``src`` and the
    ``integrator`` key of the scene format, e.g. ``scene.json: integrator.max_depth: ...``."""
    try:
        return make()
    except RenderSettingsError as exc:
        msg = str(exc)
        if msg.startswith("accel:"):  # the scene file's top-level "accel"
            raise SceneError(f"{src}: {msg}") from None
        key = "type" + msg[len("integrator"):] if msg.startswith("integrator:") else msg
        raise SceneError(f"{src}: integrator.{key}") from None

