"""Command-line interface: ``jaxpt render | grad | fit | reference | compare``.

Every command that takes a scene accepts the same overrides: ``--width``, ``--height`` (the
horizontal field of view is kept), ``--max-depth``, ``--rr-depth``, ``--integrator``, ``--sampler``,
``--seed`` and (except ``fit``) ``--lanes``; render, grad and fit also ``--spp`` and ``--batches``.
Numbers are checked when the arguments are parsed, and output names before any rendering, so a bad
value stops at once with a message naming the flag (exit 2). Warnings (:class:`JaxptWarning`) are
printed as ``jaxpt COMMAND: warning: MESSAGE``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from jaxpt.integrators.sppm import DIRECT_MODES
from jaxpt.io import ImageFileError
from jaxpt.scene import INTEGRATOR_TYPES

DEFAULT_SCENE = "data/cornell/scene.json"
IMAGE_SUFFIXES = (".png", ".exr", ".npy")
LINEAR_SUFFIXES = (".exr", ".npy")
MKDIR_NOTE = "missing folders are created"


class CommandLineError(ValueError):
    """A bad value or combination of command-line values; the message names the flags."""


def _default_scene() -> str:
    """The bundled Cornell box: ./data/cornell, the source checkout's, or the installed copy."""
    candidates = [Path(DEFAULT_SCENE), Path(__file__).resolve().parents[1] / DEFAULT_SCENE,
                  Path(sys.prefix) / "share" / "jaxpt" / "cornell" / "scene.json"]
    for c in candidates:
        if c.is_file():
            return str(c)
    return DEFAULT_SCENE


def _version() -> str:
    """The installed package's version (the source tree's ``jaxpt.__version__`` if not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jaxpt")
    except PackageNotFoundError:
        from jaxpt import __version__

        return __version__


def _enable_compile_cache() -> None:
    """JAX's persistent compilation cache, so a second run of the same shapes starts fast."""
    import jax

    cache = os.environ.get("JAXPT_CACHE_DIR", str(Path.home() / ".cache" / "jaxpt" / "xla"))
    if cache.lower() in ("", "0", "off", "none"):
        return
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


# ----------------------------------------------------------------------------------------------
# argument types: argparse reports their message as "argument --flag: MESSAGE" (exit 2)


def int_at_least(low: int, what: str):
    """An argparse type: an integer >= ``low`` (``what`` describes the range in the message)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in(low: float, high: float, what: str, *, closed_high: bool = False):
    """An argparse type: a finite float in ``(low, high)`` (``(low, high]`` with ``closed_high``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        ok = math.isfinite(value) and low < value and (value <= high if closed_high else value < high)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


positive_int = int_at_least(1, "a positive integer")
nonnegative_int = int_at_least(0, "a non-negative integer")
depth_int = int_at_least(-1, "-1 (unbounded) or >= 0")
positive_float = float_in(0.0, math.inf, "a positive finite number")
nonnegative_float = float_in(-math.ulp(0.0), math.inf, "a finite number >= 0")


def check_output(path: str | None, flag: str, what: str, suffixes: tuple[str, ...]) -> None:
    """Raise :class:`CommandLineError` unless ``path`` (if given) ends in one of ``suffixes``
    and is not a folder."""
    if path is None:
        return
    suffix = Path(path).suffix.lower()
    if suffix not in suffixes:
        raise CommandLineError(f"{flag} {path}: {what} must be {' or '.join(suffixes)}, "
                               f"got {suffix or 'no extension'!r}")
    if Path(path).is_dir():
        raise CommandLineError(f"{flag} {path}: is a folder")


def figure_suffixes() -> tuple[str, ...]:
    """The file types matplotlib can save a figure as (``.png``, ``.pdf``, ``.svg`` ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    preferred = [".png", ".pdf", ".svg"]
    others = sorted("." + e for e in FigureCanvasBase.get_supported_filetypes() if "." + e not in preferred)
    return tuple(preferred + others)


def check_figure(path: str | None, flag: str = "--figure") -> None:
    if path is not None:
        suffixes = figure_suffixes()
        if Path(path).suffix.lower() not in suffixes:
            raise CommandLineError(f"{flag} {path}: a figure must be .png, .pdf, .svg or another type "
                                   f"matplotlib writes ({', '.join(suffixes[3:])}), "
                                   f"got {Path(path).suffix.lower() or 'no extension'!r}")
        check_output(path, flag, "a figure", suffixes)


def _check_batches(args) -> None:
    b = getattr(args, "batches", None)
    if b is not None and args.spp % b:
        raise CommandLineError(f"--batches {b} must divide --spp {args.spp} (each batch renders "
                               "spp / batches samples per pixel)")


def add_scene_args(p: argparse.ArgumentParser, *, spp: int | None, lanes: bool = True,
                   batches_help: str | None = None, sppm: bool = False) -> None:
    """The scene argument and its overrides; ``spp=None``: no ``--spp``/``--batches`` (reference);
    ``sppm``: ``--integrator`` also offers ``sppm`` (render only)."""
    p.add_argument("scene", nargs="?", default=None,
                   help="scene file: jaxpt JSON, Mitsuba 3 XML (.xml) or glTF 2.0 (.gltf, .glb) (default: the "
                        f"bundled Cornell box, {DEFAULT_SCENE}, or its installed copy)")
    p.add_argument("-D", "--define", action="append", default=[], metavar="NAME=VALUE", type=_definition,
                   help="Mitsuba XML: set a <default> parameter, as mitsuba -D (repeatable)")
    p.add_argument("--lenient", action="store_true",
                   help="Mitsuba XML: drop unsupported plugins with a warning instead of an error")
    if spp is not None:
        p.add_argument("--spp", type=positive_int, default=spp, help=f"samples per pixel (default {spp})")
        p.add_argument("--batches", type=positive_int, default=None,
                       help=batches_help or "independent batches for standard errors; must divide --spp "
                                            "(default: largest divisor of spp <= 16)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed, >= 0 (default 0)")
    p.add_argument("--width", type=positive_int, default=None, help="override the image width in pixels")
    p.add_argument("--height", type=positive_int, default=None, help="override the image height in pixels")
    p.add_argument("--max-depth", type=depth_int, default=None,
                   help="path segments (Mitsuba convention: 1 = emitters only, 2 = direct, -1 = unbounded; "
                        "default: the scene's)")
    p.add_argument("--rr-depth", type=positive_int, default=None,
                   help="Russian roulette from this depth (default: the scene's, else 5)")
    if lanes:
        p.add_argument("--lanes", type=positive_int, default=None,
                       help="paths in flight (memory bound; default 8192 on CPU, 262144 on GPU/other backends)")
    p.add_argument("--integrator", choices=[t for t in INTEGRATOR_TYPES if sppm or t != "sppm"],
                   default=None,
                   help="estimator (default: the scene's, else mis)" + (
                       "; sppm = photon mapping, see --iterations" if sppm else ""))
    p.add_argument("--sampler", choices=["stratified", "independent"], default=None,
                   help="stratified or independent film/first-bounce samples (default: the scene's, "
                        "else stratified)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _definition(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value


def load_scene_args(args):
    """The scene of ``args.scene`` (default: the bundled Cornell box) with every override applied:
    the one scene-loading path of all commands."""
    from jaxpt.scene import load_scene

    scene = load_scene(args.scene or _default_scene(), params=dict(args.define) or None, lenient=args.lenient,
                       summary=lambda text: print(text, file=sys.stderr))
    return scene.with_settings(width=args.width, height=args.height, max_depth=args.max_depth,
                               rr_depth=args.rr_depth, integrator=args.integrator, sampler=args.sampler)


def _cmd_render(args) -> int:
    import numpy as np

    from jaxpt.io import save_image
    from jaxpt.render import render, samples_per_second

    check_output(args.output, "-o", "a rendered image", IMAGE_SUFFIXES)
    check_output(args.stderr_output, "--stderr-output", "a standard-error image (linear)", LINEAR_SUFFIXES)
    check_output(args.spread_output, "--spread-output", "a spread image (linear)", LINEAR_SUFFIXES)
    _check_batches(args)
    t_load = time.perf_counter()
    scene = load_scene_args(args)
    t_load = time.perf_counter() - t_load
    acc = scene.accel
    grid = f"{acc.kind} {'x'.join(map(str, acc.res))}" if acc.kind == "grid" else acc.kind
    print(f"scene {scene.source}: {scene.num_triangles:,} triangles, loaded and {grid} built in "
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
    from jaxpt.render_sppm import NO_STDERR, render_sppm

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


def _write_json(path: str, data: dict) -> None:
    import json

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


def _cmd_grad(args) -> int:
    from jaxpt.gradients import l2_loss, render_and_grad, sum_loss
    from jaxpt.io import load_image

    check_output(args.output, "-o", "the gradients file", (".json",))
    _check_batches(args)
    scene = load_scene_args(args)
    loss = sum_loss
    if args.target:
        target = load_image(args.target)
        want = (scene.camera.height, scene.camera.width, 3)
        if target.shape != want:
            raise ImageFileError(f"{args.target}: target has shape {target.shape}, the render is {want} "
                                 "(use --width/--height)")
        loss = l2_loss(target)
    t0 = time.perf_counter()
    res = render_and_grad(scene, loss, args.spp, args.seed, grad_seed=args.grad_seed, batches=args.batches,
                          lanes=args.lanes, progress=not args.no_progress)
    out = res.as_dict(scene.material_names)
    out.update(spp=args.spp, batches=res.batches, seed=args.seed,
               grad_seed=args.seed if args.grad_seed is None else args.grad_seed,
               loss_kind="l2" if args.target else "sum", scene=scene.source)
    _write_json(args.output, out)
    print(f"loss {res.loss:.6g}; gradients of {len(scene.material_names)} materials from {res.batches} "
          f"batches in {time.perf_counter() - t0:.2f} s -> {args.output}")
    return 0


def _cmd_fit(args) -> int:
    import numpy as np

    from jaxpt.fit import Target, fit, plot_fit
    from jaxpt.io import load_image
    from jaxpt.render import render

    check_output(args.output, "-o", "the fit result", (".json",))
    check_figure(args.figure)
    _check_batches(args)
    scene = load_scene_args(args)
    targets = [Target(load_image(t)) for t in args.target]
    if args.mask_emitters:
        direct = np.asarray(render(scene, 16, 0, max_depth=1, progress=False)).max(-1) > 0
        targets = [Target(t.image, weights=(~direct).astype(np.float32)) for t in targets]
    from jaxpt.fit import parameter_names

    listed = args.materials if args.params is None else args.params
    names = parameter_names(scene, [m.strip() for m in listed.split(",") if m.strip()])
    start = None if args.start is None else float(args.start)
    res = fit(scene, targets, params=names, solver=args.solver, spp=args.spp, seed=args.seed, steps=args.steps,
              start=start, fresh_noise=args.fresh_noise, learning_rate=args.learning_rate,
              batches=args.batches or 1, smoothness=args.smoothness, progress=not args.no_progress)
    values = {}
    for name, value in res.params.items():  # textures and vertex colours go to .npy files next to the JSON file
        if value.ndim >= 2:
            path = Path(args.output).with_suffix(f".{name}.npy")
            np.save(path, value.astype(np.float32))
            values[name] = {"file": str(path), "shape": list(value.shape), "mean": value.reshape(-1, 3).mean(0).tolist()}
        else:
            values[name] = value.tolist()
    _write_json(args.output, {"albedo": {m: res.albedo[m] for m in scene.material_names}, "params": values,
                              "loss": res.loss, "status": res.status, "steps": res.steps, "history": res.history,
                              "materials": list(res.materials), "solver": args.solver, "spp": args.spp,
                              "seconds": res.seconds})
    if args.figure:
        start_scene = scene if start is None else scene.with_params(
            {n: np.full(np.shape(v), start, np.float32) for n, v in scene.params().items() if n in names})
        start_img = [np.asarray(render(start_scene, args.spp, args.seed, progress=False))]
        fit_img = [np.asarray(render(scene.with_params(res.params), args.spp, args.seed, progress=False))]
        plot_fit(res, targets[:1], start_img, fit_img, args.figure)
    print(f"fit ({args.solver}) {res.status} after {res.steps} steps, loss {res.loss:.6g}, "
          f"{res.seconds:.1f} s -> {args.output}")
    for name, value in values.items():
        if isinstance(value, dict):  # a texture or vertex colours: their mean, the values in a file
            print(f"  {name} (mean; values in {value['file']}): " + ", ".join(f"{x:.4f}" for x in value["mean"]))
        else:  # (3,) or a scalar (a roughness)
            print(f"  {name}: " + ", ".join(f"{x:.4f}" for x in np.atleast_1d(value)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxpt", description="jaxpt: a differentiable reference path tracer")
    parser.add_argument("--version", action="version", version=f"jaxpt {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", help="render a scene to an image",
                       description="Render a scene. The output extension picks the format: .exr (linear "
                                   "float), .npy (linear float32 (H, W, 3)), .png (8-bit sRGB RGB, clipped). "
                                   f"Output names are checked before rendering; {MKDIR_NOTE}.")
    add_scene_args(p, spp=64, sppm=True)
    p.add_argument("-o", "--output", required=True, help="output image (.exr, .npy or .png)")
    p.add_argument("--stderr-output", default=None,
                   help="also write the per-pixel standard error (linear: .exr or .npy; not with sppm)")
    g = p.add_argument_group("photon mapping (--integrator sppm; consistent, not unbiased: no standard "
                             "error; writes a note OUTPUT.json that jaxpt compare reads; --spp is unused)")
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
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("grad", help="gradients of an image loss w.r.t. the material albedos",
                       description="Render, then estimate d loss / d albedo with the path-replay adjoint. "
                                   "Loss: the sum of all pixel values (3 channels) without --target, "
                                   "0.5 * sum (image - target)^2 with one. Writes {loss, grad: {material: "
                                   "[dR, dG, dB]}, stderr: {...}} as JSON; stderr from the independent "
                                   f"batches. {MKDIR_NOTE.capitalize()}.")
    add_scene_args(p, spp=64)
    p.add_argument("--target", default=None, help="target image (.npy, .exr or .png) for the L2 loss")
    p.add_argument("--grad-seed", type=nonnegative_int, default=None,
                   help="seed of the adjoint pass (default: the primal's seed, i.e. correlated)")
    p.add_argument("-o", "--output", required=True, help="output JSON file (.json)")
    p.set_defaults(func=_cmd_grad)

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
    p.add_argument("--target", action="append", required=True, help="target image; repeat for several")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--params", help="comma-separated parameter names to fit, e.g. "
                                        "red.albedo,back.albedo,light.emission,gold.alpha (a textured "
                                        "material's albedo is its texture)")
    which.add_argument("--materials", help="comma-separated material names: their albedos (red = red.albedo)")
    p.add_argument("--smoothness", type=nonnegative_float, default=0.0,
                   help="weight of a smoothness prior on fitted textures: lambda/2 x sum of squared "
                        "neighbour differences (default 0)")
    p.add_argument("--solver", choices=["lm", "gn", "bfgs", "adam"], default="lm",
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
    p.set_defaults(func=_cmd_fit)

    from jaxpt.testing.commands import add_compare_parser, add_reference_parser

    add_reference_parser(sub)
    add_compare_parser(sub)
    return parser


def _show_warning(command: str, fallback):
    """``warnings.showwarning`` for the command line: a :class:`JaxptWarning` as one line
    ``jaxpt COMMAND: warning: MESSAGE`` (no source location); others as Python shows them."""
    from jaxpt.diagnostics import JaxptWarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, JaxptWarning):
            print(f"jaxpt {command}: warning: {message}", file=sys.stderr if file is None else file)
        else:
            fallback(message, category, filename, lineno, file, line)

    return show


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status: 0 done
    (also after ``--help``/``--version``), 2 bad input (argparse's message for a bad flag value, else
    ``jaxpt COMMAND: error: MESSAGE``), 1 for compare's INCONSISTENT, an unmet --require-target or
    a `TraversalBoundError` (a render produced NaN samples)."""
    import warnings

    from jaxpt.diagnostics import JaxptWarning
    from jaxpt.errors import FitError, RenderSettingsError, SceneError, TraversalBoundError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or argparse's usage error (already printed)
        return 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 2
    with warnings.catch_warnings():
        warnings.simplefilter("always", JaxptWarning)
        warnings.showwarning = _show_warning(args.command, warnings.showwarning)
        _enable_compile_cache()
        try:
            return int(args.func(args))
        except (SceneError, RenderSettingsError, ImageFileError, FitError, CommandLineError) as exc:
            print(f"jaxpt {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except TraversalBoundError as exc:  # a bug, not bad input: nothing is written
            print(f"jaxpt {args.command}: error: {exc}", file=sys.stderr)
            return 1


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["CommandLineError", "add_scene_args", "build_parser", "load_scene_args", "main"]
