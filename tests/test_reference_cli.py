"""``jaxpt.reference`` (render to a target standard error) and the ``reference`` / ``compare``
subcommands (through a local parser of the two, and through ``python -m jaxpt.cli``).

The scene is the white furnace with roulette from the first vertex (``rr_depth=1``) and a grey
albedo 1/2: each path sample is ``Le K`` with ``K`` geometric (p = 1/2), so the per-sample
variance is exactly ``2 Le^2`` and the stderr after ``n`` spp is ``sqrt(2 / n)`` (Le = 1).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxpt.cli import compare as compare_command
from jaxpt.cli import reference as reference_command
from jaxpt.reference import (
    MIN_BATCHES,
    Reference,
    error_statistic,
    load_reference,
    render_reference,
    save_reference,
)
from jaxpt.testing import compare_images, read_estimate, save_estimate
from jaxpt.testing.scenes import furnace_box

ROOT = Path(__file__).resolve().parents[1]
CORNELL = ROOT / "data" / "cornell" / "scene.json"
SAMPLE_VAR = 2.0  # variance of one path sample of the furnace below


@pytest.fixture(scope="module")
def furnace():
    scene, exp = furnace_box(0.5, 1.0, resolution=8, rr_depth=1)
    return scene.with_settings(integrator="path"), exp


@pytest.fixture(scope="module")
def two_refs(furnace):
    scene, _ = furnace
    kw = {"max_spp": 64 * 128, "batch_spp": 64, "batches_per_call": 16, "progress": False}
    return render_reference(scene, 0.03, seed=1, **kw), render_reference(scene, 0.03, seed=2, **kw)


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="jaxpt")
    sub = parser.add_subparsers(dest="command", required=True)
    reference_command.add_parser(sub)
    compare_command.add_parser(sub)
    args = parser.parse_args([str(a) for a in argv])
    return args.func(args)


# ----------------------------------------------------------------------------------------------
# render_reference


def test_reference_stops_at_the_first_check_below_the_target(furnace):
    scene, _ = furnace
    target = 0.05  # expected stop near 2 / 0.05^2 = 800 spp
    ref = render_reference(scene, target, max_spp=64 * 64, batch_spp=64, batches_per_call=2,
                           min_batches=8, progress=False)
    m = ref.meta
    assert m["reached"] and m["target"] == target and m["statistic"] == "mean"
    hist = np.array(m["history"])
    assert hist[-1, 1] <= target and np.all(hist[:-1, 1][hist[:-1, 0] >= 8 * 64] > target)
    assert hist[-1, 0] == ref.spp == ref.batches * 64 < 64 * 64 and ref.batches >= 8
    assert error_statistic(ref.stderr) == pytest.approx(m["error"], rel=1e-5)
    assert ref.mean.shape == ref.stderr.shape == (8, 8, 3) and ref.mean.dtype == np.float32
    # stopping early is legitimate: the batches so far still estimate the right value
    assert 400 < ref.spp < 1600


def test_reference_stops_at_max_spp_when_the_target_is_out_of_reach(furnace):
    scene, _ = furnace
    # 10 whole batches fit in max_spp; calls of 4 batches: the last one is cut to 2
    ref = render_reference(scene, 1e-6, max_spp=64 * 10 + 30, batch_spp=64, batches_per_call=4,
                           progress=False)
    assert not ref.meta["reached"]
    assert ref.batches == 10 and ref.spp == 640 and ref.dof == 9
    assert [h[0] for h in ref.meta["history"]] == [256, 512, 640]
    # the min-batches rule: a generous target still waits for MIN_BATCHES (32) batches
    ref = render_reference(scene, 10.0, max_spp=64 * 100, batch_spp=64, batches_per_call=3, progress=False)
    assert MIN_BATCHES == 32 and ref.meta["reached"] and ref.batches == 33


def test_reference_settings_are_validated(furnace):
    scene, _ = furnace
    for kw, match in [({"target_stderr": 0.0}, "target_stderr"), ({"max_spp": 100}, "fewer than 2"),
                      ({"statistic": "median"}, "statistic"), ({"seed": -1}, "seed"),
                      ({"batch_spp": 0}, "batch_spp")]:
        args = {"target_stderr": 0.1, "max_spp": 64 * 8, "batch_spp": 64, "progress": False} | kw
        target = args.pop("target_stderr")
        with pytest.raises(ValueError, match=match):
            render_reference(scene, target, **args)


def test_error_statistic():
    se = np.zeros((2, 5, 3))
    assert error_statistic(se) == 0.0 and error_statistic(se, "p90") == 0.0
    se[0, :, 0] = np.arange(1, 6)  # five nonzero entries 1..5; the zeros do not count
    assert error_statistic(se, "mean") == pytest.approx(3.0)
    assert error_statistic(se, "p90") == pytest.approx(np.percentile([1, 2, 3, 4, 5], 90))
    with pytest.raises(ValueError):
        error_statistic(se, "max")


def test_reference_is_reproducible_and_seeds_are_independent(furnace, two_refs):
    scene, _ = furnace
    a, b = two_refs
    kw = {"max_spp": 64 * 128, "batch_spp": 64, "batches_per_call": 16, "progress": False}
    again = render_reference(scene, 0.03, seed=1, **kw)
    assert np.array_equal(again.mean, a.mean) and np.array_equal(again.stderr, a.stderr)
    assert not np.allclose(a.mean, b.mean)
    assert a.meta["seed"] == 1 and b.meta["seed"] == 2


def test_reference_stderr_matches_the_spread_of_independent_references(furnace, two_refs):
    _, exp = furnace
    a, b = two_refs
    assert a.meta["reached"] and b.meta["reached"]
    report = compare_images(a.mean, a.stderr, b.mean, b.stderr, alpha=1e-3, a_dof=a.dof, b_dof=b.dof)
    assert report.consistent, str(report)
    # the stderr is not too large either: z = (a - b) / sqrt(se_a^2 + se_b^2) has unit spread.
    # Channels are identical here (grey albedo), so 64 independent z; the sample std of 64
    # t-like values has sd ~0.1: [0.6, 1.45] is a > 4 sd band that a factor-2 error leaves.
    z = report.z[..., 0].ravel()
    assert 0.6 < np.std(z) < 1.45, np.std(z)
    # and it matches the known variance: se^2 ~ 2 / spp per pixel (mean of 64 scaled chi2(dof)/dof)
    for ref in (a, b):
        ratio = np.mean(ref.stderr[..., 0].astype(np.float64) ** 2) * ref.spp / SAMPLE_VAR
        assert abs(ratio - 1) < 5 * np.sqrt(2 / (ref.dof * 64)) + 0.05, ratio
        within = compare_images(ref.mean, ref.stderr, np.full(ref.shape, exp.radiance), None, alpha=1e-3,
                                a_dof=ref.dof)
        assert within.consistent, str(within)


def test_save_reference_npz_contents(tmp_path, furnace, two_refs):
    scene, _ = furnace
    a, _ = two_refs
    path = save_reference(tmp_path / "sub" / "ref.npz", a)
    with np.load(path, allow_pickle=False) as data:
        assert set(data.files) == {"mean", "stderr", "spp", "batches", "dof", "meta", "unreliable", "third"}
        assert data["mean"].dtype == data["stderr"].dtype == np.float32
        assert int(data["spp"]) == a.spp and int(data["batches"]) == a.batches
        assert float(data["dof"]) == a.batches - 1
        meta = json.loads(str(data["meta"]))
    assert meta["scene_digest"] == scene.digest and meta["scene_source"] == scene.source
    assert meta["integrator"] == "path" and meta["max_depth"] == -1 and meta["rr_depth"] == 1
    assert meta["seed"] == 1 and meta["batch_spp"] == 64 and meta["reached"] is True
    assert meta["target"] == 0.03 and "jaxpt_version" in meta
    est = read_estimate(path)  # the jaxpt.testing reader sees mean, stderr and dof
    assert est.dof == a.batches - 1 and np.array_equal(est.mean, a.mean)
    back = load_reference(path)
    assert isinstance(back, Reference) and back.meta == meta
    assert (back.spp, back.batches, back.dof) == (a.spp, a.batches, a.dof)
    assert np.array_equal(back.mean, a.mean) and np.array_equal(back.stderr, a.stderr)
    assert np.array_equal(back.unreliable, a.unreliable) and np.array_equal(back.third, a.third)
    assert est.spp == a.spp and np.array_equal(est.third, a.third)  # what compare reads
    with pytest.raises(ValueError, match="npz"):
        save_reference(tmp_path / "ref.exr", a)


def test_load_reference_from_exr_pairs(tmp_path, two_refs):
    pytest.importorskip("OpenEXR")
    from jaxpt.io import save_image

    a, _ = two_refs
    save_image(tmp_path / "mean.exr", a.mean)
    save_image(tmp_path / "stderr.exr", a.stderr)
    save_image(tmp_path / "cb_mean.exr", a.mean)
    save_image(tmp_path / "cb_stderr.exr", a.stderr)
    save_image(tmp_path / "other.exr", a.stderr)
    for ref in (load_reference(tmp_path / "mean.exr"), load_reference(tmp_path / "cb_mean.exr"),
                load_reference(tmp_path / "cb_mean.exr", tmp_path / "other.exr")):
        assert np.array_equal(ref.mean, a.mean) and np.array_equal(ref.stderr, a.stderr)
        assert ref.batches == 0 and ref.dof is None
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    save_image(lonely / "mean.exr", a.mean)
    assert np.all(load_reference(lonely / "mean.exr").stderr == 0)  # no stderr file: exact
    save_image(lonely / "small.exr", a.stderr[:4])
    with pytest.raises(ValueError, match="shape"):
        load_reference(lonely / "mean.exr", lonely / "small.exr")
    # the pair also works for jaxpt compare, against the .npz it came from
    save_reference(tmp_path / "ref.npz", a)
    assert _run(["compare", tmp_path / "cb_mean.exr", tmp_path / "ref.npz"]) == 0


def test_load_reference_from_npy_pairs(tmp_path, two_refs):
    a, _ = two_refs
    np.save(tmp_path / "mean.npy", a.mean)
    np.save(tmp_path / "stderr.npy", a.stderr)
    ref = load_reference(tmp_path / "mean.npy")
    assert np.array_equal(ref.mean, a.mean) and np.array_equal(ref.stderr, a.stderr)


# ----------------------------------------------------------------------------------------------
# jaxpt compare


@pytest.fixture(scope="module")
def files(tmp_path_factory, two_refs):
    d = tmp_path_factory.mktemp("compare")
    a, b = two_refs
    save_reference(d / "a.npz", a)
    save_reference(d / "b.npz", b)
    save_estimate(d / "a_scaled.npz", 1.2 * a.mean, 1.2 * a.stderr, dof=a.dof)
    save_estimate(d / "small.npz", a.mean[:4], a.stderr[:4], dof=a.dof)
    np.save(d / "exact.npy", np.full(a.shape, 2.0, np.float32))
    nan = a.mean.copy()
    nan[1, 2, 0] = np.nan
    save_estimate(d / "nan.npz", nan, a.stderr)
    np.savez(d / "no_stderr.npz", mean=a.mean)
    return d


def test_compare_consistent_independent_references(files, capsys):
    assert _run(["compare", files / "a.npz", files / "b.npz"]) == 0
    out = capsys.readouterr().out
    assert "VERDICT: CONSISTENT" in out and "a.npz" in out


def test_compare_scaled_render_is_inconsistent(files, capsys, tmp_path):
    fig = tmp_path / "z.png"
    assert _run(["compare", files / "a.npz", files / "a_scaled.npz", "--figure", fig]) == 1
    assert "VERDICT: INCONSISTENT" in capsys.readouterr().out
    assert fig.is_file() and fig.stat().st_size > 1000


def test_compare_against_an_exact_image(files):
    # a reference of the furnace against its exact closed form Le / (1 - rho) = 2 (stderr 0)
    assert _run(["compare", files / "a.npz", files / "exact.npy"]) == 0
    assert _run(["compare", files / "a_scaled.npz", files / "exact.npy"]) == 1
    assert _run(["compare", files / "exact.npy", files / "exact.npy"]) == 0  # identical (see test_user_answers)


@pytest.mark.parametrize("other,message", [("small.npz", "size mismatch"), ("missing.npz", "no such file"),
                                           ("no_stderr.npz", "missing array"), ("nan.npz", "non-finite")])
def test_compare_bad_input_exits_2(files, capsys, other, message):
    assert _run(["compare", files / "a.npz", files / other]) == 2
    captured = capsys.readouterr()
    assert message in captured.err and "jaxpt compare: error:" in captured.err
    assert "VERDICT" not in captured.out


def test_compare_bad_alpha_or_figure_exits_2(files, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_:  # argparse rejects it, naming the flag
        _run(["compare", files / "a.npz", files / "b.npz", "--alpha", "1.5"])
    assert exit_.value.code == 2 and "argument --alpha" in capsys.readouterr().err
    # an unknown figure type is refused before anything is compared or written
    assert _run(["compare", files / "a.npz", files / "b.npz", "--figure", tmp_path / "z.unknown"]) == 2
    captured = capsys.readouterr()
    assert "--figure" in captured.err and ".png, .pdf, .svg" in captured.err and "VERDICT" not in captured.out
    assert not (tmp_path / "z.unknown").exists()
    # so is a figure path under a file, before anything is compared
    (tmp_path / "file").write_text("")
    assert _run(["compare", files / "a.npz", files / "b.npz", "--figure", tmp_path / "file" / "z.png"]) == 2
    captured = capsys.readouterr()
    assert "--figure" in captured.err and "is a file, not a folder" in captured.err and "VERDICT" not in captured.out


# ----------------------------------------------------------------------------------------------
# jaxpt reference


def test_reference_command(tmp_path, capsys):
    out = tmp_path / "cb.npz"
    argv = ["reference", CORNELL, "--stderr", "1e-6", "--max-spp", "256", "--batch-spp", "32",
            "--width", "4", "--height", "4", "--max-depth", "3", "--integrator", "nee", "--seed", "5",
            "--sampler", "independent", "--batches", "3", "--no-progress", "-o", out]
    assert _run(argv) == 0  # target not reached: written anyway, with a warning
    captured = capsys.readouterr()
    assert "NOT reached" in captured.out and "warning" in captured.err
    ref = load_reference(out)
    assert ref.shape == (4, 4, 3) and ref.spp == 256 and ref.batches == 8
    assert ref.meta["max_depth"] == 3 and ref.meta["seed"] == 5 and not ref.meta["reached"]
    assert ref.meta["integrator"] == "nee" and ref.meta["sampler"] == "independent"
    assert ref.meta["scene_source"].endswith("scene.json")
    assert _run(argv + ["--require-target"]) == 1
    assert _run(["compare", out, out]) == 0


def test_reference_command_bad_input(tmp_path, capsys):
    base = ["--stderr", "0.1", "--no-progress", "-o", tmp_path / "x.npz"]
    assert _run(["reference", tmp_path / "nope.json"] + base) == 2
    assert "not found" in capsys.readouterr().err
    assert _run(["reference", CORNELL, "--width", "4", "--height", "4", "--max-spp", "8"] + base) == 2
    assert "fewer than 2" in capsys.readouterr().err
    assert _run(["reference", CORNELL, "--stderr", "0.1", "-o", tmp_path / "x.exr"]) == 2
    assert not (tmp_path / "x.npz").exists()


def test_python_m_jaxpt_cli(tmp_path):
    # `python -m jaxpt.cli` in a fresh process: reference, then compare it with itself
    out = tmp_path / "r.npz"
    cmd = [sys.executable, "-m", "jaxpt.cli", "reference", str(CORNELL), "--stderr", "10", "--max-spp", "64",
           "--batch-spp", "8", "--width", "4", "--height", "4", "--no-progress", "-o", str(out)]
    run = subprocess.run(cmd, check=False, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert run.returncode == 0, run.stderr
    run = subprocess.run([sys.executable, "-m", "jaxpt.cli", "compare", str(out), str(out)],
                         check=False, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert run.returncode == 0 and "CONSISTENT" in run.stdout, run.stdout + run.stderr
