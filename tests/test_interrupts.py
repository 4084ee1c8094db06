"""Ctrl-C: one line, exit 130, no half-written file; an interrupted ``jaxpt reference`` keeps the
batches it finished as a valid estimate."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import jaxpt.rendering
from jaxpt.cli import main
from jaxpt.io import written_whole
from jaxpt.reference import load_reference

from .conftest import CORNELL, ROOT


def test_written_whole_leaves_the_old_file_when_the_writer_is_interrupted(tmp_path):
    out = tmp_path / "image.npy"
    np.save(out, np.zeros(3))
    with pytest.raises(KeyboardInterrupt), written_whole(out) as partial:
        np.save(partial, np.ones(1000))
        raise KeyboardInterrupt
    assert np.array_equal(np.load(out), np.zeros(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["image.npy"]  # no partial file left
    with written_whole(tmp_path / "new" / "x.npy") as partial:
        np.save(partial, np.ones(2))
    assert np.array_equal(np.load(tmp_path / "new" / "x.npy"), np.ones(2))
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["x.npy"]


@pytest.mark.parametrize("delay", [0.5, 2.0])  # in tracing, in compiling or rendering
def test_ctrl_c_during_a_render_is_one_line_and_exit_130(tmp_path, delay):
    """A real SIGINT to a ``jaxpt render`` that is rendering (a long render: it cannot finish
    first): one line on stderr, exit 130, and the output folder holds nothing."""
    out = tmp_path / "out" / "image.png"
    env = {**os.environ, "JAXPT_CACHE_DIR": "off"}
    proc = subprocess.Popen([sys.executable, "-m", "jaxpt.cli", "render", str(CORNELL / "scene.json"), "--spp",
                             "65536", "--width", "32", "--height", "32", "--no-progress", "-o", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)  # noqa: PLW1509 (the child runs nothing else)
    line = proc.stdout.readline()  # "scene ...: loaded and ... built": the render starts next
    assert line.startswith("scene "), line
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["jaxpt render: interrupted (Ctrl-C); no file was left half-written"], err
    assert not out.exists() and (not out.parent.exists() or not any(out.parent.iterdir()))


def _default_sigint() -> None:
    """In the child: SIGINT as a terminal delivers it (a test runner started in the background
    inherits it ignored, and Python then installs no KeyboardInterrupt handler)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_an_interrupted_reference_keeps_its_finished_batches(tmp_path, monkeypatch, capsys):
    """Ctrl-C arrives during the third call of the batch renderer (a stand-in that returns known
    batch images): the two finished calls are saved as the reference, with their exact mean and
    standard error, and the command says how many spp it holds."""
    rng = np.random.default_rng(3)
    calls: list[np.ndarray] = []

    def batches(scene, spp, seed, *, batches, lanes=None, progress=True):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(rng.random((batches, scene.camera.height, scene.camera.width, 3)))
        return calls[-1]

    monkeypatch.setattr(jaxpt.rendering, "render_batches", batches)
    out = tmp_path / "ref.npz"
    argv = ["reference", str(CORNELL / "scene.json"), "--width", "4", "--height", "3", "--stderr", "1e-9",
            "--batch-spp", "4", "--max-spp", "4096", "--no-progress", "-o", str(out)]
    assert main(argv) == 130
    err = capsys.readouterr().err
    ref = load_reference(out)
    done = np.concatenate(calls)
    assert ref.batches == len(done) >= 4 and ref.spp == 4 * len(done)
    assert f"{ref.batches} finished batches, {ref.spp} spp" in err and err.count("\n") == 1, err
    np.testing.assert_allclose(ref.mean, done.mean(0), rtol=1e-6)
    np.testing.assert_allclose(ref.stderr, done.std(0, ddof=1) / np.sqrt(len(done)), rtol=1e-5)
    meta = json.loads(str(np.load(out)["meta"]))
    assert meta["interrupted"] is True and meta["reached"] is False


def test_ctrl_c_before_two_reference_batches_saves_nothing(tmp_path, monkeypatch, capsys):
    def batches(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(jaxpt.rendering, "render_batches", batches)
    out = tmp_path / "ref.npz"
    assert main(["reference", str(CORNELL / "scene.json"), "--width", "4", "--height", "3", "--stderr", "0.1",
                 "--no-progress", "-o", str(out)]) == 130
    assert capsys.readouterr().err == "jaxpt reference: interrupted (Ctrl-C); no file was left half-written\n"
    assert not out.exists()



def test_an_interrupt_raised_in_a_gc_callback_still_reaches_the_command():
    """Python ignores exceptions in gc callbacks (JAX installs one, which runs often while JAX
    traces); the command line's SIGINT handler raises the interrupt again until the command has
    caught it. Without it the same script prints 'swallowed'."""
    code = """
import gc, os, signal, time
from jaxpt.cli._common import INTERRUPTS
fired = []
def callback(phase, info):
    if phase == "start" and not fired:
        fired.append(1)
        os.kill(os.getpid(), signal.SIGINT)  # delivered here, inside the gc callback
        time.sleep(0.01)
INSTALL
gc.callbacks.append(callback)
try:
    gc.collect()
    time.sleep(2.0)
    print("swallowed")
except KeyboardInterrupt:
    INTERRUPTS.acknowledge()
    print("delivered")
"""
    for install, expect in (("INTERRUPTS.install()", "delivered"), ("pass", "swallowed")):
        out = subprocess.run([sys.executable, "-c", code.replace("INSTALL", install)], capture_output=True, text=True,
                             timeout=60, check=False, preexec_fn=_default_sigint)
        assert out.stdout.strip() == expect, (install, out.stdout, out.stderr)
