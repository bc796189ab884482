"""`feetslam imu`: raw foot-mounted IMU recording (CSV) -> FootSLAM walk (one row per stride).

Runs the SHOE zero-velocity detector, the ZUPT-aided error-state EKF and stride segmentation of
`app.engine.imu.zupt`; writes the walk (`t_s,dx_m,dy_m,dz_m`) and optionally the full-rate trajectory.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from app.cli import UsageError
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
    try:
        with open(args.recording, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise UsageError(f"cannot read {args.recording}: {exc.strerror}") from None
    try:
        rec = imu_io.parse_imu_csv(
            data,
            time_col=args.time_col,
            accel_cols=args.accel_cols,
            gyro_cols=args.gyro_cols,
            accel_units=args.accel_units,
            gyro_units=args.gyro_units,
            on_bad_time=args.on_bad_time,
            min_samples=max(imu_io.MIN_SAMPLES, params.window_samples),
        )
        steps, traj = zupt.process_recording(rec, params)
    except ValueError as exc:
        raise UsageError(f"{args.recording}: {exc}") from None
    if len(steps) == 0:
        raise UsageError(f"{args.recording}: no stride found (the foot never left a stance)")
    try:
        walk_text = zupt.walk_csv(steps)
    except WalkFormatError as exc:
        raise UsageError(
            f"{args.recording}: {exc} (a missed stance joins strides: try a higher --threshold)"
        ) from None
    _write(args.walk_out, walk_text)
    if args.trajectory_out:
        _write(args.trajectory_out, zupt.trajectory_csv(traj))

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
    length_m = float(np.hypot(steps.d_m[:, 0], steps.d_m[:, 1]).sum())
    print(
        f"{rec.n_samples} samples at {rec.sample_rate_hz:.1f} Hz over {rec.duration_s:.1f} s; "
        f"{len(steps)} strides, {length_m:.2f} m walked; wrote {args.walk_out}"
    )
    return 0
