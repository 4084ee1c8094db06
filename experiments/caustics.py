"""Caustics: RMSE against a long path-traced reference versus wall time, for MIS path tracing and
stochastic progressive photon mapping (SPPM).

Scene (built here): a diffuse floor (albedo 0.8) under a small square light (side ``--light-size``,
default 0.1, facing down, height 2, power fixed) and a smooth glass sphere (ior 1.5, radius 0.5, an icosphere of 1280 faces) resting on the
floor under it, seen obliquely; the sphere focuses the light into a caustic on the floor and the
floor seen through the sphere is a caustic seen through glass (light -> glass -> diffuse -> glass
-> camera), which unidirectional path tracing samples only by BSDF-sampled rays that happen to hit
the small light.

The reference is a long MIS render (``--ref-spp``); its own mean standard error is printed and
subtracted from the squared errors (``E[(x - ref)^2] = E[(x - L)^2] + Var(ref)``) and drawn. MIS renders of increasing spp and one
SPPM run with snapshots give (seconds, RMSE) points (compile time excluded); the crossover is the
first time where SPPM's RMSE is below MIS's (interpolated on log axes).

Usage::

    python experiments/caustics.py [--size 32] [--ref-spp 4096] [--light-size 0.1] [--radius 0.02]
        [--figure experiments/figures/caustics.png]

Measured (2-core CPU, the defaults): no crossover within 42 s. MIS reaches RMSE 0.030 at 1024 spp
in 6 s; SPPM 0.040 after 128 iterations (42 s) and still falling slowly. The reference's own
error is heavy-tailed (single fireflies of ~0.14 per pixel), and SPPM traces one camera path per
pixel per iteration, so it samples the light's tiny reflection on the sphere no better than a
128-spp path tracer.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import jaxpt
from jaxpt.rendering.sppm import render_sppm
from jaxpt.testing.scenes import caustic_scene


def _rmse(img: np.ndarray, ref: np.ndarray, ref_var: float) -> float:
    """RMSE against the true image, estimated against a noisy reference: E[(x - ref)^2] = E[(x - L)^2]
    + Var(ref), so the reference's mean variance ``ref_var`` is subtracted (clipped at 0)."""
    return float(np.sqrt(max(np.mean((img - ref) ** 2) - ref_var, 0.0)))


def crossover(t_a, e_a, t_b, e_b) -> float | None:
    """The time (log-interpolated, over the times both curves cover) after which curve b's error
    stays below curve a's; ``None`` if b is not below a at the end of the common range. Both
    errors are noisy (heavy-tailed caustic samples), so an early, passing dip does not count."""
    grid = np.geomspace(max(min(t_a), min(t_b)), min(max(t_a), max(t_b)), 200)
    ea = np.exp(np.interp(np.log(grid), np.log(t_a), np.log(e_a)))
    eb = np.exp(np.interp(np.log(grid), np.log(t_b), np.log(e_b)))
    above = np.flatnonzero(eb >= ea)
    if above.size == 0:
        return float(grid[0])
    return None if above[-1] == grid.size - 1 else float(grid[above[-1] + 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--ref-spp", type=int, default=4096)
    ap.add_argument("--max-spp", type=int, default=1024)
    ap.add_argument("--iterations", type=int, default=128)
    ap.add_argument("--photons", type=int, default=1 << 15)
    ap.add_argument("--light-size", type=float, default=0.1)
    ap.add_argument("--radius", type=float, default=0.02,
                    help="SPPM initial radius (default 0.02: the scene default, 1/100 of the 8.7 diagonal "
                         "of the large floor, blurs the 0.1-wide caustic)")
    ap.add_argument("--figure", default="experiments/figures/caustics.png")
    args = ap.parse_args()
    scene = caustic_scene(args.size, args.light_size)
    mis = scene.with_settings(integrator="mis")

    t0 = time.perf_counter()
    ref = jaxpt.render(mis, args.ref_spp, seed=12345, return_stderr=True, progress=True)
    ref_img, ref_se = np.asarray(ref.image), np.asarray(ref.stderr)
    ref_var = float(np.mean(ref_se ** 2))
    floor = float(np.sqrt(ref_var))
    print(f"reference: mis {args.ref_spp} spp in {time.perf_counter() - t0:.1f} s, RMS stderr {floor:.4g}, "
          f"image mean {ref_img.mean():.4g}")

    t_mis, e_mis = [], []
    spp = 4
    while spp <= args.max_spp:
        res = jaxpt.render(mis, spp, seed=1, return_stderr=True, progress=False)
        t_mis.append(res.seconds - res.compile_seconds)
        e_mis.append(_rmse(np.asarray(res.image), ref_img, ref_var))
        print(f"mis  {spp:5d} spp  {t_mis[-1]:7.2f} s  RMSE {e_mis[-1]:.4g}", flush=True)
        spp *= 2

    shots = tuple(k for k in (2, 4, 8, 16, 32, 64, 128, 256, 512, 1024) if k <= args.iterations)
    res = render_sppm(scene, args.iterations, seed=1, photons=args.photons, radius=args.radius, snapshots=shots,
                      progress=True)
    t_sppm = [res.snapshots[k].seconds for k in shots]
    e_sppm = [_rmse(res.snapshots[k].image, ref_img, ref_var) for k in shots]
    for k, t, e in zip(shots, t_sppm, e_sppm, strict=True):
        print(f"sppm {k:5d} it   {t:7.2f} s  RMSE {e:.4g}")
    print(f"sppm: {res.photons:,} photons/iteration, radius {res.initial_radius:.4g}, compile "
          f"{res.compile_seconds:.1f} s")
    cross = crossover(t_mis, e_mis, t_sppm, e_sppm)
    print("crossover: " + (f"SPPM's RMSE stays below MIS's after {cross:.2f} s" if cross
                           else f"none: MIS's RMSE is lower at the end of the common time range "
                                f"({min(max(t_mis), max(t_sppm)):.1f} s)"))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxpt.io import to_display

    fig, ax = plt.subplots(1, 4, figsize=(16, 4))
    ax[0].loglog(t_mis, e_mis, "o-", label="mis (path tracing)")
    ax[0].loglog(t_sppm, e_sppm, "s-", label="sppm")
    ax[0].axhline(floor, color="grey", ls=":", label="reference RMS stderr (subtracted)")
    if cross:
        ax[0].axvline(cross, color="k", ls="--", lw=0.8, label=f"crossover {cross:.1f} s")
    ax[0].set_xlabel("render seconds (compile excluded)")
    ax[0].set_ylabel("RMSE (reference variance subtracted)")
    ax[0].legend(fontsize=8)
    last_mis = jaxpt.render(mis, args.max_spp, seed=1, progress=False)
    for a, img, title in ((ax[1], ref_img, f"reference (mis {args.ref_spp} spp)"),
                          (ax[2], np.asarray(last_mis), f"mis {args.max_spp} spp"),
                          (ax[3], res.image, f"sppm {args.iterations} iterations")):
        a.imshow(to_display(img))
        a.set_title(title)
        a.axis("off")
    fig.tight_layout()
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=110)
    print(f"figure -> {args.figure}")


if __name__ == "__main__":
    main()
