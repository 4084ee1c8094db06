"""Comparing estimate files (backend of ``jaxpt compare A B``); the file formats are those of
:mod:`jaxpt.estimates`, re-exported here."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from jaxpt.estimates import Estimate, EstimateFileError, load_estimate, read_estimate, save_estimate
from jaxpt.io import srgb_encode
from jaxpt.plotting import plot_comparison
from jaxpt.testing.stats import ImageComparison, compare_images

__all__ = [
    "Estimate",
    "EstimateFileError",
    "compare_files",
    "exact_comparison_lines",
    "load_estimate",
    "plot_comparison",
    "read_estimate",
    "save_estimate",
    "srgb_encode",
]


def compare_files(
    path_a: str | Path,
    path_b: str | Path,
    alpha: float = 0.01,
    figure: str | Path | None = None,
    *,
    dof_a: float | None = None,
    dof_b: float | None = None,
) -> tuple[ImageComparison | None, int]:
    """Compare two estimate files: (report, exit code 0 consistent / 1 not / 2 bad input).

    Bad input (unreadable file, shape mismatch) is not raised: the message is printed to
    stderr and ``(None, 2)`` returned. ``dof_a``/``dof_b`` (stderr degrees of freedom, e.g. 63
    for ``data/cornell``) override a ``dof`` stored in an ``.npz``, which is used otherwise. With
    ``figure``, :func:`plot_comparison` writes a PNG there.
    """
    try:
        a = read_estimate(path_a)
        b = read_estimate(path_b)
        if a.mean.shape != b.mean.shape:
            raise EstimateFileError(f"shape mismatch: {a.path} is {a.mean.shape}, {b.path} is {b.mean.shape}")
        report = compare_images(
            a.mean,
            a.stderr,
            b.mean,
            b.stderr,
            alpha=alpha,
            a_dof=a.dof if dof_a is None else dof_a,
            b_dof=b.dof if dof_b is None else dof_b,
        )
    except ValueError as exc:  # EstimateFileError, bad alpha
        print(f"jaxpt compare: error: {exc}", file=sys.stderr)
        return None, 2
    if figure is not None:
        plot_comparison(a.mean, b.mean, report, figure)
    return report, 0 if report.consistent else 1


def exact_comparison_lines(a_mean: object, b_mean: object, comparison: ImageComparison) -> list[str]:
    """The report of a comparison of two exact estimates (``comparison.n_tested == 0``: no entry
    has a standard error), where the z statistics are undefined: the images are IDENTICAL (every
    entry equal to float32 round-off, ``comparison.consistent``) or INCONSISTENT (how many
    entries differ, and the largest difference)."""
    a, b = np.asarray(a_mean, np.float64), np.asarray(b_mean, np.float64)
    h, w, c = a.shape
    head = (f"image comparison {h}x{w}x{c}: both estimates are exact (standard error 0 everywhere), "
            "so they must be equal")
    lines = [head]
    if comparison.n_exact_mismatch == 0:
        lines.append(f"  all {comparison.n_entries} entries are equal (to float32 round-off)")
        lines.append("VERDICT: IDENTICAL")
        return lines
    diff = np.abs(a - b)
    worst = tuple(int(i) for i in np.unravel_index(int(np.argmax(diff)), diff.shape))
    lines.append(f"  {comparison.n_exact_mismatch} of {comparison.n_entries} entries differ; largest "
                 f"|A - B| = {diff[worst]:.6g} at (row {worst[0]}, col {worst[1]}, ch {worst[2]}): "
                 f"A = {a[worst]:.6g}, B = {b[worst]:.6g}")
    lines.append("VERDICT: INCONSISTENT (two exact images that differ)")
    return lines


