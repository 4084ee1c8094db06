"""Recover the Cornell box albedos from the independent Mitsuba reference image, starting from grey.

Fits all three materials (white, red, green; 9 parameters) to ``data/cornell/cornell_64_mean.npy``
with Levenberg-Marquardt (forward-mode Jacobian) and with Adam (reverse mode, path-replay adjoint),
prints the recovered albedos next to the true ones with time and peak memory, and saves a figure
(loss curves, albedo trajectories with the true values, target / start / fit / difference).
Pixels that see the light directly get zero weight (their box-filter noise carries no albedo
information).

    python experiments/fit_cornell.py [--spp 32] [--lm-steps 30] [--adam-steps 150] [-o fit_cornell.png]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

import jaxpt
from jaxpt.fitting import Target
from jaxpt.plotting import plot_fit

TRUE = {"white": [0.885809, 0.698859, 0.666422], "red": [0.570068, 0.0430135, 0.0443706],
        "green": [0.105421, 0.37798, 0.076425]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spp", type=int, default=32)
    ap.add_argument("--lm-steps", type=int, default=30)
    ap.add_argument("--adam-steps", type=int, default=150)
    ap.add_argument("--learning-rate", type=float, default=0.1)
    ap.add_argument("-o", "--output", default="fit_cornell.png")
    args = ap.parse_args()
    scene = jaxpt.load_scene("data/cornell/scene.json")
    target = np.load("data/cornell/cornell_64_mean.npy")
    direct = np.asarray(jaxpt.render(scene, 16, 0, max_depth=1, progress=False)).max(-1) > 0
    tgt = Target(target, weights=(~direct).astype(np.float32))
    mats = ["white", "red", "green"]
    results = {}
    for solver, steps in (("lm", args.lm_steps), ("adam", args.adam_steps)):
        t0 = time.perf_counter()
        res = jaxpt.fit(scene, [tgt], mats, solver=solver, spp=args.spp, seed=1, steps=steps, start=0.5,
                        learning_rate=args.learning_rate)
        results[solver] = res
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"{solver}: {res.status}, {res.steps} steps, loss {res.loss:.5g}, "
              f"{time.perf_counter() - t0:.1f} s, peak RSS so far {peak:.0f} MiB")
    print(f"{'material':8s} {'true':>26s} {'lm':>26s} {'adam':>26s}")
    for m in mats:
        fmt = lambda v: " ".join(f"{x:8.4f}" for x in v)
        print(f"{m:8s} {fmt(TRUE[m])} {fmt(results['lm'].albedo[m])} {fmt(results['adam'].albedo[m])}")
    best = results["lm"]
    start = scene.with_albedo(scene.albedo.at[:].set(0.5))
    start_img = np.asarray(jaxpt.render(start, 256, 3, progress=False))
    fit_img = np.asarray(jaxpt.render(scene.with_albedo(best.albedo_table), 256, 3, progress=False))
    plot_fit(best, [target], [start_img], [fit_img], args.output, true_albedo=TRUE)
    print(f"figure -> {args.output}")


if __name__ == "__main__":
    main()
