"""Compile options per program (`jaxpt.compile_options`): which scenes get the lean XLA:CPU
codegen, that it changes no bits on the Cornell box, and that a lean function staged inside
another ``jax.jit`` falls back to the defaults instead of failing."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.accel import available_accels
from jaxpt.compile_options import lean_options_supported, scene_jit, uses_lean_options
from jaxpt.rendering import core
from jaxpt.sampling import seed_key
from jaxpt.testing.compiles import compiles

CORNELL = Path(__file__).resolve().parents[1] / "data" / "cornell"


def test_brute_force_scenes_are_lean_and_grid_scenes_are_not(cornell):
    """Backends whose queries are small fused loops or one native call get the lean codegen; the
    grid's traversal (2-3x slower with it) keeps XLA's defaults."""
    assert jax.default_backend() != "cpu" or lean_options_supported()  # this jaxlib knows the option
    assert uses_lean_options(cornell.with_settings(accel="bruteforce")) == lean_options_supported()
    for kind in available_accels():
        assert uses_lean_options(cornell.with_settings(accel=kind)) == (kind != "grid" and lean_options_supported())
    grid = jaxpt.load_scene(CORNELL / "scene.json", accel_kind="grid")
    assert not uses_lean_options(grid)
    assert core.group_images.for_scene(grid) is core.group_images.plain
    assert core.group_images.for_scene(cornell) is (core.group_images.lean if lean_options_supported()
                                                    else core.group_images.plain)


def test_lean_program_gives_the_same_bits_and_the_driver_runs_it(cornell):
    scene = cornell.with_settings(width=6, height=5, max_depth=11)  # a depth no other test compiles
    plan = core.plan_render(scene, 4, batches=2)
    args = (scene, seed_key(3), jnp.int32(0), plan.work, "adjoint", 64)
    lean = np.asarray(core.group_images.lean(*args))
    plain = np.asarray(core.group_images.plain(*args))
    assert lean.shape == (2, 5, 6, 3) and np.all(np.isfinite(lean)) and lean.max() > 0
    assert np.array_equal(lean, plain)

    with compiles() as seen:
        driven = np.asarray(jaxpt.render_batches(scene, 4, 3, batches=2, progress=False))
    assert seen["_call_advance_lean"] == 1 and "_call_advance" not in seen, seen  # the host driver ran the lean one
    assert np.array_equal(driven, plain)

    # staged into the caller's jax.jit (XLA refuses inner compile options) the defaults are used:
    # with the scene traced, and with it closed over as a constant (the lean call is refused)
    def images(s):
        return core.group_images(s, seed_key(3), jnp.int32(0), plan.work, "adjoint", 64)

    assert np.array_equal(np.asarray(jax.jit(images)(scene)), plain)
    assert np.array_equal(np.asarray(jax.jit(lambda: images(scene))()), plain)


def test_scene_jit_passes_other_errors_through(cornell):
    @scene_jit
    def bad(scene, x):
        raise ValueError("not about compile options")

    with pytest.raises(ValueError, match="not about compile options"):
        bad(cornell, 1.0)
