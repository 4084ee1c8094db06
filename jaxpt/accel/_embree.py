"""The ``embree`` backend: the CPU engine. Embree 4's BVH, queried from jitted JAX through two XLA
FFI handlers (``native/embree_ffi.cc``, built by ``pip install .`` as ``jaxpt.accel._embree_ffi``).

How it fits together:

* HOST: the native library loads Embree 4 from the ``embreex`` wheel (or from the file that
  ``JAXPT_EMBREE_LIBRARY`` names) and builds one BVH per scene. The BVH lives in the native
  library's table under a scene id; :class:`EmbreeAccel` carries that id as an int32 array leaf,
  a runtime operand of the FFI call, so a program compiled once (or loaded from the persistent
  compilation cache) serves every scene of its shapes and never embeds a stale pointer.
* DEVICE: ``closest_hit``/``any_hit`` lower to one ``jax.ffi.ffi_call`` each (XLA:CPU calls the
  handler in place, under 1 us per call); the handler traces the rays over XLA's own thread pool
  with ``rtcIntersect1``/``rtcOccluded1`` and a filter that drops the ``skip`` triangle.
* Where the native part is missing (no compiler at install time, another platform, embreex not
  installed, a library that does not load), :func:`unavailable` says why and ``"auto"`` falls
  back to the JAX grid with one warning (:mod:`jaxpt.accel._registry`).

Embree's triangle test is watertight in its robust mode (used here) and its float32 arithmetic
differs from the JAX backends' Möller–Trumbore in the last bits: the same triangle except within
round-off of an edge, ``t`` to about 1e-6 relative (``tests/test_accel_conformance.py``).
"""

from __future__ import annotations

import ctypes
import functools
import glob
import importlib.metadata
import importlib.util
import os
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ._interface import Accel, Hit, Rays
from ._registry import Backend, Soup, register

#: The FFI targets (platform "cpu").
CLOSEST_TARGET = "jaxpt_embree_closest"
OCCLUDED_TARGET = "jaxpt_embree_occluded"
#: An environment variable naming an Embree 4 shared library to use instead of embreex's.
LIBRARY_VARIABLE = "JAXPT_EMBREE_LIBRARY"


def _embree_library() -> str:
    """The path of an Embree 4 shared library: ``$JAXPT_EMBREE_LIBRARY``, else the one the
    embreex wheel ships (``embreex.libs/`` on Linux, ``.dylibs/`` on macOS, beside it on
    Windows); raises ``OSError`` naming what is missing."""
    path = os.environ.get(LIBRARY_VARIABLE)
    if path:
        if not os.path.isfile(path):
            raise OSError(f"{LIBRARY_VARIABLE}={path} is not a file")
        return path
    spec = importlib.util.find_spec("embreex")
    if spec is None or not spec.submodule_search_locations:
        raise OSError("embreex is not installed (pip install embreex)")
    pkg = next(iter(spec.submodule_search_locations))
    for folder in (os.path.join(os.path.dirname(pkg), "embreex.libs"), os.path.join(pkg, ".dylibs"), pkg,
                   os.path.dirname(pkg)):
        for pattern in ("libembree4*.so*", "libembree4*.dylib", "embree4*.dll"):
            found = sorted(glob.glob(os.path.join(folder, pattern)))
            if found:
                return found[0]
    raise OSError(f"embreex at {pkg} ships no Embree 4 library")


def _native_path() -> str:
    """The path of the native library: beside this module, else the one that the installed
    jaxpt distribution holds.

    The second place matters when ``jaxpt`` is imported from a source checkout while an installed
    copy exists, as in ``python -m pytest`` from the repository root after ``pip install .``: the
    checkout's ``jaxpt/accel/`` has no compiled library (``pip`` builds it into site-packages),
    but the installed one serves it (it is loaded with ctypes, not imported)."""
    spec = importlib.util.find_spec("jaxpt.accel._embree_ffi")
    if spec is not None and spec.origin:
        return spec.origin
    # every record of an installed jaxpt: a checkout's own jaxpt.egg-info comes first on sys.path
    files = [file for dist in importlib.metadata.distributions(name="jaxpt") for file in dist.files or []]
    for file in files:
        parts = file.parts
        if parts[:2] == ("jaxpt", "accel") and parts[-1].startswith("_embree_ffi") and \
                parts[-1].endswith((".so", ".pyd", ".dylib")):
            path = str(file.locate())
            if os.path.isfile(path):
                return path
    raise OSError("jaxpt's native extension was not built (no C++ compiler when jaxpt was installed?)")


@functools.cache
def _load() -> tuple[ctypes.CDLL | None, str | None]:
    """HOST, once per process: ``(library, None)``, or ``(None, reason)``."""
    try:
        lib = ctypes.CDLL(_native_path())
        err = ctypes.create_string_buffer(512)
        if lib.jaxpt_embree_load(_embree_library().encode(), err, len(err)) != 0:
            return None, f"Embree 4 did not load: {err.value.decode(errors='replace')}"
    except OSError as exc:
        return None, str(exc)
    lib.jaxpt_embree_build.restype = ctypes.c_int32
    lib.jaxpt_embree_build.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_char_p, ctypes.c_int]
    lib.jaxpt_embree_release.argtypes = [ctypes.c_int32]
    lib.jaxpt_embree_record.argtypes = [ctypes.c_int64]
    lib.jaxpt_embree_recorded.restype = ctypes.c_int64
    lib.jaxpt_embree_recorded.argtypes = [ctypes.c_void_p, ctypes.c_int64]
    lib.jaxpt_embree_counters.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    lib.jaxpt_embree_trace.argtypes = [ctypes.c_int32] + [ctypes.c_void_p] * 5 + [ctypes.c_int64] + [ctypes.c_void_p] * 4
    jax.ffi.register_ffi_target(CLOSEST_TARGET, jax.ffi.pycapsule(lib.JaxptEmbreeClosest), platform="cpu")
    jax.ffi.register_ffi_target(OCCLUDED_TARGET, jax.ffi.pycapsule(lib.JaxptEmbreeOccluded), platform="cpu")
    return lib, None


def unavailable() -> str | None:
    """``None`` where the engine can run (XLA:CPU, the native library and Embree loaded), else
    the reason, one line."""
    if jax.default_backend() != "cpu":
        return f"it runs on the CPU and JAX's default backend is {jax.default_backend()!r}"
    return _load()[1]


def native() -> ctypes.CDLL:
    """HOST: the loaded native library (benchmarks and tests); raises ``OSError`` with the reason
    when it is unavailable."""
    lib, reason = _load()
    if lib is None:
        raise OSError(reason)
    return lib


class _Lifetime:
    """Frees a BVH when the last structure (or compiled program) that refers to it is gone.

    Held as a static field of :class:`EmbreeAccel`; every holder compares equal, so scenes of the
    same size share compiled programs (the scene id is a runtime operand)."""

    def __init__(self, lib: ctypes.CDLL, scene_id: int) -> None:
        self._lib, self._id = lib, scene_id

    def __del__(self) -> None:
        self._lib.jaxpt_embree_release(self._id)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Lifetime)

    def __hash__(self) -> int:
        return hash(_Lifetime)


class EmbreeAccel(Accel):
    """``scene_id`` (1,) int32: the BVH's id in the native library of this process."""

    scene_id: Array
    lifetime: _Lifetime = eqx.field(static=True)

    name: ClassVar[str] = "embree"
    lean_codegen: ClassVar[bool] = True

    def describe(self) -> str:
        return "embree BVH"

    def _closest(self, rays: Rays) -> Hit:
        return _closest(self.scene_id, rays)

    def _any(self, rays: Rays) -> tuple[Array, Array]:
        blocked = _occluded(self.scene_id, rays)
        return blocked, jnp.zeros_like(blocked)


def _operands(scene_id: Array, rays: Rays) -> tuple[Array, ...]:
    return scene_id, rays.origin, rays.direction, rays.tmax, rays.skip, rays.active


@jax.jit
def _closest(scene_id: Array, rays: Rays) -> Hit:
    shape = rays.tmax.shape
    f32, i32 = jax.ShapeDtypeStruct(shape, jnp.float32), jax.ShapeDtypeStruct(shape, jnp.int32)
    t, tri, u, v = jax.ffi.ffi_call(CLOSEST_TARGET, (f32, i32, f32, f32), vmap_method="broadcast_all")(
        *_operands(scene_id, rays))
    return Hit(t=t, tri=tri, u=u, v=v, exceeded=jnp.zeros(shape, bool))


@jax.jit
def _occluded(scene_id: Array, rays: Rays) -> Array:
    out = jax.ShapeDtypeStruct(rays.tmax.shape, jnp.bool_)
    return jax.ffi.ffi_call(OCCLUDED_TARGET, out, vmap_method="broadcast_all")(*_operands(scene_id, rays))


def build_embree(soup: Soup) -> EmbreeAccel:
    """HOST: Embree's BVH over ``soup`` (degenerate triangles collapsed to a point: never hit)."""
    lib = native()
    v = soup.vertices.astype(np.float32)
    if soup.degenerate.any():
        v[soup.degenerate] = v[soup.degenerate, :1]
    flat = np.ascontiguousarray(v.reshape(-1, 9))
    err = ctypes.create_string_buffer(512)
    sid = lib.jaxpt_embree_build(flat.ctypes.data, len(flat), err, len(err))
    if sid <= 0:
        raise RuntimeError(f"Embree could not build the BVH: {err.value.decode(errors='replace')}")
    return EmbreeAccel(num_triangles=len(flat), scene_scale=soup.scale, scene_id=jnp.asarray([sid], jnp.int32),
                       lifetime=_Lifetime(lib, sid))


register(Backend("embree", build_embree, unavailable=unavailable))
