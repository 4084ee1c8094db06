"""The ``jaxpt reference`` and ``jaxpt compare`` subcommands (wired into :mod:`jaxpt.cli`).

``add_reference_parser(subparsers)`` / ``add_compare_parser(subparsers)`` add the subcommand and
set ``func``; ``args.func(args)`` runs it and returns the exit code:

* ``jaxpt reference SCENE --stderr E [--max-spp N] [--batch-spp K] [--statistic mean|p90]
  [--seed S] [--width W --height H --max-depth D --rr-depth R --integrator I] -o ref.npz``: 0 when written
  (1 with ``--require-target`` if the target was not reached), 2 on bad input.
* ``jaxpt compare A B [--alpha 0.01] [--figure z.png] [--dof-a N --dof-b N]``: prints the report;
  0 consistent, 1 not, 2 bad input (missing/unreadable file, missing arrays, size mismatch,
  non-finite values). Inputs: ``.npz`` (``mean``, ``stderr``, optional ``dof``), ``.npy`` / ``.exr``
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
    from jaxpt.reference import DEFAULT_BATCH_SPP, MIN_BATCHES, STATISTICS
    from jaxpt.scene import INTEGRATOR_TYPES

    p = subparsers.add_parser(
        "reference", help="render a reference until its standard error reaches a target",
        description="Render independent batches until the chosen statistic of the per-pixel standard "
                    "error (std of the batch images, ddof=1, / sqrt(batches)) is at most --stderr, or "
                    "--max-spp is reached. Writes .npz: mean, stderr, spp, batches, dof, meta (JSON).")
    p.add_argument("scene", nargs="?", default=None,
                   help="scene JSON file (default: the bundled Cornell box)")
    p.add_argument("--stderr", type=float, required=True, dest="target_stderr",
                   help="target standard error (absolute, linear radiance)")
    p.add_argument("--max-spp", type=int, default=65536, help="stop at this many spp (default 65536)")
    p.add_argument("--batch-spp", type=int, default=DEFAULT_BATCH_SPP,
                   help=f"samples per pixel of one batch (default {DEFAULT_BATCH_SPP})")
    p.add_argument("--statistic", choices=STATISTICS, default="mean",
                   help="mean or 90th percentile of the stderr over pixels with nonzero stderr")
    p.add_argument("--min-batches", type=int, default=MIN_BATCHES,
                   help=f"batches before the target may stop the render (default {MIN_BATCHES})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--width", type=int, default=None, help="override the image width in pixels")
    p.add_argument("--height", type=int, default=None, help="override the image height in pixels")
    p.add_argument("--max-depth", type=int, default=None,
                   help="path segments (1 = emitters only, 2 = direct, -1 = unbounded)")
    p.add_argument("--rr-depth", type=int, default=None, help="Russian roulette from this depth")
    p.add_argument("--integrator", choices=INTEGRATOR_TYPES, default=None,
                   help="estimator (default: the scene's)")
    p.add_argument("--lanes", type=int, default=None, help="paths in flight (memory bound)")
    p.add_argument("--require-target", action="store_true",
                   help="exit with status 1 if --max-spp stopped the render before the target")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-o", "--output", required=True, help="output .npz")
    p.set_defaults(func=cmd_reference)
    return p


def add_compare_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``compare`` to ``subparsers``."""
    p = subparsers.add_parser(
        "compare", help="test whether two image estimates agree within their standard errors",
        description="Compare two estimates A and B (.npz with mean/stderr[/dof], or .npy/.exr images, "
                    "exact unless paired with a _stderr file). Exit status: 0 consistent, 1 not, "
                    "2 bad input.")
    p.add_argument("a", help="estimate A")
    p.add_argument("b", help="estimate B")
    p.add_argument("--alpha", type=float, default=0.01,
                   help="false-alarm probability of the whole test (default 0.01)")
    p.add_argument("--figure", default=None, help="write a PNG of A, B and the z map here")
    p.add_argument("--dof-a", type=float, default=None,
                   help="degrees of freedom of A's stderr (overrides a stored dof; e.g. batches - 1)")
    p.add_argument("--dof-b", type=float, default=None, help="degrees of freedom of B's stderr")
    p.set_defaults(func=cmd_compare)
    return p


def _error(command: str, message: object) -> int:
    print(f"jaxpt {command}: error: {message}", file=sys.stderr)
    return 2


def _load_scene(args: argparse.Namespace):
    """The scene of ``args.scene`` (default: the bundled Cornell box) with the overrides applied."""
    from jaxpt.cli import _default_scene  # lazy: jaxpt.cli imports this module
    from jaxpt.scene import load_scene

    scene = load_scene(args.scene or _default_scene())
    return scene.with_settings(width=args.width, height=args.height, max_depth=args.max_depth,
                               rr_depth=args.rr_depth, integrator=args.integrator)


def cmd_reference(args: argparse.Namespace) -> int:
    """Run ``jaxpt reference``; returns the exit code."""
    from pathlib import Path

    from jaxpt.errors import RenderSettingsError, SceneError
    from jaxpt.reference import render_reference, save_reference

    out = Path(args.output)
    if out.suffix.lower() != ".npz":
        return _error("reference", f"{out}: the output must be an .npz file")
    try:
        scene = _load_scene(args)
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
    from jaxpt.reference import read_reference_estimate
    from jaxpt.testing.compare_io import plot_comparison
    from jaxpt.testing.stats import compare_images

    try:
        a = read_reference_estimate(args.a)
        b = read_reference_estimate(args.b)
        if a.mean.shape != b.mean.shape:
            raise ValueError(f"size mismatch: {a.path} is {a.mean.shape[1]}x{a.mean.shape[0]} "
                             f"(W x H), {b.path} is {b.mean.shape[1]}x{b.mean.shape[0]}")
        report = compare_images(a.mean, a.stderr, b.mean, b.stderr, alpha=args.alpha,
                                a_dof=a.dof if args.dof_a is None else args.dof_a,
                                b_dof=b.dof if args.dof_b is None else args.dof_b)
    except ValueError as exc:  # EstimateFileError, bad alpha / dof
        return _error("compare", exc)
    print(f"A = {a.path}\nB = {b.path}")
    print(report)
    if args.figure:
        try:
            plot_comparison(a.mean, b.mean, report, args.figure)
        except (OSError, ValueError) as exc:  # unwritable path, unknown image extension
            return _error("compare", f"cannot write figure {args.figure}: {exc}")
        print(f"figure -> {args.figure}")
    return 0 if report.consistent else 1
