"""Shared fixtures: the bundled Cornell box and its independent reference render."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

# The CLI turns on JAX's persistent compilation cache for the whole process (a global config);
# tests that call `jaxpt.cli.main` would then make every later compile of the session write to
# ~/.cache (and one full run aborted inside jax's cache write). Tests stay hermetic without it.
os.environ.setdefault("JAXPT_CACHE_DIR", "off")

# Strict promotion, as equinox's tests run: an int32 array meeting a float32 one, or arrays of
# different ranks broadcast against each other, raise instead of promoting silently (Python
# scalars still mix freely). The library casts where it means to; tests that mix on purpose cast too.
import jax

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")

ROOT = Path(__file__).resolve().parents[1]
CORNELL = ROOT / "data" / "cornell"


#: Memory mappings of this process above which a finished test module drops JAX's compiled
#: programs (Linux's default limit, vm.max_map_count, is 65530).
MAP_BUDGET = 30_000


def _memory_mappings() -> int:
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux: no such limit to watch
        return 0


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop JAX's compiled executables after a test module once the process holds more than
    :data:`MAP_BUDGET` memory mappings. Each XLA:CPU executable keeps ~350 of them, and the
    suite compiles a few hundred programs: without this a full run passed Linux's default
    vm.max_map_count (65530) and XLA aborted inside a compile. Below the budget the programs
    stay, and a later module that renders the same scene with the same settings reuses them
    (the renderer compiles once per scene, not per image size)."""
    yield
    if _memory_mappings() > MAP_BUDGET:
        import gc

        import jax

        jax.clear_caches()
        gc.collect()


@pytest.fixture(scope="session")
def cornell():
    import jaxpt

    return jaxpt.load_scene(CORNELL / "scene.json")


@pytest.fixture(scope="session")
def cornell_reference():
    return np.load(CORNELL / "cornell_64_mean.npy"), np.load(CORNELL / "cornell_64_stderr.npy")


def adjoint_and_naive(scene, spp: int, seed: int, naive_steps: int, weight_seed: int = 0):
    """Value and albedo gradient of a random weighting of the image, by the path-replay adjoint and by
    plain autodiff of the unrolled renderer (same seed, so the same paths): ``(p_adj, g_adj, p_naive,
    g_naive)``."""
    import jax
    import jax.numpy as jnp

    import jaxpt

    h, w = scene.camera.height, scene.camera.width
    v = jnp.asarray(np.random.default_rng(weight_seed).random((h, w, 3)), jnp.float32)

    def loss(albedo, mode):
        img = jaxpt.render(scene.with_albedo(albedo), spp, seed, grad_mode=mode, naive_steps=naive_steps,
                           progress=False)
        return jnp.sum(v * img)

    p_adj, g_adj = jax.value_and_grad(lambda a: loss(a, "adjoint"))(scene.albedo)
    p_nai, g_nai = jax.value_and_grad(lambda a: loss(a, "naive"))(scene.albedo)
    return float(p_adj), np.asarray(g_adj), float(p_nai), np.asarray(g_nai)


# With JAXPT_COMPILE_PROFILE=<file>, each test's XLA compile seconds and compile count (from
# jax.monitoring's compile events, :mod:`jaxpt.testing.compiles`) are appended to <file> as
# "<seconds> <count> <test id>" lines: how much of the suite's time is spent compiling.
_COMPILE_PROFILE = os.environ.get("JAXPT_COMPILE_PROFILE")
if _COMPILE_PROFILE:

    @pytest.fixture(autouse=True)
    def _compile_seconds(request):
        from jaxpt.testing.compiles import compiles

        with compiles() as seen:
            yield
        with open(_COMPILE_PROFILE, "a") as f:
            f.write(f"{seen.seconds:.2f} {sum(seen.values())} {request.node.nodeid}\n")
