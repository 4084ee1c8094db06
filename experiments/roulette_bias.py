"""Fixed-depth truncation bias vs Russian roulette (unbiased), on the white furnace and the Cornell box.

For max_depth = 1 .. 16 renders the furnace (albedo 0.8, Le 1: L = 5) and the Cornell box (image mean),
with roulette from depth 5, and compares with the unbounded estimate (roulette, -1) and, for the
furnace, the analytic value and truncated series. Plots value vs depth with error bars.

    python experiments/roulette_bias.py [--spp 256] [-o roulette_bias.png]
"""

from __future__ import annotations

import argparse

import numpy as np

import jaxpt
from jaxpt.testing.scenes import furnace_box, furnace_series


def _mean_and_se(scene, spp, depth):
    r = jaxpt.render(scene, spp, 0, batches=16, max_depth=depth, return_stderr=True, progress=False)
    img, se = np.asarray(r.image), np.asarray(r.stderr)
    return img.mean(axis=(0, 1)), np.sqrt((se**2).sum(axis=(0, 1))) / (img.shape[0] * img.shape[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("-o", "--output", default="roulette_bias.png")
    args = ap.parse_args()
    furnace, exp = furnace_box(0.8, 1.0, resolution=16)
    cornell = jaxpt.load_scene("data/cornell/scene.json").with_settings(width=32, height=32)
    depths = list(range(1, 17))
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4))
    for k, (name, scene) in enumerate((("white furnace (rho 0.8, Le 1)", furnace), ("Cornell box 32x32", cornell))):
        vals = np.array([_mean_and_se(scene, args.spp, d) for d in depths])  # (D, 2, 3)
        inf_mean, inf_se = _mean_and_se(scene, args.spp, -1)
        ax = fig.add_subplot(1, 2, k + 1)
        ax.errorbar(depths, vals[:, 0, 0], yerr=3 * vals[:, 1, 0], fmt="o-", ms=3, label="fixed max_depth (R)")
        ax.axhspan(inf_mean[0] - 3 * inf_se[0], inf_mean[0] + 3 * inf_se[0], color="tab:orange", alpha=0.3,
                   label="unbounded + roulette (±3 se)")
        print(f"{name}: unbounded {inf_mean[0]:.5f} ± {inf_se[0]:.5f}")
        for d, (m, s) in zip(depths, vals, strict=True):
            line = f"  max_depth {d:2d}: {m[0]:.5f} ± {s[0]:.5f}  bias vs unbounded {m[0] - inf_mean[0]:+.5f}"
            if k == 0:
                line += f"  (series {furnace_series(0.8, 1.0, d)[0][0]:.5f})"
            print(line)
        if k == 0:
            ax.plot(depths, [furnace_series(0.8, 1.0, d)[0][0] for d in depths], "k:", label="truncated series")
            ax.axhline(exp.radiance[0], color="k", lw=0.8, label="Le / (1 - rho)")
        ax.set_xlabel("max_depth (path segments)")
        ax.set_ylabel("image mean radiance, R")
        ax.set_title(name)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.output, dpi=120)
    print(f"figure -> {args.output}")


if __name__ == "__main__":
    main()
