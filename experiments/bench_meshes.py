"""Benchmark on real meshes: the four meshes in the Cornell box (``data/meshes/``) and a 100k+
triangle "scan" alone under a quad light, each next to Mitsuba 3 and Embree when installed.

Per scene and ray-query backend (``--accels``, default ``embree,grid``: the CPU engine and the
JAX grid, both in one run) it prints: triangles, scene load + structure build seconds, the
structure; compile seconds (first render; 0 when already compiled in this process); jaxpt path
samples/s (``mis``, compile excluded) next to Mitsuba 3 ``llvm_ad_rgb`` (``path`` = MIS, same
scene, resolution, spp and depth); closest-hit rays/s next to embreex (single thread) on the
same coherent (camera) and incoherent (random) rays; for the Embree backend, its closest-hit
rays/s inside the render (the native handler's own counters) against the same engine on the
same rays alone (the rays the render traced, recorded, then queried again from jit); and the
process's peak resident memory and the load average.

The scan is a displaced icosphere (``--scan-subdiv`` 7: 327,680 triangles; 8: 1.31M) standing on
nothing, lit by a quad light, or the mesh file ``--scan FILE`` (scaled to height 1). Run from the
repository root (peers: ``pip install ".[bench]"``; Mitsuba's Dr.Jit needs libLLVM >= 16, e.g.
``apt-get install libllvm19``)::

    python experiments/bench_meshes.py                      # 128x128, 16 spp, unbounded depth
    python experiments/bench_meshes.py --res 64 --spp 4 --scenes spot,scan
    python experiments/bench_meshes.py --scenes scan --scan-subdiv 8    # the 1.31M-triangle scan
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

sys.path.insert(0, os.path.dirname(__file__))
from bench_peers import Clock, load_embree, load_mitsuba, random_rays

import jaxpt
from jaxpt.accel import Rays, closest_hit
from jaxpt.camera import generate_rays
from jaxpt.rendering import samples_per_second

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT / "data" / "meshes"
CORNELL = ROOT / "data" / "cornell"


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def scan_scene(folder: Path, subdiv: int, mesh_file: str | None) -> Path:
    """A scene JSON: a scan (a file, or a displaced icosphere) of height 1 on y = -1, lit by a
    quad light 1 unit above it, seen by the Cornell camera; no walls."""
    if mesh_file:
        m = trimesh.load(mesh_file, force="mesh", process=False)
    else:
        m = trimesh.creation.icosphere(subdivisions=subdiv)
        rng = np.random.default_rng(0)
        v = m.vertices
        bump = 1.0 + 0.04 * np.sin(9 * v[:, 0]) * np.sin(11 * v[:, 1]) * np.sin(7 * v[:, 2])
        bump += 0.01 * rng.standard_normal(len(v))
        m = trimesh.Trimesh(v * bump[:, None], m.faces, process=False)
    v = np.asarray(m.vertices, np.float64)
    lo, hi = v.min(0), v.max(0)
    v = (v - [(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2]) / (hi[1] - lo[1]) + [0, -1, 0]
    trimesh.Trimesh(v, m.faces, process=False).export(folder / "scan.obj")
    light = trimesh.Trimesh([[-0.5, 0.5, -0.5], [0.5, 0.5, -0.5], [0.5, 0.5, 0.5], [-0.5, 0.5, 0.5]],
                            [[0, 1, 2], [0, 2, 3]], process=False)  # normal -y (counter-clockwise from below)
    light.export(folder / "light.obj")
    spec = json.loads((CORNELL / "scene.json").read_text())
    spec["materials"] = {"white": {"albedo": [0.8, 0.8, 0.8]}}
    spec["meshes"] = [{"file": "light.obj", "material": "white", "emission": [8.0, 8.0, 8.0]},
                      {"file": "scan.obj", "material": "white"}]
    spec.pop("integrator", None)
    path = folder / "scan.json"
    path.write_text(json.dumps(spec))
    return path


def scene_paths(names: str, folder: Path, subdiv: int, mesh_file: str | None):
    """(name, scene file) of each comma-separated name: a mesh in the box, or ``scan`` (made in ``folder``)."""
    for name in names.split(","):
        yield name, scan_scene(folder, subdiv, mesh_file) if name == "scan" else MESHES / f"{name}_cornell.json"


def mitsuba_dict(mi, scene_file: Path, res: int, spp: int, max_depth: int) -> dict:
    """A jaxpt scene file (Lambertian materials) as a Mitsuba dict scene: the same OBJ files."""
    spec = json.loads(scene_file.read_text())
    cam = spec["camera"]
    d = {"type": "scene",
         "integrator": {"type": "path", "max_depth": max_depth, "rr_depth": 5},
         "sensor": {"type": "perspective", "fov": float(cam["fov"]), "fov_axis": cam.get("fov_axis", "x"),
                    "to_world": mi.ScalarTransform4f().look_at(origin=cam["eye"], target=cam["target"],
                                                               up=cam["up"]),
                    "sampler": {"type": "independent", "sample_count": spp},
                    "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"},
                             "pixel_format": "rgb"}}}
    for name, m in spec["materials"].items():
        d[f"mat-{name}"] = {"type": "diffuse", "id": f"mat-{name}",
                            "reflectance": {"type": "rgb", "value": m["albedo"]}}
    for i, mesh in enumerate(spec["meshes"]):
        shape = {"type": "obj", "filename": str((scene_file.parent / mesh["file"]).resolve()),
                 "face_normals": True, "bsdf": {"type": "ref", "id": f"mat-{mesh['material']}"}}
        if "emission" in mesh:
            shape["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": mesh["emission"]}}
        d[f"shape-{i}"] = shape
    return d


def load() -> str:
    return "load average " + " / ".join(f"{x:.2f}" for x in os.getloadavg())


def engine_inside_render(scene, args) -> str:
    """The Embree handler's closest-hit rays/s inside a render (its own counters), and the same
    engine alone on the same rays (recorded during the render, then one jitted query)."""
    import ctypes

    from jaxpt.accel import _embree

    lib = _embree.native()
    rays, ns = ctypes.c_int64(), ctypes.c_int64()
    lib.jaxpt_embree_counters(0, ctypes.byref(rays), ctypes.byref(ns), 1)
    lib.jaxpt_embree_record(1 << 20)
    jaxpt.render(scene, spp=args.spp, seed=7, progress=False)
    lib.jaxpt_embree_counters(0, ctypes.byref(rays), ctypes.byref(ns), 1)
    inside = rays.value / max(ns.value, 1) * 1e3
    rows = np.zeros((1 << 20, 8), np.float32)
    n = int(lib.jaxpt_embree_recorded(rows.ctypes.data, len(rows)))
    lib.jaxpt_embree_record(0)
    rows = rows[:n]
    rec = Rays.make(rows[:, 0:3], rows[:, 3:6], rows[:, 6], rows[:, 7].view(np.int32))
    q = jax.jit(lambda r: closest_hit(scene.accel, r))
    jax.block_until_ready(q(rec))
    best = np.inf
    for _ in range(3):
        with Clock() as c:
            jax.block_until_ready(q(rec))
        best = min(best, c.wall)
    alone = n / best / 1e6
    return (f"  embree closest hit inside the render {inside:.2f} M rays/s; alone on the same {n:,} rays "
            f"{alone:.2f} M rays/s -> {inside / alone:.0%}")


def bench_scene(name: str, path: Path, args, mitsuba, embree, kind: str) -> None:
    with Clock() as c_load:
        scene = jaxpt.load_scene(path, accel_kind=kind)
    scene = scene.with_settings(width=args.res, height=args.res, max_depth=args.max_depth)
    if args.lanes:
        scene = scene.with_options(scene.options.replace(lanes=args.lanes))
    acc = scene.accel
    bound = f", step bound {acc.step_bound}" if acc.bounded else ""
    print(f"\n{name} [{acc.name}]: {scene.num_triangles:,} triangles, load + build {c_load.wall:.2f} s, "
          f"{acc.describe()}{bound}; {load()}", flush=True)
    first = jaxpt.render(scene, spp=1, seed=0, progress=False, return_stderr=True)
    print(f"  compile {first.compile_seconds:.2f} s (first render, 1 spp: {first.seconds:.2f} s); "
          f"peak memory so far {peak_mib():.0f} MiB", flush=True)
    best = None
    for r in range(args.repeat):
        res = jaxpt.render(scene, spp=args.spp, seed=1 + r, progress=False, return_stderr=True)
        sps = samples_per_second(res, scene)
        best = sps if best is None else max(best, sps)
    mean = np.asarray(res.image).mean(axis=(0, 1))
    line = f"  jaxpt mis {best / 1e6:.3f} M samples/s, image mean {np.round(mean, 4).tolist()}"
    if mitsuba is not None:
        mi, _ = mitsuba
        ms = mi.load_dict(mitsuba_dict(mi, path, args.res, args.spp, args.max_depth))
        np.array(mi.render(ms, spp=args.spp, seed=0))  # JIT warm-up
        with Clock() as cm:
            img = np.array(mi.render(ms, spp=args.spp, seed=1))
        msps = args.res * args.res * args.spp / cm.wall
        line += (f"; mitsuba {msps / 1e6:.3f} M samples/s, image mean {np.round(img.mean(axis=(0, 1)), 4).tolist()}"
                 f" -> jaxpt/mitsuba {best / msps:.2f}x")
    print(line + f"; {load()}", flush=True)
    if acc.name == "embree":
        print(engine_inside_render(scene, args), flush=True)

    # closest hit: coherent camera rays and incoherent random rays
    n = args.rays
    side = int(np.sqrt(n))
    cam = scene.camera.with_resolution(side, side)
    pix = jnp.arange(side * side, dtype=jnp.int32)
    o_c, d_c = (np.asarray(x) for x in generate_rays(cam, pix, jnp.full((side * side, 5), 0.5)))
    verts = np.asarray(scene.triangles, np.float64)
    o_i, d_i = random_rays(verts, side * side)
    for label, o, d in (("coherent", o_c, d_c), ("incoherent", o_i, d_i)):
        rays = Rays.make(o, d)
        closest_hit(acc, rays).t.block_until_ready()
        with Clock() as cj:
            h = closest_hit(acc, rays)
            h.t.block_until_ready()
        row = f"  closest hit {label}: jaxpt {len(o) / cj.wall / 1e6:.2f} M rays/s"
        if embree is not None:
            rtcore_scene, TriangleMesh = embree
            es = rtcore_scene.EmbreeScene()
            TriangleMesh(es, verts.astype(np.float32))
            es.run(o[:16], d[:16], output=1)  # BVH build
            with Clock() as ce:
                es.run(o, d, output=1)
            row += f", embree {len(o) / ce.wall / 1e6:.2f} M rays/s -> jaxpt/embree {ce.wall / cj.wall * 100:.0f} %"
        print(row, flush=True)
    print(f"  peak memory so far {peak_mib():.0f} MiB", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", default="spot,cow,teapot,homer,scan")
    p.add_argument("--res", type=int, default=128)
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--max-depth", type=int, default=-1)
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--rays", type=int, default=512 * 512, help="closest-hit rays per ray set")
    p.add_argument("--scan", default=None, help="a mesh file to use as the scan (default: generated)")
    p.add_argument("--scan-subdiv", type=int, default=7, help="icosphere subdivisions of the generated scan")
    p.add_argument("--no-peers", action="store_true", help="skip Mitsuba and Embree")
    p.add_argument("--accels", default="embree,grid", help="ray-query backends to run, in this order")
    p.add_argument("--lanes", type=int, default=None, help="paths in flight (default: the renderer's)")
    args = p.parse_args()
    mitsuba = embree = None
    if not args.no_peers:
        mitsuba, why = load_mitsuba(None)
        if why:
            print(why)
        embree, why = load_embree()
        if why:
            print(why)
    print(f"jaxpt {jaxpt.__version__}, {args.res}x{args.res}, {args.spp} spp, max_depth {args.max_depth}; "
          f"{time.strftime('%Y-%m-%d %H:%M')}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, path in scene_paths(args.scenes, Path(tmp), args.scan_subdiv, args.scan):
            for kind in args.accels.split(","):
                bench_scene(name, path, args, mitsuba, embree, kind)


if __name__ == "__main__":
    main()
