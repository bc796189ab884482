"""How much slower this machine runs now than when a wall-clock budget was set.

The 2-core machines the suite runs on drift 1.5-3x in speed (other tenants, CPU throttling): a budget in
seconds set on a quiet machine fails on a slow one with nothing wrong in the code (CI's run of the
20,000-hexagon page took 2.12 s against 2.0 while everything else also ran about 1.9x slower). A test
with a wall-clock budget therefore scales it by :func:`slowdown`, the time of a fixed CPU workload now
over its time on the quiet machine where the budget was set (a ratio measured in the same minute,
as the benchmarks do).
"""

from __future__ import annotations

import json
import time

#: best time of :func:`_workload` on the quiet 2-core machine the budgets were set on (the least of
#: 10 calls of `reference_s()` with nothing else running, 2026-12-25: 0.0133-0.0149 s)
QUIET_WORKLOAD_S = 0.0133
#: a budget grows at most this much: a machine 3x slower than the quiet one is broken, not slow
MAX_SLOWDOWN = 3.0


def _workload() -> None:
    """Python-level work like a page's or a request's: building, serialising and parsing objects."""
    rows = [{"q": q, "r": -q, "counts": [q % 7, 1, 2, 3, 4, 5]} for q in range(6000)]
    text = json.dumps(rows)
    back = json.loads(text)
    total = 0
    for row in back:
        total += sum(row["counts"]) + len(f"{row['q']},{row['r']}")
    assert total > 0


def reference_s(repeats: int = 7) -> float:
    """The best of ``repeats`` timed calls of the workload (the least disturbed one), seconds."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        _workload()
        best = min(best, time.perf_counter() - t0)
    return best


def slowdown() -> float:
    """This machine's speed now relative to the quiet one: at least 1 (a budget never shrinks), at most
    :data:`MAX_SLOWDOWN`."""
    return min(MAX_SLOWDOWN, max(1.0, reference_s() / QUIET_WORKLOAD_S))
