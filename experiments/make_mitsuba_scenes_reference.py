"""Render references of the real Mitsuba scenes in data/mitsuba_scenes/ with Mitsuba 3 itself.

``tests/test_mitsuba_xml_real.py`` renders the same files with jaxpt (strict mode, as a user would
load them) and compares: Mitsuba's own reading of ``<include>``, spectra (RGB variant), the Gaussian
and box pixel filters, the top-level area emitter and ``max_depth`` 6. For each of ``cbox.xml``
and ``cbox-rgb.xml`` writes ``data/mitsuba_scenes/cbox/<name>_<res>_{mean,stderr}.npy``: the mean
of ``--batches`` independent renders of ``--spp`` samples per pixel (seeds 0, 1, ...) and its
standard error ``std(ddof=1) / sqrt(batches)``; ``(H, W, 3)`` linear RGB, row 0 = top.

    pip install mitsuba
    python experiments/make_mitsuba_scenes_reference.py --res 32 --spp 1024 --batches 64
"""

from __future__ import annotations

import sys
from pathlib import Path

from make_textured_reference import main as render_reference  # the same procedure, other scenes

CBOX = Path(__file__).resolve().parents[1] / "data" / "mitsuba_scenes" / "cbox"

if __name__ == "__main__":
    argv = list(sys.argv)
    for name in ("cbox.xml", "cbox-rgb.xml"):
        sys.argv = list(argv)  # each render parses the same options
        render_reference(CBOX / name, name.removesuffix(".xml"), __doc__)
