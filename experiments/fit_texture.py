"""Recover a 64x64 albedo texture on the Cornell box's back wall from a few views.

The bundled box with its back wall as a textured rectangle (a known 64x64 pattern) is rendered
from ``--views`` cameras at 512 spp; ``jaxpt.fit`` then recovers the texture from a uniform grey
start with projected Adam and fresh noise (``--spp`` per view and step) and a light smoothness
prior. Prints the texel RMSE against the truth per iteration, the seconds per iteration and the
peak memory (max RSS), and saves a figure: loss and texel RMSE curves, truth / start / fit textures.

    python experiments/fit_texture.py [--steps 100] [--spp 4] [--res 96] [--views 3] [-o fit_texture.png]
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np

import jaxpt
from jaxpt.fitting import Target

ROOT = Path(__file__).resolve().parents[1]


def true_texture(n: int = 64) -> np.ndarray:
    """A 64x64 pattern in [0.05, 0.9]: a colour gradient, a checkerboard band and a disc."""
    y, x = (np.mgrid[0:n, 0:n] + 0.5) / n
    img = np.stack([0.15 + 0.7 * x, 0.15 + 0.6 * y, 0.5 - 0.35 * x * y], axis=-1)
    band = (y > 0.6) & (y < 0.8)
    checker = ((np.floor(x * 8) + np.floor(y * 8)) % 2 == 0)
    img[band & checker] = [0.85, 0.85, 0.1]
    img[(x - 0.35) ** 2 + (y - 0.3) ** 2 < 0.15**2] = [0.1, 0.2, 0.8]
    return np.clip(img, 0.05, 0.9).astype(np.float32)


def textured_box(texture: np.ndarray, res: int):
    data = json.loads((ROOT / "data" / "cornell" / "scene.json").read_text())
    for m in data["meshes"]:
        if m.get("file") == "back.obj":  # the same square as a rectangle, which has uv
            del m["file"]
            m.update(shape="rectangle", to_world=[{"translate": [0, 0, -1]}], material="back")
    data["materials"]["back"] = {"albedo": texture}
    data["camera"].update(width=res, height=res)
    return jaxpt.scene.scene_from_dict(data, ROOT / "data" / "cornell", "<textured box>")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--res", type=int, default=96)
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--learning-rate", type=float, default=0.05)
    ap.add_argument("--smoothness", type=float, default=0.01)
    ap.add_argument("-o", "--output", default="fit_texture.png")
    args = ap.parse_args()
    truth = true_texture()
    scene = textured_box(truth, args.res)
    eyes = [(0.0, 0.0, 3.9), (-1.3, 0.2, 3.6), (1.3, -0.2, 3.6), (0.0, 0.9, 3.7)][: args.views]
    cams = [jaxpt.make_camera(list(e), [0, 0, -0.5], [0, 1, 0], 39.3077, args.res, args.res) for e in eyes]
    t0 = time.perf_counter()
    targets = [Target(np.asarray(jaxpt.render(scene.with_camera(c), 512, 100 + i, progress=False)), camera=c)
               for i, c in enumerate(cams)]
    print(f"targets: {len(cams)} views of {args.res}x{args.res} at 512 spp in {time.perf_counter() - t0:.1f} s")
    rmse: list[float] = []
    stamps: list[float] = []

    def record(step: int, values: dict) -> None:
        rmse.append(float(np.sqrt(np.mean((values["back.albedo"] - truth) ** 2))))
        stamps.append(time.perf_counter())
        if step % 10 == 0:
            print(f"  step {step:4d}  texel RMSE {rmse[-1]:.4f}")

    t0 = time.perf_counter()
    res = jaxpt.fit(scene, targets, params=["back.albedo"], solver="adam", fresh_noise=True, spp=args.spp,
                    steps=args.steps, start=0.5, learning_rate=args.learning_rate, smoothness=args.smoothness,
                    callback=record)
    seconds = time.perf_counter() - t0
    fitted = res.params["back.albedo"]
    final = float(np.sqrt(np.mean((fitted - truth) ** 2)))
    per_step = np.diff(stamps)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"texel RMSE: start {rmse[0]:.4f} -> after {args.steps} steps {final:.4f}")
    print(f"{seconds:.1f} s in all ({stamps[0] - t0:.1f} s to the first step, compile included); "
          f"{np.median(per_step):.3f} s per step (median); peak memory (max RSS) {peak:.0f} MiB")
    from matplotlib.figure import Figure

    from jaxpt.io import srgb_encode

    fig = Figure(figsize=(13, 3.4))
    ax = fig.add_subplot(1, 5, 1)
    ax.semilogy(res.history)
    ax.set_title("loss (fresh noise)")
    ax.set_xlabel("step")
    ax = fig.add_subplot(1, 5, 2)
    ax.plot(rmse)
    ax.set_title("texel RMSE")
    ax.set_xlabel("step")
    for j, (title, img) in enumerate((("truth", truth), ("start", np.full_like(truth, 0.5)),
                                      (f"fit (RMSE {final:.3f})", fitted))):
        a = fig.add_subplot(1, 5, 3 + j)
        a.imshow(srgb_encode(img))
        a.set_title(title)
        a.axis("off")
    fig.tight_layout()
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
