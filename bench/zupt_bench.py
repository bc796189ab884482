"""Benchmark of the ZUPT-aided INS (`app.engine.imu`) and its figures on the PyShoe Vicon trials.

Speed: one hour of synthetic 200 Hz foot-mounted IMU data (720,000 samples) through the SHOE
detector, the numba EKF kernel, the whole pipeline and the CSV parser; the JIT is warmed first and
the first (compiling or cache-loading) call is reported separately. Target: the filter under 10 s.

Accuracy (when ../shared/data/imu/pyshoe-vicon exists): all 20 trials with the default settings at
200 Hz and decimated to 100 and 50 Hz (every n-th sample, and block means), PyShoe's 2-D ARMSE of
the trajectory against Vicon after aligning the start pose as a ratio to the published
`trial_error[0]`, split into the tuning (even) and validation (odd) trials; and, as the bound a
detector cannot beat, the same EKF on PyShoe's own optimal labels.

    .venv/bin/python bench/zupt_bench.py [--hours 1.0] [--repeats 3] [--no-vicon]
"""

from __future__ import annotations

import argparse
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


RUNNING = {
    "2017-12-15-18-03-05",
    "2017-11-27-11-13-41",
    "2017-11-27-11-18-11",
    "2017-11-27-11-11-53",
    "2017-11-27-11-22-22",
    "2017-12-15-18-02-28",
    "2017-11-27-11-25-12",
}
#: (label, decimation factor, block mean): every 2nd / 4th sample as the data README says, or the
#: mean of each block (what a sensor with its own anti-alias filter records at the lower rate)
RATES = (("200", 1, False), ("100", 2, False), ("100avg", 2, True), ("50", 4, False), ("50avg", 4, True))


def _decimate(d, factor: int, average: bool):
    ts, imu, gt = d["ts"].ravel(), d["imu"], d["gt"] * [1.0, -1.0, 1.0]  # Vicon y flipped: right-handed
    if not average:
        return ts[::factor], imu[::factor], gt[::factor]
    n = ts.size // factor * factor
    return tuple(
        x[:n].reshape(n // factor, factor, -1).mean(axis=1).squeeze() for x in (ts[:, None], imu, gt)
    )


def _armse(ts, imu, gt, params=None, labels=None) -> tuple[float, int, int]:
    rec = recording_from_arrays(ts, imu[:, :3], imu[:, 3:])
    if labels is None:
        steps, traj = zupt.process_recording(rec, params)
        pos, start, n_steps, flagged = (
            traj.pos_m,
            traj.start_index,
            len(steps),
            int(np.count_nonzero(steps.flag)),
        )
    else:  # the given zero-velocity labels, our EKF (with its smoother)
        start, stop = zupt.first_static_interval(labels, 3)
        roll, pitch = ins.initial_attitude_rad(imu[start:stop, :3].mean(axis=0))
        c0 = ins.rotation_from_euler(roll, pitch, 0.0)
        pos, *_ = ins.run_ins(ts[start:], imu[start:, :3], imu[start:, 3:], labels[start:], c0, params)
        n_steps = flagged = 0
    est, ref = zupt.align_start_pose(pos, gt[start:])
    return zupt.armse_m(est, ref), n_steps, flagged


def vicon() -> None:
    from scipy.io import loadmat

    files = sorted(VICON_DIR.glob("*.mat"))
    if not files:
        print(f"(no PyShoe Vicon data at {VICON_DIR})")
        return
    print(
        "\nPyShoe Vicon trials, default settings: ratio of our 2-D ARMSE (PyShoe's metric) to the "
        "published SHOE error; tuning set = even rows, validation = odd rows; (strides, flagged)"
    )
    print(f"{'#':>2s} {'trial':21s} {'kind':4s} {'pub m':>6s} " + " ".join(f"{r[0]:>13s}" for r in RATES))
    table: dict[str, list[float]] = {r[0]: [] for r in RATES}
    pyshoe_labels: dict[str, list[float]] = {"200": [], "100": []}
    for i, f in enumerate(files):
        d = loadmat(f)
        published = float(d["trial_error"].ravel()[0])
        kind = "run" if f.stem in RUNNING else ("slow" if f.stem.startswith("2018") else "walk")
        cells = []
        for label, factor, average in RATES:
            err, n_steps, flagged = _armse(*_decimate(d, factor, average))
            table[label].append(err / published)
            cells.append(f"{err / published:5.2f} ({n_steps:2d},{flagged:2d})")
        labels = d["zv_shoe_opt"].ravel().astype(bool)
        for label, factor in (("200", 1), ("100", 2)):
            ts, imu, gt = _decimate(d, factor, False)
            pyshoe_labels[label].append(_armse(ts, imu, gt, labels=labels[::factor])[0] / published)
        print(f"{i:2d} {f.stem:21s} {kind:4s} {published:6.3f} " + " ".join(cells))
    for label, ratios in table.items():
        r = np.asarray(ratios)
        running = [x for x, f in zip(r, files, strict=True) if f.stem in RUNNING]
        print(
            f"{label:>7s} Hz: mean {r.mean():.3f} (tuning {r[0::2].mean():.3f}, validation "
            f"{r[1::2].mean():.3f}), max {r.max():.2f}, running max {max(running):.2f}"
        )
    for label, ratios in pyshoe_labels.items():
        print(f"PyShoe's own optimal labels zv_shoe_opt in our EKF at {label} Hz: mean {np.mean(ratios):.3f}")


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
