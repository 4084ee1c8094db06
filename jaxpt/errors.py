"""Exceptions raised for bad user input."""

from __future__ import annotations


class SceneError(ValueError):
    """A scene file, mesh or scene value is invalid.

    The message names the file and the offending field, e.g.
    ``scene.json: materials.red.albedo[1]: must be finite, got nan``.
    """


class RenderSettingsError(ValueError):
    """Render settings (spp, batches, depth, resolution ...) are invalid."""


class FitError(ValueError):
    """Fit inputs (targets, materials, solver) are invalid."""


class TraversalBoundError(RuntimeError):
    """A render produced NaN samples: a ray was stopped by the traversal's iteration bound
    (``Accel.max_steps``, which holds by construction, so this is a bug to report with the
    scene), or a value overflowed. Raised instead of returning a silently wrong image."""

