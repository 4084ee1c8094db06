"""Reference renders: render independent batches until the standard error reaches a target.

A reference is the mean of ``B`` independent batch images of ``batch_spp`` samples per pixel each,
with the per-pixel standard error ``std(batch images, ddof=1) / sqrt(B)`` (``dof = B - 1``), the
convention of :func:`jaxpt.rendering.render` and :mod:`jaxpt.testing`. Arrays are ``(H, W, 3)``
float32 linear RGB, index ``[row, col, channel]``, row 0 = top.

The running mean and sums of squared and cubed deviations are accumulated in float64 (the
pairwise update of Chan et al. and Pebay per call), so memory does not grow with the number of
batches. Stopping is checked after each call of ``batches_per_call`` batches; stopping on the
estimated error is (mildly) data dependent, which is why at least ``min_batches`` batches are
rendered first.

Heavy tails. The stated error assumes that the batch means of an entry (pixel, channel) are near
normal. Where the estimator is heavy-tailed (caustics, light found only by BSDF sampling), a few
batches meet a rare bright path and the rest do not: the batch means are strongly right-skewed and
their spread, from the batches that happened to run, understates the error (a reference of 96
batches of 64 spp stated 0.6x the error of one with 10x its samples on such pixels). The
statistic is the **skewness of the estimate** (of the mean), ``kappa3 / stderr^3``, with
``kappa3 = m3 / B^3`` the third central moment of the mean of the B batch means (``m3``: their
summed cubed deviations). Why that: if k of the B batches met a rare path of weight far above the
rest, the batch means' skewness is ``~ sqrt(B / k)`` and the mean's ``~ 1 / sqrt(k)``; a z or t
statistic is near normal, and the stated error near its expectation, only where that is small.
An entry is **unreliable** where it exceeds :data:`MAX_MEAN_SKEW` (0.3: fewer than about ten
batches met its rare paths; for near-normal batch means its sampling spread is ``sqrt(6) / B``,
so at 32 batches 0.3 is about 4 of those: a false flag in about 3e-5 of the entries). ``jaxpt
compare`` judges 8x8 pixel blocks, whose summed estimate is far less skewed than its entries
where the rare paths are independent from pixel to pixel (the Cornell box's red channel on the
green wall: a few entries flagged, no block): so a block is **heavy-tailed** where its sum's
skewness, ``sum kappa3 / (sum stderr^2)^1.5``, exceeds the same bound. While any block is, the
reference keeps sampling (up to ``max_spp``) even once the error target is met, so that the rare
paths are met more often. The flags (``Reference.unreliable``) and ``kappa3``
(``Reference.third``) are saved with the estimate; ``jaxpt compare`` leaves out each block whose
summed difference is too skewed by the same measure (:func:`jaxpt.testing.compare_images`,
``a_third``/``b_third``). A rare path that no
batch met cannot be seen by any statistic of the batches; its neighbours that met it flag the
region.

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
from jaxpt.testing.stats import DEFAULT_BLOCK, MAX_MEAN_SKEW, skewed_blocks  # heavy tails (module docs)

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


__all__ = ["DEFAULT_BATCH_SPP", "MAX_MEAN_SKEW", "MIN_BATCHES", "STATISTICS", "MomentAccumulator", "Reference",
           "error_statistic", "load_reference", "render_reference", "save_reference"]


@dataclass(frozen=True)
class Reference:
    """A reference estimate: ``mean`` and ``stderr`` ``(H, W, 3)`` float32 from ``batches``
    independent batches (``spp`` samples per pixel in all); ``meta`` describes how it was made.
    ``batches == 0`` means unknown (loaded from files without that information). ``unreliable``:
    ``(H, W, 3)`` bool, the entries whose estimate is too skewed for its stated error, and
    ``third``, the third central moment of each entry's estimate (module docs); None where unknown."""

    mean: np.ndarray
    stderr: np.ndarray
    spp: int
    batches: int
    meta: dict[str, Any] = field(default_factory=dict)
    unreliable: np.ndarray | None = None
    third: np.ndarray | None = None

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


class MomentAccumulator:
    """Running count, mean and the sums of squared (``m2``) and cubed (``m3``) deviations of a
    stream of ``(H, W, 3)`` batch images, in float64, merged one group of batches at a time."""

    def __init__(self, shape: tuple[int, ...]):
        self.count = 0
        self.mean = np.zeros(shape, np.float64)
        self.m2 = np.zeros(shape, np.float64)
        self.m3 = np.zeros(shape, np.float64)

    def merged(self, images: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """``(count, mean, m2, m3)`` with the batch images ``images`` (B, H, W, 3) added (the
        accumulator itself is unchanged: :meth:`take` commits, so Ctrl-C cannot leave it half-updated)."""
        n_a, n_b = self.count, images.shape[0]
        mean_b = images.mean(axis=0)
        dev = images - mean_b
        m2_b, m3_b = np.square(dev).sum(axis=0), (dev**3).sum(axis=0)
        n = n_a + n_b
        delta = mean_b - self.mean
        mean = self.mean + delta * (n_b / n)
        m2 = self.m2 + m2_b + np.square(delta) * (n_a * n_b / n)
        m3 = (self.m3 + m3_b + delta**3 * (n_a * n_b * (n_a - n_b) / n**2)
              + 3.0 * delta * (n_a * m2_b - n_b * self.m2) / n)
        return n, mean, m2, m3

    def take(self, state: tuple[int, np.ndarray, np.ndarray, np.ndarray]) -> None:
        self.count, self.mean, self.m2, self.m3 = state

    def stderr(self) -> np.ndarray:
        """``std(batch means, ddof=1) / sqrt(count)``."""
        if self.count < 2:
            return np.full(self.mean.shape, np.inf)
        return np.sqrt(self.m2 / (self.count - 1) / self.count)

    def third(self) -> np.ndarray:
        """``kappa3 = m3 / B^3``: the third central moment of each entry's mean of B batch means."""
        return self.m3 / max(self.count, 1) ** 3

    def _spread(self) -> np.ndarray:
        """Entries whose batch means differ by more than float round-off (equal values' last bits
        would look skewed)."""
        return self.m2 > (1e-10 * np.abs(self.mean)) ** 2 * self.count

    def mean_skewness(self) -> np.ndarray:
        """``kappa3 / stderr^3``, the skewness of each entry's estimate (0 where its batch means
        are all equal, up to float round-off)."""
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            g = self.third() / self.stderr() ** 3
        return np.where(self._spread() & np.isfinite(g), g, 0.0)

    def unreliable(self) -> np.ndarray:
        """Entries whose estimate's skewness exceeds :data:`MAX_MEAN_SKEW` (module docs)."""
        if self.count < 3:
            return np.zeros(self.mean.shape, bool)
        return self.mean_skewness() > MAX_MEAN_SKEW

    def heavy_blocks(self, block: int = DEFAULT_BLOCK) -> int:
        """How many ``block`` x ``block`` pixel blocks (per channel) have a summed estimate whose
        skewness exceeds :data:`MAX_MEAN_SKEW` (module docs)."""
        if self.count < 3:
            return 0
        spread = self._spread()
        return int(skewed_blocks(np.where(spread, self.third(), 0.0), np.where(spread, self.stderr() ** 2, 0.0),
                                 block).sum())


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
    The target counts as met only where no 8x8 pixel block is heavy-tailed (module docs);
    ``meta["reached"]`` tells whether it was met, ``meta["heavy_blocks"]`` how many blocks (per
    channel) are heavy-tailed at the end and ``meta["unreliable"]`` how many entries are flagged
    (``Reference.unreliable``); ``meta["history"]`` lists ``[spp, error, heavy-tailed blocks]``
    after each call. ``progress`` shows a tqdm bar with the current error.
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
    acc = MomentAccumulator(shape)
    history: list[list[float]] = []
    err = math.inf
    reached = False
    n_heavy = 0
    start = time.perf_counter()
    interrupted = False
    with tqdm(total=max_batches * batch_spp, desc="reference", unit="spp", disable=not progress,
              leave=False) as bar:
        call = 0
        while acc.count < max_batches:
            try:  # Ctrl-C: keep the finished batches (the state is replaced in one step below)
                imgs = np.asarray(render_batches(scene, group * batch_spp, _call_seed(seed, call), batches=group,
                                                 lanes=lanes, progress=False), np.float64)
                imgs = imgs[: max_batches - acc.count]  # the last call may overshoot max_spp
                merged = acc.merged(imgs)
            except KeyboardInterrupt:
                if acc.count < 2:
                    raise
                interrupted = True
                break
            acc.take(merged)
            call += 1
            stderr = acc.stderr()
            err = error_statistic(stderr, statistic) if acc.count >= 2 else math.inf
            n_heavy = acc.heavy_blocks()
            history.append([acc.count * batch_spp, err, n_heavy])
            bar.update(imgs.shape[0] * batch_spp)
            bar.set_postfix_str(f"{statistic} stderr {err:.4g} (target {target:.4g}), {n_heavy} heavy-tailed blocks")
            if acc.count >= min_batches and err <= target and n_heavy == 0:
                reached = True
                break
    seconds = time.perf_counter() - start
    count = acc.count
    stderr = acc.stderr()
    unreliable = acc.unreliable()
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
        "unreliable": int(unreliable.sum()),
        "heavy_blocks": n_heavy,
        "block": DEFAULT_BLOCK,
        "max_mean_skew": MAX_MEAN_SKEW,
        "interrupted": interrupted,
        "seconds": seconds,
        "history": history,
    }
    ref = Reference(acc.mean.astype(np.float32), stderr.astype(np.float32), count * batch_spp, count, meta,
                    unreliable, acc.third())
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
    (H, W, 3)), ``spp``, ``batches``, ``dof`` (``batches - 1``, omitted if unknown), ``meta``
    (a JSON string), ``unreliable`` ((H, W, 3) uint8) and ``third`` ((H, W, 3) float64), where known, by :func:`jaxpt.estimates.save_estimate`. Creates the parent folder."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"{path}: a reference is saved as .npz")
    extra = {
        "spp": np.asarray(int(ref.spp), np.int64),
        "batches": np.asarray(int(ref.batches), np.int64),
        "meta": np.asarray(json.dumps(ref.meta, sort_keys=True)),
    }
    if ref.unreliable is not None:
        extra["unreliable"] = np.asarray(ref.unreliable, np.uint8)
    if ref.third is not None:
        extra["third"] = np.asarray(ref.third, np.float64)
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
    return Reference(est.mean.astype(np.float32), est.stderr.astype(np.float32), spp, batches, meta,
                     est.unreliable, est.third)
