"""Worked example: testing a NEW estimator with ``jaxpt.testing``.

Suppose we want to add uniform-hemisphere sampling of the Lambertian BSDF (an alternative to the
cosine-weighted sampler in ``jaxpt.sampling``). The tests, from the bottom up:

1. **The sampler draws what its pdf says**: ``chi2_direction_test(sample, pdf)`` bins samples over
   the sphere and compares the counts with the pdf's integral per bin (Pearson chi-square).
2. **The pdf is normalised**: ``check_pdf_normalised(pdf)`` integrates it over the sphere (Monte
   Carlo, with its standard error) and compares with 1.
3. **The estimator built on it is unbiased**: an irradiance estimator for the ``dome_plane``
   analytic scene (a Lambertian disk under a uniform dome, ``L = rho Le``), run in independent
   batches; ``mean_test(batch_means, expected)`` is a t-test against the closed form. We also check
   the test is strong enough: its standard error must resolve a 1 % bias.

Each good component must pass; each deliberately broken variant must be rejected:

* ``theta_uniform_sample``: draws theta uniformly (not uniform in solid angle) but claims the
  uniform pdf -- the chi-square test rejects it.
* ``half_pdf``: the uniform pdf with a factor-2 error (1/pi instead of 1/(2 pi)) -- rejected by the
  normalisation check.
* ``capped_sample``: never samples within ~8 degrees of the normal (z <= 0.99) but keeps the full
  hemisphere's pdf. The radiance estimate is then 1 % low: the mean test rejects it, and so does the
  chi-square test of the sampler.

Run: ``python experiments/example_estimator_test.py`` (about 5 s on a CPU); prints every
report and exits 1 if any verdict is not the expected one.
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxpt.accel import Rays, closest_hit
from jaxpt.sampling import cosine_hemisphere_pdf, square_to_cosine_hemisphere, to_world
from jaxpt.testing import check_pdf_normalised, chi2_direction_test, mean_test
from jaxpt.testing.scenes import dome_plane

ALPHA = 1e-3  # false-alarm probability of each verdict

# --------------------------------------------------------------------------------------------
# 1. the new sampler and its pdf (local frame: normal = +z); samplers take (key, n) -> (n, 3)


def uniform_hemisphere_sample(key: jax.Array, n: int) -> jax.Array:
    """Uniform directions on the upper hemisphere: z = cos(theta) uniform in [0, 1]."""
    u = jax.random.uniform(key, (n, 2))
    z = u[:, 0]
    r = jnp.sqrt(jnp.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * jnp.pi * u[:, 1]
    return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)


def uniform_hemisphere_pdf(d: np.ndarray) -> np.ndarray:
    """Solid-angle density of :func:`uniform_hemisphere_sample`: 1 / (2 pi) for z > 0."""
    return np.where(np.asarray(d)[:, 2] > 0.0, 1.0 / (2.0 * np.pi), 0.0)


# the deliberately broken variants
def theta_uniform_sample(key: jax.Array, n: int) -> jax.Array:
    """BUG: theta uniform in [0, pi/2] is not uniform in solid angle (too many near the normal)."""
    u = jax.random.uniform(key, (n, 2))
    theta = 0.5 * jnp.pi * u[:, 0]
    phi = 2.0 * jnp.pi * u[:, 1]
    s = jnp.sin(theta)
    return jnp.stack([s * jnp.cos(phi), s * jnp.sin(phi), jnp.cos(theta)], axis=-1)


def half_pdf(d: np.ndarray) -> np.ndarray:
    """BUG: 1 / pi on the hemisphere integrates to 2."""
    return 2.0 * uniform_hemisphere_pdf(d)


def capped_sample(key: jax.Array, n: int) -> jax.Array:
    """BUG: z = 0.99 u never reaches the 1 % of the hemisphere around the normal."""
    u = jax.random.uniform(key, (n, 2))
    z = 0.99 * u[:, 0]
    r = jnp.sqrt(jnp.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * jnp.pi * u[:, 1]
    return jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)


def cosine_sample(key: jax.Array, n: int) -> jax.Array:
    """jaxpt's own sampler, for comparison (it must pass too)."""
    return square_to_cosine_hemisphere(jax.random.uniform(key, (n, 2)))


def cosine_pdf(d: np.ndarray) -> np.ndarray:
    return np.asarray(cosine_hemisphere_pdf(jnp.asarray(d, jnp.float32)), np.float64)


# --------------------------------------------------------------------------------------------
# 2. the estimator: outgoing radiance of the dome_plane disk, L = rho / pi int Le cos dw


def make_radiance_estimator(scene, sample, n: int):
    """``estimate(key) -> (3,)``: the mean of ``n`` one-sample estimates ``rho/pi Le cos / pdf`` at
    random points of the disk, with directions from ``sample`` and the dome found by ray casting
    (``jaxpt.accel.closest_hit``). The pdf is the uniform hemisphere's, whatever ``sample`` does."""
    rho = scene.albedo[scene.material_index("surface")]
    normal = jnp.array([0.0, 1.0, 0.0])
    pdf = 1.0 / (2.0 * jnp.pi)

    @jax.jit
    def estimate(key: jax.Array) -> jax.Array:
        k_pos, k_dir = jax.random.split(key)
        # points uniform on a disk of radius 0.5 (inside the disk of radius 1), just above it
        u = jax.random.uniform(k_pos, (n, 2))
        r, phi = 0.5 * jnp.sqrt(u[:, 0]), 2.0 * jnp.pi * u[:, 1]
        origin = jnp.stack([r * jnp.cos(phi), jnp.full((n,), scene.ray_epsilon), r * jnp.sin(phi)], axis=-1)
        local = sample(k_dir, n)
        direction = to_world(local, jnp.broadcast_to(normal, (n, 3)))
        hit = closest_hit(scene.accel, Rays.make(origin, direction))
        tri = jnp.maximum(hit.tri, 0)
        front = (hit.tri >= 0) & (jnp.sum(direction * scene.normals[tri], axis=-1) < 0.0)
        le = jnp.where(front[:, None], scene.emission[tri], 0.0)
        cos = local[:, 2:3]
        return jnp.mean(rho / jnp.pi * le * cos / pdf, axis=0)

    return estimate


def batch_means(estimate, batches: int, seed: int) -> np.ndarray:
    """(batches, 3) independent batch estimates, keys folded from ``seed`` and the batch index."""
    root = jax.random.PRNGKey(seed)
    return np.stack([np.asarray(estimate(jax.random.fold_in(root, b)), np.float64) for b in range(batches)])


def resolves(test, rel_bias: float) -> bool:
    """Would the mean test see a relative bias ``rel_bias``? (the shift exceeds 5 standard errors)"""
    return bool(np.all(rel_bias * np.abs(test.expected) > 5.0 * np.atleast_1d(test.stderr)))


# --------------------------------------------------------------------------------------------


def main() -> int:
    start = time.perf_counter()
    failures: list[str] = []

    def verdict(name: str, consistent: bool, want: bool, report: str) -> None:
        ok = consistent == want
        print(f"\n=== {name}: {'consistent' if consistent else 'REJECTED'} "
              f"(expected {'consistent' if want else 'rejected'}) {'ok' if ok else 'UNEXPECTED'}")
        print(report)
        if not ok:
            failures.append(name)

    # --- sampling tests (three chi-square tests: Sidak over them via n_tests) -------------------
    key = jax.random.PRNGKey(0)
    chi2_cases = [("chi2: uniform hemisphere sampler", uniform_hemisphere_sample, uniform_hemisphere_pdf, True),
                  ("chi2: jaxpt cosine sampler", cosine_sample, cosine_pdf, True),
                  ("chi2: theta-uniform sampler (buggy)", theta_uniform_sample, uniform_hemisphere_pdf, False),
                  ("chi2: capped sampler (buggy)", capped_sample, uniform_hemisphere_pdf, False)]
    for i, (name, sample, pdf, want) in enumerate(chi2_cases):
        res = chi2_direction_test(sample, pdf, jax.random.fold_in(key, i), n_samples=200_000, alpha=ALPHA,
                                  n_tests=len(chi2_cases))
        verdict(name, res.consistent, want, str(res))

    for name, pdf, want in [("pdf normalised: uniform hemisphere", uniform_hemisphere_pdf, True),
                            ("pdf normalised: 1/pi (buggy)", half_pdf, False)]:
        try:
            res = check_pdf_normalised(pdf, n=1_000_000, key=jax.random.PRNGKey(1))
            verdict(name, True, want, str(res))
        except AssertionError as exc:
            verdict(name, False, want, str(exc))

    # --- the estimator against the closed form L = rho Le -------------------------------------
    scene, expected = dome_plane(albedo=(0.2, 0.5, 0.8), emission=(1.0, 2.0, 0.5), resolution=4, sections=16)
    for name, sample, want in [("mean test: uniform-hemisphere radiance estimator", uniform_hemisphere_sample, True),
                               ("mean test: capped sampler estimator (1 % low)", capped_sample, False)]:
        estimate = make_radiance_estimator(scene, sample, n=8192)
        means = batch_means(estimate, batches=32, seed=7)
        test = mean_test(means, expected.radiance, alpha=ALPHA)
        if not resolves(test, 0.01):
            failures.append(f"{name}: too few samples to resolve a 1 % bias")
        verdict(name, test.consistent, want, str(test))

    print(f"\n{len(failures)} unexpected verdict(s) in {time.perf_counter() - start:.1f} s"
          + (": " + ", ".join(failures) if failures else ""))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
