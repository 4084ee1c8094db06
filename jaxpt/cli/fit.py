"""``jaxpt fit``: parameters fitted to target images with optimistix."""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxpt.cli._common import (
    MKDIR_NOTE,
    add_scene_args,
    check_batches,
    check_figure,
    check_output,
    float_in,
    load_scene_args,
    nonnegative_float,
    positive_float,
    positive_int,
    write_json,
)
from jaxpt.io import written_whole
from jaxpt.options import SOLVERS


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("fit", help="fit albedos (constants or textures), emission or roughness to target "
                                   "images (optimistix)",
                       description="Fit the named parameters (--params: albedos, emission, GGX roughness; or "
                                   "--materials: albedos) to one or more target images. Parameters not named "
                                   "keep their scene values. lm/gn/bfgs keep albedos in (0, 1) (logistic "
                                   "parametrisation), emission > 0 and roughness > 1e-4 (log); adam steps on "
                                   "the values and clips them to their ranges. Fitted textures are written as "
                                   ".npy files "
                                   f"next to the JSON output. {MKDIR_NOTE.capitalize()}.")
    add_scene_args(p, spp=16, lanes=False,
                   batches_help="batches each objective evaluation renders; must divide --spp (default 1)")
    p.add_argument("--target", action="append", required=True,
                   help="target image (.exr, .npy, .png) or estimate (.npz from jaxpt reference, or A_mean.npy/.exr "
                        "beside A_stderr.npy/.exr, paired as jaxpt compare pairs them: its standard errors enter "
                        "the fit's); repeat for several")
    p.add_argument("--tolerance", type=positive_float, default=0.01,
                   help="the largest standard error of a fitted value that counts as a sharp fit; a wider one "
                        "is reported with the spp that would meet it (default 0.01)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--params", help="comma-separated parameter names to fit, e.g. "
                                        "red.albedo,back.albedo,light.emission,gold.alpha (a textured "
                                        "material's albedo is its texture)")
    which.add_argument("--materials", help="comma-separated material names: their albedos (red = red.albedo)")
    p.add_argument("--smoothness", type=nonnegative_float, default=0.0,
                   help="weight of a smoothness prior on fitted textures: lambda/2 x sum of squared "
                        "neighbour differences (default 0)")
    p.add_argument("--solver", choices=SOLVERS, default="lm",
                   help="lm/gn: least squares, forward-mode Jacobian; bfgs/adam: reverse mode (default lm)")
    p.add_argument("--steps", type=positive_int, default=50, help="maximum solver steps (default 50)")
    p.add_argument("--start", type=float_in(0.0, 1.0, "an albedo strictly inside (0, 1)"), default=None,
                   help="start all fitted channels at this albedo in (0, 1) (default: the materials' "
                        "albedos in the scene)")
    p.add_argument("--fresh-noise", action="store_true",
                   help="new samples every step (stochastic; adam only); default: a fixed seed")
    p.add_argument("--learning-rate", type=positive_float, default=0.05,
                   help="adam learning rate, in albedo units per step (default 0.05)")
    p.add_argument("--mask-emitters", action="store_true",
                   help="give zero weight to pixels that see an emitter directly")
    p.add_argument("--figure", default=None,
                   help="save a figure (.png, .pdf, .svg ...): loss, albedos, target/start/fit/error")
    p.add_argument("-o", "--output", required=True, help="output JSON file (.json)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import numpy as np

    from jaxpt.fit_uncertainty import format_with_error
    from jaxpt.fitting import Target, fit
    from jaxpt.plotting import plot_fit
    from jaxpt.rendering import render

    check_output(args.output, "-o", "the fit result", (".json",))
    check_figure(args.figure)
    check_batches(args)
    scene = load_scene_args(args)
    targets = [_read_target(t) for t in args.target]
    if args.mask_emitters:
        direct = np.asarray(render(scene, 16, 0, max_depth=1, progress=False)).max(-1) > 0
        targets = [Target(t.image, weights=(~direct).astype(np.float32), stderr=t.stderr) for t in targets]
    from jaxpt.fitting import parameter_names

    listed = args.materials if args.params is None else args.params
    names = parameter_names(scene, [m.strip() for m in listed.split(",") if m.strip()])
    start = None if args.start is None else float(args.start)
    res = fit(scene, targets, params=names, solver=args.solver, spp=args.spp, seed=args.seed, steps=args.steps,
              start=start, fresh_noise=args.fresh_noise, learning_rate=args.learning_rate,
              batches=args.batches or 1, smoothness=args.smoothness, progress=not args.no_progress,
              tolerance=args.tolerance)
    values = {}
    for name, value in res.params.items():  # textures and vertex colours go to .npy files next to the JSON file
        if value.ndim >= 2:
            path = Path(args.output).with_suffix(f".{name}.npy")
            with written_whole(path) as partial:
                np.save(partial, value.astype(np.float32))
            values[name] = {"file": str(path), "shape": list(value.shape), "mean": value.reshape(-1, 3).mean(0).tolist()}
        else:
            values[name] = value.tolist()
    write_json(args.output, {"albedo": {m: res.albedo[m] for m in scene.material_names}, "params": values,
                              "loss": res.loss, "status": res.status, "steps": res.steps, "history": res.history,
                              "materials": list(res.materials), "solver": args.solver, "spp": args.spp,
                              "seconds": res.seconds,
                              "stderr": None if res.stderr is None else {n: np.asarray(v).tolist()
                                                                         for n, v in res.stderr.items()},
                              "stderr_method": res.uncertainty.note, "tolerance": args.tolerance,
                              "verdict": res.verdict})
    if args.figure:
        start_scene = scene if start is None else scene.with_params(
            {n: np.full(np.shape(v), start, np.float32) for n, v in scene.params().items() if n in names})
        start_img = [np.asarray(render(start_scene, args.spp, args.seed, progress=False))]
        fit_img = [np.asarray(render(scene.with_params(res.params), args.spp, args.seed, progress=False))]
        plot_fit(res, targets[:1], start_img, fit_img, args.figure)
    print(f"fit ({args.solver}) {res.status} after {res.steps} steps, loss {res.loss:.6g}, "
          f"{res.seconds:.1f} s -> {args.output}")
    print(f"  {res.verdict.removeprefix(res.status + '; ')}")
    se = res.stderr or {}
    for name, value in values.items():
        if isinstance(value, dict):  # a texture or vertex colours: their mean, the values in a file
            print(f"  {name} (mean; values in {value['file']}): " + ", ".join(f"{x:.4f}" for x in value["mean"]))
        else:  # (3,) or a scalar (a roughness), with its standard error where it has one
            errors = np.atleast_1d(se[name]) if name in se else [None] * np.size(value)
            print(f"  {name}: " + ", ".join(format_with_error(x, e) for x, e in zip(np.atleast_1d(value), errors)))
    if res.stderr is not None:
        print(f"  (+- one standard error: {res.uncertainty.note})")
    return 0


def _read_target(path: str):
    """A :class:`jaxpt.Target` from an image, or from an estimate with standard errors (``.npz``,
    or ``A_mean`` beside ``A_stderr``: :func:`jaxpt.estimates.read_estimate_pair`)."""
    import numpy as np

    from jaxpt.estimates import read_estimate_pair
    from jaxpt.fitting import Target
    from jaxpt.io import load_image

    if Path(path).suffix.lower() == ".png":  # 8-bit sRGB: an image, never an estimate
        return Target(load_image(path))
    est = read_estimate_pair(path)
    stderr = np.asarray(est.stderr, np.float32) if np.any(est.stderr > 0) else None
    return Target(np.asarray(est.mean, np.float32), stderr=stderr)
