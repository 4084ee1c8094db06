"""Unit-level tests for Monte Carlo estimators, with calibrated verdicts.

- :mod:`jaxpt.testing.stats`: compare two image estimates (:func:`compare_images`), test a mean
  against an expected value (:func:`mean_test`, :func:`mean_test_from_stats`).
- :mod:`jaxpt.testing.sampling_tests`: chi-square test of a direction sampler against its pdf
  (:func:`chi2_direction_test`), normalisation of a pdf (:func:`check_pdf_normalised`).
- :mod:`jaxpt.testing.compare_io`: estimate files and the ``jaxpt compare`` backend.

Every result has ``consistent`` (bool), a multiplicity-corrected ``p_value`` and a readable
``str()``; ``consistent`` is False with probability <= alpha when the estimator is unbiased.
Typical use in a test: ``r = compare_images(...); assert r.consistent, str(r)``.
"""

from jaxpt.testing.compare_io import (
    Estimate,
    EstimateFileError,
    compare_files,
    load_estimate,
    plot_comparison,
    read_estimate,
    save_estimate,
    srgb_encode,
)
from jaxpt.testing.sampling_tests import (
    Chi2Result,
    check_pdf_normalised,
    chi2_direction_test,
    pdf_integral,
    plot_chi2,
    sphere_directions,
)
from jaxpt.testing.stats import (
    ImageComparison,
    MeanTest,
    compare_images,
    mean_test,
    mean_test_from_stats,
    sidak,
    two_sided_p,
)

__all__ = [
    "Chi2Result",
    "Estimate",
    "EstimateFileError",
    "ImageComparison",
    "MeanTest",
    "check_pdf_normalised",
    "chi2_direction_test",
    "compare_files",
    "compare_images",
    "load_estimate",
    "mean_test",
    "mean_test_from_stats",
    "pdf_integral",
    "plot_chi2",
    "plot_comparison",
    "read_estimate",
    "save_estimate",
    "sidak",
    "sphere_directions",
    "srgb_encode",
    "two_sided_p",
]
