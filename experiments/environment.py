"""Environment lighting: the spot mesh (data/meshes) on a floor under a procedural sky with a sun,
rendered with BSDF sampling only ("path") and with MIS (the sky importance-sampled), at the same
spp, against a high-spp MIS reference; prints RMSE and times, writes
``experiments/figures/environment.png`` (the sky map, the three renders, the error maps).

    python experiments/environment.py [--spp 64] [--size 64] [--reference-spp 2048]

The sky: 128 x 64 texels, a vertical gradient (blue-ish at the zenith, pale at the horizon, a dark
ground) and a sun of 4 x 2 texels at 35 degrees elevation whose texels are 200 x the sky.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def sky(width: int = 128) -> np.ndarray:
    """The procedural (H, W, 3) equirectangular map (Mitsuba's orientation, +y = top row)."""
    h = width // 2
    theta = np.pi * np.arange(h) / (h - 1)  # row j sits at theta = pi j / (H - 1)
    up = np.cos(theta)[:, None, None]
    zenith, horizon, ground = np.array([0.25, 0.45, 0.9]), np.array([0.9, 0.9, 0.95]), np.array([0.1, 0.09, 0.08])
    t = np.clip(up, 0.0, 1.0)
    img = np.where(up >= 0, horizon * (1 - t) + zenith * t, ground)
    img = np.broadcast_to(img, (h, width, 3)).copy()
    row = round((90 - 35) / 180 * (h - 1))
    img[row:row + 2, width // 3:width // 3 + 4] = 200.0 * np.array([1.0, 0.9, 0.75])
    return img.astype(np.float32)


def scene(integrator: str, size: int):
    import jaxpt
    from jaxpt.environment import EnvironmentSpec
    from jaxpt.mesh_io import read_mesh
    from jaxpt.scene import Material

    v, f = read_mesh(ROOT / "data" / "meshes" / "spot_cornell.obj")
    y0 = float(v[:, 1].min())
    floor = np.array([[-6, y0, -6], [6, y0, -6], [6, y0, 6], [-6, y0, 6]], float)
    meshes = [jaxpt.MeshSpec(v, f, "spot", name="spot"),
              jaxpt.MeshSpec(floor, np.array([[0, 2, 1], [0, 3, 2]]), "floor", name="floor")]
    cam = jaxpt.CameraSpec(eye=(0.0, 0.3, 3.9), target=(0.0, -0.3, 0.0), fov=39.3077, width=size, height=size)
    mats = {"spot": Material("lambertian", (0.8, 0.8, 0.8)), "floor": Material("lambertian", (0.5, 0.45, 0.4))}
    return jaxpt.build_scene(meshes, mats, cam, integrator=integrator, environment=EnvironmentSpec("envmap", texels=sky()))


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxpt
    from jaxpt.io import to_display

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--reference-spp", type=int, default=2048)
    args = ap.parse_args()

    ref = np.asarray(jaxpt.render(scene("mis", args.size), args.reference_spp, 1, progress=False))
    out, rows = {}, []
    for integrator in ("path", "mis"):
        s = scene(integrator, args.size)
        jaxpt.render(s, args.spp, 2, progress=False).block_until_ready()  # compile
        t = time.perf_counter()
        img = np.asarray(jaxpt.render(s, args.spp, 3, progress=False))
        seconds = time.perf_counter() - t
        rmse = float(np.sqrt(np.mean((img - ref) ** 2)))
        out[integrator] = img
        rows.append((integrator, seconds, rmse))
        print(f"{integrator:5s} {args.spp} spp: {seconds:6.2f} s, RMSE {rmse:.4f} vs MIS {args.reference_spp} spp")

    fig, ax = plt.subplots(2, 3, figsize=(11, 7.2))
    ax[0, 0].imshow(to_display(np.minimum(sky(), 1.5) / 1.5))
    ax[0, 0].set_title("sky (128 x 64, sun clipped)")
    ax[0, 1].imshow(to_display(ref))
    ax[0, 1].set_title(f"MIS reference, {args.reference_spp} spp")
    ax[0, 2].axis("off")
    ax[0, 2].text(0, 0.5, "\n".join(f"{n}: {t:.2f} s, RMSE {r:.4f}" for n, t, r in rows), fontsize=11)
    for k, (name, _, rmse) in enumerate(rows):
        ax[1, k].imshow(to_display(out[name]))
        ax[1, k].set_title(f"{name}, {args.spp} spp (RMSE {rmse:.4f})")
    err = np.abs(out["path"] - ref).mean(-1) - np.abs(out["mis"] - ref).mean(-1)
    m = ax[1, 2].imshow(err, cmap="coolwarm", vmin=-np.abs(err).max(), vmax=np.abs(err).max())
    ax[1, 2].set_title("|err path| - |err MIS| (red: MIS better)")
    fig.colorbar(m, ax=ax[1, 2], fraction=0.046)
    for a in ax.ravel():
        a.set_xticks([])
        a.set_yticks([])
    fig.tight_layout()
    path = ROOT / "experiments" / "figures" / "environment.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
