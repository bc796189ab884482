"""Time the four map metrics (app/engine/entropy.py) on two ~100,000-hexagon maps; prints the figures.

Both maps are symmetric, built from random edge crossings with fractional weights over a
rectangle of hexagons (like accumulated posterior maps, eq. 9); the second map is the first shifted by
one hexagon and re-weighted, so the relative metrics pad both maps to their union (5.1.2).

    .venv/bin/python bench/metrics_bench.py [--hexes 100000] [--repeats 7] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from app.engine import entropy
from app.engine.transition_map import TransitionMap

BUDGET_S = 0.100


def _build_maps(n_hexes: int, seed: int) -> tuple[TransitionMap, TransitionMap]:
    rng = np.random.default_rng(seed)
    width = int(math.sqrt(n_hexes))
    height = math.ceil(n_hexes / width)
    q, r = np.divmod(np.arange(width * height, dtype=np.int64), height)
    # Each hexagon crosses edges 0, 1, 2 (the other three come from its neighbours).
    qq, kk = np.repeat(q, 3), np.tile(np.arange(3), len(q))
    rr = np.repeat(r, 3)
    w = rng.gamma(1.0, 3.0, len(qq)) * (rng.random(len(qq)) < 0.7)
    keep = w > 0
    p = TransitionMap.from_crossings(qq[keep], rr[keep], kk[keep], w[keep])
    w2 = w[keep] * rng.uniform(0.5, 1.5, keep.sum())
    q_map = TransitionMap.from_crossings(qq[keep] + 1, rr[keep], kk[keep], w2, alpha=1.0)
    return p, q_map


def _time(func, repeats: int) -> tuple[float, float, float]:
    """(min wall, median wall, min CPU) seconds; CPU time is less disturbed by other load on 2 cores."""
    func()  # warm-up
    wall_s, cpu_s = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        func()
        wall_s.append(time.perf_counter() - t0)
        cpu_s.append(time.process_time() - c0)
    return min(wall_s), statistics.median(wall_s), min(cpu_s)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hexes", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    p, q = _build_maps(args.hexes, args.seed)
    keys, _, _ = entropy.union_params(p, q)
    print(f"map P: {p.n_hexes} hexes, map Q: {q.n_hexes} hexes, union: {len(keys)} hexes")
    cases = [
        ("map_entropy(P)", lambda: entropy.map_entropy(p)),
        ("step_entropy_rate(P)", lambda: entropy.step_entropy_rate(p)),
        ("relative_map_entropy(P, Q)", lambda: entropy.relative_map_entropy(p, q)),
        ("relative_step_entropy_rate(P, Q)", lambda: entropy.relative_step_entropy_rate(p, q)),
    ]
    header = f"{'metric':34s} {'value':>16s} {'min_ms':>8s} {'median_ms':>10s} {'cpu_ms':>8s}"
    print(f"{header}  budget {BUDGET_S * 1e3:.0f} ms (on min_ms)")
    worst_s = 0.0
    for name, func in cases:
        value = func()
        best_s, median_s, cpu_s = _time(func, args.repeats)
        worst_s = max(worst_s, best_s)
        flag = "ok" if best_s < BUDGET_S else "OVER"
        shown = f"{float(value):12.4f} {value.units:4s}"
        print(f"{name:34s} {shown}{best_s * 1e3:8.1f} {median_s * 1e3:10.1f} {cpu_s * 1e3:8.1f}  {flag}")
    print(f"slowest min: {worst_s * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
