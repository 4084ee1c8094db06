"""Reference renders: render independent batches until the standard error reaches a target.

A reference is the mean of ``B`` independent batch images of ``batch_spp`` samples per pixel each,
with the per-pixel standard error ``std(batch images, ddof=1) / sqrt(B)`` (``dof = B - 1``), the
convention of :func:`jaxpt.rendering.render` and :mod:`jaxpt.testing`. Arrays are ``(H, W, 3)``
float32 linear RGB, index ``[row, col, channel]``, row 0 = top.

The running mean and sum of squared deviations are accumulated in float64 (Chan/Welford update per
call), so memory does not grow with the number of batches. Stopping is checked after each call of
``batches_per_call`` batches; stopping on the estimated error is (mildly) data dependent, which is
why at least ``min_batches`` batches are rendered first.

File formats: :func:`save_reference` writes ``.npz`` with ``mean``, ``stderr`` (float32),
``spp``, ``batches``, ``dof`` (= batches - 1) and ``meta`` (a JSON string) -- readable by
:func:`jaxpt.estimates.read_estimate` and ``jaxpt compare``. :func:`load_reference` also reads an
EXR or ``.npy`` pair (``mean.exr`` + ``stderr.exr``, or ``X_mean.exr`` + ``X_stderr.exr``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxpt.estimates import EstimateFileError, read_estimate_pair, save_estimate

if TYPE_CHECKING:
    from jaxpt.scene import Scene

STATISTICS = ("mean", "p90")
DEFAULT_BATCH_SPP = 64
#: the least number of batches before the target may stop a reference: with fewer the stderr's
#: dof is below `jaxpt.testing.stats.MIN_RELIABLE_DOF` and comparisons of skewed pixels give
#: false alarms (8 batches did, on the bundled Cornell box; tests/test_comparison_calibration.py)
MIN_BATCHES = 32
#: path samples per call of the default ``batches_per_call`` (about 1-3 s on a CPU)
SAMPLES_PER_CHECK = 1 << 20
MAX_BATCHES_PER_CALL = 16

__all__ = ["DEFAULT_BATCH_SPP", "MIN_BATCHES", "STATISTICS", "Reference", "error_statistic",
           "load_reference", "render_reference", "save_reference"]


@dataclass(frozen=True)
class Reference:
    """A reference estimate: ``mean`` and ``stderr`` ``(H, W, 3)`` float32 from ``batches``
    independent batches (``spp`` samples per pixel in all); ``meta`` describes how it was made.
    ``batches == 0`` means unknown (loaded from files without that information)."""

    mean: np.ndarray
    stderr: np.ndarray
    spp: int
    batches: int
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def dof(self) -> int | None:
        """Degrees of freedom of ``stderr`` (``batches - 1``), None if unknown."""
        return self.batches - 1 if self.batches >= 2 else None

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.mean.shape)


def error_statistic(stderr: np.ndarray, statistic: str = "mean") -> float:
    """The error measure the stopping rule uses: the mean (``"mean"``) or 90th percentile
    (``"p90"``) of the per-entry (pixel, channel) stderr over the entries with nonzero stderr;
    0 if every entry is exact."""
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {STATISTICS}, got {statistic!r}")
    se = np.asarray(stderr, np.float64)
    noisy = se[se > 0]
    if noisy.size == 0:
        return 0.0
    return float(noisy.mean() if statistic == "mean" else np.percentile(noisy, 90.0))


def _call_seed(seed: int, call: int) -> int:
    """Independent 31-bit render seed of call ``call`` of a reference with ``seed``."""
    return int(np.random.SeedSequence([seed, call]).generate_state(1)[0] & 0x7FFFFFFF)


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def render_reference(scene: Scene, target_stderr: float, *, max_spp: int, seed: int = 0,
                     batch_spp: int = DEFAULT_BATCH_SPP, statistic: str = "mean",
                     min_batches: int = MIN_BATCHES, batches_per_call: int | None = None,
                     lanes: int | None = None, progress: bool = True) -> Reference:
    """Render batches of ``batch_spp`` spp until ``error_statistic(stderr, statistic) <= target_stderr``
    (absolute, radiance units) with at least ``min_batches`` batches, or until ``max_spp`` samples
    per pixel (rounded down to whole batches, at least 2) are rendered.

    Each call renders ``batches_per_call`` batches (default: about 2^20 path samples, at most 16)
    with :func:`jaxpt.rendering.render_batches` at a seed derived from ``(seed, call index)``, so the
    same arguments give the same reference and different seeds independent ones. The last call
    may render batches beyond ``max_spp`` that are discarded (one compiled shape for all calls).
    ``meta["reached"]`` tells whether the target was met; ``meta["history"]`` lists
    ``[spp, error]`` after each call. ``progress`` shows a tqdm bar with the current error.
    Raises ``ValueError`` (or :class:`jaxpt.errors.RenderSettingsError`) on bad settings, and
    :class:`ReferenceInterrupted` (carrying the finished batches) on Ctrl-C after 2 batches.
    """
    from tqdm.auto import tqdm

    import jaxpt
    from jaxpt.rendering import render_batches

    target = float(target_stderr)
    if not (math.isfinite(target) and target > 0):
        raise ValueError(f"target_stderr must be a positive finite number, got {target_stderr!r}")
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {STATISTICS}, got {statistic!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    batch_spp = _positive_int(batch_spp, "batch_spp")
    max_spp = _positive_int(max_spp, "max_spp")
    min_batches = max(2, _positive_int(min_batches, "min_batches"))
    max_batches = max_spp // batch_spp
    if max_batches < 2:
        raise ValueError(f"max_spp={max_spp} allows fewer than 2 batches of batch_spp={batch_spp} "
                         "(a standard error needs at least 2)")
    num_pixels = scene.camera.num_pixels
    if batches_per_call is None:
        per_batch = batch_spp * num_pixels
        batches_per_call = max(1, min(MAX_BATCHES_PER_CALL, SAMPLES_PER_CHECK // per_batch))
    group = min(_positive_int(batches_per_call, "batches_per_call"), max_batches)

    shape = (scene.camera.height, scene.camera.width, 3)
    count = 0
    mean = np.zeros(shape, np.float64)
    m2 = np.zeros(shape, np.float64)  # sum of squared deviations from the mean
    history: list[list[float]] = []
    err = math.inf
    reached = False
    start = time.perf_counter()
    interrupted = False
    with tqdm(total=max_batches * batch_spp, desc="reference", unit="spp", disable=not progress,
              leave=False) as bar:
        call = 0
        while count < max_batches:
            try:  # Ctrl-C: keep the finished batches (the state is replaced in one step below)
                imgs = np.asarray(render_batches(scene, group * batch_spp, _call_seed(seed, call), batches=group,
                                                 lanes=lanes, progress=False), np.float64)
                imgs = imgs[: max_batches - count]  # the last call may overshoot max_spp
                n_b = imgs.shape[0]
                mean_b = imgs.mean(axis=0)
                total = count + n_b
                delta = mean_b - mean
                merged = (mean + delta * (n_b / total),
                          m2 + np.square(imgs - mean_b).sum(axis=0) + np.square(delta) * (count * n_b / total))
            except KeyboardInterrupt:
                if count < 2:
                    raise
                interrupted = True
                break
            mean, m2, count = *merged, total
            call += 1
            stderr = np.sqrt(m2 / (count - 1) / count) if count >= 2 else np.full(shape, np.inf)
            err = error_statistic(stderr, statistic) if count >= 2 else math.inf
            history.append([count * batch_spp, err])
            bar.update(n_b * batch_spp)
            bar.set_postfix_str(f"{statistic} stderr {err:.4g} (target {target:.4g})")
            if count >= min_batches and err <= target:
                reached = True
                break
    seconds = time.perf_counter() - start
    stderr = np.sqrt(m2 / (count - 1) / count)
    meta = {
        "scene_digest": scene.digest,
        "scene_source": scene.source,
        "integrator": scene.integrator,
        "sampler": getattr(scene, "sampler", None),
        "max_depth": int(scene.max_depth),
        "rr_depth": int(scene.rr_depth),
        "width": int(scene.camera.width),
        "height": int(scene.camera.height),
        "seed": seed,
        "seed_rule": "call c renders with seed SeedSequence([seed, c]).generate_state(1)[0] & 0x7fffffff",
        "batch_spp": batch_spp,
        "batches_per_call": group,
        "max_spp": max_spp,
        "jaxpt_version": jaxpt.__version__,
        "statistic": statistic,
        "target": target,
        "error": float(err),
        "reached": reached,
        "interrupted": interrupted,
        "seconds": seconds,
        "history": history,
    }
    ref = Reference(mean.astype(np.float32), stderr.astype(np.float32), count * batch_spp, count, meta)
    if interrupted:
        raise ReferenceInterrupted(ref)
    return ref


class ReferenceInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`render_reference` after at least 2 batches: ``reference`` holds the
    batches finished before it (a valid estimate at ``reference.spp`` samples per pixel, with
    ``meta["interrupted"]`` true and ``meta["reached"]`` false). A ``KeyboardInterrupt``, so a
    script that does not catch it stops as on any Ctrl-C."""

    def __init__(self, reference: Reference):
        super().__init__(f"interrupted after {reference.spp} spp ({reference.batches} batches)")
        self.reference = reference


def save_reference(path: str | Path, ref: Reference) -> Path:
    """Write ``ref`` to ``path`` (must end in ``.npz``): arrays ``mean``, ``stderr`` (float32,
    (H, W, 3)), ``spp``, ``batches``, ``dof`` (``batches - 1``, omitted if unknown) and ``meta``
    (a JSON string), by :func:`jaxpt.estimates.save_estimate`. Creates the parent folder."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"{path}: a reference is saved as .npz")
    extra = {
        "spp": np.asarray(int(ref.spp), np.int64),
        "batches": np.asarray(int(ref.batches), np.int64),
        "meta": np.asarray(json.dumps(ref.meta, sort_keys=True)),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_estimate(path, ref.mean, ref.stderr, None if ref.dof is None else float(ref.dof), extra)


def load_reference(path: str | Path, stderr_path: str | Path | None = None) -> Reference:
    """Load a reference: an ``.npz`` from :func:`save_reference` (or any ``.npz`` with ``mean`` and
    ``stderr``), or a mean image with its stderr image (see :func:`jaxpt.estimates.read_estimate_pair`).
    ``spp``/``batches`` are 0 where the file does not say; ``dof`` stored without ``batches``
    gives ``batches = dof + 1``. Raises :class:`jaxpt.estimates.EstimateFileError`."""
    est = read_estimate_pair(path, stderr_path)
    spp = batches = 0
    meta: dict[str, Any] = {}
    if Path(path).suffix.lower() == ".npz":
        with np.load(path, allow_pickle=False) as data:
            if "spp" in data.files:
                spp = int(data["spp"])
            if "batches" in data.files:
                batches = int(data["batches"])
            elif "dof" in data.files and np.ndim(data["dof"]) == 0:
                batches = round(float(data["dof"])) + 1
            if "meta" in data.files:
                try:
                    meta = json.loads(str(data["meta"]))
                except json.JSONDecodeError as exc:
                    raise EstimateFileError(f"{path}: 'meta' is not valid JSON ({exc})") from exc
    return Reference(est.mean.astype(np.float32), est.stderr.astype(np.float32), spp, batches, meta)
