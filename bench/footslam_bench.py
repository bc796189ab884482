"""FootSLAM speed and memory: particle-steps per second, per-step time of the first and last fifth of the
walk, the entropy series' share of the time, and peak memory (ru_maxrss, tracemalloc).

Usage: ``python bench/footslam_bench.py [--particles 10000] [--steps 1400] [--seed 1] [--threads N]``.
The walk is a simulated office walk (app.engine.sim). A warm-up run on a short walk compiles
(or loads from the numba cache) every kernel first, so the figures are of the filter alone.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
import tracemalloc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--steps", type=int, default=1400)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    ap.add_argument("--param", action="append", default=[], help="key=value (JSON value)")
    ap.add_argument("--no-tracemalloc", action="store_true", help="time without tracemalloc's overhead")
    args = ap.parse_args()

    import numba
    import numpy as np

    from app.engine.footslam import FootSlam, FootSlamParams
    from app.engine.sim import simulate_office

    if args.threads:
        numba.set_num_threads(args.threads)
    walk = simulate_office(args.steps, args.seed).walkers[0].walk
    overrides = {k: json.loads(v) for k, v in (p.split("=", 1) for p in args.param)}
    params = FootSlamParams.from_dict({"n_particles": args.particles, **overrides})
    # warm-up: every kernel compiled / loaded from numba's cache (a walk back and forth revisits, so
    # it resamples too), then the measured run
    back_and_forth = np.tile([[0.7, 0.0]] * 6 + [[-0.7, 0.0]] * 6, (6, 1))
    warm = FootSlam(back_and_forth, FootSlamParams(n_particles=500, step_noise_sigma_m=0.1), seed=0)
    for _ in warm:
        pass
    assert len(warm.result().resample_steps) > 0
    warm._collect()  # the sweeps' kernels too (a short walk never fills a pool)
    warm._collect_poses()
    warm._grow_roots()
    if not args.no_tracemalloc:
        tracemalloc.start()
    t0 = time.perf_counter()
    fs = FootSlam(walk, params, seed=args.seed)
    step_s = []
    last = time.perf_counter()
    for _ in fs:
        now = time.perf_counter()
        step_s.append(now - last)
        last = now
    res = fs.result()
    total_s = time.perf_counter() - t0
    traced_peak = tracemalloc.get_traced_memory()[1] if not args.no_tracemalloc else None
    tracemalloc.stop()
    step_s = np.array(step_s)
    fifth = max(1, len(step_s) // 5)
    first, lastf = step_s[:fifth].mean(), step_s[-fifth:].mean()
    pstep = args.particles * args.steps / total_s
    maxrss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t = res.timings_s
    stats = fs.pool_stats()
    print(f"walk: {args.steps} steps, {walk.length_m:.0f} m; particles: {args.particles}; "
          f"numba threads: {numba.get_num_threads()} ({numba.threading_layer()})")  # fmt: skip
    print(f"total time: {total_s:.2f} s  ->  {pstep / 1e6:.2f} M particle-steps/s")
    print(f"per step: first fifth {first * 1e3:.2f} ms, last fifth {lastf * 1e3:.2f} ms, "
          f"ratio {lastf / first:.2f}")  # fmt: skip
    filt = t["step"] + t["resample"] + t["collect"]
    print(f"time split: step kernel {t['step']:.2f} s, resampling {t['resample']:.2f} s, "
          f"collection {t['collect']:.2f} s, entropy series + snapshots {t['metrics']:.2f} s "
          f"({100 * t['metrics'] / filt:.1f}% of the filter's {filt:.2f} s, stride "
          f"{params.stride_steps(args.steps)})")  # fmt: skip
    print(f"resamplings: {len(res.resample_steps)}; collections: {stats['collections']}; "
          f"leaves copied {stats['leaves_copied']}, nodes copied {stats['nodes_copied']}")  # fmt: skip
    print(f"pools: {stats['pool_bytes'] / 2**20:.0f} MiB ({stats['leaves_allocated']} leaves, "
          f"{stats['nodes_allocated']} nodes, {stats['poses_allocated']} poses)")  # fmt: skip
    mem = f"peak memory: ru_maxrss {maxrss_mib:.0f} MiB"
    if traced_peak is not None:
        mem += f", tracemalloc peak {traced_peak / 2**20:.0f} MiB"
    print(mem)
    return 0


if __name__ == "__main__":
    sys.exit(main())
