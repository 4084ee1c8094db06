"""Render benchmark: compile time, path samples/s, rays/s and peak memory.

Scenes: the bundled Cornell box (36 triangles) at 128x128, and a large mesh (a displaced icosphere,
~164k triangles by default) inside a lit box. Unbounded depth, Russian roulette from depth 5.

    python experiments/bench_render.py [--spp 64] [--integrator mis] [--lanes 8192] [--large-subdiv 7]

Samples/s counts camera paths (spp x pixels); rays/s counts closest-hit rays (path segments) and
shadow rays separately, measured after a warm-up call (compile time is the first call's extra time).
Peak memory is the process's maximum resident set size (includes JAX/XLA itself, ~0.4 GB).
"""

from __future__ import annotations

import argparse
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

import jaxpt
from jaxpt.integrators import primal_images_and_counts
from jaxpt.rendering.core import plan_render
from jaxpt.sampling import seed_key


def large_scene(subdivisions: int, width: int, floor_size: float = 0.0) -> jaxpt.Scene:
    """A bumpy icosphere (20 * 4^subdivisions triangles) under an area light; with ``floor_size`` > 0
    also on a floor of that size ("teapot in a stadium" for a uniform grid when it is large)."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.6)
    v = np.asarray(sphere.vertices)
    bump = 1.0 + 0.08 * np.sin(9 * v[:, 0]) * np.sin(11 * v[:, 1]) * np.sin(7 * v[:, 2])
    v = v * bump[:, None]
    light = trimesh.creation.box(extents=(0.8, 0.02, 0.8))
    meshes = [jaxpt.MeshSpec(v, sphere.faces, "white", name="sphere"),
              jaxpt.MeshSpec(np.asarray(light.vertices) + [0, 0.9, 0], light.faces, "white", (10.0, 10.0, 10.0),
                             name="light")]
    if floor_size > 0:
        floor = trimesh.creation.box(extents=(floor_size, 0.02, floor_size))
        meshes.append(jaxpt.MeshSpec(np.asarray(floor.vertices) - [0, 0.7, 0], floor.faces, "white", name="floor"))
    cam = jaxpt.CameraSpec(eye=(0, 0.3, 1.9), target=(0, 0, 0), fov=45, width=width, height=width)
    return jaxpt.build_scene(meshes, {"white": [0.7, 0.7, 0.7]}, cam, source=f"<bumpy icosphere s{subdivisions}>")


def bench(scene: jaxpt.Scene, spp: int, lanes: int, repeats: int = 2) -> dict:
    plan = plan_render(scene, spp, batches=1, lanes=lanes, group=1)
    fn = jax.jit(primal_images_and_counts, static_argnames=("work",))
    root = seed_key(0)
    t0 = time.perf_counter()
    img, counts = fn(scene, root, jnp.int32(0), work=plan.work)
    jax.block_until_ready(img)
    first = time.perf_counter() - t0
    best = np.inf
    for r in range(repeats):
        t0 = time.perf_counter()
        img, counts = fn(scene, root, jnp.int32(r + 1), work=plan.work)
        jax.block_until_ready(img)
        best = min(best, time.perf_counter() - t0)
    it, seg, shadow = (int(x) for x in np.asarray(counts)[:3])
    samples = spp * scene.camera.num_pixels
    return {"compile_s": first - best, "run_s": best, "samples_per_s": samples / best,
            "rays_per_s": seg / best, "shadow_rays_per_s": shadow / best, "segments_per_sample": seg / samples,
            "iterations": it, "lane_utilisation": seg / (it * min(lanes, samples))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--large-spp", type=int, default=4)
    ap.add_argument("--integrator", default="mis", choices=["mis", "nee", "path"])
    ap.add_argument("--lanes", type=int, default=8192)
    ap.add_argument("--large-subdiv", type=int, default=7, help="icosphere subdivisions (7: 328k triangles)")
    ap.add_argument("--floor", type=float, default=0.0, help="add a floor of this size (6: teapot in a stadium)")
    ap.add_argument("--skip-large", action="store_true")
    args = ap.parse_args()
    print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({jax.device_count()} device(s))")
    rows = []
    cornell = jaxpt.load_scene("data/cornell/scene.json").with_settings(width=128, height=128,
                                                                        integrator=args.integrator)
    rows.append(("cornell 128x128", cornell, bench(cornell, args.spp, args.lanes)))
    no_rr = cornell.with_settings(rr_depth=100_000)
    rows.append(("cornell 128x128, no roulette", no_rr, bench(no_rr, args.spp, args.lanes)))
    if not args.skip_large:
        t0 = time.perf_counter()
        big = large_scene(args.large_subdiv, 128, args.floor).with_settings(integrator=args.integrator)
        build = time.perf_counter() - t0
        rows.append((f"icosphere {big.num_triangles} tris (scene+grid build {build:.1f} s)", big,
                     bench(big, args.large_spp, args.lanes)))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"integrator {args.integrator}, lanes {args.lanes}, unbounded depth, rr_depth 5")
    print(f"{'scene':58s} {'accel':10s} {'compile s':>9s} {'Msamples/s':>10s} {'Mrays/s':>8s} "
          f"{'Mshadow/s':>9s} {'seg/sample':>10s} {'lane use':>8s}")
    for name, scene, r in rows:
        print(f"{name:58s} {scene.accel.name:10s} {r['compile_s']:9.2f} {r['samples_per_s'] / 1e6:10.3f} "
              f"{r['rays_per_s'] / 1e6:8.3f} {r['shadow_rays_per_s'] / 1e6:9.3f} "
              f"{r['segments_per_sample']:10.2f} {r['lane_utilisation']:8.2f}")
    print(f"peak RSS {peak:.0f} MiB")


if __name__ == "__main__":
    main()
