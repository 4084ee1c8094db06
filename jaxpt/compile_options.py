"""XLA compile options per program: :func:`scene_jit`, a ``jax.jit`` that picks them from the scene.

The host driver's programs (render, gradient, photon-mapping iteration) of scenes whose ray queries
are small fused loops or a native call (:attr:`jaxpt.accel.Accel.lean_codegen`: the brute-force and
Embree backends) are compiled with XLA:CPU's loop emitters instead of its fusion emitters
(:data:`LEAN_CPU_OPTIONS`): that cuts their compile time by a quarter to a half at the same
samples/s; the grid's traversal, whose gathers ran 2-3x slower with the loop emitters, keeps XLA's
defaults (measurements: ``docs/benchmarks.md``, "Compile options").

The images are the same samples either way; both codegens gave the Cornell box's image and
albedo gradient bit for bit, the media box to float rounding (2.5e-7 of 20). JAX accepts compile
options only on an outermost program, so only calls on concrete arrays (the host driver's, an
eager ``group_images``) are lean. A call with traced arguments (inside ``jax.jit``, ``jax.grad``,
``jax.jvp``, ``jax.vmap``) takes the defaults: under reverse-mode autodiff a lean program would
be refused only after its primal part had been compiled and run. Other backends always get the
defaults.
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
    return scene.accel.lean_codegen and lean_options_supported()


def _nested_jit_error(err: ValueError) -> bool:
    return "compiler_options" in str(err)


def holds_tracers(tree: Any) -> bool:
    """Whether a leaf of ``tree`` is a JAX tracer (the call is inside ``jax.jit``, ``grad``,
    ``jvp`` or ``vmap``)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(tree))


def scene_jit(fun: Callable | None = None, **jit_kwargs: Any) -> Callable:
    """``jax.jit(fun, **jit_kwargs)`` for a function whose first argument is a
    :class:`jaxpt.Scene`: two jitted versions, with and without :data:`LEAN_CPU_OPTIONS`, and
    each call on concrete arguments takes the one :func:`uses_lean_options` picks for its scene;
    calls with traced arguments take the defaults, and so does a lean call that turns out to be
    staged into another ``jax.jit`` (a scene closed over as a constant there).
    The wrapper has ``plain`` and ``lean`` (the two ``jax.jit`` objects), ``for_scene(scene)``
    (the one a call on concrete arguments takes, e.g. to ``.lower(...).compile()`` it); the lean
    program is named ``<fun>_lean`` (what XLA's compile log and :func:`jaxpt.testing.compiles.compiles`
    see). Usable as ``@scene_jit`` or ``@scene_jit(...)``."""
    if fun is None:
        return functools.partial(scene_jit, **jit_kwargs)
    plain = jax.jit(fun, **jit_kwargs)

    @functools.wraps(fun)
    def lean_fun(*args, **kwargs):
        return fun(*args, **kwargs)

    lean_fun.__name__ = lean_fun.__qualname__ = f"{fun.__name__}_lean"  # its compiles are told apart
    lean = jax.jit(lean_fun, compiler_options=LEAN_CPU_OPTIONS, **jit_kwargs)

    @functools.wraps(fun)
    def call(scene, *args, **kwargs):
        if uses_lean_options(scene) and not holds_tracers((scene, args, kwargs)):
            try:
                return lean(scene, *args, **kwargs)
            except ValueError as err:  # staged into another jax.jit after all: its options rule
                if not _nested_jit_error(err):
                    raise
        return plain(scene, *args, **kwargs)

    call.plain, call.lean = plain, lean  # type: ignore[attr-defined]
    call.for_scene = lambda scene: lean if uses_lean_options(scene) else plain  # type: ignore[attr-defined]
    return call


__all__ = ["LEAN_CPU_OPTIONS", "holds_tracers", "lean_options_supported", "scene_jit", "uses_lean_options"]
