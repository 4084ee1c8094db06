"""Render the reference of the Cornell box with media (data/media/cornell_media.xml) with Mitsuba 3.

``tests/test_media.py`` compares jaxpt against it: an independent renderer's homogeneous media
(free-flight sampling, a chromatic ``sigma_t``, a Henyey-Greenstein phase function, next-event
estimation from inside a medium, transmittance through a ``null`` boundary, and a medium behind a
smooth dielectric). Writes ``data/media/cornell_media_<res>_{mean,stderr}.npy``: the mean of
``--batches`` independent ``volpath`` renders of ``--spp`` samples per pixel each (seeds 0, 1, ...)
and its standard error ``std(ddof=1) / sqrt(batches)``; ``(H, W, 3)`` linear RGB, row 0 = top.

    pip install mitsuba
    python experiments/make_media_reference.py --res 32 --spp 1024 --batches 64
"""

from __future__ import annotations

from pathlib import Path

from make_textured_reference import main as render_reference  # the same procedure, another scene

SCENE = Path(__file__).resolve().parents[1] / "data" / "media" / "cornell_media.xml"

if __name__ == "__main__":
    render_reference(SCENE, "cornell_media", __doc__)
