"""Point, spot and directional lights (:mod:`jaxpt.delta_lights`) against closed forms.

A diffuse plane lit by one delta light has a closed-form radiance at every point (the light's
irradiance times albedo / pi; a plane cannot light itself), which
:func:`jaxpt.testing.scenes.delta_light_plane` averages over each pixel by quadrature. Renders are
compared pixel block by pixel block with :func:`jaxpt.testing.compare_images` at alpha 1e-3 on 256
spp in 16 independent batches (the only noise is where the pixel's samples land, and a batch of
16 is near-normal there); each check is shown able to fail (a 2 % brighter light, the other spot
profile, a cutoff one degree narrower). A directional light on a plane has no variance at all:
that one is exact to float32 rounding. Light selection among delta, area and environment lights
is checked by superposition: the scene with all three is the sum of its three one-light renders.
"""

from __future__ import annotations

import numpy as np
import pytest

import jaxpt
from jaxpt.errors import SceneError
from jaxpt.scene import scene_from_dict
from jaxpt.testing import compare_images
from jaxpt.testing.scenes import delta_light_plane

SPP, BATCHES, SEED = 256, 16, 7
POINT = {"type": "point", "position": [0.3, 2.0, -0.2], "intensity": [3.0, 2.0, 1.0]}
SPOT = {"type": "spot", "position": [0.0, 2.0, 0.0], "target": [0.8, 0.0, 0.3], "intensity": [3.0, 2.0, 1.0],
        "cutoff_angle": 30, "beam_width": 15}
DIRECTIONAL = {"type": "directional", "direction": [1.0, -2.0, 0.5], "irradiance": [1.0, 2.0, 3.0]}


def _render(scene) -> tuple[np.ndarray, np.ndarray]:
    r = jaxpt.render(scene, SPP, SEED, batches=BATCHES, return_stderr=True, progress=False)
    return np.asarray(r.image, np.float64), np.asarray(r.stderr, np.float64)


def _agrees(image, stderr, expected, error) -> bool:
    return compare_images(image, stderr, expected, error, alpha=1e-3, a_dof=BATCHES - 1).consistent


@pytest.mark.parametrize("light,integrator", [
    (POINT, "mis"), (POINT, "nee"), (SPOT, "mis"), ({**SPOT, "falloff": "smooth"}, "mis")],
    ids=["point-mis", "point-nee", "spot-linear", "spot-smooth"])
def test_a_delta_light_on_a_plane_matches_its_closed_form(light, integrator):
    scene, expected, error = delta_light_plane(light, integrator=integrator)
    image, stderr = _render(scene)
    lit = expected.max(axis=-1) > 0
    assert lit.sum() >= 20 and (~lit).sum() >= 20 if light["type"] == "spot" else lit.all()
    assert _agrees(image, stderr, expected, error)
    np.testing.assert_array_equal(image[~lit], 0.0)  # outside the spot's cone: black
    # the test can fail: a light 2 % brighter, or (spots) the other profile or a narrower cone
    brighter = {**light, "intensity": [1.02 * c for c in light["intensity"]]}
    assert not _agrees(*_render(delta_light_plane(brighter, integrator=integrator)[0]), expected, error)
    if light["type"] == "spot":
        other = {**light, "falloff": "linear" if light.get("falloff") == "smooth" else "smooth"}
        assert not _agrees(*_render(delta_light_plane(other)[0]), expected, error)
        narrower = {**light, "cutoff_angle": light["cutoff_angle"] - 1}
        assert not _agrees(*_render(delta_light_plane(narrower)[0]), expected, error)


def test_a_directional_light_on_a_plane_is_exact():
    """Every sample of every pixel is the same ``albedo / pi * E cos``: no variance."""
    scene, expected, _ = delta_light_plane(DIRECTIONAL)
    image, stderr = _render(scene)
    np.testing.assert_array_equal(stderr, 0.0)
    np.testing.assert_allclose(image, expected, rtol=2e-6)
    d = np.asarray(DIRECTIONAL["direction"]) / np.linalg.norm(DIRECTIONAL["direction"])
    np.testing.assert_allclose(expected[0, 0], np.array([0.6, 0.5, 0.4]) / np.pi * -d[1] * np.array([1, 2, 3]))


@pytest.mark.parametrize("light", [POINT, DIRECTIONAL], ids=["point", "directional"])
def test_delta_lights_through_an_absorbing_medium(light):
    """The volume path's next-event estimation: a purely absorbing slab (behind null surfaces)
    between the plane and the camera and light; the closed form's Beer-Lambert factor on both
    legs. Half the extinction is caught."""
    sigma = (0.8, 0.5, 0.3)
    scene, expected, error = delta_light_plane(light, slab=(0.5, 1.0, sigma))
    assert scene.has_media
    image, stderr = _render(scene)  # free-flight sampling makes even the directional light noisy
    assert _agrees(image, stderr, expected, error)
    thinner = delta_light_plane(light, slab=(0.5, 1.0, tuple(0.5 * x for x in sigma)))[0]
    assert not _agrees(*_render(thinner), expected, error)


def test_the_albedo_gradient_under_a_point_light():
    """Path replay through a delta light's sample: d(pixel) / d(albedo) = pixel / albedo on the
    plane (linear in its albedo), per channel; the image mean's gradient is checked against the
    closed form's at its standard error, and a 2 % error would be seen."""
    albedo = np.array([0.6, 0.5, 0.4])
    scene, expected, _ = delta_light_plane(POINT, albedo=tuple(albedo))
    h, w = expected.shape[:2]
    cotangent = np.full((h, w, 3), 1.0 / (h * w), np.float32)
    g = np.asarray(jaxpt.albedo_gradient_batches(scene, cotangent, SPP, SEED, batches=BATCHES, progress=False),
                   np.float64)[:, scene.material_index("surface")]
    mean, se = g.mean(axis=0), g.std(axis=0, ddof=1) / np.sqrt(BATCHES)
    truth = expected.mean(axis=(0, 1)) / albedo
    assert np.all(np.abs(mean - truth) < 4 * se + 1e-7), (mean, truth, se)
    assert np.all(4 * se < 0.005 * truth), (se, truth)  # resolves a 2 % error with room


@pytest.mark.parametrize("light", [POINT, SPOT], ids=["point", "spot"])
def test_a_delta_light_intensity_differentiates_in_forward_and_naive_modes(light):
    """The plane is linear in its light's intensity: forward mode's tangent along channel 0 is the
    image's channel 0 over the intensity's (float rounding), the other channels' is 0, and plain
    autodiff of the unrolled renderer gives the same gradient of a weighted image. The path-replay
    adjoint has no rows for it and refuses in one line instead of returning a zero."""
    import jax
    import jax.numpy as jnp

    from jaxpt.errors import RenderSettingsError

    scene, _, _ = delta_light_plane(light, resolution=8)
    (name,) = scene.delta_lights.param_names()
    assert name.endswith(".intensity") and name in scene.param_names()
    value = scene.params()[name]
    np.testing.assert_array_equal(np.asarray(value), light["intensity"])

    def image(i, mode, **kw):
        return jaxpt.render(scene.with_params({name: i}), 16, 3, batches=2, grad_mode=mode, progress=False, **kw)

    img, tangent = jax.jvp(lambda i: image(i, "forward"), (value,), (jnp.array([1.0, 0.0, 0.0]),))
    img, tangent = np.asarray(img), np.asarray(tangent)
    assert img[..., 0].max() > 0
    np.testing.assert_allclose(tangent[..., 0], img[..., 0] / light["intensity"][0], rtol=1e-5, atol=1e-7)
    assert np.all(tangent[..., 1:] == 0)
    v = jnp.asarray(np.random.default_rng(1).random(img.shape), jnp.float32)
    g = np.asarray(jax.grad(lambda i: jnp.sum(v * image(i, "naive", naive_steps=4)))(value))
    np.testing.assert_allclose(g, np.sum(np.asarray(v) * img, axis=(0, 1)) / np.asarray(light["intensity"]),
                               rtol=1e-5)
    with pytest.raises(RenderSettingsError, match="grad_mode='adjoint'"):
        jax.grad(lambda i: jnp.sum(image(i, "adjoint")))(value)


def test_delta_light_parameters_are_named_by_the_light_and_unique():
    from jaxpt.delta_lights import build_delta_lights, parse_lights

    specs = parse_lights([{**POINT, "name": "lamp"}, {**SPOT, "name": "lamp"}, DIRECTIONAL], "t.json")
    assert build_delta_lights(specs, False, 1.0).param_names() == (
        "lamp.intensity", "lamp_1.intensity", "directional_2.irradiance")
    scene, _, _ = delta_light_plane(DIRECTIONAL, resolution=4)
    brighter = scene.with_params({"directional_0.irradiance": 2.0 * np.asarray(DIRECTIONAL["irradiance"])})
    np.testing.assert_allclose(np.asarray(jaxpt.render(brighter, 4, 0, progress=False)),
                               2.0 * np.asarray(jaxpt.render(scene, 4, 0, progress=False)), rtol=1e-5)


def _mixed(lights: list[dict], emission, environment) -> dict:
    data = {"camera": {"eye": [0.0, 5.0, 0.0], "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, -1.0], "fov": 60.0,
                       "width": 16, "height": 16},
            "materials": {"surface": [0.6, 0.5, 0.4], "lamp": [0.0, 0.0, 0.0]},
            "meshes": [{"shape": "rectangle", "material": "surface",
                        "to_world": [[10, 0, 0, 0], [0, 0, 10, 0], [0, -10, 0, 0], [0, 0, 0, 1]]},
                       {"shape": "rectangle", "material": "lamp", "emission": emission,  # facing down
                        "to_world": [[0.5, 0, 0, -1.0], [0, 0, 0.5, 1.5], [0, 0.5, 0, 0.5], [0, 0, 0, 1]]}],
            "lights": lights, "integrator": {"type": "mis", "max_depth": 3}}
    if environment is not None:
        data["environment"] = {"type": "constant", "radiance": environment}
    return data


def test_delta_area_and_environment_lights_add_up():
    """Light selection (delta 1/2, then environment 1/2, then triangles) is unbiased: the render
    with a point light, a spot, an area light and a sky equals the sum of the renders with each
    kind alone (independent seeds, 512 spp each in 32 batches of 16; the point light 5 % brighter,
    1-2 % of the image, is caught)."""
    def image(lights, emission, environment, seed):
        scene = scene_from_dict(_mixed(lights, emission, environment), ".", "mixed")
        r = jaxpt.render(scene, 512, seed, batches=32, return_stderr=True, progress=False)
        return np.asarray(r.image, np.float64), np.asarray(r.stderr, np.float64)

    lamp, sky, point = [4.0, 4.0, 4.0], [0.2, 0.3, 0.4], {**POINT, "intensity": [12.0, 8.0, 4.0]}
    parts = [image([point, SPOT], [0.0, 0.0, 0.0], None, 1), image([], lamp, None, 2), image([], [0.0] * 3, sky, 3)]
    total = sum(p[0] for p in parts)
    total_se = np.sqrt(sum(p[1] ** 2 for p in parts))
    both, both_se = image([point, SPOT], lamp, sky, 4)
    assert compare_images(both, both_se, total, total_se, alpha=1e-3, a_dof=31, b_dof=31).consistent
    brighter = {**point, "intensity": [1.05 * c for c in point["intensity"]]}
    more, more_se = image([brighter, SPOT], lamp, sky, 4)
    assert not compare_images(more, more_se, total, total_se, alpha=1e-3, a_dof=31, b_dof=31).consistent


@pytest.mark.parametrize("integrator", ["path", "sppm"])
def test_integrators_that_cannot_see_delta_lights_refuse_them(integrator):
    data = _mixed([POINT], [0.0] * 3, None)
    with pytest.raises(SceneError, match=f"point, spot or directional lights.*{integrator!r}.*use 'mis' or 'nee'"):
        scene_from_dict({**data, "integrator": {"type": integrator}}, ".", "s")
    scene = scene_from_dict(data, ".", "s")
    with pytest.raises(SceneError, match="only next-event estimation reaches"):
        scene.with_options(scene.options.replace(integrator=integrator))


@pytest.mark.parametrize("light,message", [
    ({"type": "area"}, r"lights\[0\]\.type: expected one of point, spot, directional"),
    ({"type": "point", "position": [0, 1, 0]}, r"lights\[0\].*intensity"),
    ({"type": "point", "position": [0, 1, 0], "intensity": [-1, 0, 0]}, r"lights\[0\]\.intensity"),
    ({"type": "directional", "direction": [0, 0, 0], "irradiance": [1, 1, 1]}, r"lights\[0\]\.direction: must not be zero"),
    ({**SPOT, "cutoff_angle": 200}, r"lights\[0\]: .*cutoff_angle must be in \(0, 180\)"),
    ({**SPOT, "beam_width": 40}, r"lights\[0\]: .*beam_width must be in \[0, cutoff_angle\]"),
    ({**SPOT, "direction": [0, -1, 0]}, r"either 'target' or 'direction'"),
    ({**SPOT, "falloff": "cosine"}, r"falloff must be one of linear, smooth"),
    ({**POINT, "radius": 1}, r"lights\[0\].*radius"),
])
def test_bad_lights_are_one_line(light, message):
    with pytest.raises(SceneError, match=message) as info:
        scene_from_dict(_mixed([light], [0.0] * 3, None), ".", "s")
    assert "\n" not in str(info.value)


def test_a_scene_lit_only_by_delta_lights_gets_no_default_sky_and_no_black_warning(recwarn):
    from jaxpt.scene_defaults import emits_light

    data = _mixed([POINT], [0.0] * 3, None)
    assert emits_light(data)
    scene_from_dict(data, ".", "s")
    assert not [w for w in recwarn if "no emitters" in str(w.message)]


def test_a_camera_that_sees_nothing_still_warns_under_delta_lights():
    """A delta light lights surfaces but is never seen: a camera looking away from all geometry
    renders black, and says so (an environment would have been seen instead)."""
    data = _mixed([POINT], [0.0] * 3, None)
    data["camera"] = {**data["camera"], "eye": [0.0, 5.0, 0.0], "target": [0.0, 10.0, 0.0], "up": [0.0, 0.0, 1.0]}
    with pytest.warns(jaxpt.JaxptWarning, match="the camera sees no geometry"):
        scene_from_dict(data, ".", "s")
