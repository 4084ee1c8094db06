"""Integrators: path tracing state machine, lane-pool schedulers, adjoint and naive autodiff.

Unbounded depth (``max_depth = -1``) stops every path after ``UNBOUNDED_SEGMENT_CAP`` = 1024
segments. This drops the paths longer than that; their expected contribution is at most
``Le_max * rho_max**1024 / (1 - rho_max)`` per pixel (``rho_max`` the largest albedo channel, ``Le_max``
the largest emission), e.g. below 1e-40 Le for rho = 0.9 and 3e-3 Le for rho = 0.99 --
negligible against the noise of any feasible render unless the albedo is within ~1 % of 1.
"""

from jaxpt.integrators._naive import naive_images
from jaxpt.integrators._path import PathState, bounce, start_paths
from jaxpt.integrators._schedule import Work, adjoint_gradients, primal_images, primal_images_and_counts
from jaxpt.integrators._vertex import UNBOUNDED_SEGMENT_CAP

__all__ = ["UNBOUNDED_SEGMENT_CAP", "PathState", "Work", "adjoint_gradients", "bounce",
           "naive_images", "primal_images", "primal_images_and_counts", "start_paths"]
