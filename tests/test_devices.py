"""Scale-out: renders and gradients spread over several (forced CPU) devices equal a one-device run."""

from __future__ import annotations

import os
import subprocess
import sys

from .conftest import ROOT

SCRIPT = r"""
import numpy as np, jax, jaxpt
assert jax.local_device_count() == 4, jax.devices()
scene = jaxpt.load_scene("data/cornell/scene.json").with_settings(width=16, height=16)
devs = jax.local_devices()
a = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, group=1, devices=devs, progress=False))
b = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, group=1, devices=devs[:1], progress=False))
assert np.array_equal(a, b), np.abs(a - b).max()
ct = np.ones((16, 16, 3), np.float32)
g4 = np.asarray(jaxpt.albedo_gradient_batches(scene, ct, 16, 3, batches=8, group=1, devices=devs, progress=False))
g1 = np.asarray(jaxpt.albedo_gradient_batches(scene, ct, 16, 3, batches=8, group=1, devices=devs[:1],
                                              progress=False))
assert np.array_equal(g4, g1), np.abs(g4 - g1).max()
print("OK", a.shape, g4.shape)
"""


def test_four_cpu_devices_match_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    run = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600, check=False)
    assert run.returncode == 0 and "OK" in run.stdout, run.stdout + run.stderr
