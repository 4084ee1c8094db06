"""Warnings about input that is valid but probably not what was meant.

:class:`JaxptWarning` is the category of every warning jaxpt issues (dropped zero-area triangles,
a scene that can only render black ...); the message names the file, like the errors do. The
command line prints them as ``jaxpt COMMAND: warning: MESSAGE``; from Python they point at the
caller's line outside jaxpt. Silence them with
``warnings.filterwarnings("ignore", category=JaxptWarning)``.
"""

from __future__ import annotations

import sys
import warnings

__all__ = ["JaxptWarning", "warn"]


class JaxptWarning(UserWarning):
    """Valid but suspicious input (see the module docstring)."""


#: frames of these packages are skipped to find the caller (equinox wraps Module methods)
_INTERNAL = ("jaxpt", "equinox", "jax", "jaxtyping", "beartype")  # and runtime type checkers' wrappers


def warn(message: str) -> None:
    """Issue a :class:`JaxptWarning` attributed to the first caller outside jaxpt (and the
    equinox/jax frames between, and those of a runtime type checker wrapping jaxpt's functions),
    so Python shows the user's line, not one of jaxpt's."""
    level, frame = 2, sys._getframe(1)
    while frame is not None and str(frame.f_globals.get("__name__", "")).split(".")[0] in _INTERNAL:
        frame = frame.f_back
        level += 1
    warnings.warn(message, JaxptWarning, stacklevel=level)
