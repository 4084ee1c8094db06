"""Environment emitters (``constant``, ``envmap``): the map's orientation and interpolation, the
importance sampler (chi-square, normalisation, sampler/density agreement), renders with closed forms
(a convex Lambertian sphere under a constant sky: exactly ``rho Le`` on it and ``Le`` around it),
agreement of the estimators that use the sampler (NEE, MIS) with the one that does not (BSDF
sampling only) under a non-uniform map with occlusion, and bad input."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.environment import (
    EnvironmentSpec,
    build_environment,
    direction_pdf,
    parse_environment,
    radiance_at,
    sample_direction,
)
from jaxpt.errors import RenderSettingsError, SceneError
from jaxpt.scene import Material
from jaxpt.shapes import sphere
from jaxpt.testing import check_pdf_normalised, chi2_direction_test, compare_images, mean_test
from jaxpt.transforms import parse_to_world

H, W = 8, 16
ROTATION = [{"rotate": {"axis": [0.3, 1.0, 0.2], "angle": 37.0}}]


def _map(seed: int = 0, sun: bool = True) -> np.ndarray:
    """A non-uniform map: random texels in [0.05, 1] plus (``sun``) one bright texel."""
    rng = np.random.default_rng(seed)
    img = rng.uniform(0.05, 1.0, (H, W, 3)).astype(np.float32)
    if sun:
        img[2, 5] = (40.0, 30.0, 20.0)
    return img


def _env(rotation=None, img=None) -> jaxpt.environment.Environment:
    r = np.eye(3) if rotation is None else parse_to_world(rotation, "test")[:3, :3]
    return build_environment(EnvironmentSpec("envmap", texels=_map() if img is None else img, rotation=r), False)


def _direction(u: float, v: float) -> np.ndarray:
    """The map-frame direction of map coordinates (u, v) (Mitsuba's convention, module docs)."""
    theta, phi = np.pi * v, 2 * np.pi * u
    return np.array([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)])


def test_envmap_orientation_and_texel_positions():
    img = _map()
    env = _env(img=img)
    # texel (row j, column i) sits at u = (i + 1/2) / W, v = j / (H - 1): the value there is the texel
    js, is_ = np.meshgrid(np.arange(1, H - 1), np.arange(W), indexing="ij")
    d = np.stack([_direction((i + 0.5) / W, j / (H - 1)) for j, i in zip(js.ravel(), is_.ravel())])
    got = np.asarray(radiance_at(env, jnp.asarray(d, jnp.float32)))
    np.testing.assert_allclose(got, img[js.ravel(), is_.ravel()], rtol=5e-4)  # float32 trigonometry
    # the named axes: +y is the top row, the image centre looks along +z, a quarter along +x
    axes = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0], [0, -1, 0]], np.float32)
    got = np.asarray(radiance_at(env, jnp.asarray(axes)))
    top = 0.5 * (img[0, W // 2 - 1] + img[0, W // 2])  # u = 1/2 lies between two column centres
    np.testing.assert_allclose(got[0], top, rtol=1e-5)
    np.testing.assert_allclose(got[1], 0.5 * (img[(H - 1) // 2, W // 2 - 1] + img[(H - 1) // 2, W // 2]) * 0.5
                               + 0.5 * (img[H // 2, W // 2 - 1] + img[H // 2, W // 2]) * 0.5, rtol=1e-5)
    np.testing.assert_allclose(got[2], 0.5 * (img[3, W // 4 - 1] + img[3, W // 4]) * 0.5
                               + 0.5 * (img[4, W // 4 - 1] + img[4, W // 4]) * 0.5, rtol=1e-5)
    np.testing.assert_allclose(got[3], 0.5 * (img[H - 1, W // 2 - 1] + img[H - 1, W // 2]), rtol=1e-5)


def test_envmap_rotation_rotates_directions():
    env, plain = _env(ROTATION), _env()
    r = parse_to_world(ROTATION, "test")[:3, :3]
    d = np.random.default_rng(3).normal(size=(64, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_allclose(np.asarray(radiance_at(env, jnp.asarray(d @ r.T, jnp.float32))),
                               np.asarray(radiance_at(plain, jnp.asarray(d, jnp.float32))), rtol=1e-4, atol=1e-5)


def test_envmap_matches_mitsuba():
    mi = pytest.importorskip("mitsuba")
    dr = pytest.importorskip("drjit")
    mi.set_variant("scalar_rgb")
    img = _map(5)
    r = parse_to_world(ROTATION, "test")[:3, :3]
    env = build_environment(EnvironmentSpec("envmap", texels=img * 2.0, rotation=r), False)
    m = np.eye(4)
    m[:3, :3] = r
    emitter = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(img), "scale": 2.0,
                            "to_world": mi.ScalarTransform4f(m.tolist())})
    d = np.random.default_rng(1).normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ref = []
    for x in d:
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = -mi.Vector3f(*x)
        ref.append(np.array(emitter.eval(si)))
    np.testing.assert_allclose(np.asarray(radiance_at(env, jnp.asarray(d, jnp.float32))), np.array(ref),
                               rtol=1e-4, atol=1e-5)


def _sampler(env):
    def sample(key, n):
        return sample_direction(env, jax.random.uniform(key, (n, 3)))[0]

    return sample


@pytest.mark.parametrize("kind", ["envmap", "constant"])
def test_environment_sampler_chi2_and_normalised(kind):
    env = _env(ROTATION) if kind == "envmap" else build_environment(EnvironmentSpec("constant", (1, 1, 1)), False)
    pdf = lambda d: direction_pdf(env, jnp.asarray(d, jnp.float32))
    res = chi2_direction_test(_sampler(env), pdf, jax.random.PRNGKey(0), n_samples=400_000,
                              theta_bins=16, phi_bins=32)
    assert res.consistent, res.failure or res.p_value
    assert abs(res.pdf_total - 1.0) < 2e-3
    check_pdf_normalised(pdf, 2_000_000, jax.random.PRNGKey(1))
    # the density the sampler reports is the density of the direction it returns
    d, p = sample_direction(env, jax.random.uniform(jax.random.PRNGKey(2), (4096, 3)))
    np.testing.assert_allclose(np.asarray(p), np.asarray(direction_pdf(env, d)), rtol=1e-4)


def test_envmap_sampler_follows_radiance():
    # importance sampling: the bright texel's neighbourhood gets most samples (chi2 passes for any
    # valid density, so check the density tracks radiance x sin(theta))
    env = _env()
    d, p = sample_direction(env, jax.random.uniform(jax.random.PRNGKey(4), (20000, 3)))
    le = np.asarray(radiance_at(env, d)).mean(axis=1)
    ratio = le / np.asarray(p)  # the NEE weight per unit BSDF: nearly constant for a good sampler
    assert np.std(ratio) / np.mean(ratio) < 0.6
    sun = _direction(5.5 / W, 2 / (H - 1))
    assert float(np.mean(np.asarray(d) @ sun > 0.9)) > 0.3


# ----------------------------------------------------------------------------------------------
# renders

LE = (1.0, 0.5, 0.25)
RHO = (0.8, 0.6, 0.4)
EYE = 4.0


def _sphere_scene(integrator: str, environment: EnvironmentSpec, floor: bool = False, size: int = 16):
    v, f = sphere(3)
    meshes = [jaxpt.MeshSpec(v, f, "s")]
    if floor:  # a floor under the sphere: shadows (shadow rays towards the sky are blocked)
        fv = np.array([[-3, -1, -3], [3, -1, -3], [3, -1, 3], [-3, -1, 3]], float)
        meshes.append(jaxpt.MeshSpec(fv, np.array([[0, 2, 1], [0, 3, 2]]), "floor"))
    cam = jaxpt.CameraSpec(eye=(0.0, 1.0 if floor else 0.0, EYE), target=(0.0, 0.0, 0.0), fov=40.0,
                           width=size, height=size)
    mats = {"s": Material("lambertian", RHO), "floor": Material("lambertian", (0.5, 0.5, 0.5))}
    # brute-force ray queries compile in a third of the grid's time (the grid is tested in test_accel.py)
    return jaxpt.build_scene(meshes, mats, cam, integrator=integrator, environment=environment,
                             accel_kind="bruteforce")


def _pixel_classes(scene) -> tuple[np.ndarray, np.ndarray]:
    """(inside, outside) (H, W) bool: pixels whose whole footprint sees the sphere / misses it."""
    cam = scene.camera
    h, w = cam.height, cam.width
    corners = []
    for du in (0.0, 1.0):
        for dv in (0.0, 1.0):
            u = (np.arange(w)[None, :] + du) / w
            v = (np.arange(h)[:, None] + dv) / h
            x, y = (2 * u - 1) * cam.tan_x, (1 - 2 * v) * cam.tan_y
            corners.append(np.arctan(np.hypot(x, y)))
    ang = np.stack(corners)
    return ang.max(0) < np.arcsin(0.95 / EYE), ang.min(0) > np.arcsin(1.0 / EYE) + 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["path", "nee", "mis"])
def test_convex_sphere_under_constant_sky(integrator):
    scene = _sphere_scene(integrator, EnvironmentSpec("constant", LE))
    inside, outside = _pixel_classes(scene)
    assert inside.sum() >= 8 and outside.sum() >= 40
    images = np.asarray(jaxpt.render_batches(scene, 16, 1, batches=16, progress=False))
    # around it: exactly Le (camera rays see the sky with weight 1 in every estimator)
    np.testing.assert_allclose(images[:, outside], np.broadcast_to(LE, images[:, outside].shape), rtol=1e-6)
    on = images[:, inside].mean(axis=1)  # (batches, 3): each batch's mean over the sphere's pixels
    expected = np.asarray(RHO) * np.asarray(LE)
    if integrator == "path":  # one bounce, then the ray escapes with Le: no noise at all
        np.testing.assert_allclose(on, np.broadcast_to(expected, on.shape), rtol=1e-5)
    else:
        res = mean_test(on, expected)
        assert res.consistent, res


@pytest.mark.slow
def test_envmap_estimators_agree_with_shadows():
    # BSDF sampling alone ("path") does not use the environment sampler; MIS uses it for its light
    # samples and its density for the weights of BSDF-sampled rays that escape (NEE alone is tested
    # under the constant sky)
    spec = EnvironmentSpec("envmap", texels=_map(), rotation=parse_to_world(ROTATION, "t")[:3, :3])
    res = {}
    for integrator in ("path", "mis"):
        images = np.asarray(jaxpt.render_batches(_sphere_scene(integrator, spec, floor=True, size=12), 64, 7,
                                                 batches=16, progress=False))
        res[integrator] = (images.mean(0), images.std(0, ddof=1) / np.sqrt(len(images)))
    assert res["mis"][0].mean() > 0.05
    cmp = compare_images(*res["path"], *res["mis"], a_dof=15, b_dof=15)
    assert cmp.consistent, cmp
    # MIS beats BSDF sampling alone under a map with a sun
    assert np.median(res["mis"][1]) < np.median(res["path"][1])


def test_envmap_albedo_gradients_adjoint_equals_autodiff():
    # the path-replay adjoint books the environment seen on escape and through NEE like emission
    from .conftest import adjoint_and_naive

    spec = EnvironmentSpec("envmap", texels=_map(), rotation=parse_to_world(ROTATION, "t")[:3, :3])
    scene = _sphere_scene("mis", spec, floor=True, size=6).with_settings(max_depth=4)
    p_adj, g_adj, p_nai, g_nai = adjoint_and_naive(scene, 4, 3, naive_steps=4)
    assert p_adj == pytest.approx(p_nai, rel=1e-5)
    np.testing.assert_allclose(g_adj, g_nai, rtol=1e-4, atol=1e-5)
    assert np.all(np.abs(g_adj) > 0)  # both the sphere's and the floor's albedos matter


# ----------------------------------------------------------------------------------------------
# scene files and bad input


def _write_scene(tmp_path, environment, integrator="mis"):
    scene = {
        "camera": {"eye": [0, 0, 4], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 40, "width": 8, "height": 8},
        "materials": {"s": {"albedo": list(RHO)}},
        "meshes": [{"shape": "sphere", "material": "s"}],
        "environment": environment,
        "integrator": {"type": integrator},
    }
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    return path


def test_scene_file_environment(tmp_path):
    np.save(tmp_path / "sky.npy", _map())
    scene = jaxpt.load_scene(_write_scene(tmp_path, {"type": "envmap", "file": "sky.npy", "scale": 2.0,
                                                     "to_world": ROTATION}))
    assert scene.environment.kind == "envmap"
    np.testing.assert_allclose(np.asarray(scene.environment.texels), 2.0 * _map())
    assert float(scene.environment.select) == 1.0  # no emissive triangles
    scene = jaxpt.load_scene(_write_scene(tmp_path, {"type": "constant", "radiance": list(LE)}))
    np.testing.assert_allclose(np.asarray(scene.environment.radiance), LE)
    # an OpenEXR map (linear) and an 8-bit PNG (sRGB-decoded to linear)
    from jaxpt.io import save_image, srgb_decode, srgb_encode

    save_image(tmp_path / "sky.exr", _map())
    scene = jaxpt.load_scene(_write_scene(tmp_path, {"type": "envmap", "file": "sky.exr"}))
    np.testing.assert_array_equal(np.asarray(scene.environment.texels), _map())
    save_image(tmp_path / "sky.png", _map())
    scene = jaxpt.load_scene(_write_scene(tmp_path, {"type": "envmap", "file": "sky.png"}))
    expected = srgb_decode(np.round(srgb_encode(_map()) * 255) / 255)  # what 8 bits keep, back to linear
    np.testing.assert_allclose(np.asarray(scene.environment.texels), expected, atol=1e-6)


BAD = [
    ({"type": "sky"}, "unknown environment emitter 'sky'"),
    ({"type": "constant"}, "missing required key 'radiance'"),
    ({"type": "constant", "radiance": [1, -1, 1]}, "must be >= 0"),
    ({"type": "constant", "radiance": [1, 1, 1], "file": "x"}, "unknown key"),
    ({"type": "envmap", "file": "missing.npy"}, "envmap not found"),
    ({"type": "envmap", "file": "square.npy"}, "must be 2:1"),
    ({"type": "envmap", "file": "nan.npy"}, "cannot read the envmap: .*non-finite"),
    ({"type": "envmap", "file": "negative.npy"}, "finite and >= 0"),
    ({"type": "envmap", "file": "sky.npy", "scale": -1}, "scale: must be >= 0"),
    ({"type": "envmap", "file": "sky.npy", "to_world": [{"scale": 2}]}, "must be a rotation"),
    ({"type": "envmap", "file": "sky.npy", "to_world": [{"scale": [1, 1, -1]}]}, "must be a rotation"),
    ([1, 2, 3], "expected an object"),
]


def test_an_environments_translation_has_no_effect(tmp_path):
    """Directions only rotate: a to_world with a translation is the same map (as in Mitsuba, whose
    matpreview.xml places its envmap with one)."""
    np.save(tmp_path / "sky.npy", _map())
    turn = {"rotate": {"axis": [0, 1, 0], "angle": 30}}
    moved = jaxpt.load_scene(_write_scene(tmp_path, {"type": "envmap", "file": "sky.npy",
                                                     "to_world": [turn, {"translate": [1, 2, 8.87]}]}))
    still = jaxpt.load_scene(_write_scene(tmp_path, {"type": "envmap", "file": "sky.npy", "to_world": [turn]}))
    np.testing.assert_array_equal(np.asarray(moved.environment.to_world), np.asarray(still.environment.to_world))
    assert not np.allclose(np.asarray(still.environment.to_world), np.eye(3))


@pytest.mark.parametrize(("env", "message"), BAD)
def test_environment_bad_input(tmp_path, env, message):
    np.save(tmp_path / "sky.npy", _map())
    np.save(tmp_path / "square.npy", np.ones((8, 8, 3), np.float32))
    bad = _map()
    bad[0, 0, 0] = np.nan
    np.save(tmp_path / "nan.npy", bad)
    np.save(tmp_path / "negative.npy", -_map())
    with pytest.raises(SceneError, match=message) as info:
        jaxpt.load_scene(_write_scene(tmp_path, env))
    assert "scene.json" in str(info.value)


def _sppm_sphere_means(scene, inside, direct: str, runs: int = 8, iterations: int = 32) -> np.ndarray:
    """(runs, 3): each independent SPPM run's mean over the pixels that see only the sphere."""
    from jaxpt.rendering.sppm import sppm_image

    return np.array([np.asarray(sppm_image(scene, iterations, seed, photons=16384, direct=direct))[inside].mean(0)
                     for seed in range(runs)], np.float64)


@pytest.mark.heavy  # ~50 s in the suite, like its envmap sibling below: run with -m heavy
def test_sppm_photons_from_a_constant_sky():
    # photons leave the sky from a disk around the scene: on a convex Lambertian sphere every run's
    # mean is rho Le up to noise (16 runs: a t-test at 99.9 %, and its tolerance resolves 4 %: a
    # missing factor of the selection probability, pi or R^2 is far outside)
    from scipy import stats

    v, f = sphere(2)
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, EYE), target=(0.0, 0.0, 0.0), fov=40.0, width=16, height=16)
    scene = jaxpt.build_scene([jaxpt.MeshSpec(v, f, "s")], {"s": Material("lambertian", RHO)}, cam,
                              integrator="sppm", environment=EnvironmentSpec("constant", LE), accel_kind="bruteforce")
    inside, outside = _pixel_classes(scene)
    expected = np.asarray(RHO) * np.asarray(LE)
    means = _sppm_sphere_means(scene, inside, "photons", runs=16) / expected
    se = means.std(0, ddof=1) / np.sqrt(len(means))
    tol = stats.t.ppf(1 - 0.0005, len(means) - 1) * se
    assert np.all(np.abs(means.mean(0) - 1.0) < tol), (means.mean(0), tol)
    assert np.all(tol < 0.04), tol
    from jaxpt.rendering.sppm import sppm_image

    img = np.asarray(sppm_image(scene, 2, 0, photons=1024, direct="nee"))
    np.testing.assert_allclose(img[outside], np.broadcast_to(LE, img[outside].shape), rtol=1e-6)  # the sky itself


@pytest.mark.heavy  # ~30 s alone, 50 s in the suite: run with -m heavy
def test_sppm_envmap_direct_light_agrees_with_mis():
    # importance-sampled photon directions (flux Le / p): SPPM's photon estimate of direct light on the
    # sphere (max_depth 2) agrees with MIS's (a difference test over independent runs and batches;
    # a map without the sun, whose few bright photons would make the test weak)
    from scipy import stats

    spec = EnvironmentSpec("envmap", texels=_map(sun=False), rotation=parse_to_world(ROTATION, "t")[:3, :3])
    mis = _sphere_scene("mis", spec).with_settings(max_depth=2)
    inside, _ = _pixel_classes(mis)
    batches = np.asarray(jaxpt.render_batches(mis, 64, 5, batches=16, progress=False))[:, inside].mean(1)
    runs = _sppm_sphere_means(mis.with_settings(integrator="sppm"), inside, "photons", runs=16, iterations=16)
    d = runs.mean(0) - batches.mean(0)
    se = np.sqrt(runs.var(0, ddof=1) / len(runs) + batches.var(0, ddof=1) / len(batches))
    tol = stats.t.ppf(1 - 0.0005, len(runs) - 1) * se
    assert np.all(np.abs(d) < tol), (runs.mean(0), batches.mean(0), tol)
    assert np.all(tol < 0.06 * batches.mean(0)), tol  # resolves a 6 % error


def test_parse_environment_names_the_file(tmp_path):
    with pytest.raises(SceneError, match="my.json: environment.type"):
        parse_environment({"type": None}, tmp_path, "my.json")


def test_shadow_rays_to_the_sky_on_the_grid():
    # shadow rays towards the environment have tmax = inf: the grid's any-hit agrees with brute force
    from jaxpt.accel import Rays, any_hit, build_accel

    v, f = sphere(3)
    fv = np.array([[-3, -1, -3], [3, -1, -3], [3, -1, 3], [-3, -1, 3]], float)
    tris = np.concatenate([v[f], fv[np.array([[0, 2, 1], [0, 3, 2]])]]).astype(np.float32)
    rng = np.random.default_rng(0)
    origin = np.c_[rng.uniform(-2, 2, 4096), np.full(4096, -0.999), rng.uniform(-2, 2, 4096)].astype(np.float32)
    d = rng.normal(size=(4096, 3))
    d[:, 1] = np.abs(d[:, 1])
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    rays = Rays.make(origin, d)
    grid = np.asarray(any_hit(build_accel(tris, kind="grid"), rays))
    brute = np.asarray(any_hit(build_accel(tris, kind="bruteforce"), rays))
    assert 0.05 < grid.mean() < 0.95  # some rays are blocked by the sphere, some reach the sky
    np.testing.assert_array_equal(grid, brute)


def test_environment_radiance_is_differentiable_outside_the_adjoint():
    # with only the sky emitting, the image is linear in its radiance (and in the map's texels):
    # forward mode and reverse-mode autodiff of the unrolled renderer give image / Le exactly; the
    # path-replay adjoint (albedos, their texels and triangle emission only) refuses instead of
    # returning a silent zero
    import equinox as eqx

    from jaxpt.rendering.core import ADJOINT_PARAMETERS_ONLY

    scene = _sphere_scene("mis", EnvironmentSpec("constant", LE), size=4).with_settings(max_depth=3)
    le = scene.environment.radiance

    def image(r, mode):
        return jaxpt.render(eqx.tree_at(lambda s: s.environment.radiance, scene, r), 8, 0, grad_mode=mode,
                            progress=False)

    img, tangent = jax.jvp(lambda r: image(r, "forward"), (le,), (jnp.array([1.0, 0.0, 0.0]),))
    np.testing.assert_allclose(np.asarray(tangent)[..., 0], np.asarray(img)[..., 0] / LE[0], rtol=1e-5)
    assert np.all(np.asarray(tangent)[..., 1:] == 0)
    g = jax.grad(lambda r: image(r, "naive").sum())(le)
    np.testing.assert_allclose(np.asarray(g), np.asarray(img).sum(axis=(0, 1)) / np.asarray(LE), rtol=1e-5)
    with pytest.raises(RenderSettingsError, match="albedos, albedo texels, emission, GGX roughness and media only") as info:
        jax.grad(lambda r: image(r, "adjoint").sum())(le)
    assert str(info.value) == ADJOINT_PARAMETERS_ONLY
    # an envmap: scaling every texel by (1 + t) scales the image by (1 + t)
    env_scene = _sphere_scene("mis", EnvironmentSpec("envmap", texels=_map()), size=4).with_settings(max_depth=3)
    texels = env_scene.environment.texels
    f = lambda t: jaxpt.render(eqx.tree_at(lambda s: s.environment.texels, env_scene, t), 8, 0,
                               grad_mode="forward", progress=False)
    img, tangent = jax.jvp(f, (texels,), (texels,))
    np.testing.assert_allclose(np.asarray(tangent), np.asarray(img), rtol=1e-4, atol=1e-7)


def test_environment_radiance_in_the_parameter_tree():
    # "environment.radiance" is a parameter of scene.params(): with_params, forward mode and a
    # Gauss-Newton fit (log parametrisation) recover a constant sky from a same-seed target exactly
    scene = _sphere_scene("mis", EnvironmentSpec("constant", LE), size=4).with_settings(max_depth=3)
    assert scene.param_names()[-1] == "environment.radiance"
    np.testing.assert_allclose(np.asarray(scene.params()["environment.radiance"]), LE)
    brighter = scene.with_params({"environment.radiance": 2.0 * np.asarray(LE)})
    a = np.asarray(jaxpt.render(scene, 8, 0, progress=False))
    b = np.asarray(jaxpt.render(brighter, 8, 0, progress=False))
    np.testing.assert_allclose(b, 2.0 * a, rtol=1e-5)  # only the sky emits: the image is linear in it
    target = np.asarray(jaxpt.render(scene, 16, 3, batches=1, progress=False))  # the fit's own samples
    res = jaxpt.fit(scene, [target], params=["environment.radiance"], solver="gn", spp=16, seed=3, steps=20,
                    start=1.0, progress=False)
    np.testing.assert_allclose(res.params["environment.radiance"], LE, rtol=1e-4)
    with pytest.raises(jaxpt.FitError, match="forward mode only"):
        jaxpt.fit(scene, [target], params=["environment.radiance"], solver="adam", progress=False)
    with pytest.raises(RenderSettingsError, match="albedos, albedo texels, emission, GGX roughness and media only"):
        jaxpt.param_gradient_batches(scene, jnp.ones((4, 4, 3)), 4, names=["environment.radiance"])
    env_scene = _sphere_scene("mis", EnvironmentSpec("envmap", texels=_map()), size=4)
    texels = env_scene.params()["environment.radiance"]
    assert texels.shape == env_scene.environment.texels.shape
    with pytest.raises(SceneError, match="expected shape"):
        env_scene.with_params({"environment.radiance": np.ones(3)})
