"""Plain autodiff reference: the same paths as the schedulers, unrolled with ``lax.scan``.

Every sample gets ``steps`` bounces (``max_depth`` when bounded, else ``steps``); both ``jax.jvp``
and ``jax.grad`` work, but reverse mode keeps every bounce of every sample on the tape, so memory
grows with spp and path length. Use it to check the adjoint on small images; paths still alive
after ``steps`` segments are truncated (compare the primal with :func:`primal_images` to see it).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpt.integrators._path import bounce
from jaxpt.integrators._schedule import Work, call_keys, exact_call, exact_total, start_samples, strata_of
from jaxpt.integrators._vertex import segment_limit


def naive_images(scene, root: jax.Array, first_batch: jax.Array, work: Work, steps: int = 64) -> jax.Array:
    """Per-batch images ``(G, P, 3)`` like :func:`jaxpt.integrators._schedule.primal_images`."""
    kernel, job = exact_call(work, scene.camera.film, first_batch)
    total = exact_total(kernel, work)
    chunk = kernel.lanes
    n_chunks = -(-total // chunk)
    keys, strata = call_keys(root, kernel, job), strata_of(kernel, job)
    # null crossings (media) take a step without a segment: then every sample gets ``steps``
    n_steps = steps if scene.null_triangles else min(steps, segment_limit(work.max_depth))

    def one_chunk(c):
        sid = c * chunk + jnp.arange(chunk, dtype=jnp.int32)
        valid = sid < total
        slot, st = start_samples(scene, keys, kernel, job, jnp.where(valid, sid, 0), valid)
        st, _ = jax.lax.scan(lambda s, _: (bounce(scene, s, work.max_depth, work.rr_depth, strata)[0], None),
                             st, None, length=n_steps)
        return slot, jnp.where(valid[:, None], st.radiance, 0.0)

    slots, radiance = jax.lax.map(one_chunk, jnp.arange(n_chunks))
    acc = jnp.zeros((kernel.slots, 3), jnp.float32)
    acc = acc.at[slots.reshape(-1)].add(radiance.reshape(-1, 3))
    return acc.reshape(work.num_batches, scene.camera.num_pixels, 3) / jnp.float32(job.spp)
