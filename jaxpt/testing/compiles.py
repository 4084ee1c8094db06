"""Counting XLA compiles, for tests that a program is compiled once and then reused.

:func:`compiles` listens to JAX's public monitoring events (``jax.monitoring``): every backend
compile reports its duration under :data:`BACKEND_COMPILE_EVENT` with the program's name, e.g.
``"jit(_call_advance)"``. Counting those is what "this render compiled nothing new" means, without
reading a ``jax.jit`` object's private cache.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

import jax.monitoring

#: The event JAX records once per XLA compile (``jax._src.dispatch.BACKEND_COMPILE_EVENT``).
BACKEND_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


class Compiles(Counter):
    """Programs compiled, by name (a :class:`collections.Counter`), and ``seconds``, the compile
    time they took together."""

    seconds: float = 0.0


@contextmanager
def compiles() -> Iterator[Compiles]:
    """A :class:`Compiles` of the programs XLA compiled inside the ``with`` block, by name without
    ``jit(...)`` (``{"_call_advance": 1, ...}``), with their total compile seconds. A program
    served from JAX's caches does not count. Not thread-safe across concurrent blocks (they would
    share the counts)."""
    seen = Compiles()

    def listen(event: str, duration: float, **kwargs) -> None:
        if event == BACKEND_COMPILE_EVENT:
            name = str(kwargs.get("fun_name", "?"))
            seen[name[4:-1] if name.startswith("jit(") and name.endswith(")") else name] += 1
            seen.seconds += duration

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


__all__ = ["BACKEND_COMPILE_EVENT", "Compiles", "compiles"]
