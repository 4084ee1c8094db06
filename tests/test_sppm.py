"""Stochastic progressive photon mapping: photon lookup, emission, convergence, interfaces.

SPPM is consistent, not unbiased, so its images are tested by what must hold for it: the hash-grid
gather finds exactly the photons a brute-force search finds; the emitted flux averages the emitters'
power; the white furnace (where the density estimate has no blur bias on flat parts) gives
``Le (1 + rho + ... )`` for bounded and unbounded depth; and on the Cornell box the error of the
photon part against the independent reference falls with the iterations when the radius shrinks
and stops falling when it does not (the control that shows the criterion can fail).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.cli import main
from jaxpt.errors import RenderSettingsError, SceneError
from jaxpt.integrators._photon_map import build_photon_grid, candidate_pairs, gather
from jaxpt.integrators._sppm import emit_photons
from jaxpt.options import ExecutionOptions
from jaxpt.rendering.sppm import render_sppm, sppm_image
from jaxpt.sampling import sample_key
from jaxpt.scene import CameraSpec, MeshSpec, build_scene
from jaxpt.testing.compiles import compiles
from jaxpt.testing.scenes import furnace_sphere

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "data" / "cornell" / "cornell_64_mean.npy"  # the independent reference (Mitsuba 3)
SCENE = ROOT / "data" / "cornell" / "scene.json"


# ----------------------------------------------------------------------------------------------
# photon lookup


@pytest.mark.parametrize("buckets, chunk", [(16, 257), (4096, 1 << 16)])
def test_hash_grid_gather_equals_brute_force(buckets, chunk):
    """Sums and counts of a gather equal an all-pairs numpy search, with many hash collisions
    (16 buckets: cells of one query share buckets, which must be read once) and with chunks
    smaller than the candidate list."""
    rng = np.random.default_rng(3)
    p, q = 3000, 400
    photons = rng.uniform(-1.0, 1.0, (p, 3)).astype(np.float32)
    valid = rng.uniform(size=p) < 0.8
    flux = rng.uniform(0.0, 1.0, (p, 3)).astype(np.float32)
    queries = rng.uniform(-1.1, 1.1, (q, 3)).astype(np.float32)
    cell = 0.2
    radius = rng.uniform(0.01, cell / 2, q).astype(np.float32)
    grid = build_photon_grid(jnp.asarray(photons), jnp.asarray(valid), cell, buckets)
    fj = jnp.asarray(flux)

    def contribution(qi, pi, inside):
        return jnp.where(inside[:, None], fj[pi], 0.0), inside.astype(jnp.float32)

    value, count = jax.jit(lambda: gather(grid, jnp.asarray(photons), jnp.asarray(queries), jnp.asarray(radius),
                                          contribution, chunk=chunk))()
    d2 = ((queries[:, None, :].astype(np.float64) - photons[None].astype(np.float64)) ** 2).sum(-1)
    inside = (d2 < radius[:, None].astype(np.float64) ** 2) & valid[None]
    np.testing.assert_array_equal(np.asarray(count), inside.sum(1))
    np.testing.assert_allclose(np.asarray(value), inside.astype(np.float64) @ flux, rtol=1e-5, atol=1e-5)
    assert inside.sum() > 100  # the test has neighbours to find
    # the work is the candidate list of 8 buckets per query, at least the true neighbours
    assert int(candidate_pairs(grid, jnp.asarray(queries), jnp.asarray(radius))) >= inside.sum()


# ----------------------------------------------------------------------------------------------
# photon emission


def _two_lights_scene():
    """A floor and two emitting quads of different size and emission, facing down."""
    def quad(x0, x1, z0, z1, y, down=True):
        v = np.array([[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]], float)
        f = np.array([[0, 1, 2], [0, 2, 3]]) if down else np.array([[0, 2, 1], [0, 3, 2]])
        return v, f

    meshes = [MeshSpec(*quad(-2, 2, -2, 2, 0.0, down=False), "white", name="floor"),
              MeshSpec(*quad(-0.5, 0.5, -0.2, 0.2, 1.0), "white", (4.0, 2.0, 1.0), "a"),
              MeshSpec(*quad(0.6, 1.4, -0.6, 0.6, 1.2), "white", (0.5, 1.0, 3.0), "b")]
    cam = CameraSpec(eye=(0, 0.5, 4), target=(0, 0.3, 0), fov=45, width=8, height=8)
    return build_scene(meshes, {"white": [0.5, 0.5, 0.5]}, cam), [(0.4, (4.0, 2.0, 1.0)), (0.96, (0.5, 1.0, 3.0))]


def test_photon_flux_averages_the_emitted_power():
    """The mean photon flux equals sum(pi A Le) over the emitters (z-test on 2^16 photons), the
    photons start on the emitters' front side and their directions are cosine distributed
    (mean cosine 2/3)."""
    scene, lights = _two_lights_scene()
    power = sum(np.pi * area * np.asarray(le) for area, le in lights)
    n = 1 << 16
    keys = sample_key(jax.random.PRNGKey(1), jnp.zeros(n, jnp.int32), jnp.arange(n, dtype=jnp.int32),
                      jnp.zeros(n, jnp.int32))
    origin, direction, flux, tri = (np.asarray(a) for a in emit_photons(scene, keys))
    mean, se = flux.mean(0), flux.std(0, ddof=1) / np.sqrt(n)
    assert np.all(np.abs(mean - power) < 4.0 * se), (mean, power, se)
    assert np.all(np.isin(tri, np.flatnonzero(np.asarray(scene.emission).max(1) > 0)))
    normals = np.asarray(scene.normals)[tri]
    cos = (direction * normals).sum(1)
    assert cos.min() >= 0.0
    assert abs(cos.mean() - 2 / 3) < 4.0 * cos.std() / np.sqrt(n)
    assert np.all(origin[:, 1] > 0.99)  # on the lights (y = 1 or 1.2), not the floor


# ----------------------------------------------------------------------------------------------
# estimates


@pytest.mark.slow
def test_furnace_converges_to_the_series_and_so_does_its_derivative():
    """A closed emitting sphere (rho 0.5, Le 1) seen from inside, 3 segments, direct light from
    photons: every pixel tends to Le (1 + rho + rho^2) = 1.75. The photon part has no blur bias on
    the flat facets; the facet edges' bias shrinks with the radius. The forward-mode derivative
    w.r.t. all channels of the albedo tends to Le (1 + 2 rho) = 2 (the roulette decisions move with
    rho: the jvp is the derivative for fixed decisions, whose expectation is the path-replay
    derivative).

    SPPM has no per-render standard error, so the tolerance comes from 16 independent runs (seeds;
    one compiled program): the image mean must be within t(15, 0.9995) = 4.07 standard errors of
    their mean (measured 1.0005 +- 0.0022 of 1.75 on 8 runs; derivative 0.997 +- 0.006 of 2), and
    that tolerance must be below 1 % of the answer, so a 1 % bias fails the test. A depth
    bookkeeping off by one segment would be off by 7 %. (Unbounded depth with NEE: the Cornell
    tests; measured here too: 0.9992 of Le / (1 - rho).)"""
    from scipy import stats

    scene, expected = furnace_sphere(0.5, 1.0, resolution=8, max_depth=3)
    assert expected.radiance[0] == 1.75 and expected.d_albedo[0] == 2.0
    values, slopes = [], []
    for seed in range(16):
        f = lambda a, seed=seed: sppm_image(scene.with_albedo(a), 32, seed, photons=4096, direct="photons")
        image, tangent = jax.jvp(f, (scene.albedo,), (jnp.ones_like(scene.albedo),))
        values.append(float(np.asarray(image).mean()))
        slopes.append(float(np.asarray(tangent).mean()))
    t = stats.t.ppf(1 - 0.0005, len(values) - 1)
    for runs, truth in ((values, 1.75), (slopes, 2.0)):
        se = np.std(runs, ddof=1) / np.sqrt(len(runs))
        assert abs(np.mean(runs) - truth) < t * se, (np.mean(runs), truth, se)
    assert t * np.std(values, ddof=1) / np.sqrt(len(values)) < 0.01 * 1.75  # a 1 % bias is caught
    np.testing.assert_allclose(np.mean(values), expected.radiance[0], rtol=0.01)
    np.testing.assert_allclose(np.mean(slopes), expected.d_albedo[0], rtol=0.05)


@pytest.fixture(scope="module")
def cornell16():
    scene = jaxpt.load_scene(SCENE).with_settings(width=16, height=16)
    ref = np.load(REF).reshape(16, 4, 16, 4, 3).mean((1, 3))  # box filter: 4x4 means are exact
    direct = np.asarray(jaxpt.render(scene, 1024, 0, max_depth=2, progress=False))
    # pixels that see an emitter carry the hit-or-miss noise of the light's edges (reference
    # stderr up to 0.04; one hit adds ~18 to a pixel) in both renderers: it is nobody's photon
    # map and is left out. 4096 spp finds the pixels the light's edge barely enters.
    dark = np.asarray(jaxpt.render(scene, 4096, 0, max_depth=1, progress=False)).max(-1) == 0
    return scene, ref, ref - direct, dark  # indirect: the reference's segments >= 3


@pytest.mark.slow
def test_cornell_photon_error_falls_only_when_the_radius_shrinks(cornell16):
    """RMSE of the photon part (the image minus emission and NEE) against the reference's
    indirect part at 8, 32 and 128 iterations, from a large radius (0.3) where the blur bias
    dominates. With alpha = 2/3 each 4x of iterations cuts the error (measured ratios 0.61,
    0.72; the asymptotic rate is 4^(-1/3) = 0.63); with alpha = 1 (fixed radius) the bias stays
    and the last ratio is 0.89, so the same criterion (< 0.82) fails: the test fails if the bias
    stops shrinking. (alpha is a traced argument: both runs share one program.)"""
    scene, _, indirect, dark = cornell16

    def ratios(alpha):
        res = render_sppm(scene, 128, 0, photons=4096, radius=0.3, alpha=alpha, progress=False,
                          snapshots=(8, 32, 128))
        rmse = np.array([np.sqrt(np.mean((res.snapshots[k].photon_image - indirect)[dark] ** 2))
                         for k in (8, 32, 128)])
        return rmse[1:] / rmse[:-1]

    shrinking = ratios(2.0 / 3.0)
    fixed = ratios(1.0)
    assert np.all(shrinking < 0.82), shrinking
    assert not np.all(fixed < 0.82), fixed


@pytest.mark.slow
def test_cornell_default_settings_agree_with_the_reference(cornell16):
    """Defaults (radius 1/100 of the diagonal, alpha 2/3, NEE): after 128 iterations the mean
    over the pixels that see no emitter is within 2 % of the independent reference per channel
    (measured -0.55, -0.30, -0.46 %; 4x the photons: -0.10, -0.21, -0.05 %)."""
    scene, ref, _, dark = cornell16
    res = render_sppm(scene, 128, 0, progress=False)
    np.testing.assert_allclose(res.image[dark].mean(0), ref[dark].mean(0), rtol=0.02)
    assert res.initial_radius == pytest.approx(0.01 * scene.extent)
    assert res.photons == 16384 and res.stderr is None and "no unbiased standard error" in res.note


def test_max_depth_2_with_nee_is_exactly_the_direct_estimate(cornell16):
    """At max_depth 2 no photon path fits (k >= 1 and m >= 2 with NEE), so the photon count does
    not change a bit of the image (and, being a traced argument, does not recompile)."""
    scene = cornell16[0]
    s2 = scene.with_settings(width=4, height=4, max_depth=2)
    a = render_sppm(s2, 2, 5, photons=64, lanes=64, progress=False)
    b = render_sppm(s2, 2, 5, photons=4096, lanes=64, progress=False)
    assert b.compile_seconds < 0.5 * a.compile_seconds  # photons and alpha are traced: one program
    a, b = a.image, b.image
    np.testing.assert_array_equal(a, b)
    assert a.max() > 0


def test_runs_snapshots_reproducibility_and_render_dispatch():
    """Same arguments, same bits; runs give a spread; a snapshot is the shorter render's image;
    `jaxpt.render` of an SPPM scene is `render_sppm` and refuses standard errors and gradients
    (one compiled program for all of it). (The traceable `sppm_image` runs the same iteration in a
    fori_loop; its values and derivatives are checked by the furnace and finite-difference tests.)"""
    scene = jaxpt.load_scene(SCENE).with_settings(width=8, height=8, integrator="sppm")  # as the CLI test's
    a = render_sppm(scene, 4, 1, photons=512, runs=3, snapshots=(2, 4), progress=False)
    b = render_sppm(scene, 4, 1, photons=512, runs=3, progress=False)
    np.testing.assert_array_equal(a.image, b.image)
    seen = a.spread[a.image.max(-1) > 0]
    assert a.spread.shape == (8, 8, 3) and np.all(seen > 0) and b.snapshots is None
    scene = scene.with_options(scene.options.replace(sppm=jaxpt.SPPMOptions(photons=512)))
    one = render_sppm(scene, 4, 1, progress=False)
    assert one.spread is None
    # the snapshot at the full count is the first run's image; 2 iterations is its prefix
    first = np.asarray(jaxpt.render(scene, 2, 1, progress=False))
    np.testing.assert_array_equal(a.snapshots[2].image, first)
    np.testing.assert_array_equal(a.snapshots[4].image, one.image)
    with pytest.raises(RenderSettingsError, match="no unbiased standard error"):
        jaxpt.render(scene, 2, return_stderr=True)
    with pytest.raises(RenderSettingsError, match="sppm"):
        jaxpt.render_batches(scene, 2)
    with pytest.raises(RenderSettingsError, match="sppm"):
        jaxpt.render_and_grad(scene, jaxpt.sum_loss, 2)
    # settings photon mapping has no use for are errors, not silently dropped
    for kw in ({"batches": 2}, {"sampler": "independent"}, {"grad_mode": "forward"}, {"group": 1}):
        with pytest.raises(RenderSettingsError, match=f"does not take {next(iter(kw))}"):
            jaxpt.render(scene, 2, **kw)
    with pytest.raises(RenderSettingsError, match="sppm_image"):
        jax.jit(lambda a: jaxpt.render(scene.with_albedo(a), 2, 1))(scene.albedo)


def test_one_compile_serves_every_image_in_a_pixel_pool():
    """The host driver renders in a pixel pool (a power of two of pixels; the film is traced):
    after one render, a render at another size in the same pool compiles nothing, and the pool's
    spare rows change no pixel's bits (a larger pool gives the same image)."""
    import importlib

    rs = importlib.import_module("jaxpt.rendering.sppm")
    base = jaxpt.load_scene(SCENE).with_settings(integrator="sppm")
    small, other = base.with_settings(width=8, height=8), base.with_settings(width=30, height=25)
    assert rs.pixel_pool(64) == rs.pixel_pool(750) == 1024 and rs.pixel_pool(1025) == 2048
    assert rs.pixel_pool(750, 2048) == 2048
    render_sppm(small, 2, 1, photons=512, progress=False)
    with compiles() as seen:
        a = render_sppm(other, 2, 1, photons=512, progress=False)
    assert not [n for n in seen if n.startswith("_iteration")], seen
    larger = ExecutionOptions(min_pixel_pool=2048)
    with compiles() as grown:  # a larger pool is another program: the counter is seen to see it
        b = render_sppm(other.with_options(other.options.replace(execution=larger)), 2, 1, photons=512,
                        progress=False)
    assert [n for n in grown if n.startswith("_iteration")], grown
    assert a.image.shape == (25, 30, 3) and np.all(np.isfinite(a.image)) and a.image.max() > 0
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.radius, b.radius)


# ----------------------------------------------------------------------------------------------
# interfaces and bad input


def _scene_file(tmp_path, integrator: dict):
    """The bundled Cornell box's scene file with another integrator block, in ``tmp_path``."""
    data = json.loads(SCENE.read_text())
    for m in data["meshes"]:
        (tmp_path / m["file"]).write_bytes((SCENE.parent / m["file"]).read_bytes())
    data["integrator"] = integrator
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("kw, match", [
    ({"iterations": 0}, "iterations"), ({"photons": -1}, "photons"), ({"radius": 0}, "radius"),
    ({"alpha": 1.5}, "alpha"), ({"direct": "bsdf"}, "direct"), ({"photons": "many"}, "photons"),
])
def test_scene_file_sppm_keys_are_validated(tmp_path, kw, match):
    with pytest.raises(SceneError, match=f"integrator.{match}"):
        jaxpt.load_scene(_scene_file(tmp_path, {"type": "sppm", **kw}))


def test_scene_file_sppm_block(tmp_path):
    scene = jaxpt.load_scene(_scene_file(tmp_path, {"type": "sppm", "iterations": 3, "photons": 1000,
                                                    "radius": 0.05, "alpha": 0.5, "direct": "photons"}))
    assert scene.sppm == jaxpt.SPPMOptions(3, 1000, 0.05, 0.5, "photons")
    with pytest.raises(SceneError, match="unknown key"):
        jaxpt.load_scene(_scene_file(tmp_path, {"type": "mis", "photons": 1000}))


def test_cli_sppm_render_writes_a_note_that_compare_refuses(tmp_path, capsys):
    out = tmp_path / "s.npy"
    rc = main(["render", str(SCENE), "--integrator", "sppm", "--iterations", "2", "--photons", "512", "--width", "8",
               "--height", "8", "--runs", "2", "--spread-output", str(tmp_path / "spread.npy"), "-o", str(out),
               "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "sppm" in text and "no unbiased standard error" in text
    note = json.loads((tmp_path / "s.npy.json").read_text())
    assert note["estimator"] == "sppm" and note["iterations"] == 2 and note["runs"] == 2
    assert np.load(tmp_path / "spread.npy").shape == (8, 8, 3)
    assert main(["compare", str(out), str(out)]) == 2
    assert "SPPM" in capsys.readouterr().err
    # a path-traced render to the same name removes the stale note
    assert main(["render", "--spp", "1", "--width", "8", "--height", "8", "-o", str(out), "--no-progress"]) == 0
    assert not (tmp_path / "s.npy.json").exists()


@pytest.mark.parametrize("argv, match", [
    (["--iterations", "3"], "only with --integrator sppm"),
    (["--integrator", "sppm", "--stderr-output", "se.npy"], "no unbiased"),
    (["--integrator", "sppm", "--batches", "2", "--spp", "4"], "--runs"),
    (["--integrator", "sppm", "--spread-output", "sp.npy"], "--runs"),
    (["--integrator", "sppm", "--spp", "4"], "takes --iterations"),
])
def test_cli_sppm_flag_errors(tmp_path, capsys, argv, match):
    argv = [a if not a.endswith(".npy") else str(tmp_path / a) for a in argv]
    assert main(["render", *argv, "-o", str(tmp_path / "x.npy"), "--no-progress"]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "x.npy").exists()


# ----------------------------------------------------------------------------------------------
# forward-mode albedo derivatives


def test_sppm_jvp_matches_finite_differences(cornell16):
    """The forward-mode derivative of `sppm_image` w.r.t. one albedo
    channel equals central finite differences with common random numbers. The channel is the
    green of "white", which is no material's largest channel, so no roulette decision (survival
    = max-channel ratio) moves with it and the difference quotient sees the same paths."""
    scene = cornell16[0].with_settings(width=8, height=8, max_depth=4)
    settings = {"photons": 2048}
    m = scene.material_index("white")
    d = jnp.zeros_like(scene.albedo).at[m, 1].set(1.0)
    f = lambda a: sppm_image(scene.with_albedo(a), 3, 7, **settings)
    _, tangent = jax.jvp(f, (scene.albedo,), (d,))
    h = 2e-3
    fd = (np.asarray(f(scene.albedo + h * d), np.float64) - np.asarray(f(scene.albedo - h * d), np.float64)) / (2 * h)
    tangent = np.asarray(tangent)
    assert np.abs(tangent).sum() > 0
    np.testing.assert_allclose(tangent.sum(), fd.sum(), rtol=2e-3)
    np.testing.assert_allclose(tangent, fd, rtol=0.02, atol=2e-3 * np.abs(fd).max())
