"""Command-line interface: ``jaxpt render | grad | fit | reference | compare``, one module per
subcommand (each with ``add_parser`` and ``run``); :mod:`jaxpt.cli._common` holds what they share.

Every command that takes a scene accepts the same overrides: ``--width``, ``--height`` (the
horizontal field of view is kept), ``--max-depth``, ``--rr-depth``, ``--integrator``, ``--sampler``,
``--seed`` and (except ``fit``) ``--lanes``; render, grad and fit also ``--spp`` and ``--batches``.
Numbers are checked when the arguments are parsed, and output names before any rendering, so a bad
value stops at once with a message naming the flag (exit 2). Warnings (:class:`JaxptWarning`) are
printed as ``jaxpt COMMAND: warning: MESSAGE``.
"""

from __future__ import annotations

import argparse
import sys

from jaxpt.cli import compare, fit, grad, reference, render
from jaxpt.cli._common import (
    IMAGE_SUFFIXES,
    LINEAR_SUFFIXES,
    MKDIR_NOTE,
    CommandLineError,
    add_scene_args,
    check_figure,
    check_output,
    enable_compile_cache,
    float_in,
    load_scene_args,
    positive_float,
    positive_int,
    show_warning,
    version_string,
)
from jaxpt.io import ImageFileError

#: The subcommands, in the order ``--help`` lists them.
COMMANDS = (render, grad, fit, reference, compare)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxpt", description="jaxpt: a differentiable reference path tracer")
    parser.add_argument("--version", action="version", version=f"jaxpt {version_string()}")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status: 0 done
    (also after ``--help``/``--version``), 2 bad input (argparse's message for a bad flag value, else
    ``jaxpt COMMAND: error: MESSAGE``), 1 for compare's INCONSISTENT, an unmet --require-target or
    a `TraversalBoundError` (a render produced NaN samples)."""
    import warnings

    from jaxpt.diagnostics import JaxptWarning
    from jaxpt.errors import FitError, RenderSettingsError, SceneError, TraversalBoundError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or argparse's usage error (already printed)
        return 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 2
    with warnings.catch_warnings():
        warnings.simplefilter("always", JaxptWarning)
        warnings.showwarning = show_warning(args.command, warnings.showwarning)
        enable_compile_cache()
        try:
            return int(args.func(args))
        except (SceneError, RenderSettingsError, ImageFileError, FitError, CommandLineError) as exc:
            print(f"jaxpt {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except TraversalBoundError as exc:  # a bug, not bad input: nothing is written
            print(f"jaxpt {args.command}: error: {exc}", file=sys.stderr)
            return 1


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["IMAGE_SUFFIXES", "LINEAR_SUFFIXES", "MKDIR_NOTE", "CommandLineError", "add_scene_args", "build_parser",
           "check_figure", "check_output", "float_in", "load_scene_args", "main", "positive_float", "positive_int"]
