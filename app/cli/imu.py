"""`feetslam imu`: raw foot-mounted IMU recording (CSV) -> FootSLAM walk (one row per stride).

Runs the SHOE zero-velocity detector, the ZUPT-aided error-state EKF and stride segmentation of
`app.engine.imu.zupt`; writes the walk (`t_s,dx_m,dy_m,dz_m`) and optionally the full-rate trajectory.
A progress bar of the stages on a terminal; at the end a summary (app/cli/report.py): files written,
samples, strides and distance, the estimated initial attitude, wall time (``--json``: as JSON).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from app.cli import UsageError, report
from app.cli import params as cli_params
from app.engine.imu import imu_io, zupt
from app.engine.walk import WalkFormatError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "imu",
        help="convert a raw foot-mounted IMU recording into a walk of strides",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "recording",
        metavar="RECORDING.csv",
        help="CSV with a header row: time (s), 3 accelerometer and 3 gyroscope axes",
    )
    p.add_argument(
        "--walk-out",
        required=True,
        metavar="WALK.csv",
        help="where to write the walk (t_s,dx_m,dy_m,dz_m, one row per stride)",
    )
    p.add_argument(
        "--trajectory-out",
        metavar="TRAJ.csv",
        help="also write the full-rate trajectory (t_s,x_m,y_m,z_m,...,zv)",
    )
    p.add_argument(
        "--accel-units", choices=["m/s^2", "g"], default="m/s^2", help="unit of the accelerometer columns"
    )
    p.add_argument(
        "--gyro-units", choices=["rad/s", "deg/s"], default="rad/s", help="unit of the gyroscope columns"
    )
    p.add_argument("--time-col", default=imu_io.DEFAULT_TIME_COL, help="time column (seconds)")
    p.add_argument(
        "--rate-hz",
        type=float,
        default=None,
        help="sample rate of a file without a time column, Hz (the samples are then taken as evenly "
        "spaced; a time column is not read)",
    )
    p.add_argument(
        "--accel-cols", default=",".join(imu_io.DEFAULT_ACCEL_COLS), help="accelerometer x,y,z column names"
    )
    p.add_argument(
        "--gyro-cols", default=",".join(imu_io.DEFAULT_GYRO_COLS), help="gyroscope x,y,z column names"
    )
    p.add_argument(
        "--on-bad-time",
        choices=["drop", "reject"],
        default="drop",
        help="what to do with rows whose time does not increase",
    )
    report.add_output_options(p)
    group = p.add_argument_group("ZUPT parameters (app/engine/imu/params.py)")
    p.set_defaults(param_options=cli_params.add_options(group, zupt.ZuptParams))
    p.set_defaults(func=run)


def _write(path: str, text: str) -> None:
    try:
        with open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror}") from None


def run(args: argparse.Namespace) -> int:
    params = cli_params.build(zupt.ZuptParams, args, args.param_options)
    clock = report.Clock()
    stages = ("reading", "parsing", *zupt.STAGES, "writing")
    with report.Bar(report.bar_wanted(args), len(stages), "IMU") as bar:
        rec, steps, traj, walk_text = _process(args, params, lambda i: bar.update(i, stages[i]))
        bar.update(len(stages) - 1, stages[-1])
        written = [{"path": args.walk_out, "what": "walk"}]
        _write(args.walk_out, walk_text)
        if args.trajectory_out:
            _write(args.trajectory_out, zupt.trajectory_csv(traj))
            written.append({"path": args.trajectory_out, "what": "trajectory"})
        bar.update(len(stages), "done")
    _warn(rec)
    doc = summary(rec, steps, traj, written, clock.seconds())
    report.emit(args, doc, summary_lines(doc))
    return 0


def _process(args, params, stage):
    stage(0)
    try:
        with open(args.recording, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise UsageError(f"cannot read {args.recording}: {exc.strerror}") from None
    stage(1)
    try:
        rec = imu_io.parse_imu_csv(
            data,
            time_col=args.time_col,
            rate_hz=args.rate_hz,
            accel_cols=args.accel_cols,
            gyro_cols=args.gyro_cols,
            accel_units=args.accel_units,
            gyro_units=args.gyro_units,
            on_bad_time=args.on_bad_time,
        )
        steps, traj = zupt.process_recording(rec, params, lambda i, _: stage(min(2 + i, 4)))
    except ValueError as exc:
        raise UsageError(f"{args.recording}: {exc}") from None
    if len(steps) == 0:
        raise UsageError(f"{args.recording}: no stride found (the foot never left a stance)")
    try:
        walk_text = zupt.walk_csv(steps)
    except WalkFormatError as exc:  # pragma: no cover - the gait check splits over-long strides
        raise UsageError(f"{args.recording}: {exc}") from None
    return rec, steps, traj, walk_text


def _warn(rec) -> None:
    if rec.dropped_lines:
        shown = ", ".join(map(str, rec.dropped_lines[:5]))
        more = " ..." if len(rec.dropped_lines) > 5 else ""
        print(
            f"warning: dropped {len(rec.dropped_lines)} row(s) whose time did not increase "
            f"(line {shown}{more})",
            file=sys.stderr,
        )
    for gap in rec.gaps[:5]:
        print(
            f"warning: {gap.duration_s:.3f} s gap in the timestamps before line {gap.line}", file=sys.stderr
        )
    if len(rec.gaps) > 5:
        print(f"warning: {len(rec.gaps) - 5} more gap(s)", file=sys.stderr)


def summary(rec, steps, traj, written: list[dict], wall_time_s: float) -> dict:
    """The recording, the strides found and the distance walked, the zero-velocity share, and what the
    filter estimated at the start: the sensor's roll and pitch from gravity (its yaw is 0 by definition)."""
    length_m = float(np.hypot(steps.d_m[:, 0], steps.d_m[:, 1]).sum())
    return {
        "command": "imu",
        "written": written,
        "samples": rec.n_samples,
        "sample_rate_hz": rec.sample_rate_hz,
        "duration_s": rec.duration_s,
        "dropped_rows": len(rec.dropped_lines),
        "gaps": len(rec.gaps),
        "strides": len(steps),
        "length_m": length_m,
        "climb_m": float(steps.d_m[:, 2].sum()),
        "flagged_strides": steps.flag_counts(),
        "noise": {
            "sigma_accel_mps2": traj.noise.sigma_accel_mps2,
            "sigma_gyro_radps": traj.noise.sigma_gyro_radps,
            "gravity_mps2": traj.noise.gravity_mps2,
            "estimated": traj.noise.estimated,
        },
        "zero_velocity_frac": float(np.mean(traj.zv)),
        "initial_roll_rad": float(traj.euler_rad[0, 0]),
        "initial_pitch_rad": float(traj.euler_rad[0, 1]),
        "wall_time_s": wall_time_s,
    }


def summary_lines(doc: dict) -> list[str]:
    return [
        report.written_line(doc["written"]),
        f"{doc['samples']} samples at {doc['sample_rate_hz']:.1f} Hz over {doc['duration_s']:.1f} s; "
        f"{doc['strides']} strides, {doc['length_m']:.2f} m walked, {doc['climb_m']:+.2f} m height change",
        f"zero velocity {100 * doc['zero_velocity_frac']:.1f} % of the samples; initial attitude roll "
        f"{math.degrees(doc['initial_roll_rad']):.2f} deg, "
        f"pitch {math.degrees(doc['initial_pitch_rad']):.2f} deg",
        _flag_line(doc["flagged_strides"]),
        _noise_line(doc["noise"]),
        f"wall time: {doc['wall_time_s']:.1f} s",
    ]


def _noise_line(noise: dict) -> str:
    return (
        f"sensor noise{' (estimated)' if noise['estimated'] else ''}: accelerometer "
        f"{noise['sigma_accel_mps2']:.3g} m/s^2, gyroscope {noise['sigma_gyro_radps']:.3g} rad/s, "
        f"gravity {noise['gravity_mps2']:.4f} m/s^2"
    )


def _flag_line(counts: dict[str, int]) -> str:
    if not any(counts.values()):
        return "gait check: every stride plausible"
    said = {
        "redetected": "with a re-detected stance",
        "split": "split at a velocity minimum",
        "long": "still long (kept)",
    }
    parts = [f"{n} {said[k]}" for k, n in counts.items() if n]
    return "gait check (walk column flag): " + ", ".join(parts)
