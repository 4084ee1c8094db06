"""Side-by-side benchmark of jaxpt against two established CPU ray tracers.

* Embree (through ``embreex``, the binding trimesh uses for its optional ray backend), closest-hit
  throughput in rays/s on identical rays, plus the agreement of the answers.
* Mitsuba 3 (``mitsuba``, variant ``llvm_ad_rgb``), path samples/s on the bundled Cornell box,
  plus the image means (both are unbiased estimates of the same scene).

Both peers are optional: install them with ``pip install ".[bench]"`` (or ``pip install embreex
mitsuba``); a peer that cannot be imported is skipped with a message. Run from the repository root::

    .venv/bin/python experiments/bench_peers.py            # default (modest) sizes
    .venv/bin/python experiments/bench_peers.py --quick    # smaller, a smoke run
    .venv/bin/python experiments/bench_peers.py --skip-render / --skip-hits

Closest hit: scenes (a) the Cornell box (36 triangles), (b) a bumpy icosphere (``--big-subdiv``,
7: 327,680 triangles) and (c) many small spheres inside a large closed box (~80k triangles). Per scene
two ray sets: coherent (pinhole camera, ``--cam`` squared rays) and incoherent (as many rays with
origins uniform in the scene bounds and uniform directions). jaxpt: ``build_accel(tris, kind="auto")``
then the jitted ``closest_hit``; Embree: ``EmbreeScene.run(o, d, output=1)`` (returns t, triangle id,
u, v and normal, like jaxpt's ``Hit``). Each query is run once as warm-up (jaxpt: compilation; Embree:
BVH build, which embreex does on the first query), then the best of ``--repeat`` runs is timed.
"agree" is the fraction of rays where hit/miss agree and, for hits, ``|t_jaxpt - t_embree| <= 1e-4
max(t_jaxpt, t_embree)``; "same tri" counts rays with the same triangle id too (ties on shared edges
may pick either triangle).

Render: 128x128 (``--res``), ``--spp`` samples per pixel, unbounded depth, Russian roulette from depth
5. Mitsuba's ``path`` integrator (which combines emitter sampling and BSDF sampling by MIS, i.e. the
same estimator as jaxpt's ``mis``) with an ``independent`` sampler, box filter and the camera and
materials of ``data/cornell/scene.json``, built as a dict scene from the OBJ files; jaxpt with
``mis`` (default) and ``path`` (BSDF sampling only, a different and noisier estimator). One warm-up
render (reported separately: compilation / kernel JIT, both libraries also have on-disk caches that
make a second process start faster), then the best of ``--repeat`` renders with other seeds. Image
means are averaged over all renders of an estimator (warm-up included), +- the standard error from
the per-pixel spread over those renders, and compared with the 65,536-spp Mitsuba reference mean in ``data/cornell/README.md`` (the box filter makes
the image mean independent of the resolution).

Threads: Mitsuba (Dr.Jit's LLVM backend) uses all cores by default (``--threads`` sets Dr.Jit's thread
count); embreex's ``run`` traces the rays one by one in a single thread (Embree's BVH build uses its
own thread pool, all cores); XLA:CPU uses its intra-op thread pool (all cores). The header line
prints what each library reports, and every timing row prints the CPU time / wall time ratio of
the process (the number of cores effectively busy).
"""

from __future__ import annotations

import argparse
import glob
import importlib.metadata
import json
import os
import platform
import re
import shlex
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

import jaxpt
from jaxpt.accel import Rays, available_accels, build_accel, closest_hit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CORNELL = os.path.join(ROOT, "data", "cornell")
#: Image mean (R, G, B) of the 65,536-spp Mitsuba 3.9.1 reference, from data/cornell/README.md.
REFERENCE_MEAN = (0.244403, 0.141429, 0.060002)
REFERENCE_MEAN_SE = (3.2e-5, 2.3e-5, 1.1e-5)


# ---------------------------------------------------------------------------------------------
# optional peers


def load_embree():
    """(rtcore_scene module, TriangleMesh class) or the reason they are unavailable."""
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except (ImportError, OSError) as e:  # not installed, or a broken binary wheel
        return None, f"embreex not importable ({type(e).__name__}: {e}); pip install embreex"
    return (rtcore_scene, TriangleMesh), None


def newest_libllvm() -> tuple[str, int] | None:
    """(path, major version) of the newest ``libLLVM`` shared library in the usual places."""
    found = []
    dirs = ["/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64", "/usr/lib",
            "/usr/local/lib", *glob.glob("/usr/lib/llvm-*/lib"), "/opt/homebrew/opt/llvm/lib"]
    for d in dirs:
        for f in glob.glob(os.path.join(d, "libLLVM*.so*")) + glob.glob(os.path.join(d, "libLLVM*.dylib")):
            m = re.match(r"libLLVM(?:-|\.so\.|\.)(\d+)", os.path.basename(f))
            if m and os.path.isfile(f):
                found.append((int(m.group(1)), f))
    if not found:
        return None
    major, path = max(found)
    return path, major


def load_mitsuba(threads: int | None):
    """(mitsuba module, drjit module) with variant llvm_ad_rgb, or the reason they are unavailable.

    Dr.Jit's LLVM backend loads ``libLLVM.so`` (whichever version that link names) unless
    ``DRJIT_LIBLLVM_PATH`` says otherwise. With LLVM 15 (Debian 12's default) its kernels abort the
    whole process ("LLVM ERROR: Cannot select: ... fminimum"; LLVM 14 is refused as too old), so when
    the variable is unset we point it at the newest libLLVM installed (``apt-get install libllvm19``).
    """
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        lib = newest_libllvm()
        if lib is not None:
            os.environ["DRJIT_LIBLLVM_PATH"] = lib[0]
            if lib[1] < 16:
                print(f"warning: newest libLLVM found is {lib[0]} (LLVM {lib[1]}); Dr.Jit kernels may abort "
                      f"with 'Cannot select: fminimum' on it: install a newer one (apt-get install libllvm19)")
    try:
        import drjit as dr
        import mitsuba as mi

        mi.set_variant("llvm_ad_rgb")
        if threads:
            dr.set_thread_count(threads)
    except (ImportError, OSError, RuntimeError, AttributeError) as e:  # e.g. no usable LLVM found
        return None, f"mitsuba (llvm_ad_rgb) not usable ({type(e).__name__}: {e}); pip install mitsuba"
    return (mi, dr), None


def version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "-"


class Clock:
    """Wall and process CPU time of a block: ``.wall``, ``.cores`` (CPU time / wall time)."""

    def __enter__(self):
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self._w
        self.cores = (time.process_time() - self._c) / max(self.wall, 1e-9)


def best_of(fn, repeat: int) -> tuple[float, float, object]:
    """(best wall s, CPU/wall of that run, last output) over ``repeat`` calls of ``fn()``."""
    best, cores, out = np.inf, 0.0, None
    for _ in range(repeat):
        with Clock() as c:
            out = fn()
        if c.wall < best:
            best, cores = c.wall, c.cores
    return best, cores, out


# ---------------------------------------------------------------------------------------------
# scenes and rays


def cornell_triangles() -> np.ndarray:
    files = sorted(glob.glob(os.path.join(CORNELL, "*.obj")))
    return np.concatenate([trimesh.load(f, force="mesh", process=False).triangles for f in files])


def bumpy_icosphere(subdivisions: int) -> np.ndarray:
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.6)
    v = np.asarray(s.vertices)
    v = v * (1.0 + 0.08 * np.sin(9 * v[:, 0]) * np.sin(11 * v[:, 1]) * np.sin(7 * v[:, 2]))[:, None]
    return v[np.asarray(s.faces)]


def spheres_in_box(count: int, subdivisions: int, radius: float, extent: float, seed: int = 0) -> np.ndarray:
    """``count`` small icospheres with centres uniform in the inner 80 % of a closed cube of side
    ``extent`` (the cube's 12 triangles included)."""
    rng = np.random.default_rng(seed)
    unit = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius).triangles
    centres = rng.uniform(-0.4 * extent, 0.4 * extent, (count, 1, 1, 3))
    balls = (unit[None] + centres).reshape(-1, 3, 3)
    box = trimesh.creation.box(extents=(extent,) * 3).triangles
    return np.concatenate([balls, box])


def pinhole_rays(eye, target, fov_x: float, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre pinhole rays (w*h, 3), ``fov_x`` the full horizontal angle in degrees, up = +y."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    t = np.tan(np.radians(fov_x) / 2)
    u, v = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    d = fwd + ((2 * u - 1) * t)[..., None] * right + ((1 - 2 * v) * t * h / w)[..., None] * up
    d = d.reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.broadcast_to(eye, d.shape).astype(np.float32), d.astype(np.float32)


def random_rays(tris: np.ndarray, n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = tris.reshape(-1, 3)
    o = rng.uniform(pts.min(0), pts.max(0), (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o.astype(np.float32), d.astype(np.float32)


# ---------------------------------------------------------------------------------------------
# closest hit


def bench_hits(args, embree) -> list[dict]:
    cam = args.cam
    n_inc = cam * cam
    scenes = [
        ("cornell", cornell_triangles(), ((0, 0, 3.9), (0, 0, 0), 39.3077)),
        (f"bumpy icosphere({args.big_subdiv})", bumpy_icosphere(args.big_subdiv),
         ((0, 0.3, 1.9), (0, 0, 0), 45.0)),
        (f"{args.spheres} spheres in box", spheres_in_box(args.spheres, 2, 0.15, 10.0),
         ((0, 0.5, 4.9), (0, 0, 0), 60.0)),  # camera inside the closed box
    ]
    rows = []
    for name, tris, (eye, target, fov) in scenes:
        tris = np.asarray(tris, np.float32)
        with Clock() as cb:
            acc = build_accel(tris, kind="auto")
            jax.block_until_ready(acc)
        esc = None
        if embree is not None:
            rtcore_scene, TriangleMesh = embree
            esc = rtcore_scene.EmbreeScene()
            TriangleMesh(esc, tris)  # triangle soup (N, 3, 3): primID = our triangle index
        print(f"{name}: N={len(tris)} jaxpt accel {acc.describe()} (build {cb.wall:.2f} s)",
              flush=True)
        sets = [("coherent", *pinhole_rays(eye, target, fov, cam, cam)),
                ("incoherent", *random_rays(tris, n_inc))]
        for i, (rays, o, d) in enumerate(sets):
            r = len(o)
            oj, dj = jnp.asarray(o), jnp.asarray(d)
            rays_j = Rays.make(oj, dj)

            def run_j(acc=acc, rays_j=rays_j):
                return jax.block_until_ready(closest_hit(acc, rays_j))

            with Clock() as cw:
                run_j()
            tj, cj, hj = best_of(run_j, args.repeat)
            row = {"scene": name, "n": len(tris), "rays": rays, "r": r, "kind": acc.name, "j_build": cb.wall,
                   "j_warm": cw.wall - tj if i == 0 else None, "j_rps": r / tj, "j_cores": cj,
                   "hit": float(np.mean(np.asarray(hj.tri) >= 0))}
            if esc is not None:
                with Clock() as ew:  # first query commits the scene (BVH build)
                    esc.run(o, d, output=1)
                te, ce, he = best_of(lambda esc=esc, o=o, d=d: esc.run(o, d, output=1), args.repeat)
                t_j, id_j = np.asarray(hj.t), np.asarray(hj.tri)
                id_e = np.asarray(he["primID"])
                t_e = np.asarray(he["tfar"])
                hit_j, hit_e = id_j >= 0, id_e >= 0
                both = hit_j & hit_e
                t_ok = np.abs(np.where(both, t_j, 0) - np.where(both, t_e, 0)) <= 1e-4 * np.where(
                    both, np.maximum(t_j, t_e), 0)
                agree = (hit_j == hit_e) & (~both | t_ok)
                row.update(e_warm=ew.wall - te if i == 0 else None, e_rps=r / te, e_cores=ce,
                           agree=float(np.mean(agree)), same_tri=float(np.mean(agree & (id_j == id_e))),
                           hitmiss=int(np.sum(hit_j != hit_e)))
            rows.append(row)
            print("  " + format_hit_row(row), flush=True)
    return rows


HIT_HEADER = (f"{'scene':<24} {'N':>7} {'rays':<10} {'R':>7} {'accel':<10} {'jaxpt Mr/s':>10} "
              f"{'cores':>5} {'embree Mr/s':>11} {'cores':>5} {'jaxpt/embree':>12} {'hit':>5} "
              f"{'agree':>7} {'same tri':>8} {'hit!=':>5}  warm-up s (jaxpt compile / embree build)")


def format_hit_row(x: dict) -> str:
    s = (f"{x['scene']:<24} {x['n']:>7} {x['rays']:<10} {x['r']:>7} {x['kind']:<10} "
         f"{x['j_rps'] / 1e6:>10.3f} {x['j_cores']:>5.2f} ")
    if "e_rps" in x:
        s += (f"{x['e_rps'] / 1e6:>11.3f} {x['e_cores']:>5.2f} {x['j_rps'] / x['e_rps']:>11.1%} "
              f"{x['hit']:>5.3f} {x['agree']:>7.4f} {x['same_tri']:>8.4f} {x['hitmiss']:>5}")
    else:
        s += f"{'-':>11} {'-':>5} {'-':>12} {x['hit']:>5.3f} {'-':>7} {'-':>8} {'-':>5}"
    if x["j_warm"] is not None:
        s += f"  {x['j_warm']:.2f}"
        if x.get("e_warm") is not None:
            s += f" / {x['e_warm']:.3f}"
    return s


# ---------------------------------------------------------------------------------------------
# path tracing


def mitsuba_cornell(mi, res: int, spp: int) -> dict:
    """The Cornell box of data/cornell/scene.json as a Mitsuba dict scene (OBJ files, face normals)."""
    with open(os.path.join(CORNELL, "scene.json")) as f:
        spec = json.load(f)
    cam = spec["camera"]
    scene = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": -1, "rr_depth": 5},
        "sensor": {
            "type": "perspective",
            "fov": float(cam["fov"]),
            "fov_axis": cam.get("fov_axis", "x"),
            "to_world": mi.ScalarTransform4f().look_at(origin=cam["eye"], target=cam["target"], up=cam["up"]),
            "sampler": {"type": "independent", "sample_count": spp},
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"},
                     "pixel_format": "rgb"},
        },
    }
    for name, m in spec["materials"].items():
        scene[f"mat-{name}"] = {"type": "diffuse", "id": f"mat-{name}",
                                "reflectance": {"type": "rgb", "value": m["albedo"]}}
    for i, mesh in enumerate(spec["meshes"]):
        shape = {"type": "obj", "filename": os.path.join(CORNELL, mesh["file"]), "face_normals": True,
                 "bsdf": {"type": "ref", "id": f"mat-{mesh['material']}"}}
        if "emission" in mesh:
            shape["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": mesh["emission"]}}
        scene[f"shape-{i}"] = shape
    return scene


def image_stats(images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Image mean (3,) over all renders and its standard error. Pixels are independent, so the
    variance of the image mean is the sum of the per-pixel variances (each estimated from the spread
    over the n renders) / P^2: far more precise than the spread of n image means alone."""
    x = np.asarray(images, np.float64).reshape(len(images), -1, 3)
    n, p = x.shape[:2]
    if n < 2:
        return x.mean((0, 1)), np.full(3, np.nan)
    return x.mean((0, 1)), np.sqrt(x.var(0, ddof=1).sum(0) / n) / p


def bench_render(args, mitsuba) -> list[dict]:
    res, spp, samples = args.res, args.spp, args.spp * args.res * args.res
    rows = []
    if mitsuba is not None:
        mi = mitsuba[0]
        with Clock() as cl:
            scene = mi.load_dict(mitsuba_cornell(mi, res, spp))
        print(f"  mitsuba load_dict (OBJ files, dict scene): {cl.wall:.2f} s", flush=True)
        images = []

        def run_m(seed):
            img = np.array(mi.render(scene, spp=spp, seed=seed))
            images.append(img)
            return img

        with Clock() as cw:
            run_m(0)
        seeds = iter(range(1, args.repeat + 1))
        tb, cores, _ = best_of(lambda: run_m(next(seeds)), args.repeat)
        rows.append({"name": "mitsuba llvm_ad_rgb", "est": "path (=MIS)", "load": cl.wall, "warm": cw.wall,
                     "best": tb, "cores": cores, "sps": samples / tb, "stats": image_stats(images)})
        print("  " + format_render_row(rows[-1], None), flush=True)
    base = jaxpt.load_scene(os.path.join(CORNELL, "scene.json")).with_settings(width=res, height=res)
    runs = [("mis", "bruteforce"), ("path", "bruteforce")] + [("mis", "embree")] * ("embree" in available_accels())
    for integ, kind in runs:
        scene = base.with_settings(integrator=integ, accel=kind)
        images = []

        def run_j(seed, scene=scene, images=images):
            img = np.asarray(jaxpt.render(scene, spp, seed, batches=1, progress=False))
            images.append(img)
            return img

        with Clock() as cw:
            run_j(0)
        seeds = iter(range(1, args.repeat + 1))
        tb, cores, _ = best_of(lambda run_j=run_j, seeds=seeds: run_j(next(seeds)), args.repeat)
        rows.append({"name": f"jaxpt {kind}", "est": f"{integ} ({scene.sampler})", "load": None, "warm": cw.wall,
                     "best": tb, "cores": cores, "sps": samples / tb, "stats": image_stats(images)})
        print("  " + format_render_row(rows[-1], rows[0] if mitsuba is not None else None), flush=True)
    return rows


RENDER_HEADER = (f"{'renderer':<20} {'estimator':<22} {'warm-up s':>9} {'best s':>7} {'cores':>5} "
                 f"{'Msamples/s':>10} {'vs mitsuba':>10}  image mean R G B over all renders +- se; z vs reference")


def format_render_row(x: dict, mitsuba_row: dict | None) -> str:
    mean, se = x["stats"]
    z = (mean - REFERENCE_MEAN) / np.sqrt(se ** 2 + np.square(REFERENCE_MEAN_SE))
    ratio = f"{x['sps'] / mitsuba_row['sps']:.2f}x" if mitsuba_row is not None else "-"
    if x["name"].startswith("mitsuba"):
        ratio = "1.00x"
    ms = "  ".join(f"{m:.5f}+-{s:.5f}" for m, s in zip(mean, se, strict=True))
    return (f"{x['name']:<20} {x['est']:<22} {x['warm']:>9.2f} {x['best']:>7.3f} {x['cores']:>5.2f} "
            f"{x['sps'] / 1e6:>10.3f} {ratio:>10}  {ms}  z=" + ",".join(f"{v:+.1f}" for v in z))


# ---------------------------------------------------------------------------------------------


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller sizes (cam 256, big-subdiv 6, spp 16)")
    ap.add_argument("--cam", type=int, help="camera rays per side; incoherent rays = cam^2 (default 512)")
    ap.add_argument("--big-subdiv", type=int, help="icosphere subdivisions of mesh (b) (default 7: 327,680)")
    ap.add_argument("--spheres", type=int, default=250, help="spheres of 320 triangles in scene (c)")
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--spp", type=int, help="samples per pixel (default 64)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, help="Dr.Jit (Mitsuba) thread count (default: all cores)")
    ap.add_argument("--skip-hits", action="store_true")
    ap.add_argument("--skip-render", action="store_true")
    args = ap.parse_args()
    args.cam = args.cam or (256 if args.quick else 512)
    args.big_subdiv = args.big_subdiv or (6 if args.quick else 7)
    args.spp = args.spp or (16 if args.quick else 64)

    embree, e_why = load_embree()
    mitsuba, m_why = load_mitsuba(args.threads)
    print("command:", shlex.join([sys.executable] + sys.argv))
    print(f"python {platform.python_version()} on {platform.machine()}, os.cpu_count()={os.cpu_count()}, "
          f"affinity={len(os.sched_getaffinity(0))} cores")
    print(f"jaxpt {jaxpt.__version__}, jax {jax.__version__} / jaxlib {version('jaxlib')} on "
          f"{jax.devices()[0].platform} (XLA:CPU intra-op pool: all cores; "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}), numpy {np.__version__}, trimesh {trimesh.__version__}")
    if embree is None:
        print(f"embree: SKIPPED: {e_why}")
    else:
        print(f"embree: embreex {version('embreex')} (EmbreeScene.run: 1 thread, rays traced one by one; "
              f"BVH build: Embree's thread pool, all cores)")
    if mitsuba is None:
        print(f"mitsuba: SKIPPED: {m_why}")
    else:
        mi, dr = mitsuba
        print(f"mitsuba: {mi.__version__} variant {mi.variant()}, drjit {dr.__version__}, "
              f"dr.thread_count()={dr.thread_count()}, "
              f"DRJIT_LIBLLVM_PATH={os.environ.get('DRJIT_LIBLLVM_PATH', '(unset)')}")
    print(f"timings: best of {args.repeat} after one warm-up; cores = process CPU time / wall time of the best run")

    if not args.skip_hits:
        print(f"\n== closest hit: {args.cam}x{args.cam} camera rays and {args.cam ** 2} random rays per scene")
        rows = bench_hits(args, embree)
        print("\n" + HIT_HEADER)
        for x in rows:
            print(format_hit_row(x))
    if not args.skip_render:
        print(f"\n== path tracing: Cornell box {args.res}x{args.res}, {args.spp} spp, max_depth -1, rr_depth 5")
        rows = bench_render(args, mitsuba)
        print("\n" + RENDER_HEADER)
        m = rows[0] if mitsuba is not None else None
        for x in rows:
            print(format_render_row(x, m))
        print("reference (65,536 spp Mitsuba, data/cornell/README.md): "
              + "  ".join(f"{m:.5f}+-{s:.5f}" for m, s in zip(REFERENCE_MEAN, REFERENCE_MEAN_SE, strict=True)))
    print(f"peak RSS {__import__('resource').getrusage(__import__('resource').RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
