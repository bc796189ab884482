"""FootSLAM accuracy over INS error levels in generated buildings: the best path's raw and shape errors
against dead reckoning's, per level and seed (the measurement for "FootSLAM that calibrates itself").

Usage: ``python bench/footslam_calibration.py [--set validation|tuning] [--seeds 10] [--particles 10000]
[--levels rw0.1,rw0.3,...] [--json PATH|-] [--param key=value]``.

Levels (:data:`LEVELS`): heading random walk 0.1, 0.3, 0.5, 0.8 deg/step; constant heading drift 0.01
deg/step; stride scale error 5 %; each with the other errors at the defaults (0.3 deg/step, no drift,
2 %, 2 cm step noise), so "rw0.3" is also the drift-0 and the 2 % level. Seed i of the set walks in
the building family ``family_of(i)`` (the families in turn), 1,000-1,400 steps drawn from the seed, and
the scale error's sign drawn from it; one seed is the same building, route and error draws at every
level. FootSLAM runs with the default FootSlamParams (but ``--particles``), sequentially (numba
already uses both cores).

Errors are mean position errors over the walk, in the walk frame (the filter knows the start pose, so
truth is expressed in the frame the start pose defines, as in footslam_accuracy.py): "raw" as is,
"shape" after the least-squares rigid 2-D fit (rotation + translation, no scale) of the path to the
truth (app/engine/rigid_fit.py), which removes the one rotation a single walk cannot observe; "sim"
after the similarity fit (scale too), which also removes the stride scale error that no map observes
(a map scaled about the start explains the revisits as well); "floor" is the shape error of the
truth scaled by the walk's own stride scale error, the least shape error of any path that keeps the
measured scale (bench/RESULTS.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

#: level name -> the INS errors (deg/step, deg/step, fraction, m) that differ from the defaults
DEFAULT_INS = {
    "heading_rw_deg_per_step": 0.3,
    "drift_deg_per_step": 0.0,
    "scale_error_frac": 0.02,
    "step_noise_m": 0.02,
}
LEVELS = {
    "rw0.1": {"heading_rw_deg_per_step": 0.1},
    "rw0.3": {},
    "rw0.5": {"heading_rw_deg_per_step": 0.5},
    "rw0.8": {"heading_rw_deg_per_step": 0.8},
    "drift0.01": {"drift_deg_per_step": 0.01},
    "scale0.05": {"scale_error_frac": 0.05},
}


def run_seed(level: dict, seed: int, params) -> dict:
    """Simulate one seed at one level, run FootSLAM and measure its path and dead reckoning's."""
    import numpy as np

    from app.engine.footslam import run_footslam
    from app.engine.rigid_fit import rigid_fit_2d
    from app.engine.sim import WalkerIns, simulate_building
    from app.engine.sim.buildings import family_of

    rng = np.random.default_rng([seed, 7])
    n_steps = int(rng.integers(1000, 1401))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    e = {**DEFAULT_INS, **level}
    ins = WalkerIns(math.radians(e["heading_rw_deg_per_step"]), math.radians(e["drift_deg_per_step"]),
                    sign * e["scale_error_frac"], e["step_noise_m"])  # fmt: skip
    kind = family_of(seed)
    sim = simulate_building(kind, seed, n_steps, ins)
    truth = sim.truth_in_walk_frame().positions_m()
    t0 = time.perf_counter()
    res = run_footslam(sim.walk, params, seed=seed)
    wall_s = time.perf_counter() - t0
    best, dr = res.best_path[:, :2], sim.walk.positions_m()
    raw = float(np.hypot(*(best - truth).T).mean())
    dr_raw = float(np.hypot(*(dr - truth).T).mean())
    shape = rigid_fit_2d(best, truth).mean_error_m
    dr_shape = rigid_fit_2d(dr, truth).mean_error_m
    sim_fit = rigid_fit_2d(best, truth, scale=True)
    floor = rigid_fit_2d(truth * (1.0 + ins.scale_error_frac), truth).mean_error_m
    return {
        "seed": seed,
        "kind": kind,
        "steps": n_steps,
        "walked_m": round(float(sim.walk.length_m), 1),
        "scale_error_frac": ins.scale_error_frac,
        "raw_m": raw,
        "shape_m": shape,
        "dr_raw_m": dr_raw,
        "dr_shape_m": dr_shape,
        "sim_m": sim_fit.mean_error_m,
        "dr_sim_m": rigid_fit_2d(dr, truth, scale=True).mean_error_m,
        "scale_floor_m": floor,
        "path_scale_to_truth": 1.0 / sim_fit.scale,
        "raw_ratio": raw / dr_raw,
        "shape_ratio": shape / dr_shape,
        "wall_s": wall_s,
    }


def summarise(rows: list[dict]) -> dict:
    """Mean shape error, the worst seed, dead reckoning's means and the ratios of the means."""
    n = len(rows)
    keys = ("raw_m", "shape_m", "dr_raw_m", "dr_shape_m", "sim_m", "dr_sim_m", "scale_floor_m", "wall_s")
    mean = {k: sum(r[k] for r in rows) / n for k in keys}
    worst = max(rows, key=lambda r: r["shape_m"])
    return {
        "seeds": n,
        "mean_shape_m": mean["shape_m"],
        "max_shape_m": worst["shape_m"],
        "max_seed": worst["seed"],
        "max_kind": worst["kind"],
        "mean_dr_shape_m": mean["dr_shape_m"],
        "shape_ratio_to_dr": mean["shape_m"] / mean["dr_shape_m"],
        "mean_raw_m": mean["raw_m"],
        "mean_dr_raw_m": mean["dr_raw_m"],
        "raw_ratio_to_dr": mean["raw_m"] / mean["dr_raw_m"],
        "mean_sim_m": mean["sim_m"],
        "max_sim_m": max(r["sim_m"] for r in rows),
        "sim_ratio_to_dr": mean["sim_m"] / mean["dr_sim_m"],
        "mean_scale_floor_m": mean["scale_floor_m"],
        "mean_wall_s": mean["wall_s"],
    }


def _warm_up(params) -> None:
    """Compile the filter's numba kernels on a short walk, so that no seed's wall time includes it."""
    import dataclasses

    from app.engine.footslam import run_footslam
    from app.engine.sim import simulate_building

    run_footslam(simulate_building("loop", 0, 60).walk, dataclasses.replace(params, n_particles=256), seed=0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=("validation", "tuning"), default="validation")
    ap.add_argument("--seeds", type=int, default=10, help="the first N seeds of the set")
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--levels", default=",".join(LEVELS), help=f"comma-separated, of {', '.join(LEVELS)}")
    ap.add_argument("--json", default=None, help="write the summary and rows as JSON to PATH (- : stdout)")
    ap.add_argument("--param", action="append", default=[], help="FootSlamParams key=value (JSON value)")
    args = ap.parse_args()

    from app.engine.footslam import FootSlamParams
    from app.engine.sim import TUNING_SEEDS, VALIDATION_SEEDS

    levels = args.levels.split(",")
    unknown = [lv for lv in levels if lv not in LEVELS]
    if unknown:
        ap.error(f"unknown levels {unknown}; known: {', '.join(LEVELS)}")
    seeds = (VALIDATION_SEEDS if args.set == "validation" else TUNING_SEEDS)[: args.seeds]
    overrides = {k: json.loads(v) for k, v in (p.split("=", 1) for p in args.param)}
    params = FootSlamParams.from_dict({"n_particles": args.particles, **overrides})
    out = sys.stderr if args.json == "-" else sys.stdout
    _warm_up(params)
    print(f"set {args.set}, seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}), {args.particles} particles",
          file=out)  # fmt: skip
    cols = (
        "level",
        "seed",
        "kind",
        "steps",
        "raw m",
        "shape m",
        "DR raw",
        "DR shp",
        "raw/DR",
        "shp/DR",
        "sim m",
        "DR sim",
        "floor",
        "wall s",
    )
    print(" ".join(f"{c:>7}" for c in cols), file=out, flush=True)
    doc: dict = {"set": args.set, "particles": args.particles, "params": overrides, "levels": {}}
    for name in levels:
        rows = []
        for seed in seeds:
            r = run_seed(LEVELS[name], seed, params)
            rows.append(r)
            nums = [r[k] for k in ("raw_m", "shape_m", "dr_raw_m", "dr_shape_m", "raw_ratio", "shape_ratio",
                                   "sim_m", "dr_sim_m", "scale_floor_m")]  # fmt: skip
            line = [f"{name:>7}", f"{seed:>7}", f"{r['kind']:>7}", f"{r['steps']:>7}"]
            line += [f"{v:7.2f}" for v in nums] + [f"{r['wall_s']:7.1f}"]
            print(" ".join(line), file=out, flush=True)
        s = summarise(rows)
        print(f"{name} summary: mean shape {s['mean_shape_m']:.2f} m, max {s['max_shape_m']:.2f} m "
              f"(seed {s['max_seed']}, {s['max_kind']}), DR shape {s['mean_dr_shape_m']:.2f} m, "
              f"ratio to DR {s['shape_ratio_to_dr']:.2f}; mean raw {s['mean_raw_m']:.2f} m, "
              f"DR raw {s['mean_dr_raw_m']:.2f} m, ratio {s['raw_ratio_to_dr']:.2f}; "
              f"sim {s['mean_sim_m']:.2f} m (max {s['max_sim_m']:.2f}), ratio {s['sim_ratio_to_dr']:.2f}; "
              f"scale floor {s['mean_scale_floor_m']:.2f} m; "
              f"{s['mean_wall_s']:.1f} s per seed", file=out, flush=True)  # fmt: skip
        doc["levels"][name] = {"ins": {**DEFAULT_INS, **LEVELS[name]}, "summary": s, "rows": rows}
    if args.json == "-":
        json.dump(doc, sys.stdout, indent=1)
        print()
    elif args.json:
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
