"""Benchmark of the ZUPT-aided INS (`app.engine.imu`) and its figures on the PyShoe Vicon trials.

Speed: one hour of synthetic 200 Hz foot-mounted IMU data (720,000 samples) through the SHOE
detector, the numba EKF kernel, the whole pipeline and the CSV parser; the JIT is warmed first and
the first (compiling or cache-loading) call is reported separately. Target: the filter under 10 s.

Accuracy (when ../shared/data/imu/pyshoe-vicon exists): per trial, the detector's agreement with
the dataset's `zv_shoe_opt` at `G_shoe_opt`, and PyShoe's 2-D ARMSE of the trajectory against
Vicon after aligning the start pose, with its ratio to the published `trial_error[0]`.

    .venv/bin/python bench/zupt_bench.py [--hours 1.0] [--repeats 3] [--no-vicon]
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import sys
import time
from pathlib import Path

import numpy as np

from app.engine.imu import ins, zupt
from app.engine.imu.imu_io import parse_imu_csv, recording_from_arrays
from app.engine.sim import imu_signal

VICON_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "imu" / "pyshoe-vicon"


def _best_of(fn, repeats: int) -> float:
    best_s = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best_s = min(best_s, time.perf_counter() - t0)
    return best_s


def speed(hours: float, repeats: int) -> None:
    rng = np.random.default_rng(2024)
    stride_s = 0.7 + 0.5
    t0 = time.perf_counter()
    w = imu_signal.simulate_walk_imu(rng, int(hours * 3600 / stride_s))
    gen_s = time.perf_counter() - t0
    n = w.t_s.size
    rec = recording_from_arrays(w.t_s, w.accel_mps2, w.gyro_radps)
    print(f"synthetic walk: {n:,} samples = {n / 200 / 3600:.3f} h at 200 Hz (generated in {gen_s:.2f} s)")

    small = imu_signal.simulate_walk_imu(np.random.default_rng(1), 2)
    t0 = time.perf_counter()
    zupt.process_recording(recording_from_arrays(small.t_s, small.accel_mps2, small.gyro_radps))
    first_s = time.perf_counter() - t0
    print(f"first call (JIT compile or numba cache load), 2 strides: {first_s:.3f} s")

    zv = zupt.detect_zero_velocity(rec.accel_mps2, rec.gyro_radps)
    roll, pitch = ins.initial_attitude_rad(rec.accel_mps2[:100].mean(axis=0))
    c0 = ins.rotation_from_euler(roll, pitch, 0.0)
    det_s = _best_of(lambda: zupt.detect_zero_velocity(rec.accel_mps2, rec.gyro_radps), repeats)
    ekf_s = _best_of(lambda: ins.run_ins(rec.t_s, rec.accel_mps2, rec.gyro_radps, zv, c0), repeats)
    all_s = _best_of(lambda: zupt.process_recording(rec), repeats)
    steps, traj = zupt.process_recording(rec)
    print(f"SHOE detector:          {det_s:7.3f} s  {n / det_s / 1e6:6.2f} M samples/s")
    print(
        f"EKF kernel (run_ins):   {ekf_s:7.3f} s  {n / ekf_s / 1e6:6.2f} M samples/s  "
        f"{ekf_s / n * 1e6:.3f} us/sample"
    )
    print(
        f"whole pipeline:         {all_s:7.3f} s  {n / all_s / 1e6:6.2f} M samples/s  "
        f"({len(steps):,} strides of {len(w.stride_d_m):,} simulated)"
    )
    yaw0 = np.arctan2(w.c_world_sensor[0, 1, 0], w.c_world_sensor[0, 0, 0])
    c, s = np.cos(-yaw0), np.sin(-yaw0)
    true_end = w.pos_m[-1] - w.pos_m[0]
    true_end = np.array([c * true_end[0] - s * true_end[1], s * true_end[0] + c * true_end[1], true_end[2]])
    dist_m = float(np.hypot(w.stride_d_m[:, 0], w.stride_d_m[:, 1]).sum())
    print(f"end-point error after {dist_m / 1000:.2f} km: {np.linalg.norm(traj.pos_m[-1] - true_end):.2f} m")

    buf = io.StringIO()
    np.savetxt(
        buf,
        np.column_stack((w.t_s, w.accel_mps2, w.gyro_radps)),
        fmt="%.6f",
        delimiter=",",
        header="t_s,ax,ay,az,gx,gy,gz",
        comments="",
    )
    text = buf.getvalue()
    parse_s = _best_of(lambda: parse_imu_csv(text), 1)
    print(f"CSV parse ({len(text) / 1e6:.0f} MB):     {parse_s:7.3f} s  {n / parse_s / 1e6:6.2f} M samples/s")


def vicon() -> None:
    from scipy.io import loadmat

    files = sorted(VICON_DIR.glob("*.mat"))
    if not files:
        print(f"(no PyShoe Vicon data at {VICON_DIR})")
        return
    print("\nPyShoe Vicon trials (ARMSE: PyShoe's 2-D metric, Vicon y flipped to right-handed)")
    print(
        f"{'trial':21s} {'agree':>7s} {'agree':>7s} {'ARMSE':>7s} {'mean':>7s} {'ratio':>6s} "
        f"{'ARMSE':>7s} {'ratio':>6s} {'pub':>6s} {'steps':>5s}"
    )
    print(
        f"{'':21s} {'block':>7s} {'slide':>7s} {'@Gopt':>7s} {'horiz':>7s} {'':>6s} "
        f"{'dflt':>7s} {'dflt':>6s} {'':>6s} {'':>5s}"
    )
    ratios, ratios_default = [], []
    for f in files:
        d = loadmat(f)
        imu = d["imu"]
        labels = d["zv_shoe_opt"].ravel().astype(bool)
        p = dataclasses.replace(
            zupt.ZuptParams(), **zupt.PYSHOE_VICON_DETECTOR, threshold=float(d["G_shoe_opt"].item())
        )
        agree_b = np.mean(zupt.detect_zero_velocity(imu[:, :3], imu[:, 3:], p) == labels)
        agree_s = np.mean(
            zupt.detect_zero_velocity(imu[:, :3], imu[:, 3:], p, detector_mode="sliding") == labels
        )
        rec = recording_from_arrays(d["ts"].ravel(), imu[:, :3], imu[:, 3:])
        published = float(d["trial_error"].ravel()[0])
        row = []
        for params in (p, zupt.ZuptParams()):
            steps, traj = zupt.process_recording(rec, params)
            est, ref = zupt.align_start_pose(traj.pos_m, d["gt"][traj.start_index :] * [1.0, -1.0, 1.0])
            horiz = float(np.mean(np.hypot(*(est[:, :2] - ref[:, :2]).T)))
            row.append((zupt.armse_m(est, ref), horiz, len(steps)))
        (e_opt, h_opt, n_steps), (e_def, _, _) = row
        ratios.append(e_opt / published)
        ratios_default.append(e_def / published)
        print(
            f"{f.stem:21s} {agree_b:7.4f} {agree_s:7.4f} {e_opt:7.4f} {h_opt:7.4f} "
            f"{e_opt / published:6.2f} {e_def:7.4f} {e_def / published:6.2f} {published:6.3f} "
            f"{n_steps:5d}"
        )
    print(
        f"ratio to published at G_shoe_opt: mean {np.mean(ratios):.2f}, "
        f"range {min(ratios):.2f}..{max(ratios):.2f}; with the default detector: mean "
        f"{np.mean(ratios_default):.2f}, range {min(ratios_default):.2f}.."
        f"{max(ratios_default):.2f}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0, help="length of the synthetic recording")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs (best is reported)")
    ap.add_argument("--no-vicon", action="store_true", help="skip the PyShoe Vicon table")
    args = ap.parse_args()
    speed(args.hours, args.repeats)
    if not args.no_vicon:
        vicon()
    return 0


if __name__ == "__main__":
    sys.exit(main())
