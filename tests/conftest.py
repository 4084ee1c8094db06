"""Shared fixtures: the bundled Cornell box and its independent reference render."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CORNELL = ROOT / "data" / "cornell"


@pytest.fixture(scope="session")
def cornell():
    import jaxpt

    return jaxpt.load_scene(CORNELL / "scene.json")


@pytest.fixture(scope="session")
def cornell_reference():
    return np.load(CORNELL / "cornell_64_mean.npy"), np.load(CORNELL / "cornell_64_stderr.npy")
