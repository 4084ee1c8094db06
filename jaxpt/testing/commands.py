"""The ``jaxpt reference`` and ``jaxpt compare`` subcommands (wired into :mod:`jaxpt.cli`).

``add_reference_parser(subparsers)`` / ``add_compare_parser(subparsers)`` add the subcommand and
set ``func``; ``args.func(args)`` runs it and returns the exit code:

* ``jaxpt reference SCENE --stderr E [--max-spp N] [--batch-spp K] [--statistic mean|p90]
  [--min-batches|--batches B] [--seed S] [--width W --height H --max-depth D --rr-depth R
  --integrator I --sampler S --lanes L] -o ref.npz``: 0 when written (1 with ``--require-target`` if
  the target was not reached), 2 on bad input. The scene and its overrides are loaded by
  :func:`jaxpt.cli.load_scene_args`, as for every command.
* ``jaxpt compare A B [--alpha 0.01] [--figure z.png] [--dof-a N --dof-b N]``: prints the report;
  0 consistent (or, for two exact estimates, identical), 1 not, 2 bad input (missing/unreadable
  file, missing arrays, size mismatch, non-finite values, a figure type matplotlib cannot write).
  Inputs: ``.npz`` (``mean``, ``stderr``, optional ``dof``), ``.npy`` / ``.exr``
  (exact, stderr 0, unless paired: ``A_mean.exr`` + ``A_stderr.exr``, ``A_mean.npy`` +
  ``A_stderr.npy``, or ``mean.exr`` + ``stderr.exr``; a single EXR may carry ``stderr.R/G/B``).

Heavy imports (jax) happen when a command runs, not when the parser is built.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_compare_parser", "add_reference_parser", "cmd_compare", "cmd_reference"]


def add_reference_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``reference`` to ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    from jaxpt.cli import MKDIR_NOTE, add_scene_args, positive_float, positive_int
    from jaxpt.reference import DEFAULT_BATCH_SPP, MIN_BATCHES, STATISTICS

    p = subparsers.add_parser(
        "reference", help="render a reference until its standard error reaches a target",
        description="Render independent batches of --batch-spp samples per pixel until the chosen "
                    "statistic of the per-pixel standard error (std of the batch images, ddof=1, "
                    "/ sqrt(batches)) is at most --stderr (after at least --min-batches batches), or "
                    "--max-spp is reached. The number of batches follows from the stopping rule, so "
                    "--batches here is the least number of batches (the same as --min-batches). "
                    "Writes .npz: mean, stderr, spp, batches, dof (batches - 1), meta (JSON); "
                    f"{MKDIR_NOTE}.")
    add_scene_args(p, spp=None)
    p.add_argument("--stderr", type=positive_float, required=True, dest="target_stderr",
                   help="target standard error (absolute, linear radiance)")
    p.add_argument("--max-spp", type=positive_int, default=65536,
                   help="stop at this many spp, rounded down to whole batches (default 65536)")
    p.add_argument("--batch-spp", type=positive_int, default=DEFAULT_BATCH_SPP,
                   help=f"samples per pixel of one batch (default {DEFAULT_BATCH_SPP})")
    p.add_argument("--statistic", choices=STATISTICS, default="mean",
                   help="mean or 90th percentile of the stderr over pixels with nonzero stderr (default mean)")
    p.add_argument("--min-batches", "--batches", type=positive_int, default=MIN_BATCHES, dest="min_batches",
                   help=f"render at least this many batches before the target may stop the render "
                        f"(at least 2; default {MIN_BATCHES}); the stderr has batches - 1 degrees of freedom")
    p.add_argument("--require-target", action="store_true",
                   help="exit with status 1 if --max-spp stopped the render before the target")
    p.add_argument("-o", "--output", required=True, help="output .npz")
    p.set_defaults(func=cmd_reference)
    return p


def add_compare_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``compare`` to ``subparsers``."""
    from jaxpt.cli import MKDIR_NOTE, float_in, positive_float

    p = subparsers.add_parser(
        "compare", help="test whether two image estimates agree within their standard errors",
        description="Compare two estimates A and B (.npz with mean/stderr[/dof], or .npy/.exr images, "
                    "exact unless paired with a _stderr file). Two exact estimates (no stderr anywhere) "
                    "are IDENTICAL (equal to float32 round-off) or INCONSISTENT. Exit status: "
                    "0 consistent or identical, 1 not, 2 bad input.")
    p.add_argument("a", help="estimate A")
    p.add_argument("b", help="estimate B")
    p.add_argument("--alpha", type=float_in(0.0, 1.0, "a probability in (0, 1)"), default=0.01,
                   help="false-alarm probability of the whole test (default 0.01)")
    p.add_argument("--figure", default=None,
                   help=f"write a figure of A, B and the z map here (.png, .pdf, .svg ...; {MKDIR_NOTE})")
    p.add_argument("--dof-a", type=positive_float, default=None,
                   help="degrees of freedom of A's stderr (overrides a stored dof; e.g. batches - 1)")
    p.add_argument("--dof-b", type=positive_float, default=None, help="degrees of freedom of B's stderr")
    p.set_defaults(func=cmd_compare)
    return p


def _error(command: str, message: object) -> int:
    print(f"jaxpt {command}: error: {message}", file=sys.stderr)
    return 2


def cmd_reference(args: argparse.Namespace) -> int:
    """Run ``jaxpt reference``; returns the exit code."""
    from pathlib import Path

    from jaxpt.cli import check_output, load_scene_args
    from jaxpt.errors import RenderSettingsError, SceneError
    from jaxpt.reference import render_reference, save_reference

    out = Path(args.output)
    try:
        check_output(args.output, "-o", "a reference", (".npz",))
        if args.max_spp // args.batch_spp < 2:
            raise ValueError(f"--max-spp {args.max_spp} allows fewer than 2 batches of --batch-spp "
                             f"{args.batch_spp} (a standard error needs at least 2)")
        scene = load_scene_args(args)
        ref = render_reference(scene, args.target_stderr, max_spp=args.max_spp, seed=args.seed,
                               batch_spp=args.batch_spp, statistic=args.statistic,
                               min_batches=args.min_batches, lanes=args.lanes,
                               progress=not args.no_progress)
    except (SceneError, RenderSettingsError, ValueError) as exc:
        return _error("reference", exc)
    save_reference(out, ref)
    m = ref.meta
    verdict = "reached" if m["reached"] else "NOT reached (stopped at --max-spp)"
    print(f"reference {scene.source} {m['width']}x{m['height']}: {ref.spp} spp in {ref.batches} batches "
          f"of {m['batch_spp']}, {m['statistic']} stderr {m['error']:.4g}, target {m['target']:.4g} "
          f"{verdict}, {m['seconds']:.1f} s -> {out}")
    if not m["reached"]:
        print(f"jaxpt reference: warning: target stderr {m['target']:.4g} not reached "
              f"({m['statistic']} stderr {m['error']:.4g} at {ref.spp} spp)", file=sys.stderr)
        if args.require_target:
            return 1
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Run ``jaxpt compare``; prints the report and returns 0 / 1 / 2."""
    from jaxpt.cli import check_figure
    from jaxpt.estimates import read_estimate_pair
    from jaxpt.testing.compare_io import exact_comparison_lines, plot_comparison
    from jaxpt.testing.stats import compare_images

    try:
        check_figure(args.figure)
        a = read_estimate_pair(args.a)
        b = read_estimate_pair(args.b)
        if a.mean.shape != b.mean.shape:
            raise ValueError(f"size mismatch: {a.path} is {a.mean.shape[1]}x{a.mean.shape[0]} "
                             f"(W x H), {b.path} is {b.mean.shape[1]}x{b.mean.shape[0]}")
        report = compare_images(a.mean, a.stderr, b.mean, b.stderr, alpha=args.alpha,
                                a_dof=a.dof if args.dof_a is None else args.dof_a,
                                b_dof=b.dof if args.dof_b is None else args.dof_b)
    except ValueError as exc:  # EstimateFileError, CommandLineError, bad alpha / dof
        return _error("compare", exc)
    print(f"A = {a.path}\nB = {b.path}")
    if report.n_tested == 0:  # both exact everywhere: no statistics, only equal or not
        print("\n".join(exact_comparison_lines(a.mean, b.mean, report)))
    else:
        print(report)
    if args.figure:
        try:
            plot_comparison(a.mean, b.mean, report, args.figure)
        except (OSError, ValueError) as exc:  # unwritable path
            return _error("compare", f"cannot write figure {args.figure}: {exc}")
        print(f"figure -> {args.figure}")
    return 0 if report.consistent else 1
