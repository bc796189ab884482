"""FootSLAM accuracy on simulated office walks: best-path mean position error against dead reckoning.

Usage: ``python bench/footslam_accuracy.py [--particles 10000] [--steps 1400] [--seeds 1,2,3,4,5]``
(each ``--param key=value`` overrides a FootSlamParams default). Errors are in the walk frame: the
simulator's truth transformed into the walker's own frame; the filter starts at the known start
pose, so no alignment is done (as in the paper). "in plan" is the share of the accumulated map's
counts whose hexagon centre lies in a corridor or room of the floor plan.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--steps", type=int, default=1400)
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--param", action="append", default=[], help="key=value (JSON value)")
    args = ap.parse_args()

    import numpy as np

    from app.engine import hexgrid
    from app.engine.footslam import FootSlamParams, run_footslam
    from app.engine.sim import simulate_office

    overrides = {k: json.loads(v) for k, v in (p.split("=", 1) for p in args.param)}
    params = FootSlamParams.from_dict({"n_particles": args.particles, **overrides})
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        sim = simulate_office(args.steps, seed)
        walker = sim.walkers[0]
        truth = walker.truth_in_walk_frame().positions_m()
        t0 = time.perf_counter()
        res = run_footslam(walker.walk, params, seed=seed)
        dt = time.perf_counter() - t0
        best = float(np.hypot(*(res.best_path[:, :2] - truth).T).mean())
        mean = float(np.hypot(*(res.mean_path[:, :2] - truth).T).mean())
        dr = float(walker.dead_reckoning_errors_m().mean())
        x0, y0, h0 = walker.start_pose
        acc = res.accumulated_map
        cx, cy = hexgrid.hex_to_point(acc.qr[:, 0], acc.qr[:, 1], acc.hex_radius_m)
        bx = x0 + math.cos(h0) * cx - math.sin(h0) * cy
        by = y0 + math.sin(h0) * cx + math.cos(h0) * cy
        mass = acc.counts.sum(axis=1)
        inside = float((sim.floor_plan.contains(bx, by) * mass).sum() / mass.sum())
        rot_deg, resid = _rotation_about_start(res.best_path[:, :2], truth)
        _, dr_resid = _rotation_about_start(walker.walk.positions_m(), truth)
        rows.append((best, dr, resid, dr_resid))
        print(f"seed {seed}: best path {best:.2f} m, weighted mean path {mean:.2f} m, dead reckoning "
              f"{dr:.2f} m, ratio {best / dr:.2f}, map in plan {100 * inside:.1f}%; best path rotated "
              f"{rot_deg:+.2f} deg about the start, {resid:.2f} m without that rotation (dead reckoning "
              f"{dr_resid:.2f} m); "
              f"{walker.walk.length_m:.0f} m walked, {dt:.1f} s", flush=True)  # fmt: skip
    best = np.array(rows)
    ok = (best[:, 0] < 1.5) & (best[:, 0] <= best[:, 1] / 3)
    m_best, m_dr = best[:, 0].mean(), best[:, 1].mean()
    print(f"mean over seeds: best path {m_best:.2f} m, dead reckoning {m_dr:.2f} m, "
          f"ratio {m_best / m_dr:.2f} "
          f"({'meets' if m_best < 1.5 and m_best <= m_dr / 3 else 'misses'} < 1.5 m and <= 1/3); "
          f"{int(ok.sum())}/{len(ok)} seeds each under 1.5 m and <= 1/3 of dead reckoning")  # fmt: skip
    ok = (best[:, 2] < 1.5) & (best[:, 2] <= best[:, 3] / 3)
    print(f"with each path turned about the start to fit (trajectory error up to the rotation one walk "
          f"cannot observe): best path {best[:, 2].mean():.2f} m, dead reckoning {best[:, 3].mean():.2f} m; "
          f"{int(ok.sum())}/{len(ok)} seeds each under 1.5 m and <= 1/3 of dead reckoning")  # fmt: skip
    return 0


def _rotation_about_start(path_xy, truth_xy):
    """The rotation about the start that best fits the path to the truth (least squares), in degrees,
    and the mean error left after it: the share of the error that is one rigid turn of the whole map,
    which a single walk cannot observe (its early heading error before the first revisit)."""
    import numpy as np

    zp = (path_xy[:, 0] - path_xy[0, 0]) + 1j * (path_xy[:, 1] - path_xy[0, 1])
    zt = (truth_xy[:, 0] - truth_xy[0, 0]) + 1j * (truth_xy[:, 1] - truth_xy[0, 1])
    turn = np.angle(np.vdot(zt, zp))
    return float(np.degrees(turn)), float(np.abs(zp - np.exp(1j * turn) * zt).mean())


if __name__ == "__main__":
    sys.exit(main())
