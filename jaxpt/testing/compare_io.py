"""Reading estimate files and comparing them (backend of ``jaxpt compare A B``).

File formats (arrays (H, W, 3), linear RGB, index [row, col, channel]):

- ``.npz`` with arrays ``mean`` and ``stderr`` (optional ``dof``: scalar or (H, W, 3), the
  degrees of freedom of the stderr estimate, e.g. number of batches - 1). Write with
  :func:`save_estimate`.
- ``.npy``: a mean only, exact (stderr 0) - unless it is ``mean.npy`` or ``A_mean.npy`` and a sibling
  ``stderr.npy`` / ``A_stderr.npy`` exists (the layout of ``data/cornell/``), which is then the stderr.
- ``.exr`` (needs ``pip install OpenEXR``): channels R, G, B are the mean; channels
  ``stderr.R``, ``stderr.G``, ``stderr.B``, if present, the stderr (else exact).
- An image with a note ``NAME.EXT.json`` saying ``"estimator": "sppm"`` (written by ``jaxpt render
  --integrator sppm``) is refused: photon mapping is biased and has no standard error.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jaxpt.io import (
    ImageFileError,
    estimate_note_path,
    read_estimate_note,
    read_exr_channels,
    srgb_encode,
    stderr_sibling,
)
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


class EstimateFileError(ValueError):
    """An estimate file is missing, unreadable or malformed (message names the file)."""


@dataclass(frozen=True)
class Estimate:
    """An image estimate read from ``path``: mean, stderr (H, W, 3) float64, dof or None."""

    mean: np.ndarray
    stderr: np.ndarray
    dof: np.ndarray | float | None
    path: Path


def _check_image(arr: np.ndarray, what: str, path: Path) -> np.ndarray:
    if arr.dtype.kind not in "fiu":
        raise EstimateFileError(f"{path}: {what} has dtype {arr.dtype}, expected float")
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise EstimateFileError(f"{path}: {what} has shape {arr.shape}, expected (H, W, 3)")
    arr = arr.astype(np.float64)
    bad = ~np.isfinite(arr)
    if np.any(bad):
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise EstimateFileError(f"{path}: {what} has {int(bad.sum())} non-finite value(s), first at {first}")
    return arr


def _load_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:  # any reader error is a bad file
        raise EstimateFileError(f"{path}: cannot read .npy file ({exc})") from exc


def _read_exr(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        channels = read_exr_channels(path)
    except ImageFileError as exc:
        raise EstimateFileError(str(exc)) from None
    missing = [c for c in "RGB" if c not in channels]
    if missing:
        raise EstimateFileError(f"{path}: EXR lacks channel(s) {missing}; has {sorted(channels)}")
    mean = np.stack([channels[c] for c in "RGB"], axis=-1)
    se_names = [f"stderr.{c}" for c in "RGB"]
    stderr = (
        np.stack([channels[n] for n in se_names], axis=-1) if all(n in channels for n in se_names) else None
    )
    return mean, stderr


def read_estimate(path: str | Path) -> Estimate:
    """Read an estimate file (see the module docstring); raises :class:`EstimateFileError`."""
    path = Path(path)
    if not path.is_file():
        raise EstimateFileError(f"{path}: no such file")
    note = read_estimate_note(path)
    if note is not None and note.get("estimator") == "sppm":
        raise EstimateFileError(
            f"{path}: is an SPPM (photon mapping) render ({estimate_note_path(path).name} says so): it is "
            "consistent but biased at any finite iteration count and has no standard error, so it "
            "cannot be compared as an exact image; compare a path-traced estimate, or judge SPPM by "
            "its convergence (see experiments/caustics.py)")
    suffix = path.suffix.lower()
    dof: np.ndarray | float | None = None
    if suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except Exception as exc:
            raise EstimateFileError(f"{path}: cannot read .npz file ({exc})") from exc
        missing = [k for k in ("mean", "stderr") if k not in arrays]
        if missing:
            raise EstimateFileError(
                f"{path}: missing array(s) {missing} (has {sorted(arrays)});"
                " an .npz estimate needs 'mean' and 'stderr'"
            )
        mean_raw, se_raw = arrays["mean"], arrays["stderr"]
        if "dof" in arrays:
            d = np.asarray(arrays["dof"], dtype=np.float64)
            if np.any(np.isnan(d)) or np.any(d <= 0):
                raise EstimateFileError(f"{path}: 'dof' must be > 0")
            dof = float(d) if d.ndim == 0 else d
    elif suffix == ".npy":
        mean_raw, se_raw = _load_npy(path), None
        sibling = stderr_sibling(path)  # the one pairing rule of jaxpt.io
        if sibling is not None and sibling.is_file():
            se_raw = _load_npy(sibling)
    elif suffix == ".exr":
        mean_raw, se_raw = _read_exr(path)
    else:
        raise EstimateFileError(f"{path}: unknown estimate format {suffix!r} (.npz, .npy, .exr)")
    mean = _check_image(np.asarray(mean_raw), "mean", path)
    if se_raw is None:
        stderr = np.zeros_like(mean)
    else:
        stderr = _check_image(np.asarray(se_raw), "stderr", path)
        if stderr.shape != mean.shape:
            raise EstimateFileError(f"{path}: stderr has shape {stderr.shape}, mean has {mean.shape}")
        if np.any(stderr < 0):
            raise EstimateFileError(f"{path}: stderr has {int((stderr < 0).sum())} negative values")
    if isinstance(dof, np.ndarray):
        try:
            dof = np.broadcast_to(dof, mean.shape)
        except ValueError:
            raise EstimateFileError(f"{path}: 'dof' has shape {dof.shape}") from None
    return Estimate(mean=mean, stderr=stderr, dof=dof, path=path)


def load_estimate(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(mean, stderr), both (H, W, 3) float64, from an estimate file; stderr 0 = exact."""
    est = read_estimate(path)
    return est.mean, est.stderr


def save_estimate(
    path: str | Path,
    mean: object,
    stderr: object,
    dof: object | None = None,
) -> None:
    """Write an ``.npz`` estimate (float32 ``mean``, ``stderr``; optional ``dof``)."""
    arrays = {
        "mean": np.asarray(mean, dtype=np.float32),
        "stderr": np.asarray(stderr, dtype=np.float32),
    }
    if dof is not None:
        arrays["dof"] = np.asarray(dof, dtype=np.float64)
    with open(path, "wb") as f:  # keeps the exact file name (np.savez would add .npz)
        np.savez(f, **arrays)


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


def plot_comparison(
    a_mean: object,
    b_mean: object,
    comparison: ImageComparison,
    path: str | Path,
    *,
    z_limit: float = 4.0,
    labels: tuple[str, str] = ("A", "B"),
) -> None:
    """Save a PNG: A and B (sRGB, clipped), the per-pixel z map and the z histogram.

    The map shows, per pixel, the signed z of the channel with the largest |z| (diverging
    colormap, limits +-``z_limit``, grey where all channels are exact).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    z = comparison.z
    finite = np.isfinite(z)
    absz = np.where(finite, np.abs(z), -1.0)
    idx = np.argmax(absz, axis=-1)[..., None]
    zmap = np.take_along_axis(np.where(finite, z, np.nan), idx, axis=-1)[..., 0]

    fig = Figure(figsize=(16, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 4)
    for ax, img, label in ((axes[0], a_mean, labels[0]), (axes[1], b_mean, labels[1])):
        ax.imshow(srgb_encode(np.asarray(img)), interpolation="nearest")
        ax.set_title(label)
        ax.set_axis_off()
    import matplotlib

    cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="0.6")
    im = axes[2].imshow(zmap, cmap=cmap, vmin=-z_limit, vmax=z_limit, interpolation="nearest")
    axes[2].set_title(f"z ({labels[0]} - {labels[1]}), worst channel")
    axes[2].set_axis_off()
    fig.colorbar(im, ax=axes[2], shrink=0.85)
    zt = z[finite]
    ax = axes[3]
    if zt.size:
        lim = max(float(np.max(np.abs(zt))), z_limit)
        ax.hist(zt, bins=80, range=(-lim, lim), density=True, color="0.5", label="z")
        xs = np.linspace(-lim, lim, 400)
        ax.plot(xs, np.exp(-0.5 * xs**2) / np.sqrt(2 * np.pi), "k-", label="N(0, 1)")
        ax.set_yscale("log")
        ax.set_ylim(bottom=0.3 / (zt.size * 2 * lim / 80))  # below one count per bin
        ax.legend()
    ax.set_title("z histogram")
    verdict = "consistent" if comparison.consistent else "INCONSISTENT"
    fig.suptitle(
        f"{verdict}: p = {comparison.p_value:.3g} (alpha {comparison.alpha:g}),"
        f" max|z| = {comparison.max_abs_z:.2f}, channel z = "
        + ", ".join(f"{v:.2f}" for v in comparison.channel_z)
    )
    fig.savefig(str(path), dpi=100)
