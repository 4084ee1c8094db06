"""Render options: one frozen record, validated once, read by the scene loader and the renderer;
and the split of a render into the pure core (traced) and the host driver."""

from __future__ import annotations

import functools
import inspect
import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpt
from jaxpt import RenderOptions, RenderSettingsError, SceneError, SPPMOptions

CORNELL = Path(__file__).resolve().parents[1] / "data" / "cornell"

BAD = [  # (field, value, the rule the message states)
    ("max_depth", -2, "max_depth: must be -1 (unbounded) or >= 0, got -2"),
    ("max_depth", 2.5, "max_depth: must be -1 (unbounded) or >= 0, got 2.5"),
    ("max_depth", True, "max_depth: must be -1 (unbounded) or >= 0, got True"),
    ("rr_depth", 0, "rr_depth: must be >= 1, got 0"),
    ("sampler", "sobol", "sampler: unknown sampler 'sobol'; supported: stratified, independent"),
    ("integrator", "bdpt", "integrator: unknown integrator 'bdpt'; supported: mis, nee, path, sppm"),
    ("lanes", 0, "lanes: must be a positive integer, got 0"),
    ("group", -1, "group: must be a positive integer, got -1"),
]


@pytest.mark.parametrize("field, value, message", BAD)
def test_options_are_validated_when_made(field, value, message):
    with pytest.raises(RenderSettingsError) as err:
        RenderOptions(**{field: value})
    assert str(err.value) == message
    with pytest.raises(RenderSettingsError) as err:  # and when changed: the same validator
        RenderOptions().replace(**{field: value})
    assert str(err.value) == message


def test_options_are_normalised_frozen_and_replace_keeps_none():
    a = RenderOptions(max_depth=3.0, rr_depth=np.int64(2), lanes=64.0)
    assert (a.max_depth, a.rr_depth, a.lanes) == (3, 2, 64)
    assert all(type(v) is int for v in (a.max_depth, a.rr_depth, a.lanes))
    same = RenderOptions(max_depth=3, rr_depth=2, lanes=64)
    assert a == same and hash(a) == hash(same)  # equal options, one compiled program
    assert a.replace(max_depth=None, sampler=None) is a
    assert a.replace(max_depth=5).max_depth == 5 and a.max_depth == 3
    with pytest.raises(AttributeError):
        a.max_depth = 4  # type: ignore[misc]
    for bad, message in (({"iterations": 0}, "iterations: must be a positive integer"),
                         ({"radius": -1.0}, "radius: must be a positive finite number"),
                         ({"alpha": 0.0}, "alpha: must be in (0, 1]"),
                         ({"direct": "bsdf"}, "direct: must be one of")):
        with pytest.raises(RenderSettingsError, match=message.replace("(", r"\(").replace("]", r"\]")):
            SPPMOptions(**bad)
    assert SPPMOptions(np.float32(3), radius=np.float32(0.5)).iterations == 3


def _scene_file(tmp_path: Path, integrator: dict) -> Path:
    for f in CORNELL.iterdir():
        if f.is_file():
            shutil.copy(f, tmp_path / f.name)
    data = json.loads((CORNELL / "scene.json").read_text())
    data["integrator"] = integrator
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


def as_called_by_a_user(fn):
    """``fn`` without the test suite's type checker (jaxtyping's hook, pyproject.toml), as a user
    calls it: a wrong type then meets jaxpt's own check and its one-line message."""
    if hasattr(fn, "__self__") and hasattr(fn, "__func__"):  # a bound method (also equinox's)
        return functools.partial(inspect.unwrap(fn.__func__), fn.__self__)
    return inspect.unwrap(fn)


@pytest.mark.parametrize("field, value, message", [b for b in BAD if b[0] in ("max_depth", "rr_depth", "sampler",
                                                                              "integrator")])
def test_scene_files_and_build_scene_report_the_same_rule(tmp_path, field, value, message, cornell):
    """The scene loader, `Scene.with_settings` and `build_scene` raise :class:`SceneError` with the
    option's own message (one validator), prefixed with the source and the file's key."""
    key = "type" if field == "integrator" else field
    rule = message.split(": ", 1)[1]
    with pytest.raises(SceneError) as err:
        jaxpt.load_scene(_scene_file(tmp_path, {key: value}))
    assert str(err.value).endswith(f"scene.json: integrator.{key}: {rule}")
    with pytest.raises(SceneError) as err:
        as_called_by_a_user(cornell.with_settings)(**{field: value})
    assert str(err.value) == f"{cornell.source}: integrator.{key}: {rule}"
    mesh = jaxpt.MeshSpec(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]), "m", (1, 1, 1))
    cam = jaxpt.CameraSpec(eye=(0.3, 0.3, 2), target=(0.3, 0.3, 0), up=(0, 1, 0), fov=40, width=4, height=4)
    with pytest.raises(SceneError) as err:
        as_called_by_a_user(jaxpt.build_scene)([mesh], {"m": [0.5, 0.5, 0.5]}, cam, **{field: value})
    assert str(err.value) == f"<arrays>: integrator.{key}: {rule}"


def test_render_keywords_override_the_scenes_options(cornell):
    scene = cornell.with_settings(width=4, height=4, max_depth=3)
    assert scene.options == cornell.options.replace(max_depth=3) and scene.max_depth == 3
    for field, value, message in BAD:
        if field == "integrator":
            continue
        with pytest.raises(RenderSettingsError) as err:
            as_called_by_a_user(jaxpt.render)(scene, 2, **{field: value}, progress=False)
        assert str(err.value) == message
    with pytest.raises(RenderSettingsError, match="group must divide batches=4"):
        jaxpt.render(scene, 4, batches=4, group=3, progress=False)


def test_traced_render_is_the_pure_core_and_host_options_are_errors(cornell):
    """Inside ``jax.jit`` a render runs the pure core (also with only the seed traced, which the
    host driver could not take); it gives the host driver's bits, and the host driver's own
    options (devices, distributed, progress) raise instead of being dropped, as do the host-only
    gradient batches."""
    scene = cornell.with_settings(width=6, height=5)
    host = np.asarray(jaxpt.render_batches(scene, 4, 3, batches=2, progress=False))
    by_seed = jax.jit(lambda s: jaxpt.render_batches(scene, 4, s, batches=2))(jnp.int32(3))
    by_albedo = jax.jit(lambda a: jaxpt.render_batches(scene.with_albedo(a), 4, 3, batches=2))(scene.albedo)
    for traced in (by_seed, by_albedo):  # the same bits (the exact programs take sizes at run time)
        np.testing.assert_array_equal(np.asarray(traced), host)
    other = np.asarray(jaxpt.render_batches(scene, 4, 4, batches=2, progress=False))
    assert np.abs(other - host).max() > 1e-2  # the seed matters: the comparison can fail
    for kw in ({"devices": jax.local_devices()}, {"distributed": True}, {"progress": True}):
        with pytest.raises(RenderSettingsError, match="host driver"):
            jax.jit(lambda a, kw=kw: jaxpt.render(scene.with_albedo(a), 4, 3, **kw))(scene.albedo)
    ct = jnp.ones((5, 6, 3))
    with pytest.raises(RenderSettingsError, match="run on the host"):
        jax.jit(lambda c: jaxpt.albedo_gradient_batches(scene, c, 4, 3))(ct)


def test_unknown_fields_with_options_and_build_scene_options(cornell):
    with pytest.raises(RenderSettingsError, match="unknown field.*max_dpeth"):
        RenderOptions().replace(max_dpeth=None)
    with pytest.raises(RenderSettingsError, match="unknown field.*photon"):
        SPPMOptions().replace(photon=10)
    scene = cornell.with_options(cornell.options.replace(lanes=512, sampler="independent"))
    assert scene.options.lanes == 512 and scene.sampler == "independent" and cornell.options.lanes is None
    assert cornell.with_options(cornell.options) is cornell
    with pytest.raises(SceneError, match="RenderOptions"):
        cornell.with_options({"lanes": 512})
    # build_scene: the keywords override the options record
    mesh = jaxpt.MeshSpec(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]), "m", (1, 1, 1))
    cam = jaxpt.CameraSpec(eye=(0.3, 0.3, 2), target=(0.3, 0.3, 0), up=(0, 1, 0), fov=40, width=4, height=4)
    built = jaxpt.build_scene([mesh], {"m": [0.5, 0.5, 0.5]}, cam, options=RenderOptions(max_depth=4, rr_depth=2),
                              max_depth=3)
    assert (built.max_depth, built.rr_depth) == (3, 2)
    assert jaxpt.accel.GridConfig(max_lg=0).max_lg == 0  # no sub-grids: a valid grid config


def test_scene_file_reports_an_unknown_integrator_before_its_keys(tmp_path):
    with pytest.raises(SceneError, match="integrator.type: unknown integrator 'spm'"):
        jaxpt.load_scene(_scene_file(tmp_path, {"type": "spm", "iterations": 8}))
