"""Convergence of each estimator on the Cornell box against the independent Mitsuba reference.

For integrators path, nee and mis (stratified sampling, unbounded depth) renders 64x64 at
spp = 4 .. 256, measures RMSE against ``data/cornell/cornell_64_mean.npy`` (excluding the reference's
own noise: MSE - mean(ref_stderr^2)) and the wall time, and plots RMSE vs spp on log-log axes with a
1/sqrt(N) slope; prints RMSE at equal spp and efficiency = 1 / (MSE x time).

    python experiments/convergence.py [--max-spp 256] [-o convergence.png]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import jaxpt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max-spp", type=int, default=256)
    ap.add_argument("--sampler", default="stratified", choices=["stratified", "independent"])
    ap.add_argument("-o", "--output", default="convergence.png")
    args = ap.parse_args()
    base = jaxpt.load_scene("data/cornell/scene.json").with_settings(sampler=args.sampler)
    ref = np.load("data/cornell/cornell_64_mean.npy")
    ref_var = float(np.mean(np.load("data/cornell/cornell_64_stderr.npy") ** 2))
    spps = [s for s in (4, 8, 16, 32, 64, 128, 256, 512, 1024) if s <= args.max_spp]
    table = {}
    for integ in ("path", "nee", "mis"):
        scene = base.with_settings(integrator=integ)
        jaxpt.render(scene, spps[0], 0, batches=1, progress=False)  # compile
        rows = []
        for spp in spps:
            jaxpt.render(scene, spp, 99, batches=1, progress=False).block_until_ready()  # compile this shape
            t0 = time.perf_counter()
            img = np.asarray(jaxpt.render(scene, spp, 1, batches=1, progress=False))
            dt = time.perf_counter() - t0
            mse = max(float(np.mean((img - ref) ** 2)) - ref_var, 1e-30)
            rows.append((spp, np.sqrt(mse), dt, 1.0 / (mse * dt)))
            print(f"{integ:5s} spp {spp:5d}  RMSE {np.sqrt(mse):.5f}  time {dt:6.2f} s  efficiency {1 / (mse * dt):.4g}",
                  flush=True)
        table[integ] = np.array(rows)
    print("\nat the largest spp:")
    for integ, rows in table.items():
        spp, rmse, dt, eff = rows[-1]
        print(f"  {integ:5s} RMSE {rmse:.5f} ({rmse / table['mis'][-1, 1]:.2f}x mis), efficiency "
              f"{eff:.4g} ({eff / table['path'][-1, 3]:.1f}x path)")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    for integ, rows in table.items():
        ax.loglog(rows[:, 0], rows[:, 1], "o-", label=integ)
    r0 = table["path"][0]
    ax.loglog(r0[0] * np.array([1, spps[-1] / spps[0]]), r0[1] * np.array([1, np.sqrt(spps[0] / spps[-1])]),
              "k--", lw=0.8, label=r"$1/\sqrt{N}$")
    ax.set_xlabel("samples per pixel")
    ax.set_ylabel("RMSE vs Mitsuba reference")
    ax.set_title(f"Cornell box 64x64, {args.sampler} sampling")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.output, dpi=120)
    print(f"figure -> {args.output}")


if __name__ == "__main__":
    main()
