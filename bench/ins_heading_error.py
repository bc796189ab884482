"""Heading error of our ZUPT-aided INS against Vicon on the PyShoe trials, next to the simulator's model.

    .venv/bin/python bench/ins_heading_error.py [--data ../shared/data/imu/pyshoe-vicon]

For each trial: the strides (stance end to stance end) of our INS and the Vicon foot positions at the
same samples; each stride's heading error is the angle from the Vicon stride to ours. The change of
heading error over the trial is the mean error of the last 3 strides minus that of the first 3 (the
start heading is what an INS cannot know). Beside it, the simulator's default model
(:class:`app.engine.sim.InsErrorModel`: a random walk per stride plus a drift per second) gives
the rms change over the same strides and seconds, sqrt(n sigma^2 + (drift t)^2). This is what the
start heading of a walk can be recovered from: the map only fixes headings after tens of metres.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np
from scipy.io import loadmat

from app.engine.imu import zupt
from app.engine.imu.imu_io import recording_from_arrays
from app.engine.sim import InsErrorModel

DEFAULT_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "imu" / "pyshoe-vicon"


def stride_heading_errors_deg(trial) -> tuple[np.ndarray, np.ndarray]:
    """(stride end times s, heading error deg) of the strides of at least 0.5 m, unwrapped."""
    imu = trial["imu"]
    params = dataclasses.replace(
        zupt.ZuptParams(), **zupt.PYSHOE_VICON_DETECTOR, threshold=float(trial["G_shoe_opt"].item())
    )
    recording = recording_from_arrays(trial["ts"].ravel(), imu[:, :3], imu[:, 3:])
    steps, traj = zupt.process_recording(recording, params)
    # Vicon is left-handed against the IMU axes (tests/engine/test_zupt.py): flip y
    ref = trial["gt"][traj.start_index :] * [1.0, -1.0, 1.0]
    ends = np.array([b - 1 for _, b in steps.stance_intervals])
    ours, truth = np.diff(traj.pos_m[ends, :2], axis=0), np.diff(ref[ends, :2], axis=0)
    keep = np.hypot(truth[:, 0], truth[:, 1]) >= 0.5
    ratio = (ours[:, 0] + 1j * ours[:, 1]) / (truth[:, 0] + 1j * truth[:, 1])
    return traj.t_s[ends[1:]][keep], np.degrees(np.unwrap(np.angle(ratio[keep])))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DIR)
    args = ap.parse_args()
    ins = InsErrorModel()
    sigma_deg = math.degrees(ins.heading_rw_sigma_rad)
    drift_deg_s = math.degrees(ins.heading_drift_rad_per_s)
    print(f"simulator: {sigma_deg:.2f} deg per stride random walk, {drift_deg_s * 60:.1f} deg/min drift")
    print("trial | strides | seconds | change of heading error | simulator's rms change over the same")
    real, model = [], []
    for path in sorted(args.data.glob("*.mat")):
        t_s, err = stride_heading_errors_deg(loadmat(path))
        if len(err) < 8:
            print(f"{path.stem} | {len(err)} strides of 0.5 m or more: too few, skipped")
            continue
        change = float(err[-3:].mean() - err[:3].mean())
        n, secs = len(err) - 3, float(t_s[-2] - t_s[1])  # between the two 3-stride means' centres
        rms = math.sqrt(n * sigma_deg**2 + (drift_deg_s * secs) ** 2)
        real.append(change)
        model.append(rms)
        print(f"{path.stem} | {len(err)} | {t_s[-1] - t_s[0]:.0f} | {change:+.2f} deg | {rms:.2f} deg")
    if real:
        print(
            f"rms over {len(real)} trials: ours {math.sqrt(np.mean(np.square(real))):.2f} deg, "
            f"simulator {math.sqrt(np.mean(np.square(model))):.2f} deg"
        )


if __name__ == "__main__":
    main()
