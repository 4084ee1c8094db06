"""``jaxpt render``: a scene to an image (path tracing, or photon mapping with ``--integrator sppm``)."""

from __future__ import annotations

import argparse
import time

from jaxpt.cli._common import (
    IMAGE_SUFFIXES,
    LINEAR_SUFFIXES,
    MKDIR_NOTE,
    CommandLineError,
    add_scene_args,
    check_batches,
    check_output,
    float_in,
    load_scene_args,
    positive_float,
    positive_int,
)
from jaxpt.options import DIRECT_MODES


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("render", help="render a scene to an image",
                       description="Render a scene. The output extension picks the format: .exr (linear "
                                   "float), .npy (linear float32 (H, W, 3)), .png (8-bit sRGB RGB, clipped). "
                                   f"Output names are checked before rendering; {MKDIR_NOTE}.")
    add_scene_args(p, spp=64, sppm=True)
    p.add_argument("-o", "--output", required=True, help="output image (.exr, .npy or .png)")
    p.add_argument("--stderr-output", default=None,
                   help="also write the per-pixel standard error (linear: .exr or .npy; not with sppm)")
    g = p.add_argument_group("photon mapping (--integrator sppm; consistent, not unbiased: no standard "
                             "error; writes a note OUTPUT.json that jaxpt compare reads; --iterations, not --spp)")
    g.add_argument("--iterations", type=positive_int, default=None,
                   help="iterations, one camera path per pixel each (default: the scene's, else 64)")
    g.add_argument("--photons", type=positive_int, default=None,
                   help="photons per iteration (default: the scene's, else the pixel count, at least 16384)")
    g.add_argument("--radius", type=positive_float, default=None,
                   help="initial gather radius in world units (default: the scene's, else 1/100 of the "
                        "scene's bounding-box diagonal)")
    g.add_argument("--alpha", type=float_in(0.0, 1.0, "in (0, 1]", closed_high=True), default=None,
                   help="radius reduction per iteration (default: the scene's, else 2/3)")
    g.add_argument("--direct", choices=DIRECT_MODES, default=None,
                   help="direct light at visible points from light sampling or from photons (default nee)")
    g.add_argument("--runs", type=positive_int, default=None,
                   help="independent runs averaged (default 1); their spread is the noise, not the bias")
    g.add_argument("--spread-output", default=None,
                   help="write std(runs, ddof=1)/sqrt(runs) per pixel (linear: .exr or .npy; --runs >= 2)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import numpy as np

    from jaxpt.io import save_image
    from jaxpt.rendering import render, samples_per_second

    check_output(args.output, "-o", "a rendered image", IMAGE_SUFFIXES)
    check_output(args.stderr_output, "--stderr-output", "a standard-error image (linear)", LINEAR_SUFFIXES)
    check_output(args.spread_output, "--spread-output", "a spread image (linear)", LINEAR_SUFFIXES)
    check_batches(args)
    t_load = time.perf_counter()
    scene = load_scene_args(args)
    t_load = time.perf_counter() - t_load
    print(f"scene {scene.source}: {scene.num_triangles:,} triangles, loaded and {scene.accel.describe()} built in "
          f"{t_load:.2f} s", flush=True)
    _check_sppm_flags(args, scene.integrator == "sppm")
    if scene.integrator == "sppm":
        return _render_sppm(args, scene)
    t0 = time.perf_counter()
    result = render(scene, args.spp, args.seed, batches=args.batches, lanes=args.lanes,
                    progress=not args.no_progress, return_stderr=True)
    image = np.asarray(result.image)
    elapsed = time.perf_counter() - t0
    save_image(args.output, image)
    _drop_sppm_note(args.output)
    if args.stderr_output:
        save_image(args.stderr_output, np.asarray(result.stderr))
    cam = scene.camera
    print(f"rendered {cam.width}x{cam.height} at {args.spp} spp ({result.batches} batches, max_depth "
          f"{scene.max_depth}): compile {result.compile_seconds:.2f} s, render "
          f"{elapsed - result.compile_seconds:.2f} s ({samples_per_second(result, scene) / 1e6:.3f} M "
          f"samples/s) -> {args.output}")
    return 0


SPPM_FLAGS = ("iterations", "photons", "radius", "alpha", "direct", "runs", "spread_output")


def _check_sppm_flags(args, sppm: bool) -> None:
    """Photon-mapping flags only with ``--integrator sppm``, and no batches/stderr with it."""
    flag = lambda name: "--" + name.replace("_", "-")
    if not sppm:
        given = [flag(n) for n in SPPM_FLAGS if getattr(args, n) is not None]
        if given:
            raise CommandLineError(f"{', '.join(given)}: only with --integrator sppm (photon mapping)")
        return
    if args.batches is not None:
        raise CommandLineError("--batches: photon mapping (sppm) has no batches; use --runs for independent runs")
    if "spp" in getattr(args, "given", ()):
        raise CommandLineError("--spp: photon mapping (sppm) takes --iterations (one camera sample per pixel "
                               "each) instead")
    if args.stderr_output:
        raise CommandLineError("--stderr-output: photon mapping (sppm) is consistent but biased, so no unbiased "
                               "standard error exists; use --runs K --spread-output FILE for the spread of "
                               "K independent runs (noise only)")
    if args.spread_output and (args.runs or 1) < 2:
        raise CommandLineError("--spread-output needs --runs of at least 2")


def _drop_sppm_note(output: str) -> None:
    """Remove an SPPM note left beside ``output`` by an earlier photon-mapping render."""
    from jaxpt.io import read_estimate_note, write_estimate_note

    note = read_estimate_note(output)
    if note is not None and note.get("estimator") == "sppm":
        write_estimate_note(output, None)


def _render_sppm(args, scene) -> int:
    """``jaxpt render --integrator sppm``: the image, a note beside it, and the timing line."""
    from jaxpt.io import estimate_note_path, save_image, write_estimate_note
    from jaxpt.rendering.sppm import NO_STDERR, render_sppm

    res = render_sppm(scene, args.iterations, args.seed, photons=args.photons, radius=args.radius,
                      alpha=args.alpha, direct=args.direct, lanes=args.lanes, runs=args.runs or 1,
                      progress=not args.no_progress)
    save_image(args.output, res.image)
    write_estimate_note(args.output, {
        "estimator": "sppm", "unbiased": False, "note": NO_STDERR, "scene": scene.source,
        "iterations": res.iterations, "photons": res.photons, "radius": res.initial_radius,
        "alpha": res.alpha, "direct": res.direct, "runs": res.runs, "seed": args.seed,
        "max_depth": scene.max_depth, "rr_depth": scene.rr_depth})
    if args.spread_output:
        save_image(args.spread_output, res.spread)
    cam = scene.camera
    per_iter = (res.seconds - res.compile_seconds) / (res.iterations * res.runs)
    print(f"rendered {cam.width}x{cam.height} with sppm: {res.runs} run(s) x {res.iterations} iterations x "
          f"{res.photons:,} photons (radius {res.initial_radius:.4g}, alpha {res.alpha:.3g}, direct "
          f"{res.direct}, max_depth {scene.max_depth}): compile {res.compile_seconds:.2f} s, render "
          f"{res.seconds - res.compile_seconds:.2f} s ({per_iter * 1e3:.1f} ms/iteration) -> {args.output} "
          f"(note: {estimate_note_path(args.output).name})")
    print(f"note: {NO_STDERR}")
    return 0
