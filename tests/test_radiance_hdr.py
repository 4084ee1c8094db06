"""Radiance .hdr images (jaxpt.radiance_hdr): a hand-encoded file with known pixels, files written
by Mitsuba 3 (where it is installed), and one-line errors for files it cannot read."""

from __future__ import annotations

import numpy as np
import pytest

from jaxpt.io import ImageFileError, load_image
from jaxpt.radiance_hdr import read_radiance_hdr

HEADER = b"#?RADIANCE\n# made by hand\nFORMAT=32-bit_rle_rgbe\nEXPOSURE=2.0\n\n"


def _rle_channel(values: list[int]) -> bytes:
    """A channel as one run (the first half) and literals (the rest)."""
    half = len(values) // 2
    assert len(set(values[:half])) == 1
    return bytes([128 + half, values[0], len(values) - half, *values[half:]])


def test_hand_encoded_pixels(tmp_path):
    # 2 rows of 8: row 0 run-length encoded, row 1 flat; (r, g, b, e) = (128, 64, 32, 129): 1, 0.5, 0.25
    width = 8
    row0 = bytes([2, 2, 0, width]) + b"".join(_rle_channel(c) for c in (
        [128] * 4 + [0, 128, 255, 1], [64] * 4 + [0, 64, 255, 1], [32] * 4 + [0, 32, 255, 1], [129] * 4 + [0, 130, 136, 1]))
    row1 = bytes([128, 64, 32, 129] * width)
    path = tmp_path / "hand.hdr"
    path.write_bytes(HEADER + b"-Y 2 +X 8\n" + row0 + row1)
    img = read_radiance_hdr(path)
    assert img.shape == (2, 8, 3) and img.dtype == np.float32
    np.testing.assert_array_equal(img[1], np.tile([1.0, 0.5, 0.25], (8, 1)))  # EXPOSURE ignored
    np.testing.assert_array_equal(img[0, :4], np.tile([1.0, 0.5, 0.25], (4, 1)))
    np.testing.assert_array_equal(img[0, 4], [0, 0, 0])  # e = 0: black
    np.testing.assert_array_equal(img[0, 5], [2.0, 1.0, 0.5])  # e = 130
    np.testing.assert_array_equal(img[0, 6], [255.0, 255.0, 255.0])  # e = 136: the mantissa itself
    assert np.all(np.isfinite(load_image(path)))


def test_agrees_with_mitsubas_writer(tmp_path):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    rng = np.random.default_rng(0)
    for h, w in ((5, 7), (16, 40)):  # 7 wide: flat scanlines; 40: run-length encoded
        ref = (rng.random((h, w, 3)) * rng.choice([1e-3, 1.0, 50.0], size=(h, w, 1))).astype(np.float32)
        ref[0, :3] = 0.0
        path = tmp_path / f"m{w}.hdr"
        mi.Bitmap(ref).write(str(path))
        img = read_radiance_hdr(path)
        # RGBE keeps 8 bits of mantissa for the largest channel of each pixel
        tol = ref.max(axis=-1, keepdims=True) / 128
        assert np.all(np.abs(img - ref) <= tol), np.abs(img - ref).max()
        np.testing.assert_allclose(img, np.asarray(mi.Bitmap(str(path)), np.float32)[..., :3], rtol=1e-6, atol=0)


@pytest.mark.parametrize("data, message", [
    (b"P6\n", "not a Radiance HDR file"),
    (HEADER + b"+Y 2 +X 8\n", "unsupported resolution line '\\+Y 2 \\+X 8'"),
    (b"#?RADIANCE\nFORMAT=32-bit_rle_xyze\n\n-Y 1 +X 1\n\x00\x00\x00\x00", "unsupported pixel format"),
    (HEADER + b"-Y 2 +X 8\n" + bytes([128, 64, 32, 129] * 8), "ends at scanline 1 of 2"),
])
def test_bad_files_are_one_line(tmp_path, data, message):
    path = tmp_path / "bad.hdr"
    path.write_bytes(data)
    with pytest.raises(ImageFileError, match=message):
        load_image(path)
