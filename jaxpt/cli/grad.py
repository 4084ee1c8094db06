"""``jaxpt grad``: an image loss and its path-replay gradient w.r.t. the albedos, as JSON."""

from __future__ import annotations

import argparse
import time

from jaxpt.cli._common import (
    MKDIR_NOTE,
    add_scene_args,
    check_batches,
    check_output,
    load_scene_args,
    nonnegative_int,
    write_json,
)
from jaxpt.io import ImageFileError


def add_parser(sub) -> argparse.ArgumentParser:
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
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from jaxpt.gradients import l2_loss, render_and_grad, sum_loss
    from jaxpt.io import load_image

    check_output(args.output, "-o", "the gradients file", (".json",))
    check_batches(args)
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
    write_json(args.output, out)
    print(f"loss {res.loss:.6g}; gradients of {len(scene.material_names)} materials from {res.batches} "
          f"batches in {time.perf_counter() - t0:.2f} s -> {args.output}")
    return 0
