"""XLA compile options per program: :func:`scene_jit`, a ``jax.jit`` that picks them from the scene.

The path-tracing programs of brute-force scenes (at most ``BRUTEFORCE_MAX_TRIANGLES``
triangles: the Cornell box, analytic test scenes, media and textures in a box) are compiled
with XLA:CPU's loop emitters instead of its fusion emitters (:data:`LEAN_CPU_OPTIONS`). Measured
on this project's scenes (XLA:CPU, jax 0.10, 2 cores, alternating fresh processes): their
compile time falls by 25-45 % (Cornell box render + gradient programs 7.7-9.1 s -> 4.7-5.9 s;
textured box 3.3-3.5 -> 2.0-2.1 s for a render, 5.6-5.8 -> 3.9-4.0 s for a gradient; media box
5.6-5.9 -> 3.5-3.6 s) at the same samples/s (textured box at 512 spp 0.78-0.83 s against
0.83-0.86 s; media box faster, 0.47-0.56 against 0.40-0.41 s). Grid scenes keep the defaults:
there the traversal's gathers ran 2-3x slower with the loop emitters and compiled no faster.

The images are the same samples either way; both codegens gave the Cornell box's image and
albedo gradient bit for bit, the media box to float rounding (2.5e-7 of 20). A function of
:func:`scene_jit` called inside another ``jax.jit`` (where XLA allows compile options only on the
outermost program) runs with the outer program's options, XLA's defaults unless the caller set
others. Other backends always get the defaults.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

#: The compile options of the brute-force scenes' programs on XLA:CPU.
LEAN_CPU_OPTIONS: dict[str, Any] = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def lean_options_supported() -> bool:
    """Whether the default backend is XLA:CPU and accepts :data:`LEAN_CPU_OPTIONS` (checked once
    by compiling a one-op program; another jaxlib may not know the option)."""
    if jax.default_backend() != "cpu":
        return False
    try:
        jax.jit(lambda x: x + 1, compiler_options=LEAN_CPU_OPTIONS).lower(jnp.float32(0)).compile()
    except (jax.errors.JaxRuntimeError, ValueError, TypeError):  # e.g. a jaxlib without the option
        return False
    return True


def uses_lean_options(scene: Any) -> bool:
    """Whether :func:`scene_jit` compiles the programs of ``scene`` with :data:`LEAN_CPU_OPTIONS`."""
    return scene.accel.kind == "bruteforce" and lean_options_supported()


def _nested_jit_error(err: ValueError) -> bool:
    return "compiler_options" in str(err)


def scene_jit(fun: Callable | None = None, **jit_kwargs: Any) -> Callable:
    """``jax.jit(fun, **jit_kwargs)`` for a function whose first argument is a
    :class:`jaxpt.Scene`: two jitted versions, with and without :data:`LEAN_CPU_OPTIONS`, and
    each call takes the one :func:`uses_lean_options` picks for its scene. Staged into another
    ``jax.jit`` (where XLA refuses compile options) a lean call is made again without them.
    The wrapper has ``plain`` and ``lean`` (the two ``jax.jit`` objects) and ``_cache_size()``
    (their compiled programs together). Usable as ``@scene_jit`` or ``@scene_jit(...)``."""
    if fun is None:
        return functools.partial(scene_jit, **jit_kwargs)
    plain = jax.jit(fun, **jit_kwargs)
    lean = jax.jit(fun, compiler_options=LEAN_CPU_OPTIONS, **jit_kwargs)

    @functools.wraps(fun)
    def call(scene, *args, **kwargs):
        if uses_lean_options(scene):
            try:
                return lean(scene, *args, **kwargs)
            except ValueError as err:  # inside another jax.jit: its options rule
                if not _nested_jit_error(err):
                    raise
        return plain(scene, *args, **kwargs)

    call.plain, call.lean = plain, lean  # type: ignore[attr-defined]
    call._cache_size = lambda: plain._cache_size() + lean._cache_size()  # type: ignore[attr-defined]
    return call


__all__ = ["LEAN_CPU_OPTIONS", "lean_options_supported", "scene_jit", "uses_lean_options"]
