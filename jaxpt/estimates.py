"""Image estimate files: a mean image with its per-pixel standard error (the one home of the
formats that ``jaxpt render --stderr``, ``jaxpt reference`` and ``jaxpt compare`` read and write).

File formats (arrays (H, W, 3), linear RGB, index [row, col, channel]):

- ``.npz`` with arrays ``mean`` and ``stderr`` (optional ``dof``: scalar or (H, W, 3), the
  degrees of freedom of the stderr estimate, e.g. number of batches - 1; a reference from
  :func:`jaxpt.reference.save_reference` adds ``spp``, ``batches`` and ``meta``). Write with
  :func:`save_estimate`.
- ``.npy``: a mean only, exact (stderr 0) - unless it is ``mean.npy`` or ``A_mean.npy`` and a sibling
  ``stderr.npy`` / ``A_stderr.npy`` exists (the layout of ``data/cornell/``), which is then the stderr
  (:func:`jaxpt.io.stderr_sibling`).
- ``.exr`` (needs ``pip install OpenEXR``): channels R, G, B are the mean; channels
  ``stderr.R``, ``stderr.G``, ``stderr.B``, if present, the stderr (else exact).
- An image with a note ``NAME.EXT.json`` saying ``"estimator": "sppm"`` (written by ``jaxpt render
  --integrator sppm``) is refused: photon mapping is biased and has no standard error.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jaxpt.io import (
    ImageFileError,
    estimate_note_path,
    read_estimate_note,
    read_exr_channels,
    stderr_sibling,
    written_whole,
)

__all__ = ["Estimate", "EstimateFileError", "load_estimate", "read_estimate", "read_estimate_pair",
           "save_estimate"]


class EstimateFileError(ValueError):
    """An estimate file is missing, unreadable or malformed (message names the file)."""


@dataclass(frozen=True)
class Estimate:
    """An image estimate read from ``path``: mean, stderr (H, W, 3) float64, dof or None, and
    ``unreliable`` (H, W, 3) bool, the entries a reference flagged as heavy-tailed (its stated
    error not to be trusted), and ``third``, the third central moment of each entry's estimate
    (:mod:`jaxpt.reference`), or None; ``spp``, its samples per pixel where the file says (0: unknown)."""

    mean: np.ndarray
    stderr: np.ndarray
    dof: np.ndarray | float | None
    path: Path
    unreliable: np.ndarray | None = None
    third: np.ndarray | None = None
    spp: int = 0


def _check_image(arr: np.ndarray, what: str, path: Path) -> np.ndarray:
    if arr.dtype.kind not in "fiu":
        raise EstimateFileError(f"{path}: {what} has dtype {arr.dtype}, expected float")
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise EstimateFileError(f"{path}: {what} has shape {arr.shape}, expected (H, W, 3)")
    arr = arr.astype(np.float64)
    bad = ~np.isfinite(arr)
    if np.any(bad):
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise EstimateFileError(f"{path}: {what} has {int(bad.sum())} non-finite value(s), first at {first}")
    return arr


def _load_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:  # any reader error is a bad file
        raise EstimateFileError(f"{path}: cannot read .npy file ({exc})") from exc


def _read_exr(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        channels = read_exr_channels(path)
    except ImageFileError as exc:
        raise EstimateFileError(str(exc)) from None
    missing = [c for c in "RGB" if c not in channels]
    if missing:
        raise EstimateFileError(f"{path}: EXR lacks channel(s) {missing}; has {sorted(channels)}")
    mean = np.stack([channels[c] for c in "RGB"], axis=-1)
    se_names = [f"stderr.{c}" for c in "RGB"]
    stderr = (
        np.stack([channels[n] for n in se_names], axis=-1) if all(n in channels for n in se_names) else None
    )
    return mean, stderr


def read_estimate(path: str | Path) -> Estimate:
    """Read an estimate file (see the module docstring); raises :class:`EstimateFileError`."""
    path = Path(path)
    if not path.is_file():
        raise EstimateFileError(f"{path}: no such file")
    note = read_estimate_note(path)
    if note is not None and note.get("estimator") == "sppm":
        raise EstimateFileError(
            f"{path}: is an SPPM (photon mapping) render ({estimate_note_path(path).name} says so): it is "
            "consistent but biased at any finite iteration count and has no standard error, so it "
            "cannot be compared as an exact image; compare a path-traced estimate, or judge SPPM by "
            "its convergence (see experiments/caustics.py)")
    suffix = path.suffix.lower()
    dof: np.ndarray | float | None = None
    unreliable = third = None
    spp = 0
    if suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except Exception as exc:
            raise EstimateFileError(f"{path}: cannot read .npz file ({exc})") from exc
        missing = [k for k in ("mean", "stderr") if k not in arrays]
        if missing:
            raise EstimateFileError(
                f"{path}: missing array(s) {missing} (has {sorted(arrays)});"
                " an .npz estimate needs 'mean' and 'stderr'"
            )
        mean_raw, se_raw = arrays["mean"], arrays["stderr"]
        for key in ("unreliable", "third"):
            if key in arrays and np.shape(arrays[key]) != np.shape(mean_raw):
                raise EstimateFileError(f"{path}: {key!r} has shape {np.shape(arrays[key])}, mean has "
                                        f"{np.shape(mean_raw)}")
        unreliable = arrays["unreliable"].astype(bool) if "unreliable" in arrays else None
        third = _check_image(arrays["third"], "third", path) if "third" in arrays else None
        if "spp" in arrays and np.ndim(arrays["spp"]) == 0:
            spp = int(arrays["spp"])
        if "dof" in arrays:
            d = np.asarray(arrays["dof"], dtype=np.float64)
            if np.any(np.isnan(d)) or np.any(d <= 0):
                raise EstimateFileError(f"{path}: 'dof' must be > 0")
            dof = float(d) if d.ndim == 0 else d
    elif suffix == ".npy":
        mean_raw, se_raw = _load_npy(path), None
        sibling = stderr_sibling(path)  # the one pairing rule of jaxpt.io
        if sibling is not None and sibling.is_file():
            se_raw = _load_npy(sibling)
    elif suffix == ".exr":
        mean_raw, se_raw = _read_exr(path)
    else:
        raise EstimateFileError(f"{path}: unknown estimate format {suffix!r} (.npz, .npy, .exr)")
    mean = _check_image(np.asarray(mean_raw), "mean", path)
    if se_raw is None:
        stderr = np.zeros_like(mean)
    else:
        stderr = _check_image(np.asarray(se_raw), "stderr", path)
        if stderr.shape != mean.shape:
            raise EstimateFileError(f"{path}: stderr has shape {stderr.shape}, mean has {mean.shape}")
        if np.any(stderr < 0):
            raise EstimateFileError(f"{path}: stderr has {int((stderr < 0).sum())} negative values")
    if isinstance(dof, np.ndarray):
        try:
            dof = np.broadcast_to(dof, mean.shape)
        except ValueError:
            raise EstimateFileError(f"{path}: 'dof' has shape {dof.shape}") from None
    return Estimate(mean=mean, stderr=stderr, dof=dof, path=path, unreliable=unreliable, third=third, spp=spp)


def load_estimate(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(mean, stderr), both (H, W, 3) float64, from an estimate file; stderr 0 = exact."""
    est = read_estimate(path)
    return est.mean, est.stderr


def save_estimate(path: str | Path, mean: object, stderr: object, dof: object | None = None,
                  extra: dict[str, np.ndarray] | None = None) -> Path:
    """Write an ``.npz`` estimate to exactly ``path`` (float32 ``mean``, ``stderr``; optional
    ``dof``, float64; ``extra`` arrays stored beside them, e.g. a reference's ``spp``), whole or not
    at all (:func:`jaxpt.io.written_whole`)."""
    arrays = {
        "mean": np.asarray(mean, dtype=np.float32),
        "stderr": np.asarray(stderr, dtype=np.float32),
        **(extra or {}),
    }
    if dof is not None:
        arrays["dof"] = np.asarray(dof, dtype=np.float64)
    path = Path(path)
    with written_whole(path) as partial, open(partial, "wb") as f:  # np.savez(name) would add .npz
        np.savez(f, **arrays)
    return path


def read_estimate_pair(path: str | Path, stderr_path: str | Path | None = None) -> Estimate:
    """Read an estimate like :func:`read_estimate`, and also an image pair: ``mean.exr`` +
    ``stderr.exr`` (or ``A_mean.exr`` + ``A_stderr.exr``, the same with ``.npy``, or an explicit
    ``stderr_path``). A mean file without a stderr file is exact (stderr 0). Raises
    :class:`EstimateFileError`."""
    path = Path(path)
    if stderr_path is None and path.suffix.lower() in (".exr", ".npy"):
        sib = stderr_sibling(path)
        if sib is not None and sib.is_file():
            stderr_path = sib
    if stderr_path is None:
        return read_estimate(path)
    if path.suffix.lower() == ".npz":
        raise EstimateFileError(f"{path}: an .npz estimate holds its own stderr; no stderr file expected")
    mean = read_estimate(path)
    se = read_estimate(stderr_path)
    if se.mean.shape != mean.mean.shape:
        raise EstimateFileError(f"{se.path}: stderr has shape {se.mean.shape}, {path} has {mean.mean.shape}")
    if np.any(se.mean < 0):
        raise EstimateFileError(f"{se.path}: stderr has {int((se.mean < 0).sum())} negative value(s)")
    return Estimate(mean=mean.mean, stderr=se.mean, dof=None, path=path)
