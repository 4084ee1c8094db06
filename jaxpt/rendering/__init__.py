"""Rendering: images, standard errors and gradients of a :class:`jaxpt.Scene`.

The package runs one way, top to bottom:

* :mod:`~jaxpt.rendering.entry_points`: the public functions (:func:`render`, :func:`render_batches`,
  the gradient batches). Each validates its settings once and then runs, inside JAX
  transformations (a traced scene or seed), the core; outside them, the driver.
* :mod:`~jaxpt.rendering.driver`: the host driver (devices, progress bars, timing, gathering,
  interrupts); one compiled program per scene serves every image size and spp. It calls the core.
* :mod:`~jaxpt.rendering.core`: the pure, always traceable core (plans, the exact-size programs,
  the path-replay ``custom_vjp``); it calls :mod:`jaxpt.integrators`.
* :mod:`~jaxpt.rendering.sppm`: photon-mapping renders (their own host driver, on the driver's
  progress bar).

Driver and core give the same bits for the same seed.
"""

from jaxpt.rendering.entry_points import (
    ADJOINT_SUFFIXES,
    RenderResult,
    adjoint_flags,
    adjoint_param_names,
    albedo_gradient_batches,
    batch_stderr,
    param_gradient_batches,
    render,
    render_batches,
    samples_per_second,
    table_gradient_batches,
)

__all__ = ["ADJOINT_SUFFIXES", "RenderResult", "adjoint_flags", "adjoint_param_names", "albedo_gradient_batches",
           "batch_stderr", "param_gradient_batches", "render", "render_batches", "samples_per_second",
           "table_gradient_batches"]
