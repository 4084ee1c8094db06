"""Image files: linear float ``.npy`` / ``.exr`` and sRGB ``.png``, all ``(H, W, 3)``, row 0 = top."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

IMAGE_FORMATS = (".npy", ".exr", ".png")
#: What :func:`load_image` reads: those, and Radiance ``.hdr`` (:mod:`jaxpt.radiance_hdr`).
READ_FORMATS = (*IMAGE_FORMATS, ".hdr")


class ImageFileError(ValueError):
    """An image file is missing, unreadable or not an (H, W, 3) finite image."""


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB transfer function of linear values clipped to [0, 1]."""
    x = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """Inverse of :func:`srgb_encode` (values in [0, 1])."""
    x = np.asarray(encoded, np.float64)
    return np.where(x <= 0.04045, x / 12.92, np.power((x + 0.055) / 1.055, 2.4))


def to_display(linear: np.ndarray) -> np.ndarray:
    """8-bit sRGB preview (clipped, no exposure) of a linear image."""
    return np.round(srgb_encode(linear) * 255.0).astype(np.uint8)


@contextlib.contextmanager
def written_whole(path: str | Path) -> Iterator[Path]:
    """Write a file all at once or not at all: yields a hidden sibling ``.NAME.partial-PID.EXT`` to
    write to (same folder, same suffix, so writers that go by the suffix behave the same), which
    replaces ``path`` atomically (``os.replace``) when the block ends; if the block raises (an
    error, or Ctrl-C's ``KeyboardInterrupt``), the partial file is removed and ``path`` is left as
    it was. Creates missing parent folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.stem}.partial-{os.getpid()}{path.suffix}")
    try:
        yield partial
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def save_image(path: str | Path, image) -> Path:
    """Write ``image`` (H, W, 3) linear RGB; the extension picks the format:
    ``.npy`` float32, ``.exr`` float32 (needs the ``OpenEXR`` package), ``.png`` 8-bit sRGB RGB
    (clipped, no alpha). Creates missing parent folders; the file is written whole or not at all
    (:func:`written_whole`)."""
    path = Path(path)
    img = np.asarray(image, np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ImageFileError(f"{path}: expected an (H, W, 3) image, got shape {img.shape}")
    ext = path.suffix.lower()
    if ext not in IMAGE_FORMATS:
        raise ImageFileError(f"{path}: unknown image format {ext!r}; use one of {', '.join(IMAGE_FORMATS)}")
    exr = _openexr(path) if ext == ".exr" else None
    with written_whole(path) as partial:
        if ext == ".npy":
            np.save(partial, img)
        elif ext == ".png":
            from PIL import Image  # Pillow: a dependency of matplotlib

            Image.fromarray(to_display(img)).save(partial)  # uint8 (H, W, 3): RGB, no alpha channel
        else:
            header = {"compression": exr.ZIP_COMPRESSION, "type": exr.scanlineimage}
            with exr.File(header, {"RGB": np.ascontiguousarray(img)}) as f:
                f.write(str(partial))
    return path


def load_image(path: str | Path) -> np.ndarray:
    """Read a linear ``(H, W, 3)`` float32 image from ``.npy``, ``.exr``, ``.hdr`` (Radiance RGBE)
    or ``.png`` (sRGB-decoded)."""
    path = Path(path)
    if not path.is_file():
        raise ImageFileError(f"{path}: image file not found")
    ext = path.suffix.lower()
    try:
        if ext == ".npy":
            img = np.load(path, allow_pickle=False)
        elif ext == ".png":
            import matplotlib.image

            raw = matplotlib.image.imread(path)
            img = srgb_decode(raw[..., :3])
        elif ext == ".exr":
            ch = read_exr_channels(path)
            if not all(c in ch for c in "RGB"):
                raise ImageFileError(f"{path}: EXR has no R, G, B channels (has {sorted(ch)})")
            img = np.stack([ch[c] for c in "RGB"], axis=-1)
        elif ext == ".hdr":
            from jaxpt.radiance_hdr import read_radiance_hdr

            img = read_radiance_hdr(path)
        else:
            raise ImageFileError(f"{path}: unknown image format {ext!r}; use one of {', '.join(READ_FORMATS)}")
    except ImageFileError:
        raise
    except Exception as exc:
        raise ImageFileError(f"{path}: cannot read image: {exc}") from exc
    img = np.asarray(img, np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ImageFileError(f"{path}: expected an (H, W, 3) image, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise ImageFileError(f"{path}: image has non-finite values")
    return img


def read_exr_channels(path: str | Path) -> dict[str, np.ndarray]:
    """Every channel of an ``.exr`` file as ``name -> (H, W)`` array (``R``, ``G``, ``B``,
    ``stderr.R`` ...), with the OpenEXR package (its ``File`` API, or the older ``InputFile``);
    raises :class:`ImageFileError` naming the file."""
    path = Path(path)
    exr = _openexr(path)
    try:
        if hasattr(exr, "File"):  # OpenEXR >= 3.3
            with exr.File(str(path), separate_channels=True) as f:
                return {k: np.asarray(v.pixels) for k, v in f.channels().items()}
        import Imath  # type: ignore[import-not-found]  # the older API

        f = exr.InputFile(str(path))
        header = f.header()
        dw = header["dataWindow"]
        h, w = dw.max.y - dw.min.y + 1, dw.max.x - dw.min.x + 1
        pt = Imath.PixelType(Imath.PixelType.FLOAT)
        return {k: np.frombuffer(f.channel(k, pt), dtype=np.float32).reshape(h, w) for k in header["channels"]}
    except Exception as exc:  # any reader error is a bad file
        raise ImageFileError(f"{path}: cannot read .exr file ({exc})") from exc


def estimate_note_path(path: str | Path) -> Path:
    """The JSON note written beside an image that is not an unbiased estimate: ``NAME.EXT.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def write_estimate_note(path: str | Path, note: dict | None) -> None:
    """Write ``note`` (JSON-able; ``note["estimator"]`` names it, e.g. ``"sppm"``) beside the image
    ``path``, or with ``None`` remove a note left there by an earlier render."""
    import json

    target = estimate_note_path(path)
    if note is None:
        target.unlink(missing_ok=True)
    else:
        with written_whole(target) as partial:
            partial.write_text(json.dumps(note, indent=2) + "\n")


def read_estimate_note(path: str | Path) -> dict | None:
    """The note beside the image ``path`` (see :func:`write_estimate_note`), or ``None``."""
    import json

    target = estimate_note_path(path)
    if not target.is_file():
        return None
    try:
        note = json.loads(target.read_text())
    except (OSError, ValueError):
        return None
    return note if isinstance(note, dict) else None


def _openexr(path: Path):
    try:
        import OpenEXR
    except ImportError as exc:
        raise ImageFileError(f"{path}: writing/reading .exr needs the OpenEXR package "
                             "(pip install OpenEXR)") from exc
    return OpenEXR


def stderr_sibling(path: str | Path) -> Path | None:
    """The stderr file paired with a mean file: ``mean.X -> stderr.X``, ``A_mean.X -> A_stderr.X``
    (X = ``exr`` or ``npy``); None for other names."""
    path = Path(path)
    name, suffix = path.stem, path.suffix
    if name == "mean":
        return path.with_name("stderr" + suffix)
    if name.endswith("_mean"):
        return path.with_name(name[: -len("_mean")] + "_stderr" + suffix)
    return None
