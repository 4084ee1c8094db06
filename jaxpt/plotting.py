"""Figures (matplotlib, Agg; no display needed): a fit's loss, parameters and images
(:func:`plot_fit`), the comparison of two estimates (:func:`plot_comparison`) and a chi-square
test of a direction sampler (:func:`plot_chi2`). Images are linear ``(H, W, 3)`` RGB, shown as
sRGB previews (clipped), row 0 at the top."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jaxpt.io import srgb_encode, written_whole

__all__ = ["fit_figure", "image_panel", "plot_chi2", "plot_comparison", "plot_fit"]


def image_panel(ax, image, title: str, *, interpolation: str | None = "nearest") -> None:
    """Show a linear ``(H, W, 3)`` image on the axes ``ax`` as an sRGB preview, titled, no axes."""
    ax.imshow(srgb_encode(np.asarray(image)), interpolation=interpolation)
    ax.set_title(title)
    ax.set_axis_off()


def plot_fit(result, targets: Sequence, start_images: Sequence, fit_images: Sequence,
             path: str | Path, true_albedo: dict[str, Sequence[float]] | None = None) -> None:
    """Save :func:`fit_figure` to ``path`` (the suffix picks the format)."""
    save_figure(fit_figure(result, targets, start_images, fit_images, true_albedo), path, dpi=110)


def fit_figure(result, targets: Sequence, start_images: Sequence, fit_images: Sequence,
               true_albedo: dict[str, Sequence[float]] | None = None):
    """A matplotlib ``Figure``: loss curve, parameter trajectories (``result.trajectory[:, j]`` is labelled
    ``result.materials[j]``; with ``true_albedo`` (material name -> RGB) a thin horizontal line per
    channel at the true value, in the curve's colour and style), and per target the target /
    start / fit / |fit - target| images (sRGB previews)."""
    from matplotlib.figure import Figure

    n = len(targets)
    fig = Figure(figsize=(13, 3.2 * (n + 1)))
    ax = fig.add_subplot(n + 1, 2, 1)
    ax.semilogy(np.maximum(result.history, 1e-30))
    ax.set_xlabel("objective evaluation")
    ax.set_ylabel("loss")
    ax.set_title(f"loss ({result.status}, {result.steps} steps)")
    ax = fig.add_subplot(n + 1, 2, 2)
    colors = ("tab:red", "tab:green", "tab:blue")
    for j, name in enumerate(result.materials):
        for c in range(3):
            style = ("-", "--", ":")[j % 3]
            ax.plot(result.trajectory[:, j, c], style, color=colors[c], label=f"{name} {'RGB'[c]}")
            if true_albedo and name in true_albedo:
                ax.axhline(true_albedo[name][c], color=colors[c], lw=0.8, ls=style, alpha=0.7,
                           label=f"{name} {'RGB'[c]} (true)")
    top = float(np.nanmax(result.trajectory)) if np.size(result.trajectory) else 1.0
    ax.set_ylim(0, max(1.0, 1.05 * top))  # emission and roughness may leave [0, 1]
    ax.set_xlabel("objective evaluation")
    truth = bool(true_albedo) and any(name in true_albedo for name in result.materials)
    ax.set_title("parameters, mean per channel" + (" (thin lines: true values)" if truth else ""))
    ax.legend(fontsize=6, ncol=3)
    for i in range(n):
        tgt = np.asarray(getattr(targets[i], "image", targets[i]))  # a jaxpt.fitting.Target or an image
        panels = [("target", tgt), ("start", start_images[i]), ("fit", fit_images[i])]
        for j, (title, img) in enumerate(panels):
            image_panel(fig.add_subplot(n + 1, 4, 4 * (i + 1) + j + 1), img, title, interpolation=None)
        a = fig.add_subplot(n + 1, 4, 4 * (i + 1) + 4)
        im = a.imshow(np.abs(np.asarray(fit_images[i]) - tgt).mean(-1), cmap="magma")
        a.set_title("|fit - target| (mean RGB)")
        a.axis("off")
        fig.colorbar(im, ax=a, fraction=0.046)
    fig.tight_layout()
    return fig


def plot_comparison(
    a_mean: object,
    b_mean: object,
    comparison,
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
        image_panel(ax, img, label)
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
    save_figure(fig, path, dpi=100)


def plot_chi2(result, path: str | Path) -> None:
    """Save observed, expected and (obs - exp) / sqrt(exp) histograms as a PNG (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    obs, exp = result.observed.astype(np.float64), result.expected
    with np.errstate(divide="ignore", invalid="ignore"):
        resid = np.where(exp > 0, (obs - exp) / np.sqrt(exp), np.nan)
    fig = Figure(figsize=(13, 4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    extent = (0.0, 2.0 * np.pi, -1.0, 1.0)
    vmax = float(max(obs.max(), exp.max(), 1.0))
    for ax, data, title in ((axes[0], obs, "observed"), (axes[1], exp, "expected")):
        im = ax.imshow(data, origin="lower", extent=extent, aspect="auto", vmin=0, vmax=vmax)
        ax.set_title(title)
        fig.colorbar(im, ax=ax)
    im = axes[2].imshow(resid, origin="lower", extent=extent, aspect="auto", cmap="RdBu_r", vmin=-4, vmax=4)
    axes[2].set_title("(obs - exp) / sqrt(exp)")
    fig.colorbar(im, ax=axes[2])
    for ax in axes:
        ax.set_xlabel("phi")
        ax.set_ylabel("cos theta")
    verdict = "consistent" if result.consistent else "INCONSISTENT"
    fig.suptitle(f"chi2 = {result.statistic:.1f} / {result.dof}, p = {result.p_value:.3g}: {verdict}")
    save_figure(fig, path, dpi=100)


def save_figure(fig, path: str | Path, dpi: int) -> None:
    """Save ``fig`` to ``path`` (the suffix picks the format), whole or not at all."""
    with written_whole(path) as partial:
        fig.savefig(str(partial), dpi=dpi)
