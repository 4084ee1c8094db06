"""The README's ``jaxpt reference`` -> ``jaxpt compare`` commands, run verbatim (plus ``--seed``)
on the bundled Cornell box over several seeds, against its independent Mitsuba reference: the
false-alarm rate stays at or below alpha (issue 17: with 8 batches and single-pixel z tests it
cried wolf), and a 1 % change of the white albedo is caught. The same for pairs of references
of a caustic scene (the Cornell box with a glass cube), where the tails are worst.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from jaxpt.cli import main
from jaxpt.reference import MIN_BATCHES

from .conftest import CORNELL

SEEDS = 4
ALPHA = 0.01  # compare's default


def reference(tmp_path, scene, seed: int, *extra: str) -> str:
    out = tmp_path / f"ref_{seed}.npz"
    argv = ["reference", str(scene), "--stderr", "0.005", "--max-spp", "65536", "--width", "64",
            "--height", "64", "-o", str(out), "--seed", str(seed), "--no-progress", *extra]
    assert main(argv) == 0
    return str(out)


def compare(a: str, b: str, *extra: str) -> int:
    code = main(["compare", a, b, *extra])
    assert code in (0, 1)
    return code


@pytest.mark.heavy
def test_readme_reference_compare_false_alarm_rate_and_power(tmp_path, capsys):
    ref = str(CORNELL / "cornell_64_mean.npy")
    rejected = 0
    for seed in range(SEEDS):
        path = reference(tmp_path, CORNELL / "scene.json", seed)
        assert int(np.load(path)["batches"]) >= MIN_BATCHES
        rejected += compare(path, ref, "--dof-b", "63")
    out = capsys.readouterr().out
    assert "WARNING" not in out  # >= 32 batches: no few-dof warning
    # calibrated: rejections ~ Binomial(SEEDS, <= ALPHA); 2 or more has probability 0.06 %
    assert rejected <= 1, out
    # power: the white albedo 1 % brighter is caught (the channel means resolve ~0.2 %)
    spec = json.loads((CORNELL / "scene.json").read_text())
    spec["materials"]["white"]["albedo"] = [1.01 * x for x in spec["materials"]["white"]["albedo"]]
    for mesh in spec["meshes"]:
        mesh["file"] = str(CORNELL / mesh["file"])
    brighter = tmp_path / "brighter.json"
    brighter.write_text(json.dumps(spec))
    assert compare(reference(tmp_path, brighter, 100), ref, "--dof-b", "63") == 1


@pytest.mark.heavy
def test_caustic_scene_false_alarm_rate(tmp_path):
    """Glass cube on the floor of the Cornell box (caustics, light seen through glass): pairs of
    independent references at 24x24 (32 batches of 64 spp) agree at about alpha."""
    spec = json.loads((CORNELL / "scene.json").read_text())
    spec["materials"]["glass"] = {"type": "dielectric", "ior": 1.5}
    for mesh in spec["meshes"]:
        mesh["file"] = str(CORNELL / mesh["file"])
        if mesh["file"].endswith("small-box.obj"):
            mesh["material"] = "glass"
    scene = tmp_path / "glass.json"
    scene.write_text(json.dumps(spec))
    rejected = 0
    pairs = 3
    for k in range(pairs):
        a, b = (str(tmp_path / f"glass_{k}_{i}.npz") for i in range(2))
        for i, path in enumerate((a, b)):
            assert main(["reference", str(scene), "--stderr", "0.01", "--max-spp", "2048", "--width", "24",
                         "--height", "24", "-o", path, "--seed", str(2 * k + i + 50), "--no-progress"]) == 0
        rejected += compare(a, b)
    assert rejected <= stats.binom.ppf(0.999, pairs, ALPHA)
