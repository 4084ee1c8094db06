"""Scale-out: renders and gradients sharded over several (forced CPU) devices, and over two
processes under ``jax.distributed``, equal a one-device run; one compiled program per device
count serves every image size and spp."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import numpy as np

from .conftest import ROOT

SCRIPT = r"""
import numpy as np, jax, jaxpt
from jaxpt.rendering.core import plan_render
assert jax.local_device_count() == 4, jax.devices()
scene = jaxpt.load_scene("data/cornell/scene.json").with_settings(width=16, height=16)
devs = jax.local_devices()
one = devs[:1]
# same plan: bit for bit (4 devices: two full rounds; 3 devices: a partial last round)
a = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, group=1, devices=devs, progress=False))
b = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, group=1, devices=one, progress=False))
assert np.array_equal(a, b), np.abs(a - b).max()
ct = np.ones((16, 16, 3), np.float32)
g3 = np.asarray(jaxpt.albedo_gradient_batches(scene, ct, 16, 3, batches=8, group=1, devices=devs[:3],
                                              progress=False))
g1 = np.asarray(jaxpt.albedo_gradient_batches(scene, ct, 16, 3, batches=8, group=1, devices=one,
                                              progress=False))
assert np.array_equal(g3, g1), np.abs(g3 - g1).max()
# default plan: one device renders all 8 batches in one call; on 4 devices the plan gives every
# device a call (groups of 2), bit for bit a one-device render with that group, and equal to the
# one-call render up to float rounding (the lanes add each vertex's contribution to its pixel as
# they go, so another schedule sums the same terms in another order: measured <= 4.3e-5 relative)
p4, p1 = plan_render(scene, 16, batches=8, spread=4), plan_render(scene, 16, batches=8)
assert (p4.work.num_batches, p4.calls, p1.work.num_batches, p1.calls) == (2, 4, 8, 1), (p4, p1)
c = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, devices=devs, progress=False))
d = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, group=2, devices=one, progress=False))
e = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, devices=one, progress=False))
assert np.array_equal(c, d), np.abs(c - d).max()
assert np.allclose(c, e, rtol=2e-4, atol=1e-5), np.abs(c - e).max()
# one compiled program per device count serves every image size, spp and batch count
import importlib
drv = importlib.import_module("jaxpt.rendering.driver")
from jaxpt.testing.compiles import compiles
small = scene.with_settings(width=12, height=7)
with compiles() as seen:
    f = np.asarray(jaxpt.render_batches(small, 6, 1, batches=3, group=1, devices=devs, progress=False))
    h = np.asarray(jaxpt.render_batches(small, 6, 1, batches=3, group=1, devices=one, progress=False))
    assert np.array_equal(f, h), np.abs(f - h).max()
    ct = np.random.default_rng(0).random((7, 12, 3)).astype(np.float32)
    g4 = np.asarray(jaxpt.albedo_gradient_batches(small, ct, 6, 1, batches=3, group=1, devices=devs[:3],
                                                  progress=False))
assert not [n for n in seen if n.startswith(("_sharded_slots", "_driver_adjoint", "_call_"))], seen
g5 = np.asarray(jaxpt.albedo_gradient_batches(small, ct, 6, 1, batches=3, group=1, devices=one, progress=False))
assert np.array_equal(g4, g5), np.abs(g4 - g5).max()
print("OK", a.shape, g3.shape)
"""

PROCESS = r"""
import sys, numpy as np, jax
pid, port, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
jax.config.update("jax_cpu_collectives_implementation", "gloo")
jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=2, process_id=pid)
import jaxpt
assert jax.process_count() == 2 and jax.local_device_count() == 2, jax.devices()
scene = jaxpt.load_scene("data/cornell/scene.json").with_settings(width=16, height=16)
a = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, group=1, distributed=True, progress=False))
ct = np.ones((16, 16, 3), np.float32)
g = np.asarray(jaxpt.albedo_gradient_batches(scene, ct, 16, 3, batches=8, group=1, distributed=True,
                                             progress=False))
# one call for two processes: process 1 renders nothing and still gets the image
one = np.asarray(jaxpt.render_batches(scene, 1, 5, distributed=True, progress=False))
np.savez(out, image=a, grad=g, one=one)
print("OK", pid)
"""


def test_four_cpu_devices_match_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    run = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600, check=False)
    assert run.returncode == 0 and "OK" in run.stdout, run.stdout + run.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_match_one_process(tmp_path):
    """``distributed=True`` under ``jax.distributed`` (2 processes x 2 CPU devices, gloo
    collectives): every process gets the whole result, bit for bit the one-process render."""
    import jaxpt

    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    port = str(_free_port())
    outs = [tmp_path / f"p{i}.npz" for i in range(2)]
    procs = [subprocess.Popen([sys.executable, "-c", PROCESS, str(i), port, str(outs[i])], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for i in range(2)]
    deadline = time.monotonic() + 600
    logs = []
    for p in procs:
        try:
            logs.append(p.communicate(timeout=max(1.0, deadline - time.monotonic()))[0])
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            logs.append(p.communicate()[0])
    assert all(p.returncode == 0 for p in procs), "\n".join(logs)
    scene = jaxpt.load_scene(ROOT / "data/cornell/scene.json").with_settings(width=16, height=16)
    image = np.asarray(jaxpt.render_batches(scene, 16, 3, batches=8, group=1, progress=False))
    ct = np.ones((16, 16, 3), np.float32)
    grad = np.asarray(jaxpt.albedo_gradient_batches(scene, ct, 16, 3, batches=8, group=1, progress=False))
    one = np.asarray(jaxpt.render_batches(scene, 1, 5, progress=False))
    for out in outs:
        got = np.load(out)
        assert np.array_equal(got["image"], image)
        assert np.array_equal(got["grad"], grad)
        assert np.array_equal(got["one"], one)
