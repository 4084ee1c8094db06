"""Sampling routines against their densities (chi-square), pdf normalisation, and the quality of the
per-vertex random streams."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import trimesh
from scipy import stats

import jaxpt
from jaxpt.accel import Rays, closest_hit
from jaxpt.integrators._light_sampling import light_pdf, sample_light
from jaxpt.materials import lambertian
from jaxpt.sampling import sample_key, seed_key, stream_uniforms
from jaxpt.testing import check_pdf_normalised, chi2_direction_test

from .conftest import CORNELL

N_TESTS = 4  # chi-square tests in this file: Sidak-corrected significance


def _keys(n: int, seed: int = 0) -> jax.Array:
    i = jnp.arange(n, dtype=jnp.int32)
    return sample_key(seed_key(seed), i % 3, (i // 3) % 4096, i // (3 * 4096))


def _chi2_uniform(x: np.ndarray, bins: int) -> float:
    counts = np.histogramdd(x, bins=bins, range=[(0, 1)] * x.shape[1])[0].ravel()
    return stats.chisquare(counts).pvalue


def test_stream_uniforms_are_uniform_and_independent():
    keys = _keys(1 << 18)
    assert len(np.unique(np.asarray(keys), axis=0)) == len(keys), "distinct sample keys"
    u = np.asarray(stream_uniforms(keys, 3, 6))
    v = np.asarray(stream_uniforms(keys, 4, 6))
    assert u.min() >= 0 and u.max() < 1
    alpha = 1e-3 / 8
    assert _chi2_uniform(u[:, :1], 256) > alpha
    for a, b in [(u[:, 0], u[:, 1]), (u[:, 2], u[:, 5]), (u[:, 0], v[:, 0])]:  # within / across streams
        assert _chi2_uniform(np.stack([a, b], 1), 32) > alpha
    # neighbouring samples (consecutive keys) are independent too
    assert _chi2_uniform(np.stack([u[:-1:2, 0], u[1::2, 0]], 1), 32) > alpha
    assert abs(np.corrcoef(u[:-1, 0], u[1:, 0])[0, 1]) < 5 / np.sqrt(len(u))
    # the streams differ from seed to seed
    w = np.asarray(stream_uniforms(_keys(1 << 10, seed=1), 3, 6))
    assert not np.allclose(w, u[: 1 << 10])


def test_cosine_hemisphere_sampling_matches_its_pdf():
    n = jnp.asarray([0.3, -0.5, 0.81])
    n = n / jnp.linalg.norm(n)

    def sample(key, m):
        u = jax.random.uniform(key, (m, 2))
        nn = jnp.broadcast_to(n, (m, 3))
        wo, _, _ = lambertian.sample(jnp.full((m, 3), 0.5), jnp.zeros(m), jnp.ones(m), nn, nn, u)
        return wo

    def pdf(w):
        nn = jnp.broadcast_to(n, w.shape)
        ones = jnp.ones(w.shape[0])
        return lambertian.pdf(jnp.full((w.shape[0], 3), 0.5), 0 * ones, ones, nn, nn, jnp.asarray(w, jnp.float32))

    res = chi2_direction_test(sample, pdf, jax.random.PRNGKey(0), n_samples=200_000, n_tests=N_TESTS)
    assert res.consistent, str(res)
    # and the test has power: the same samples against a uniform-hemisphere density are rejected
    uniform = lambda w: jnp.where(jnp.asarray(w) @ n > 0, 1 / (2 * jnp.pi), 0.0)
    assert not chi2_direction_test(sample, uniform, jax.random.PRNGKey(0), n_samples=200_000).consistent
    check_pdf_normalised(pdf)


def _light_only_scene():
    mesh = trimesh.load(str(CORNELL / "light.obj"), force="mesh", process=False)
    big = trimesh.creation.box(extents=(0.5, 0.5, 0.5))  # a second, differently sized emitter
    meshes = [jaxpt.MeshSpec(mesh.vertices, mesh.faces, "m", (18.0, 14.0, 7.0)),
              jaxpt.MeshSpec(np.asarray(big.vertices) + [0.9, 0.2, 0.0], big.faces, "m", (2.0, 2.0, 2.0))]
    cam = jaxpt.CameraSpec(eye=(0, 0, 3), target=(0, 0, 0), width=4, height=4)
    return jaxpt.build_scene(meshes, {"m": [0.5, 0.5, 0.5]}, cam)


def _light_pdf_at(scene, x):
    """The solid-angle density of light sampling at the point x, found by casting rays to the lights."""
    def pdf(w):
        w = jnp.asarray(w, jnp.float32)
        m = w.shape[0]
        hit = closest_hit(scene.accel, Rays.make(jnp.broadcast_to(x, (m, 3)), w))
        tri = jnp.maximum(hit.tri, 0)
        cos_l = -jnp.sum(w * scene.normals[tri], -1)
        return jnp.where(hit.tri >= 0, light_pdf(scene, tri, hit.t, cos_l), 0.0)

    return pdf


def test_light_sampling_matches_its_pdf_and_integrates_to_one():
    scene = _light_only_scene()
    x = jnp.asarray([0.1, 0.6, 0.05])

    def sample(key, m):
        w, _, pdf, _, _ = sample_light(scene, jnp.broadcast_to(x, (m, 3)), jax.random.uniform(key, (m, 3)))
        return jnp.where((pdf > 0)[:, None], w, jnp.asarray([0.0, 0.0, 1.0]))  # back sides: excluded below

    pdf = _light_pdf_at(scene, x)

    # from x every emitter is seen from the front except the box's far faces: the density of the
    # samples that are valid integrates to P(valid)
    key = jax.random.PRNGKey(1)
    _, _, p, _, _ = sample_light(scene, jnp.broadcast_to(x, (200_000, 3)), jax.random.uniform(key, (200_000, 3)))
    valid = float(jnp.mean(p > 0))
    from jaxpt.testing import pdf_integral

    value, se = pdf_integral(pdf, n=2_000_000, key=jax.random.PRNGKey(2))
    assert abs(value - valid) < 4 * np.hypot(se, np.sqrt(valid * (1 - valid) / 200_000)), (value, se, valid)

    def sample_valid(key, m):
        w = sample(key, 2 * m)
        ok = np.asarray(pdf(w)) > 0
        return np.asarray(w)[ok][:m]

    def pdf_valid(w):
        return pdf(w) / valid

    res = chi2_direction_test(sample_valid, pdf_valid, jax.random.PRNGKey(3), n_samples=100_000,
                              theta_bins=64, phi_bins=128, n_tests=N_TESTS, subdivisions=10)
    assert res.consistent, str(res)


def test_light_sampling_pdf_integrates_to_one_below_a_light():
    # every sample on the Cornell light is seen from its front side from below: the pdf integrates to 1
    mesh = trimesh.load(str(CORNELL / "light.obj"), force="mesh", process=False)
    cam = jaxpt.CameraSpec(eye=(0, 0, 3), target=(0, 0, 0), width=4, height=4)
    scene = jaxpt.build_scene([jaxpt.MeshSpec(mesh.vertices, mesh.faces, "m", (1.0, 1.0, 1.0))],
                              {"m": [0.5, 0.5, 0.5]}, cam)
    x = jnp.asarray([0.05, 0.7, -0.02])

    pdf = _light_pdf_at(scene, x)

    check_pdf_normalised(pdf, n=4_000_000, key=jax.random.PRNGKey(5))


def test_permute_index_is_a_permutation_without_order():
    from jaxpt.sampling import permute_index

    for n in (1, 3, 100, 1024):
        perm = jax.jit(jax.vmap(lambda s, n=n: permute_index(jnp.arange(n), n, jnp.full((n,), s, jnp.uint32))))
        for seed, p in zip((0, 1, 12345, 2**31 + 7), np.asarray(perm(jnp.array([0, 1, 12345, 2**31 + 7], jnp.uint32)))):
            assert sorted(p.tolist()) == list(range(n)), (n, seed)
    # no order survives: ranks of i and pi(i), and their rows of a 32 x 32 grid, are uncorrelated
    # (|r| < 4 / sqrt(n) fails by chance with probability 6e-5)
    i = np.arange(1024)
    for seed in (5, 6, 7):
        p = np.asarray(permute_index(jnp.asarray(i), 1024, jnp.full((1024,), seed, jnp.uint32)))
        assert abs(np.corrcoef(i, p)[0, 1]) < 4 / 32 and abs(np.corrcoef(i // 32, p // 32)[0, 1]) < 4 / 32


def test_stratified_sampler_is_not_worse_than_independent_on_an_edge():
    # the top row of the 16x16 box sees a sliver of the walls' front edges: with film and bounce
    # strata tied together (a cyclic shift), the spread of its 128-spp batch means was ~4x that of
    # independent samples; with a random permutation per pixel it must not exceed it beyond chance:
    # each sum of variances has at least 23 dof, so its ratio exceeds F(23, 23)^0.999 = 3.85 by
    # chance with probability below 0.001
    scene = jaxpt.load_scene(CORNELL / "scene.json").with_settings(width=16, height=16)
    spread = {}
    for sampler in ("stratified", "independent"):
        b = np.asarray(jaxpt.render_batches(scene, 128 * 24, 3, batches=24, sampler=sampler, progress=False))
        spread[sampler] = b[:, 0, 4:12].var(axis=0, ddof=1).sum()  # 8 edge pixels, 3 channels
    assert spread["stratified"] < stats.f.ppf(0.999, 23, 23) * spread["independent"], spread
