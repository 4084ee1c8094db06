"""Radiance ``.hdr`` (RGBE) images -> linear float32 ``(H, W, 3)`` arrays (host side, numpy).

The format (Greg Ward's Radiance picture format): a text header that starts with ``#?RADIANCE``
(or ``#?RGBE``) and ends at an empty line, a resolution line ``-Y H +X W`` (rows top to bottom,
columns left to right, the layout every common writer uses), then H scanlines of W pixels, each
four bytes ``(r, g, b, e)`` meaning ``(r, g, b) * 2^(e - 136)`` (``e = 0``: black), stored flat or
run-length encoded per channel (a scanline that starts with ``2, 2`` and its width). The header's
``EXPOSURE`` is ignored, as most renderers' readers (Mitsuba's, pbrt's) ignore it. Other
orientations, the old run-length scheme and the XYZE format raise ``ValueError`` with the reason.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from jaxtyping import Float

__all__ = ["read_radiance_hdr"]


def _header(data: bytes) -> tuple[int, int, int]:
    """``(height, width, offset of the first scanline)``."""
    if not data.startswith((b"#?RADIANCE", b"#?RGBE")):
        raise ValueError("not a Radiance HDR file (it must start with #?RADIANCE)")
    end = data.find(b"\n\n")
    if end < 0:
        raise ValueError("the header does not end (no empty line)")
    for line in data[:end].split(b"\n")[1:]:
        if line.startswith(b"FORMAT=") and line.strip() != b"FORMAT=32-bit_rle_rgbe":
            raise ValueError(f"unsupported pixel format {line[7:].decode(errors='replace')!r} (only 32-bit_rle_rgbe)")
    eol = data.find(b"\n", end + 2)
    parts = data[end + 2:eol].decode(errors="replace").split()
    if len(parts) != 4 or parts[0] != "-Y" or parts[2] != "+X" or not (parts[1].isdigit() and parts[3].isdigit()):
        raise ValueError(f"unsupported resolution line {' '.join(parts)!r} (only '-Y height +X width')")
    return int(parts[1]), int(parts[3]), eol + 1


def _rle_scanline(data: bytes, pos: int, width: int) -> tuple[np.ndarray, int]:
    """One run-length encoded scanline at ``pos`` (after its 4-byte marker): ``(W, 4)`` bytes."""
    out = np.empty((4, width), np.uint8)
    for channel in range(4):
        x = 0
        while x < width:
            count = data[pos]
            pos += 1
            if count > 128:  # a run of one byte
                count -= 128
                if x + count > width:
                    raise ValueError("a run passes the end of its scanline (corrupt file)")
                out[channel, x:x + count] = data[pos]
                pos += 1
            else:  # literal bytes
                if count == 0 or x + count > width:
                    raise ValueError("a bad literal count in a scanline (corrupt file)")
                out[channel, x:x + count] = np.frombuffer(data, np.uint8, count, pos)
                pos += count
            x += count
    return out.T, pos


def read_radiance_hdr(path: str | Path) -> Float[np.ndarray, "H W 3"]:
    """The linear RGB image of a Radiance ``.hdr`` file, float32 ``(H, W, 3)``, row 0 = top;
    raises ``ValueError`` (the reason) for a file it cannot read, ``OSError`` if unreadable."""
    data = Path(path).read_bytes()
    height, width, pos = _header(data)
    rgbe = np.empty((height, width, 4), np.uint8)
    for row in range(height):
        if pos + 4 > len(data):
            raise ValueError(f"the file ends at scanline {row} of {height} (truncated)")
        marker = data[pos:pos + 4]
        if 8 <= width < 32768 and marker[0] == 2 and marker[1] == 2 and marker[2] < 128:
            if (marker[2] << 8 | marker[3]) != width:
                raise ValueError(f"scanline {row}: its length {marker[2] << 8 | marker[3]} is not the width {width}")
            try:
                rgbe[row], pos = _rle_scanline(data, pos + 4, width)
            except IndexError:
                raise ValueError(f"the file ends inside scanline {row} (truncated)") from None
        else:  # flat pixels
            if marker[:3] == b"\x01\x01\x01":
                raise ValueError("old-style run-length encoding is not supported; re-save the file")
            if pos + 4 * width > len(data):
                raise ValueError(f"the file ends inside scanline {row} (truncated)")
            rgbe[row] = np.frombuffer(data, np.uint8, 4 * width, pos).reshape(width, 4)
            pos += 4 * width
    e = rgbe[..., 3].astype(np.int32)
    scale = np.where(e > 0, np.ldexp(1.0, e - 136), 0.0)
    return (rgbe[..., :3] * scale[..., None]).astype(np.float32)
