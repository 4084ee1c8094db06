"""Build script: pure Python plus one optional native extension, the CPU engine's XLA FFI handler
(``jaxpt/accel/native/embree_ffi.cc``, built against the FFI headers that jaxlib ships; Embree
itself is loaded at run time from the embreex wheel, so the build needs no Embree).

Without a C++ compiler, or without jaxlib's headers, or with ``JAXPT_NO_NATIVE=1``, the extension
is skipped with a warning and the installed package uses its JAX grid (``jaxpt.accel``).
Everything else is declared in ``pyproject.toml``.
"""

from __future__ import annotations

import os

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


def _ffi_include() -> str | None:
    """jaxlib's include folder (it holds ``xla/ffi/api/ffi.h``), or None."""
    try:
        import jaxlib
    except ImportError:
        return None
    folder = os.path.join(os.path.dirname(jaxlib.__file__), "include")
    return folder if os.path.isfile(os.path.join(folder, "xla", "ffi", "api", "ffi.h")) else None


class OptionalBuildExt(build_ext):
    """build_ext that warns instead of failing: the native engine is an optional speed-up."""

    def run(self) -> None:
        try:
            super().run()
        except Exception as exc:  # noqa: BLE001 (any failure: no compiler, no headers, a link error)
            self.warn(f"jaxpt: the native Embree engine was not built ({exc}); jaxpt will use its JAX grid")

    def build_extension(self, ext: Extension) -> None:
        try:
            super().build_extension(ext)
        except Exception as exc:  # noqa: BLE001
            self.warn(f"jaxpt: the native Embree engine was not built ({exc}); jaxpt will use its JAX grid")


include = _ffi_include()
extensions = []
if include is not None and os.environ.get("JAXPT_NO_NATIVE", "") not in ("1", "true", "yes"):
    extensions.append(Extension(
        "jaxpt.accel._embree_ffi",
        sources=["jaxpt/accel/native/embree_ffi.cc"],
        include_dirs=[include],
        language="c++",
        extra_compile_args=["-O3", "-std=c++17", "-fvisibility=hidden", "-Wno-attributes", "-Wno-return-type"],
        optional=True,
    ))

setup(ext_modules=extensions, cmdclass={"build_ext": OptionalBuildExt})
