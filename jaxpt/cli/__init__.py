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
    INTERRUPTED,
    INTERRUPTS,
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
    a `TraversalBoundError` (a render produced NaN samples), 130 after Ctrl-C (one line; an
    interrupted ``reference`` first saves the batches it finished)."""
    import warnings

    from jaxpt.diagnostics import JaxptWarning
    from jaxpt.errors import FitError, RenderSettingsError, SceneError, TraversalBoundError
    from jaxpt.estimates import EstimateFileError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or argparse's usage error (already printed)
        return 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 2
    with warnings.catch_warnings():
        warnings.simplefilter("always", JaxptWarning)
        warnings.showwarning = show_warning(args.command, warnings.showwarning)
        INTERRUPTS.install()
        try:
            enable_compile_cache()
            return int(args.func(args))
        except (SceneError, RenderSettingsError, ImageFileError, EstimateFileError, FitError, CommandLineError) as exc:
            print(f"jaxpt {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except TraversalBoundError as exc:  # a bug, not bad input: nothing is written
            print(f"jaxpt {args.command}: error: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:  # files are written whole or not at all (jaxpt.io.written_whole)
            INTERRUPTS.acknowledge()
            print(f"jaxpt {args.command}: interrupted (Ctrl-C); no file was left half-written", file=sys.stderr)
            return INTERRUPTED
        finally:
            INTERRUPTS.uninstall()


def entry() -> None:
    """The ``jaxpt`` console command and ``python -m jaxpt.cli``: :func:`main`, then exit with its
    status. After Ctrl-C it exits at once (``os._exit``, streams flushed) rather than through the
    interpreter's shutdown: interrupted while XLA compiled or ran a render, that shutdown crashed
    (SIGSEGV in native teardown, seen in 2 of 6 tries) instead of exiting with 130. Every file is
    complete or absent by then (:func:`jaxpt.io.written_whole`)."""
    import os

    status = main()
    if status == INTERRUPTED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)


if __name__ == "__main__":
    entry()


__all__ = ["IMAGE_SUFFIXES", "INTERRUPTED", "LINEAR_SUFFIXES", "MKDIR_NOTE", "CommandLineError", "add_scene_args", "build_parser",
           "check_figure", "check_output", "entry", "float_in", "load_scene_args", "main", "positive_float", "positive_int"]
