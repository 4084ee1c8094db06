"""Homogeneous media (:mod:`jaxpt.media`): exact transmission, a conservative-medium furnace, the
Henyey-Greenstein sampler, Mitsuba 3's ``volpath`` on the Cornell box, gradients of a medium's
albedo and extinction, and bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt.camera import generate_rays
from jaxpt.media import phase_hg, phase_pdf, sample_hg
from jaxpt.scene import Material
from jaxpt.shapes import make_shape
from jaxpt.testing import chi2_direction_test, compare_images, pdf_integral
from jaxpt.transforms import apply as apply_transform
from jaxpt.transforms import parse_to_world

ROOT = Path(__file__).resolve().parents[1]
MEDIA_XML = ROOT / "data" / "media" / "cornell_media.xml"
LE = (1.0, 2.0, 3.0)
SIGMA = (0.5, 1.0, 2.0)
THICKNESS = 0.5


def _mesh(shape: str, steps: list, material: str, **kw) -> jaxpt.MeshSpec:
    v, f = make_shape(shape, **({"subdivisions": 3} if shape == "sphere" else {}))
    v, f = apply_transform(parse_to_world(steps, "test"), v, f)
    return jaxpt.MeshSpec(v, f, material, name=shape, **kw)


def _slab(integrator: str, albedo: float, max_depth: int = -1, boundary: str = "null") -> jaxpt.Scene:
    """An emitter (radiance LE, facing the camera) seen through a slab of THICKNESS of a medium of
    extinction SIGMA: a 2-degree view, so that every camera ray crosses the slab."""
    meshes = [_mesh("rectangle", [{"scale": 3.0}, {"translate": [0, 0, -1.0]}], "black", emission=LE),
              _mesh("cube", [{"scale": [2.0, 2.0, THICKNESS / 2]}], "boundary", interior="slab")]
    mats = {"black": [0.0, 0.0, 0.0], "boundary": {"type": boundary}}
    media = {"slab": {"albedo": albedo, "sigma_t": list(SIGMA)}}
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 6.0), target=(0.0, 0.0, 0.0), fov=2.0, width=8, height=8)
    return jaxpt.build_scene(meshes, mats, cam, integrator=integrator, max_depth=max_depth, media=media,
                             accel_kind="bruteforce")


def _slab_transmittance(scene: jaxpt.Scene, sigma=SIGMA) -> np.ndarray:
    """``LE x exp(-sigma d / |dir_z|)`` averaged over a 16x16 grid of film positions per pixel:
    the exact pixel means (H, W, 3) of the slab scene without scattering."""
    cam = scene.camera
    n = 16
    g = (np.arange(n) + 0.5) / n
    fx, fy = np.meshgrid(g, g)
    pixels = np.repeat(np.arange(cam.num_pixels), n * n)
    xi = np.zeros((pixels.size, 5), np.float32)
    xi[:, 0], xi[:, 1] = np.tile(fx.ravel(), cam.num_pixels), np.tile(fy.ravel(), cam.num_pixels)
    _, d = generate_rays(cam, jnp.asarray(pixels, jnp.int32), jnp.asarray(xi))
    length = THICKNESS / np.abs(np.asarray(d, np.float64)[:, 2])
    tr = np.exp(-np.asarray(sigma)[None, :] * length[:, None]) * np.asarray(LE)[None, :]
    return tr.reshape(cam.height, cam.width, n * n, 3).mean(axis=2)


@pytest.mark.parametrize("integrator,albedo,max_depth", [
    ("mis", 0.0, -1), ("path", 0.0, -1),
    # a scattering event ends segment 1: with max_depth 1 only the unscattered light remains (and
    # the null boundary crossings are not segments, or the emitter behind them would be black)
    ("mis", 0.8, 1)])
def test_beer_lambert_through_a_slab_is_exact(integrator, albedo, max_depth):
    scene = _slab(integrator, albedo, max_depth)
    r = jaxpt.render(scene, 4096, 3, batches=16, return_stderr=True, progress=False)
    expected = _slab_transmittance(scene)
    res = compare_images(np.asarray(r.image), np.asarray(r.stderr), expected, None, a_dof=15, block=4)
    assert res.consistent, str(res)
    # power: a 3 % larger extinction, and an image 1 % brighter, are rejected
    for alternative in (_slab_transmittance(scene, 1.03 * np.array(SIGMA)), 1.01 * expected):
        wrong = compare_images(np.asarray(r.image), np.asarray(r.stderr), alternative, None, a_dof=15, block=4)
        assert not wrong.consistent, str(wrong)


def test_slab_behind_glass_and_transmission_through_null_surfaces_in_shadow_rays():
    # single scattering (max_depth 2) in the slab, lit only by next-event estimation through its
    # null boundary: nee and BSDF sampling (path) agree; behind a dielectric boundary the shadow
    # rays are blocked, so nee sees only the unscattered emitter, while path's phase-sampled rays
    # still refract out to the emitter (the two then differ)
    def render(integrator, boundary):
        s = _slab(integrator, 0.8, max_depth=2, boundary=boundary)
        return jaxpt.render(s, 1024, 5 if integrator == "path" else 6, batches=16, return_stderr=True, progress=False)

    a, b = render("nee", "null"), render("path", "null")
    res = compare_images(np.asarray(a.image), np.asarray(a.stderr), np.asarray(b.image), np.asarray(b.stderr),
                         a_dof=15, b_dof=15, block=4)
    assert res.consistent, str(res)
    direct = _slab_transmittance(_slab("nee", 0.8, 2))
    excess = (np.asarray(a.image) - direct).sum(axis=(0, 1))  # the scattered light is there, per channel
    assert np.all(excess > 5 * np.sqrt((np.asarray(a.stderr, np.float64) ** 2).sum(axis=(0, 1)))), excess
    g = render("nee", "dielectric")
    # through glass: Fresnel-transmitted direct light only, and no scattered light from nee
    assert float(jnp.max(g.image - direct)) < 0.0


def _furnace(boundary: str, integrator: str = "mis") -> jaxpt.Scene:
    """A closed box whose walls emit 1 and reflect 0.5 (Lambertian) on the inside, around a
    sphere of a non-absorbing (albedo 1), chromatic, forward-scattering medium: the radiance is
    1 / (1 - 0.5) = 2 everywhere (a lossless medium or dielectric does not disturb a uniform
    field)."""
    meshes = [jaxpt.MeshSpec(*apply_transform(parse_to_world([{"scale": 2.0}], "t"), *make_shape("cube")), "walls",
                             emission=(1.0, 1.0, 1.0), name="box"),
              _mesh("sphere", [{"scale": 0.7}], "boundary", interior="fog")]
    meshes[0] = dataclasses.replace(meshes[0], faces=meshes[0].faces[:, [0, 2, 1]])  # the inside is the front
    mats = {"walls": [0.5, 0.5, 0.5], "boundary": {"type": boundary} if boundary == "null" else
            Material("dielectric", ior=1.5, albedo=(1.0, 1.0, 1.0))}
    media = {"fog": {"albedo": 1.0, "sigma_t": [1.0, 3.0, 9.0], "phase": {"type": "hg", "g": 0.6}}}
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 1.8), target=(0.0, 0.0, 0.0), fov=50.0, width=4, height=4)
    return jaxpt.build_scene(meshes, mats, cam, integrator=integrator, media=media, accel_kind="bruteforce")


@pytest.mark.slow
@pytest.mark.parametrize("boundary,integrator", [("null", "mis"), ("dielectric", "mis")])
def test_furnace_with_a_conservative_medium(boundary, integrator):
    r = jaxpt.render(_furnace(boundary, integrator), 4096, 1, batches=16, return_stderr=True, progress=False)
    res = compare_images(np.asarray(r.image), np.asarray(r.stderr), np.full((4, 4, 3), 2.0), None, a_dof=15,
                         block=2)
    assert res.consistent, str(res)
    assert max(res.channel_rel_stderr) < 0.015  # resolves a 5 % bias


HG_G = (-0.7, 0.0, 0.3, 0.9)
CHI2 = {"n_samples": 200_000, "theta_bins": 32, "phi_bins": 64, "n_tests": len(HG_G)}
WI = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


@jax.jit
def _hg_draw(key, g, u_shape_like):
    m = u_shape_like.shape[0]
    wi = jnp.broadcast_to(jnp.asarray(WI, jnp.float32), (m, 3))
    return sample_hg(jnp.full((m,), g, jnp.float32), wi, jax.random.uniform(key, (m, 2)))[0]


@jax.jit
def _hg_density(g, w):
    wi = jnp.broadcast_to(jnp.asarray(WI, jnp.float32), w.shape)
    return phase_pdf(jnp.full(w.shape[:1], g, jnp.float32), wi, w)


def _hg_sampler(g):
    return lambda key, m: _hg_draw(key, jnp.float32(g), jnp.zeros((m,)))


def _hg_pdf(g):
    return lambda w: _hg_density(jnp.float32(g), jnp.asarray(w, jnp.float32))


@pytest.mark.parametrize("g", HG_G)
def test_henyey_greenstein_sampling_matches_its_pdf(g):
    res = chi2_direction_test(_hg_sampler(g), _hg_pdf(g), jax.random.PRNGKey(7), **CHI2)
    assert res.consistent, str(res)
    assert abs(res.pdf_total - 1.0) < 1e-3, str(res)
    value, se = pdf_integral(_hg_pdf(g), n=400_000)  # Monte Carlo over the sphere (0 spread when isotropic)
    assert abs(value - 1.0) < max(4.0 * se, 1e-5), (value, se)
    if g == 0.3:  # power: the lobe of g = 0.33 is rejected; and g > 0 scatters forward (along -wi)
        assert not chi2_direction_test(_hg_sampler(g), _hg_pdf(0.33), jax.random.PRNGKey(7), **CHI2).consistent
        wo = _hg_sampler(g)(jax.random.PRNGKey(1), 10_000)
        assert float(jnp.mean(wo @ jnp.asarray(-WI, jnp.float32))) == pytest.approx(g, abs=0.02)


def test_henyey_greenstein_weight_is_one_and_matches_mitsubas_formula():
    key = jax.random.PRNGKey(2)
    m = 1000
    for g in HG_G:
        wi = jnp.broadcast_to(jnp.asarray(WI, jnp.float32), (m, 3))
        gg = jnp.full((m,), g, jnp.float32)
        wo, weight, pdf = sample_hg(gg, wi, jax.random.uniform(key, (m, 2)))
        np.testing.assert_allclose(np.asarray(weight), 1.0, rtol=1e-5)
        np.testing.assert_allclose(np.asarray(pdf), np.asarray(phase_pdf(gg, wi, wo)), rtol=1e-6)
        cos = np.asarray(jnp.sum(wi * wo, axis=1), np.float64)
        ref = (1 - g * g) / (4 * np.pi * (1 + g * g + 2 * g * cos) ** 1.5)  # Mitsuba: eval_hg(dot(wo, wi))
        np.testing.assert_allclose(np.asarray(phase_hg(gg, wi, wo)), ref, rtol=1e-4)


# ---------------------------------------------------------------------------------------------
# the Cornell box with media against Mitsuba 3's volpath


def _reference16() -> tuple[np.ndarray, np.ndarray]:
    """The 32x32 Mitsuba reference box-filtered to 16x16: a 16x16 pixel is the mean of its 2x2."""
    mean = np.load(MEDIA_XML.parent / "cornell_media_32_mean.npy").astype(np.float64)
    se = np.load(MEDIA_XML.parent / "cornell_media_32_stderr.npy").astype(np.float64)
    mean = mean.reshape(16, 2, 16, 2, 3).mean(axis=(1, 3))
    se = np.sqrt((se ** 2).reshape(16, 2, 16, 2, 3).sum(axis=(1, 3))) / 4.0
    return mean, se


def _media_box(integrator: str = "mis") -> jaxpt.Scene:
    with pytest.warns(jaxpt.JaxptWarning):  # near/far clip and sample_count notes
        scene = jaxpt.load_scene(MEDIA_XML, params={"res": "16"})
    return scene.with_settings(integrator=integrator)


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["mis"])
def test_media_cornell_box_agrees_with_mitsuba_volpath(integrator):
    # Inside the glass box next-event estimation is blocked, so the milk is lit only by
    # phase-sampled paths that refract out and hit the small light: heavy-tailed pixels. Per-pixel
    # z at 64 spp per batch then gives false alarms (measured: |z| up to 10 at single pixels that
    # move with the seed, while 8x8 blocks and channel means agree), so the comparison is on
    # 8x8 blocks with 128 spp per batch (the brief's rule for BSDF-only light)
    scene = _media_box(integrator)
    assert scene.media == ("smoke", "milk") and scene.null_triangles == 12
    r = jaxpt.render(scene, 4096, 0, batches=32, return_stderr=True, progress=False)
    mean, se = _reference16()
    res = compare_images(np.asarray(r.image), np.asarray(r.stderr), mean, se, a_dof=31, b_dof=63, block=8)
    assert res.consistent, str(res)
    if integrator == "mis":  # power: the milk's albedo 8 % lower is rejected (measured: block z 6.6)
        darker = jaxpt.render(scene.with_params({"milk.albedo": 0.92 * scene.params()["milk.albedo"]}), 4096, 0,
                              batches=32, return_stderr=True, progress=False)
        bad = compare_images(np.asarray(darker.image), np.asarray(darker.stderr), mean, se, a_dof=31, b_dof=63,
                             block=8)
        assert not bad.consistent, str(bad)


# ---------------------------------------------------------------------------------------------
# gradients


MEDIUM_PARAMS = ("slab.albedo", "slab.sigma_t")


def test_medium_gradients_forward_mode_equals_reverse_mode_autodiff():
    # the same paths in both: <grad (naive reverse), t> = jvp (forward) along a random t, for the
    # medium's parameters and a surface albedo (the emitter reflects what the slab scatters back);
    # and the path-replay adjoint equals both, elementwise. The medium's red albedo is exactly 0:
    # that channel's throughput ends at the first scattering event, so "R / throughput" is
    # undefined there, and the adjoint must still be exact
    meshes = [_mesh("rectangle", [{"scale": 3.0}, {"translate": [0, 0, -1.0]}], "lamp", emission=LE),
              _mesh("cube", [{"scale": [2.0, 2.0, THICKNESS / 2]}], "boundary", interior="slab")]
    cam = jaxpt.CameraSpec(eye=(0.0, 0.0, 6.0), target=(0.0, 0.0, 0.0), fov=20.0, width=4, height=4)
    scene = jaxpt.build_scene(meshes, {"lamp": [0.6, 0.5, 0.4], "boundary": {"type": "null"}}, cam, max_depth=8,
                              media={"slab": {"albedo": [0.0, 0.7, 0.5], "sigma_t": [1.0, 3.0, 2.0],
                                              "phase": {"type": "hg", "g": 0.4}}}, accel_kind="bruteforce")
    v = jnp.asarray(np.random.default_rng(3).random((4, 4, 3)), jnp.float32)
    names = (*MEDIUM_PARAMS, "lamp.albedo")
    p0 = {n: scene.params()[n] for n in names}

    def loss(mode, keep=names):
        def f(p):
            full = {**p0, **p}
            img = jaxpt.render(scene.with_params({n: full[n] for n in keep}), 8, 5, grad_mode=mode, naive_steps=24,
                               progress=False)
            return jnp.sum(v * img)
        return f

    rng = np.random.default_rng(4)
    t = {n: jnp.asarray(rng.normal(size=np.shape(p0[n])), jnp.float32) for n in names}
    _, jvp = jax.jvp(loss("forward"), (p0,), (t,))
    g = jax.grad(loss("naive"))(p0)
    dot = sum(float(jnp.sum(g[n] * t[n])) for n in names)
    assert dot == pytest.approx(float(jvp), rel=1e-3)
    for n in MEDIUM_PARAMS:
        assert float(jnp.max(jnp.abs(g[n]))) > 0.0, n
    assert float(g["slab.albedo"][0]) > 0.0  # the zero channel's derivative
    g_adj = jax.grad(loss("adjoint"))(p0)
    for n in names:
        np.testing.assert_allclose(g_adj[n], g[n], rtol=1e-3, atol=1e-5 * float(jnp.max(jnp.abs(g[n]))), err_msg=n)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["slab.sigma_t", "slab.albedo"])
def test_medium_gradient_against_central_differences(name):
    # per-batch central differences with common random numbers against forward mode at another
    # seed: a z-test from both batch spreads, along the grey direction (1, 1, 1) of the parameter.
    # Media behind null boundaries, lit by next-event estimation (the milk behind glass is lit by
    # BSDF-sampled light only, as heavy-tailed in its derivatives as in its image): the
    # scattering slab in front of its emitter, lit through the slab's null boundary
    scene = _slab("mis", 0.8)
    spp, batches = 256, 16
    p0 = scene.params()[name]
    h = 0.05 * float(jnp.max(p0)) if name.endswith("sigma_t") else 0.02

    def batch_losses(value, seed=1, tangent=None):
        f = lambda x: jnp.sum(jaxpt.render_batches(scene.with_params({name: x}), spp, seed, batches=batches,
                                                   grad_mode="forward", progress=False), axis=(1, 2, 3))
        if tangent is None:
            return np.asarray(f(value), np.float64)
        return np.asarray(jax.jvp(f, (value,), (tangent,))[1], np.float64)

    one = jnp.ones(3, jnp.float32)
    fd = (batch_losses(p0 + h * one) - batch_losses(p0 - h * one)) / (2 * h)
    fwd = batch_losses(p0, seed=2, tangent=one)
    se_fd, se_fwd = fd.std(ddof=1) / np.sqrt(batches), fwd.std(ddof=1) / np.sqrt(batches)
    z = (fd.mean() - fwd.mean()) / np.hypot(se_fd, se_fwd)
    assert abs(z) < 4.0, (fd.mean(), se_fd, fwd.mean(), se_fwd)
    assert abs(fwd.mean()) > 10 * se_fwd  # the derivative is resolved: a 40 % error would show


# ---------------------------------------------------------------------------------------------
# scene files, parameters and bad input


def _scene_dict(**medium) -> dict:
    return {"camera": {"eye": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 30, "width": 4, "height": 4},
            "materials": {"glass": {"type": "dielectric"}, "lamp": [0, 0, 0]},
            "media": {"milk": {"albedo": [0.9, 0.8, 0.7], "sigma_t": 2.0, **medium}},
            "meshes": [{"shape": "cube", "material": "glass", "interior": "milk"},
                       {"shape": "rectangle", "material": "lamp", "emission": [1, 1, 1],
                        "to_world": [{"translate": [0, 0, -3]}]}]}


def test_media_in_scene_files_and_the_parameter_tree(tmp_path):
    scene = jaxpt.scene.scene_from_dict(_scene_dict(scale=2.0, phase={"type": "hg", "g": -0.3}), tmp_path, "t.json")
    params = scene.params()
    np.testing.assert_allclose(params["milk.sigma_t"], [4.0, 4.0, 4.0])  # scale applied
    np.testing.assert_allclose(params["milk.albedo"], [0.9, 0.8, 0.7], rtol=1e-6)
    assert float(scene.med_g[0]) == pytest.approx(-0.3)
    moved = scene.with_params({"milk.sigma_t": jnp.array([1.0, 2.0, 3.0])})
    np.testing.assert_allclose(moved.med_sigma_t[0], [1.0, 2.0, 3.0])
    null = jaxpt.scene.scene_from_dict({**_scene_dict(), "materials": {"glass": {"type": "null"}, "lamp": [0, 0, 0]}},
                                       tmp_path, "t.json")
    assert "glass.albedo" not in null.param_names() and "milk.albedo" in null.param_names()


@pytest.mark.parametrize("change,message", [
    ({"sigma_t": -1.0}, "sigma_t: must be finite and >= 0"),
    ({"sigma_t": [1.0, float("nan"), 1.0]}, "sigma_t: must be finite"),
    ({"albedo": [0.5, 1.2, 0.5]}, "albedo: must be <= 1"),
    ({"phase": {"type": "hg", "g": 1.0}}, r"phase.g: must be a number with \|g\| < 1"),
    ({"phase": {"type": "hg", "g": -1.5}}, r"\|g\| < 1"),
    ({"phase": {"type": "rayleigh"}}, "unknown phase function 'rayleigh'"),
    ({"type": "heterogeneous"}, "unknown medium type 'heterogeneous'"),
    ({"scale": 0}, "scale: must be a finite number > 0"),
    ({"density": 1}, "density"),
])
def test_bad_media_are_clear_errors(tmp_path, change, message):
    with pytest.raises(jaxpt.SceneError, match=message):
        jaxpt.scene.scene_from_dict(_scene_dict(**change), tmp_path, "t.json")


def _set(path: tuple, value):
    """A change to the scene dictionary: ``value`` at ``path`` (keys / list indices)."""
    def change(d):
        node = d
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return change


@pytest.mark.parametrize("changes,message", [
    ([_set(("meshes", 0, "interior"), "honey")], "interior: unknown medium 'honey'; defined: milk"),
    ([_set(("materials", "glass"), [0.5, 0.5, 0.5])], "bounds medium 'milk' but its material 'glass' is 'lambertian'"),
    ([_set(("camera", "eye"), [0.1, 0.2, 0.3])], "camera .* is inside medium 'milk'"),
    ([_set(("materials", "milk"), [0.5, 0.5, 0.5])], "share the name"),
    ([_set(("integrator",), {"type": "sppm"})], "'sppm' integrator does not render media"),
    ([_set(("materials", "glass"), {"type": "null"}), _set(("meshes", 0, "emission"), [1, 1, 1])],
     "a 'null' .* surface cannot emit"),
])
def test_bad_medium_use_is_a_clear_error(tmp_path, changes, message):
    d = _scene_dict()
    for change in changes:
        change(d)
    with pytest.raises(jaxpt.SceneError, match=message):
        jaxpt.scene.scene_from_dict(d, tmp_path, "t.json")


def test_a_medium_in_an_open_mesh_warns_naming_it(tmp_path):
    d = _scene_dict()
    d["meshes"][0]["shape"] = "rectangle"
    with pytest.warns(jaxpt.JaxptWarning, match=r"meshes\[0\] \(rectangle\) is not closed"):
        jaxpt.scene.scene_from_dict(d, tmp_path, "t.json")


def test_mitsuba_xml_media_map_to_the_scene_format(tmp_path):
    from jaxpt.formats.mitsuba_xml import mitsuba_xml_to_dict

    data, _ = mitsuba_xml_to_dict(MEDIA_XML)
    assert data["media"] == {
        "milk": {"type": "homogeneous", "albedo": [0.9, 0.8, 0.7], "sigma_t": [0.5, 0.75, 1.0], "scale": 8.0,
                 "phase": {"type": "hg", "g": 0.5}},
        "smoke": {"type": "homogeneous", "albedo": [0.5] * 3, "sigma_t": [2.0] * 3, "scale": 1.0}}
    interiors = {m.get("interior") for m in data["meshes"]}
    assert interiors == {None, "milk", "smoke"}
    assert data["materials"]["invisible"] == {"type": "null"} and data["integrator"]["type"] == "mis"
    # Mitsuba's path integrator ignores media; jaxpt says it renders them
    path = tmp_path / "path.xml"
    path.write_text(MEDIA_XML.read_text().replace('type="volpath"', 'type="path"'))
    _, notes = mitsuba_xml_to_dict(path)
    assert any("path integrator ignores media" in n for n in notes), notes


@pytest.mark.heavy  # 50 s: three forward-mode programs compile (python -m pytest -m heavy)
def test_levenberg_marquardt_recovers_a_mediums_extinction():
    # a fit through forward mode (LM) from half the truth; its error is, to first order,
    # (J^T J)^-1 J^T (noise_target - noise_render): sigma from both renders' standard errors
    scene = _slab("mis", 0.8)
    truth = np.array(SIGMA, np.float32)
    target = jaxpt.render(scene, 1024, 11, batches=16, return_stderr=True, progress=False)
    fit = jaxpt.fit(scene, [target.image], params=["slab.sigma_t"], solver="lm", spp=256, seed=3,
                    start={"slab.sigma_t": 0.5 * truth}, steps=8, progress=False)
    got = np.asarray(fit.params["slab.sigma_t"], np.float64)
    jac = jax.jacfwd(lambda s: jaxpt.render(scene.with_params({"slab.sigma_t": s}), 256, 3, grad_mode="forward",
                                            progress=False).ravel())(jnp.asarray(got, jnp.float32))
    j = np.asarray(jac, np.float64)
    var = 2.0 * np.asarray(target.stderr, np.float64).ravel() ** 2 * 4.0  # a 256-spp render: 4x the variance
    pinv = np.linalg.solve(j.T @ j, j.T)
    sigma = np.sqrt(np.einsum("ij,j,ij->i", pinv, var, pinv))
    assert np.all(np.abs(got - truth) < 4 * sigma + 1e-3), (got, sigma)
    assert np.all(0.5 * truth > 8 * sigma)  # the start was far outside the fit's noise
