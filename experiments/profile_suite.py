"""Where the test suite's time goes: wall time and JAX compile time per test.

As a pytest plugin it records, per test, the wall time and the seconds JAX spent tracing,
lowering and compiling (``jax.monitoring`` events; backend compiles over 0.5 s are counted as
"programs"), and at the end of the session writes one JSON file per xdist worker into
``$JAXPT_PROFILE_DIR`` (default ``suite_profile/``). Run as a script it summarises such a folder:
totals, per test file, and the tests whose time is not compilation. From the repository root::

    PYTHONPATH=experiments python -m pytest -p profile_suite
    python experiments/profile_suite.py suite_profile

(The 2026-12-21 run, 610 tests on 2 workers: 82 % of the workers' time was compilation, 1808 s
of backend compile in 299 programs over 0.5 s, 98 s tracing and 107 s lowering, of 2457 s.)
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

KINDS = ("trace", "lower", "backend")
_totals = dict.fromkeys(KINDS, 0.0) | {"programs": 0}
_rows: list[dict] = []
_listening = False


def _listen() -> None:
    global _listening
    if _listening:
        return
    import jax.monitoring

    def on_duration(event: str, seconds: float, **_: object) -> None:
        if event.endswith("jaxpr_trace_duration"):
            _totals["trace"] += seconds
        elif event.endswith("jaxpr_to_mlir_module_duration"):
            _totals["lower"] += seconds
        elif event.endswith("backend_compile_duration"):
            _totals["backend"] += seconds
            _totals["programs"] += seconds > 0.5

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    _listening = True


try:
    import pytest
except ImportError:  # summarising needs no pytest
    pytest = None

if pytest is not None:

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _listen()
        before, start = dict(_totals), time.perf_counter()
        yield
        row = {"id": item.nodeid, "wall": time.perf_counter() - start}
        row.update({k: _totals[k] - before[k] for k in (*KINDS, "programs")})
        _rows.append(row)


def pytest_sessionfinish(session, exitstatus):
    folder = Path(os.environ.get("JAXPT_PROFILE_DIR", "suite_profile"))
    folder.mkdir(parents=True, exist_ok=True)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    (folder / f"{worker}.json").write_text(json.dumps(_rows))


def summarise(folder: Path, top: int = 20) -> None:
    """Print the totals, the per-file table and the ``top`` tests with most non-compile time."""
    rows = [r for f in sorted(folder.glob("*.json")) for r in json.loads(f.read_text())]
    if not rows:
        raise SystemExit(f"{folder}: no profile files (run pytest with -p profile_suite first)")
    wall = sum(r["wall"] for r in rows)
    comp = {k: sum(r[k] for r in rows) for k in KINDS}
    print(f"{len(rows)} tests, {wall:.0f} s of worker time; compile {sum(comp.values()):.0f} s "
          f"({100 * sum(comp.values()) / wall:.0f} %): backend {comp['backend']:.0f} s in "
          f"{sum(r['programs'] for r in rows)} programs over 0.5 s, trace {comp['trace']:.0f} s, "
          f"lower {comp['lower']:.0f} s")
    files: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0, 0])
    for r in rows:
        f = files[r["id"].split("::")[0]]
        f[0] += r["wall"]
        f[1] += sum(r[k] for k in KINDS)
        f[2] += 1
        f[3] += r["programs"]
    print(f"\n{'file':44s} {'wall s':>7s} {'compile s':>9s} {'tests':>5s} {'programs':>8s}")
    for name, (w, c, n, p) in sorted(files.items(), key=lambda kv: -kv[1][0]):
        print(f"{name:44s} {w:7.1f} {c:9.1f} {n:5d} {p:8d}")
    print(f"\nthe {top} tests with the most time outside compilation (s: outside, wall, compile)")
    for r in sorted(rows, key=lambda r: sum(r[k] for k in KINDS) - r["wall"])[:top]:
        c = sum(r[k] for k in KINDS)
        print(f"{r['wall'] - c:6.1f} {r['wall']:6.1f} {c:6.1f}  {r['id']}")


if __name__ == "__main__":
    summarise(Path(sys.argv[1] if len(sys.argv) > 1 else "suite_profile"))
