"""HOST: the thread pool of the host-side build (numpy releases the GIL inside its array loops,
so independent chunks of host work run in parallel)."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

#: Threads for independent chunks of host-side build work (`host_map`): the cores this process
#: may use, at most 8 (each thread holds one chunk, so peak memory grows with it).
HOST_THREADS = max(1, min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                          else (os.cpu_count() or 1), 8))


def host_map(fn, items: list) -> list:
    """``[fn(x) for x in items]``, spread over ``HOST_THREADS`` threads."""
    if HOST_THREADS <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(max_workers=min(HOST_THREADS, len(items))) as pool:
        return list(pool.map(fn, items))
