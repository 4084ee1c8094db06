"""The package imports its public names on first use: ``import jaxpt`` and the command line's
``--help``/``--version`` load no JAX, and every public name is what it says (a function or class,
never a module that a submodule import bound over it)."""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys
import types

import pytest

import jaxpt


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["render", "--help"], ["fit", "--help"],
                                  ["reference", "--help"], ["compare", "--help"], ["grad", "--help"]])
def test_help_and_version_load_no_jax(argv):
    code = (f"import sys\nfrom jaxpt.cli import main\nrc = main({argv!r})\n"
            "heavy = sorted(m for m in ('jax', 'jaxlib', 'equinox', 'matplotlib') if m in sys.modules)\n"
            "print('LOADED', heavy)\nsys.exit(rc)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert "LOADED []" in out.stdout, out.stdout[-500:]


def test_every_public_name_resolves_to_itself_after_every_submodule_is_imported():
    for info in pkgutil.walk_packages(jaxpt.__path__, "jaxpt."):
        if not info.name.split(".")[-1].startswith(("_embree_ffi", "__main__")):
            importlib.import_module(info.name)  # binds each submodule on its parent package
    for name in jaxpt.__all__:
        value = getattr(jaxpt, name)
        assert not isinstance(value, types.ModuleType), (name, value)
        assert getattr(value, "__name__", name) == name, (name, value)
    assert set(dir(jaxpt)) >= set(jaxpt.__all__)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        jaxpt.no_such_name  # noqa: B018
