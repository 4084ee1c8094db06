"""``jaxpt reference``: render batches until the standard error reaches a target (:mod:`jaxpt.reference`)."""

from __future__ import annotations

import argparse
import sys

from jaxpt.cli._common import (
    INTERRUPTED,
    INTERRUPTS,
    MKDIR_NOTE,
    add_scene_args,
    check_output,
    command_error,
    load_scene_args,
    positive_float,
    positive_int,
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``reference`` to ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    from jaxpt.reference import DEFAULT_BATCH_SPP, MIN_BATCHES, STATISTICS

    p = subparsers.add_parser(
        "reference", help="render a reference until its standard error reaches a target",
        description="Render independent batches of --batch-spp samples per pixel until the chosen "
                    "statistic of the per-pixel standard error (std of the batch images, ddof=1, "
                    "/ sqrt(batches)) is at most --stderr (after at least --min-batches batches), or "
                    "--max-spp is reached. The number of batches follows from the stopping rule, so "
                    "--batches here is the least number of batches (the same as --min-batches). "
                    "Writes .npz: mean, stderr, spp, batches, dof (batches - 1), meta (JSON); "
                    f"{MKDIR_NOTE}.")
    add_scene_args(p, spp=None)
    p.add_argument("--stderr", type=positive_float, required=True, dest="target_stderr",
                   help="target standard error (absolute, linear radiance)")
    p.add_argument("--max-spp", type=positive_int, default=65536,
                   help="stop at this many spp, rounded down to whole batches (default 65536)")
    p.add_argument("--batch-spp", type=positive_int, default=DEFAULT_BATCH_SPP,
                   help=f"samples per pixel of one batch (default {DEFAULT_BATCH_SPP})")
    p.add_argument("--statistic", choices=STATISTICS, default="mean",
                   help="mean or 90th percentile of the stderr over pixels with nonzero stderr (default mean)")
    p.add_argument("--min-batches", "--batches", type=positive_int, default=MIN_BATCHES, dest="min_batches",
                   help=f"render at least this many batches before the target may stop the render "
                        f"(at least 2; default {MIN_BATCHES}); the stderr has batches - 1 degrees of freedom")
    p.add_argument("--require-target", action="store_true",
                   help="exit with status 1 if --max-spp stopped the render before the target")
    p.add_argument("-o", "--output", required=True, help="output .npz")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``jaxpt reference``; returns the exit code."""
    from pathlib import Path

    from jaxpt.errors import RenderSettingsError, SceneError
    from jaxpt.reference import ReferenceInterrupted, render_reference, save_reference

    out = Path(args.output)
    try:
        check_output(args.output, "-o", "a reference", (".npz",))
        if args.max_spp // args.batch_spp < 2:
            raise ValueError(f"--max-spp {args.max_spp} allows fewer than 2 batches of --batch-spp "
                             f"{args.batch_spp} (a standard error needs at least 2)")
        scene = load_scene_args(args)
        ref = render_reference(scene, args.target_stderr, max_spp=args.max_spp, seed=args.seed,
                               batch_spp=args.batch_spp, statistic=args.statistic,
                               min_batches=args.min_batches, lanes=args.lanes,
                               progress=not args.no_progress)
    except (SceneError, RenderSettingsError, ValueError) as exc:
        return command_error("reference", exc)
    except ReferenceInterrupted as stop:  # keep what is finished: a valid estimate at fewer spp
        INTERRUPTS.acknowledge()
        save_reference(out, stop.reference)
        print(f"jaxpt reference: interrupted (Ctrl-C): {out} holds the {stop.reference.batches} finished "
              f"batches, {stop.reference.spp} spp, {stop.reference.meta['statistic']} stderr "
              f"{stop.reference.meta['error']:.4g}; the target was not reached", file=sys.stderr)
        return INTERRUPTED
    save_reference(out, ref)
    m = ref.meta
    verdict = "reached" if m["reached"] else "NOT reached (stopped at --max-spp)"
    print(f"reference {scene.source} {m['width']}x{m['height']}: {ref.spp} spp in {ref.batches} batches "
          f"of {m['batch_spp']}, {m['statistic']} stderr {m['error']:.4g}, target {m['target']:.4g} "
          f"{verdict}, {m['seconds']:.1f} s -> {out}")
    if m["heavy_blocks"]:
        print(f"jaxpt reference: warning: {m['heavy_blocks']} {m['block']}x{m['block']} pixel blocks (per channel) are "
              "heavy-tailed: too few batches met their rare bright paths, so their stated error is too small; "
              f"{out.name} holds their third moments and jaxpt compare leaves them unjudged (more --max-spp "
              "reduces them)", file=sys.stderr)
    if not m["reached"]:
        why = (f"{m['heavy_blocks']} heavy-tailed pixel blocks" if m["error"] <= m["target"]
               else f"{m['statistic']} stderr {m['error']:.4g}")
        print(f"jaxpt reference: warning: target stderr {m['target']:.4g} not reached "
              f"({why} at {ref.spp} spp)", file=sys.stderr)
        if args.require_target:
            return 1
    return 0
