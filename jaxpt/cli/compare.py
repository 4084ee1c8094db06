"""``jaxpt compare``: are two estimates consistent? (:func:`jaxpt.testing.compare_images`)."""

from __future__ import annotations

import argparse

from jaxpt.cli._common import (
    MKDIR_NOTE,
    check_figure,
    command_error,
    float_in,
    positive_float,
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``compare`` to ``subparsers``."""
    p = subparsers.add_parser(
        "compare", help="test whether two image estimates agree within their standard errors",
        description="Compare two estimates A and B (.npz with mean/stderr[/dof], or .npy/.exr images, "
                    "exact unless paired with a _stderr file). Two exact estimates (no stderr anywhere) "
                    "are IDENTICAL (equal to float32 round-off) or INCONSISTENT. Pixel blocks too heavy-tailed "
                    "for their stated error (from a jaxpt reference's third moments) are not judged. Exit status: "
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
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``jaxpt compare``; prints the report and returns 0 / 1 / 2."""
    from jaxpt.estimates import read_estimate_pair
    from jaxpt.plotting import plot_comparison
    from jaxpt.testing.compare_io import exact_comparison_lines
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
                                b_dof=b.dof if args.dof_b is None else args.dof_b,
                                a_third=a.third, b_third=b.third, a_spp=a.spp, b_spp=b.spp)
    except ValueError as exc:  # EstimateFileError, CommandLineError, bad alpha / dof
        return command_error("compare", exc)
    print(f"A = {a.path}\nB = {b.path}")
    if report.n_tested == 0:  # both exact everywhere: no statistics, only equal or not
        print("\n".join(exact_comparison_lines(a.mean, b.mean, report)))
    else:
        print(report)
    if args.figure:
        try:
            plot_comparison(a.mean, b.mean, report, args.figure)
        except (OSError, ValueError) as exc:  # unwritable path
            return command_error("compare", f"cannot write figure {args.figure}: {exc}")
        print(f"figure -> {args.figure}")
    return 0 if report.consistent else 1
