"""Mitsuba 3's "gradient-based optimisation" tutorial on the bundled Cornell box, in Mitsuba and in jaxpt.

The task: recover the red wall's albedo from a start of (0.01, 0.2, 0.9), Adam, 50 iterations at
4 spp, 128x128, the loss the mean squared error against a 512-spp reference image. Mitsuba's loop
is the tutorial's (``mi.ad.Adam(lr=0.05)``, the albedo clipped to [0, 1] after each step, a new
seed per iteration); jaxpt runs ``jaxpt.fit`` with its defaults for that call (projected Adam,
``learning_rate`` 0.05, ``fresh_noise=True``). Prints the parameter error (sum of squared channel
errors) before the first, after 25 and after the last step, and the wall time of the 50
iterations (compile time included; the reference render excluded), and saves a figure.

    python experiments/fit_red_wall.py [-o fit_red_wall.png] [--no-mitsuba]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import jaxpt

TRUE_RED = np.array([0.570068, 0.0430135, 0.0443706])
START = (0.01, 0.2, 0.9)
RES, SPP, STEPS, LR = 128, 4, 50, 0.05


def run_jaxpt() -> tuple[list[float], float]:
    start = time.perf_counter()
    scene = jaxpt.load_scene("data/cornell/scene.json").with_settings(width=RES, height=RES)
    target = np.asarray(jaxpt.render(scene, 512, 12345, progress=False))
    t_fit = time.perf_counter()
    errors: list[float] = []
    stamps: list[float] = []

    def record(i: int, values: dict) -> None:
        errors.append(float(np.sum((values["red.albedo"] - TRUE_RED) ** 2)))
        stamps.append(time.perf_counter())

    res = jaxpt.fit(scene, [target], params=["red.albedo"], solver="adam", fresh_noise=True, start=START,
                    spp=SPP, steps=STEPS, progress=False, callback=record)
    seconds = time.perf_counter() - t_fit
    errors.append(float(np.sum((res.params["red.albedo"] - TRUE_RED) ** 2)))  # after the last step
    print(f"jaxpt: reference render + load {t_fit - start:.1f} s; fit {seconds:.1f} s: first step (compile "
          f"included) {stamps[0] - t_fit:.1f} s, then {np.median(np.diff(stamps)):.3f} s per step (median)")
    return errors, seconds


def run_mitsuba() -> tuple[list[float], float] | None:
    from bench_peers import load_mitsuba

    loaded, why = load_mitsuba(None)
    if loaded is None:
        print(f"mitsuba: skipped ({why})")
        return None
    mi, dr = loaded
    scene = mi.load_file("data/cornell/cornell.xml", spp="4")
    params = mi.traverse(scene)
    for key in list(params.keys()):
        if key.endswith("film.size"):
            params[key] = mi.ScalarVector2u(RES, RES)
    params.update()
    key = "red.reflectance.value"
    reference = mi.render(scene, spp=512, seed=12345)
    start = time.perf_counter()
    opt = mi.ad.Adam(lr=LR)
    opt[key] = mi.Color3f(*START)
    params.update(opt)
    errors: list[float] = []
    stamps: list[float] = []
    for it in range(STEPS):
        # the error of the parameters this iteration renders with (as jaxpt's callback reports)
        errors.append(float(np.sum((np.array(params[key]).ravel() - TRUE_RED) ** 2)))
        image = mi.render(scene, params, spp=SPP, seed=it + 1)
        loss = dr.mean(dr.square(image - reference))
        dr.backward(loss)
        opt.step()
        opt[key] = dr.clip(opt[key], 0.0, 1.0)
        params.update(opt)
        stamps.append(time.perf_counter())
    seconds = time.perf_counter() - start
    errors.append(float(np.sum((np.array(params[key]).ravel() - TRUE_RED) ** 2)))  # after the last step
    print(f"mitsuba {mi.__version__} {mi.variant()}: fit {seconds:.1f} s: first step (kernel compile included "
          f"unless cached on disk) {stamps[0] - start:.1f} s, then {np.median(np.diff(stamps)):.3f} s per step")
    return errors, seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="fit_red_wall.png")
    ap.add_argument("--no-mitsuba", action="store_true")
    args = ap.parse_args()
    results = {"jaxpt": run_jaxpt()}
    if not args.no_mitsuba:
        m = run_mitsuba()
        if m is not None:
            results["mitsuba"] = m
    for name, (errors, seconds) in results.items():
        print(f"{name:8s} parameter error: start {errors[0]:.4g}, after 25 steps {errors[25]:.4g}, "
              f"after {STEPS} {errors[-1]:.4g}; {seconds:.1f} s for {STEPS} iterations")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4))
    ax = fig.add_subplot(1, 1, 1)
    for name, (errors, seconds) in results.items():
        ax.semilogy(errors, label=f"{name} ({seconds:.1f} s)")
    ax.set_xlabel("iteration")
    ax.set_ylabel("sum of squared albedo errors")
    ax.set_title("red wall from (0.01, 0.2, 0.9): Adam lr 0.05, 4 spp, 128x128")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
