"""The command line: render / grad / fit write what the README says; bad input exits 2 with a message."""

from __future__ import annotations

import json

import numpy as np

import jaxpt
from jaxpt.cli import main
from jaxpt.io import load_image

from .conftest import CORNELL

SCENE = str(CORNELL / "scene.json")
SMALL = ["--width", "8", "--height", "8", "--no-progress"]


def test_render_writes_every_format(tmp_path, capsys):
    for ext in ("npy", "exr", "png"):
        out = tmp_path / f"img.{ext}"
        assert main(["render", SCENE, "--spp", "4", "--seed", "1", "--max-depth", "3", *SMALL, "-o", str(out)]) == 0
        img = load_image(out)
        assert img.shape == (8, 8, 3) and np.all(np.isfinite(img))
    assert "samples/s" in capsys.readouterr().out
    a, b = np.load(tmp_path / "img.npy"), load_image(tmp_path / "img.exr")
    np.testing.assert_allclose(a, b, rtol=1e-6)  # linear float round trip
    assert main(["render", "--spp", "4", *SMALL, "-o", str(tmp_path / "default.npy")]) == 0  # bundled scene


def test_grad_json(tmp_path):
    out = tmp_path / "g.json"
    assert main(["grad", SCENE, "--spp", "8", "--batches", "4", *SMALL, "-o", str(out)]) == 0
    g = json.loads(out.read_text())
    assert set(g) >= {"loss", "grad", "stderr"}
    assert set(g["grad"]) == {"white", "red", "green"} and len(g["grad"]["red"]) == 3
    assert all(s > 0 for s in g["stderr"]["white"]) and g["grad"]["white"][0] > 0
    np.save(tmp_path / "t.npy", np.zeros((8, 8, 3), np.float32))
    assert main(["grad", SCENE, "--spp", "8", "--batches", "4", *SMALL, "--target", str(tmp_path / "t.npy"),
                 "-o", str(out)]) == 0
    g2 = json.loads(out.read_text())
    assert g2["loss"] > 0 and g2["loss_kind"] == "l2"


def test_fit_json_and_figure(tmp_path):
    scene = jaxpt.load_scene(SCENE).with_settings(width=8, height=8)
    np.save(tmp_path / "t.npy", np.asarray(jaxpt.render(scene, 16, 0, batches=1, progress=False)))
    out, fig = tmp_path / "f.json", tmp_path / "f.png"
    assert main(["fit", SCENE, "--target", str(tmp_path / "t.npy"), "--materials", "red", "--solver", "gn",
                 "--spp", "16", "--steps", "5", "--start", "0.5", *SMALL, "--figure", str(fig), "-o", str(out)]) == 0
    r = json.loads(out.read_text())
    assert set(r) >= {"albedo", "loss", "status", "steps", "history"} and fig.stat().st_size > 0
    assert abs(r["albedo"]["red"][0] - 0.570068) < abs(0.5 - 0.570068)


def test_fit_roughness_and_albedo_by_name(tmp_path, capsys):
    # a GGX floor under a small light: the target rendered at alpha 0.3, the fit (LM) from 0.1
    def scene(alpha):
        return {"camera": {"eye": [0, 0.6, 1.2], "target": [0, 0, -0.3], "up": [0, 1, 0], "fov": 50,
                           "width": 8, "height": 8},
                "materials": {"gold": {"type": "ggx", "albedo": [0.9, 0.7, 0.4], "alpha": alpha}, "lamp": [0, 0, 0]},
                "meshes": [{"shape": "rectangle", "material": "gold",
                            "to_world": [{"scale": [2, 2, 1]}, {"rotate": {"axis": [1, 0, 0], "angle": -90}}]},
                           {"shape": "rectangle", "material": "lamp", "emission": [20, 20, 20],
                            "to_world": [{"scale": [0.15, 0.15, 1]}, {"rotate": {"axis": [1, 0, 0], "angle": 90}},
                                         {"translate": [0, 1, 0]}]}],
                "integrator": {"type": "mis", "max_depth": 2}}

    for name, alpha in (("truth", 0.3), ("start", 0.1)):
        (tmp_path / f"{name}.json").write_text(json.dumps(scene(alpha)))
    target = tmp_path / "target.npy"
    assert main(["render", str(tmp_path / "truth.json"), "--spp", "256", "-o", str(target), "--no-progress"]) == 0
    out = tmp_path / "res.json"
    assert main(["fit", str(tmp_path / "start.json"), "--target", str(target), "--params", "gold.alpha,gold.albedo",
                 "--spp", "64", "--steps", "20", "-o", str(out), "--no-progress"]) == 0
    res = json.loads(out.read_text())
    assert isinstance(res["params"]["gold.alpha"], float)
    # plumbing, not statistics (tests/test_roughness_gradients.py holds the fit to its standard
    # error): the roughness must leave its start 0.1 for the truth (0.299 measured at 16x16)
    assert abs(res["params"]["gold.alpha"] - 0.3) < 0.03
    out_text = capsys.readouterr().out
    se = res["stderr"]
    assert f"  gold.alpha: {res['params']['gold.alpha']:.4f} +- {se['gold.alpha']:.4f}" in out_text
    assert len(se["gold.albedo"]) == 3 and all(0 < e < 0.2 for e in [se["gold.alpha"], *se["gold.albedo"]]), se
    assert "Gauss-Newton (sandwich) covariance" in res["stderr_method"] and res["tolerance"] == 0.01
    assert res["verdict"].startswith(res["status"]) and "standard error" in res["verdict"]


def test_fit_a_texture_with_params(tmp_path, capsys):
    textured = str(CORNELL.parent / "textured" / "textured.xml")
    np.save(tmp_path / "t.npy", np.full((8, 8, 3), 0.1, np.float32))
    out = tmp_path / "f.json"
    bad = ["fit", textured, "--target", str(tmp_path / "t.npy"), *SMALL, "-o", str(out)]
    assert main([*bad, "--params", "back.emission"]) == 2
    err = capsys.readouterr().err
    assert "unknown parameter 'back.emission'; the scene's parameters: white.albedo" in err
    errors = [line for line in err.strip().splitlines() if ": warning: " not in line]  # the XML's notes warn
    assert len(errors) == 1 and not out.exists()
    assert main([*bad, "--params", "back.albedo,red.albedo", "--solver", "adam", "--fresh-noise", "--spp", "2",
                 "--steps", "3", "--smoothness", "0.1"]) == 0
    r = json.loads(out.read_text())
    texels = np.load(r["params"]["back.albedo"]["file"])
    assert texels.shape == (12, 16, 3) and len(r["params"]["red.albedo"]) == 3 and len(r["history"]) == 3
    np.testing.assert_allclose(r["params"]["back.albedo"]["mean"], texels.reshape(-1, 3).mean(0), rtol=1e-5)


def test_bad_input_exits_2(tmp_path, capsys):
    assert main(["render", str(tmp_path / "missing.json"), "-o", str(tmp_path / "x.png")]) == 2
    assert "scene file not found" in capsys.readouterr().err
    assert main(["render", SCENE, "--spp", "0", *SMALL, "-o", str(tmp_path / "x.png")]) == 2
    assert main(["render", SCENE, "--spp", "4", *SMALL, "-o", str(tmp_path / "x.tiff")]) == 2
    assert main(["grad", SCENE, "--spp", "4", *SMALL, "--target", str(tmp_path / "nope.npy"),
                 "-o", str(tmp_path / "g.json")]) == 2
    np.save(tmp_path / "big.npy", np.zeros((4, 4, 3), np.float32))
    assert main(["fit", SCENE, "--target", str(tmp_path / "big.npy"), "--materials", "red", *SMALL,
                 "-o", str(tmp_path / "f.json")]) == 2
    assert "shape" in capsys.readouterr().err
