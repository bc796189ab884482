"""`feetslam simulate`: synthetic office walks (the INS's walk and the ground truth) for FootSLAM.

Files: ``--walk-out`` is the walk as the INS reports it (CSV ``t_s,dx_m,dy_m``, or JSON if the name
ends in .json). ``--truth-out`` is CSV ``step,x_m,y_m,heading_rad`` with one row per pose including
the start (step 0), expressed in the walker's own walk frame (origin at the start, heading 0 along
the INS's heading zero), so that a FootSLAM path of the walk compares with it directly. The start
pose of that frame in the building frame is printed, and written to ``--plan-out`` with the walls.
With ``--walkers N`` > 1 every file name gets the walker index before its extension (WALK_1.csv ...).
``--symmetric`` simulates the plain rectangular office without the features that break its symmetry
(north-corridor step, cross corridor, wing, irregular rooms), for comparison: there a walker's map
fits another's about as well rotated by 180 deg as in the true placement.

A progress bar on a terminal; at the end a summary (app/cli/report.py): per walker the start pose, the
walk's length, the drawn INS errors (stride scale factor, final heading error) and the dead-reckoning
error, the files written, wall time (``--json``: as JSON).
"""

from __future__ import annotations

import json
import math
import os

from app.cli import UsageError, report

MAX_WALKERS = 100


def add_parser(sub) -> None:
    from app.engine.sim import InsErrorModel

    d = InsErrorModel()
    p = sub.add_parser("simulate", help="simulate walks in a synthetic office with INS errors")
    p.add_argument("--steps", type=int, default=1400, help="strides per walker (default 1400, about 1.9 km)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--walkers", type=int, default=1, help="number of walkers (default 1)")
    p.add_argument("--walk-out", metavar="WALK.csv", help="the INS walk (CSV, or JSON for *.json)")
    p.add_argument("--truth-out", metavar="TRUTH.csv", help="ground truth poses in the walk frame (CSV)")
    p.add_argument("--plan-out", metavar="PLAN.json", help="floor plan walls, rooms and the start poses")
    p.add_argument(
        "--heading-rw-deg",
        type=float,
        default=math.degrees(d.heading_rw_sigma_rad),
        help="heading random walk per step, deg (default %(default).2g)",
    )
    p.add_argument(
        "--drift-deg-per-min",
        type=float,
        default=math.degrees(d.heading_drift_rad_per_s) * 60.0,
        help="constant heading drift, deg/min (default %(default).2g)",
    )
    p.add_argument(
        "--scale-sigma", type=float, default=d.scale_sigma, help="stride scale error sigma (%(default)s)"
    )
    p.add_argument(
        "--noise-m", type=float, default=d.step_noise_sigma_m, help="white step noise, m (%(default)s)"
    )
    p.add_argument("--perfect-ins", action="store_true", help="no INS errors (the walk is the truth)")
    p.add_argument(
        "--symmetric",
        action="store_true",
        help="the plain rectangular office without step, cross corridor, wing or irregular rooms",
    )
    report.add_output_options(p)
    p.set_defaults(func=run)


def indexed_path(path: str, index: int, n: int) -> str:
    """``WALK.csv`` for one walker; ``WALK_<index>.csv`` (1-based) when there are several."""
    if n == 1:
        return path
    root, ext = os.path.splitext(path)
    return f"{root}_{index}{ext}"


def _truth_csv(truth) -> str:
    rows = ["step,x_m,y_m,heading_rad"]
    rows += [f"{i},{x!r},{y!r},{h!r}" for i, (x, y, h) in enumerate(truth.poses.tolist())]
    return "\n".join(rows) + "\n"


def _write(path: str, text: str) -> None:
    try:
        with open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
    except OSError as exc:
        raise UsageError(f"{path}: cannot write: {exc.strerror or exc}") from None


def run(args) -> int:
    from app.engine.sim import SYMMETRIC_LAYOUT, InsErrorModel, simulate_office
    from app.engine.walk import MAX_STEPS

    if not 1 <= args.steps <= MAX_STEPS:
        raise UsageError(f"--steps must be between 1 and {MAX_STEPS:,}, not {args.steps}")
    if not 1 <= args.walkers <= MAX_WALKERS:
        raise UsageError(f"--walkers must be between 1 and {MAX_WALKERS}, not {args.walkers}")
    values = (args.heading_rw_deg, args.drift_deg_per_min, args.scale_sigma, args.noise_m)
    if (
        not all(math.isfinite(v) for v in values)
        or min(args.heading_rw_deg, args.scale_sigma, args.noise_m) < 0
    ):
        raise UsageError("INS error parameters must be finite, and the sigmas not negative")
    if args.scale_sigma > 0.2:
        raise UsageError(f"--scale-sigma {args.scale_sigma} is implausible; use at most 0.2")
    if args.perfect_ins:
        ins = InsErrorModel.perfect()
    else:
        ins = InsErrorModel(
            heading_rw_sigma_rad=math.radians(args.heading_rw_deg),
            heading_drift_rad_per_s=math.radians(args.drift_deg_per_min) / 60.0,
            scale_sigma=args.scale_sigma,
            step_noise_sigma_m=args.noise_m,
        )
    for path in (args.walk_out, args.truth_out, args.plan_out):
        folder = os.path.dirname(os.path.abspath(path)) if path else None
        if folder and not os.path.isdir(folder):
            raise UsageError(f"{path}: the folder {folder} does not exist")
    clock = report.Clock()
    with report.Bar(report.bar_wanted(args), 1 + args.walkers, "simulate") as bar:
        bar.update(0, f"{args.walkers} walker(s) x {args.steps:,} steps")
        try:
            layout = SYMMETRIC_LAYOUT if args.symmetric else None
            result = simulate_office(args.steps, args.seed, n_walkers=args.walkers, ins=ins, layout=layout)
        except ValueError as exc:  # the walk limits (e.g. a 3 m step from extreme noise settings)
            raise UsageError(" ".join(str(exc).split())) from None
        walkers, written = _write_walkers(args, result, lambda i: bar.update(1 + i, f"wrote walker {i}"))
        if args.plan_out:
            _write(args.plan_out, json.dumps(_plan_doc(args, result)) + "\n")
            written.append({"path": args.plan_out, "what": "floor plan"})
    doc = {
        "command": "simulate",
        "written": written,
        "seed": args.seed,
        "symmetric": bool(args.symmetric),
        "walkers": walkers,
        "wall_time_s": clock.seconds(),
    }
    report.emit(args, doc, summary_lines(doc))
    return 0


def _write_walkers(args, result, done) -> tuple[list[dict], list[dict]]:
    from app.engine.walk_files import walk_to_csv, walk_to_json_dict

    n = len(result.walkers)
    walkers, written = [], []
    for i, walker in enumerate(result.walkers, start=1):
        files = {}
        if args.walk_out:
            path = indexed_path(args.walk_out, i, n)
            if path.lower().endswith(".json"):
                _write(path, json.dumps(walk_to_json_dict(walker.walk)) + "\n")
            else:
                _write(path, walk_to_csv(walker.walk))
            written.append({"path": path, "what": f"walk of walker {i}"})
            files["walk_file"] = path
        if args.truth_out:
            path = indexed_path(args.truth_out, i, n)
            _write(path, _truth_csv(walker.truth_in_walk_frame()))
            written.append({"path": path, "what": f"ground truth of walker {i}"})
            files["truth_file"] = path
        x, y, h = walker.start_pose
        err = walker.dead_reckoning_errors_m()
        walkers.append(
            {
                "walker": i,
                "start_pose": {"x_m": x, "y_m": y, "heading_rad": h},
                "steps": walker.walk.n_steps,
                "length_m": float(walker.walk.length_m),
                # the odometry errors drawn for this walker (what `feetslam run` estimates)
                "ins_scale_factor": float(walker.scale_factor),
                "ins_heading_error_final_rad": float(walker.heading_error_rad[-1]),
                "dead_reckoning_error_mean_m": float(err.mean()),
                "dead_reckoning_error_final_m": float(err[-1]),
                **files,
            }
        )
        done(i)
    return walkers, written


def _plan_doc(args, result) -> dict:
    n = len(result.walkers)
    doc = result.floor_plan.to_json_dict()
    doc["walkers"] = [
        {
            "walker": i,
            "start_pose": dict(zip(("x_m", "y_m", "heading_rad"), w.start_pose, strict=True)),
            "walk_file": indexed_path(args.walk_out, i, n) if args.walk_out else None,
            "truth_file": indexed_path(args.truth_out, i, n) if args.truth_out else None,
        }
        for i, w in enumerate(result.walkers, start=1)
    ]
    doc["note"] = (
        "walls, corridors and rooms are in the building frame; each walker's walk and truth files are in "
        "its walk frame: building = start_pose applied to walk-frame coordinates"
    )
    return doc


def summary_lines(doc: dict) -> list[str]:
    lines = []
    for w in doc["walkers"]:
        p = w["start_pose"]
        lines.append(
            f"walker {w['walker']}: start pose x_m={p['x_m']:.3f} y_m={p['y_m']:.3f} "
            f"heading_rad={p['heading_rad']:.4f} (building frame); {w['steps']} steps, "
            f"{w['length_m']:.1f} m; "
            f"INS stride scale x {w['ins_scale_factor']:.4f}, final heading error "
            f"{math.degrees(w['ins_heading_error_final_rad']):+.1f} deg; dead-reckoning error mean "
            f"{w['dead_reckoning_error_mean_m']:.2f} m, final {w['dead_reckoning_error_final_m']:.2f} m"
        )
    lines += [report.written_line(doc["written"]), f"wall time: {doc['wall_time_s']:.1f} s"]
    return lines
