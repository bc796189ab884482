"""Raw foot-mounted IMU -> steps: SHOE zero-velocity detection, the ZUPT-aided INS and stride
segmentation, producing the FootSLAM walk format (`t_s,dx_m,dy_m,dz_m`).

The paper (Sec. 5.1.1) pre-processes its IMU logs with a ZUPT-aided Kalman filter and feeds the
steps to FootSLAM; this module does the same so that a raw sensor recording can be uploaded.

Frames: the sensor ("body") frame is the IMU's; the navigation frame is local-level, right-handed,
x and y horizontal, z up, origin at the first sample of the initial static interval and heading 0
equal to the sensor's initial yaw (its x axis projected onto the horizontal plane).

Entry points: `process_recording` (recording -> (steps, trajectory)), built from
`shoe_statistic` / `detect_zero_velocity`, `ins.initial_attitude_rad`, `ins.run_ins` and
`segment_strides`; `walk_csv` / `trajectory_csv` write the outputs. Parsing lives in
`app.engine.imu.imu_io`, the settings in `app.engine.imu.params`.
"""

from __future__ import annotations

import dataclasses
import io
import math
from dataclasses import dataclass, field

import numpy as np

from app.engine.cancel import CancelCheck, check
from app.engine.imu.imu_io import STANDARD_GRAVITY_MPS2, ImuFormatError, ImuRecording
from app.engine.imu.ins import initial_attitude_rad, rotation_from_euler, run_ins
from app.engine.imu.params import PYSHOE_VICON_DETECTOR, ZuptParams
from app.engine.walk import Walk
from app.engine.walk_files import walk_to_csv

__all__ = [
    "PYSHOE_VICON_DETECTOR",
    "NoStaticIntervalError",
    "Steps",
    "Trajectory",
    "ZuptParams",
    "align_start_pose",
    "armse_m",
    "detect_zero_velocity",
    "first_static_interval",
    "process_recording",
    "segment_strides",
    "shoe_statistic",
    "stance_intervals",
    "steps_to_walk",
    "trajectory_csv",
    "walk_csv",
]


class NoStaticIntervalError(ImuFormatError):
    """The recording never holds still long enough to initialise roll and pitch from gravity."""


@dataclass
class Trajectory:
    """Full-rate INS output from the initial static interval on (sample `start_index` onwards)."""

    t_s: np.ndarray  # (M,)
    pos_m: np.ndarray  # (M, 3) navigation frame, z up
    vel_mps: np.ndarray  # (M, 3)
    euler_rad: np.ndarray  # (M, 3) roll, pitch, yaw (Z-Y-X) of the sensor in the navigation frame
    zv: np.ndarray  # (M,) bool, the detector's zero-velocity decision used for the ZUPTs
    start_index: int = 0  # index into the recording of the trajectory's first sample


@dataclass
class Steps:
    """One row per stride (stance to stance) in the navigation frame; `t_s` at the stride's end."""

    t_s: np.ndarray  # (K,) time of the heel strike that ends the stride
    d_m: np.ndarray  # (K, 3) displacement of the foot between consecutive stance ends
    stance_intervals: list[tuple[int, int]] = field(default_factory=list)  # trajectory indices

    def __len__(self) -> int:
        return int(self.t_s.size)


# --------------------------------------------------------------------------------------------
# Zero-velocity detection
# --------------------------------------------------------------------------------------------


def _shoe_windows(
    accel_w: np.ndarray, gyro_w: np.ndarray, gravity_mps2: float, sa2: float, sw2: float
) -> np.ndarray:
    """SHOE statistic of each window, for windows given as (n_windows, W, 3) arrays."""
    mean_a = accel_w.mean(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):  # a zero mean gives NaN: "moving"
        unit = mean_a / np.linalg.norm(mean_a, axis=2, keepdims=True)
    acc_term = np.sum((accel_w - gravity_mps2 * unit) ** 2, axis=(1, 2)) / sa2
    gyr_term = np.sum(gyro_w**2, axis=(1, 2)) / sw2
    return (acc_term + gyr_term) / accel_w.shape[1]


def shoe_statistic(
    accel_mps2: np.ndarray,
    gyro_radps: np.ndarray,
    *,
    window_samples: int = 5,
    sigma_accel_mps2: float = 0.01,
    sigma_gyro_radps: float = math.radians(0.1),
    gravity_mps2: float = STANDARD_GRAVITY_MPS2,
    mode: str = "sliding",
) -> np.ndarray:
    """The SHOE / GLRT zero-velocity statistic of Skog et al. (2010) for every sample.

    "sliding": the window of W samples centred on each sample (clipped at the ends).
    "block": PyShoe's convention, non-overlapping windows [kW, kW+W) each giving one value to its
    samples; the samples after the last full window get 0 (as in PyShoe, i.e. "at rest").
    """
    acc = np.asarray(accel_mps2, dtype=np.float64)
    gyr = np.asarray(gyro_radps, dtype=np.float64)
    n, w = acc.shape[0], int(window_samples)
    if w < 1 or n < w:
        raise ValueError(f"need at least window_samples={w} samples, got {n}")
    sa2, sw2 = sigma_accel_mps2**2, sigma_gyro_radps**2
    if mode == "block":
        n_win = n // w
        t = _shoe_windows(
            acc[: n_win * w].reshape(n_win, w, 3),
            gyr[: n_win * w].reshape(n_win, w, 3),
            gravity_mps2,
            sa2,
            sw2,
        )
        out = np.zeros(n)
        out[: n_win * w] = np.repeat(t, w)
        return out
    if mode != "sliding":
        raise ValueError(f"mode must be 'sliding' or 'block', got {mode!r}")
    view_a = np.lib.stride_tricks.sliding_window_view(acc, w, axis=0).transpose(0, 2, 1)
    view_g = np.lib.stride_tricks.sliding_window_view(gyr, w, axis=0).transpose(0, 2, 1)
    t = _shoe_windows(view_a, view_g, gravity_mps2, sa2, sw2)  # window [j, j+w) -> sample j+w//2
    first = w // 2
    idx = np.clip(np.arange(n) - first, 0, t.size - 1)
    return t[idx]


def detect_zero_velocity(
    accel_mps2: np.ndarray, gyro_radps: np.ndarray, params: ZuptParams | None = None, **overrides
) -> np.ndarray:
    """Boolean zero-velocity decision per sample: SHOE statistic below the threshold."""
    p = dataclasses.replace(params or ZuptParams(), **overrides)
    t = shoe_statistic(
        accel_mps2,
        gyro_radps,
        window_samples=p.window_samples,
        sigma_accel_mps2=p.sigma_accel_mps2,
        sigma_gyro_radps=p.sigma_gyro_radps,
        gravity_mps2=p.detector_gravity_mps2,
        mode=p.detector_mode,
    )
    return t < p.threshold


def _runs(mask: np.ndarray) -> np.ndarray:
    """(start, stop) pairs of the runs of True in a boolean array, stop exclusive."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(m[1:] != m[:-1])
    return edges.reshape(-1, 2)


def first_static_interval(zv: np.ndarray, min_samples: int) -> tuple[int, int]:
    """The first run of at least `min_samples` zero-velocity samples, as (start, stop)."""
    runs = _runs(zv)
    long = runs[(runs[:, 1] - runs[:, 0]) >= min_samples]
    if long.size == 0:
        raise NoStaticIntervalError(
            f"no static interval of at least {min_samples} samples: the foot must rest at the "
            "start of the recording (or the detector threshold is too low)"
        )
    return int(long[0, 0]), int(long[0, 1])


# --------------------------------------------------------------------------------------------
# Stride segmentation and the whole pipeline
# --------------------------------------------------------------------------------------------


def stance_intervals(zv: np.ndarray, min_swing_samples: int) -> np.ndarray:
    """Stance runs (start, stop) after closing breaks shorter than `min_swing_samples`."""
    runs = _runs(zv)
    if runs.shape[0] < 2 or min_swing_samples <= 0:
        return runs
    breaks = runs[1:, 0] - runs[:-1, 1]
    keep_start = np.concatenate(([True], breaks >= min_swing_samples))
    keep_stop = np.concatenate((breaks >= min_swing_samples, [True]))
    return np.stack((runs[keep_start, 0], runs[keep_stop, 1]), axis=1)


def segment_strides(
    t_s: np.ndarray, pos_m: np.ndarray, zv: np.ndarray, params: ZuptParams | None = None
) -> Steps:
    """One step per stance-to-stance interval: the foot's displacement between stance ends.

    The stride from stance i to stance i+1 is pos[end of stance i+1] - pos[end of stance i] (the
    ZUPT-settled positions) and is stamped with the heel strike, the first sample of stance i+1.
    Strides shorter than `min_stride_m` are carried into the next stride, so the sum of the
    steps is unchanged and equals the displacement from the first to the last stance end.
    """
    p = params or ZuptParams()
    t_s = np.asarray(t_s, dtype=np.float64)
    period_s = float(np.median(np.diff(t_s))) if t_s.size > 1 else 1.0
    stances = stance_intervals(zv, int(round(p.min_swing_s / period_s)))
    if stances.shape[0] < 2:
        return Steps(np.zeros(0), np.zeros((0, 3)), [(int(s[0]), int(s[1])) for s in stances])
    anchors = pos_m[stances[:, 1] - 1]
    d_m = np.diff(anchors, axis=0)
    t_end = t_s[stances[1:, 0]]
    keep_t: list[float] = []
    keep_d: list[np.ndarray] = []
    carry = np.zeros(3)
    for t, d in zip(t_end, d_m, strict=True):
        carry = carry + d
        if np.linalg.norm(carry) >= p.min_stride_m:
            keep_t.append(float(t))
            keep_d.append(carry)
            carry = np.zeros(3)
    if np.any(carry != 0.0):  # a short last stride: fold it into the previous one, or keep it
        if keep_d:
            keep_d[-1] = keep_d[-1] + carry
        else:
            keep_t.append(float(t_end[-1]))
            keep_d.append(carry)
    return Steps(
        np.asarray(keep_t), np.asarray(keep_d).reshape(-1, 3), [(int(s[0]), int(s[1])) for s in stances]
    )


def _check_units(recording: ImuRecording) -> None:
    """Catch the usual unit mistakes (g read as m/s^2, deg/s read as rad/s) before filtering.

    A walking foot's median |specific force| is close to 1 g; its angular rate stays below about
    35 rad/s (2000 deg/s, the usual gyro range), so a 99th percentile above 40 means deg/s.
    """
    acc_norm = float(np.median(np.linalg.norm(recording.accel_mps2, axis=1)))
    if not 0.5 * STANDARD_GRAVITY_MPS2 <= acc_norm <= 2.0 * STANDARD_GRAVITY_MPS2:
        raise ImuFormatError(
            f"the median accelerometer magnitude is {acc_norm:.3g} m/s^2, not about 9.8: "
            "check the accelerometer unit (m/s^2 or g) and columns"
        )
    gyr_norm = float(np.percentile(np.linalg.norm(recording.gyro_radps, axis=1), 99.0))
    if gyr_norm > 40.0:
        raise ImuFormatError(
            f"the 99th percentile angular rate is {gyr_norm:.3g} rad/s, too high for a foot: "
            "check the gyroscope unit (rad/s or deg/s)"
        )


#: the stages of :func:`process_recording`, in order, as its ``progress`` callback names them
STAGES = ("zero-velocity detection", "ZUPT filter", "stride segmentation")


def process_recording(
    recording: ImuRecording,
    params: ZuptParams | None = None,
    progress=None,
    cancelled: CancelCheck = None,
) -> tuple[Steps, Trajectory]:
    """Recording -> (steps, full-rate trajectory): detect, initialise, filter, segment.

    Roll and pitch come from the mean specific force of the first static interval (yaw 0); the
    filter starts at that interval's first sample, which is the navigation origin. ``progress(i,
    stage)`` is called before each of the :data:`STAGES` (i = 0, 1, 2) and with (3, "done") at the end.
    ``cancelled`` is asked between the stages (each about half a second for the largest upload;
    raises :class:`app.engine.cancel.Cancelled`).
    """
    p = params or ZuptParams()
    report = progress or (lambda i, stage: None)
    _check_units(recording)
    check(cancelled)
    report(0, STAGES[0])
    zv_all = detect_zero_velocity(recording.accel_mps2, recording.gyro_radps, p)
    check(cancelled)
    period_s = recording.sample_period_s
    start, stop = first_static_interval(zv_all, max(1, int(round(p.min_static_s / period_s))))
    roll, pitch = initial_attitude_rad(recording.accel_mps2[start:stop].mean(axis=0))
    c0 = rotation_from_euler(roll, pitch, 0.0)
    sl = slice(start, None)
    t_s = recording.t_s[sl]
    zv = zv_all[sl]
    report(1, STAGES[1])
    pos, vel, eul, _ = run_ins(t_s, recording.accel_mps2[sl], recording.gyro_radps[sl], zv, c0, p)
    check(cancelled)
    traj = Trajectory(t_s=t_s, pos_m=pos, vel_mps=vel, euler_rad=eul, zv=zv, start_index=start)
    report(2, STAGES[2])
    steps = segment_strides(t_s, pos, zv, p)
    report(3, "done")
    return steps, traj


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------


def steps_to_walk(steps: Steps) -> Walk:
    """The strides as a FootSLAM `Walk` (raises `WalkFormatError` if none or one is over 3 m)."""
    return Walk(steps.d_m[:, 0], steps.d_m[:, 1], steps.t_s, steps.d_m[:, 2])


def walk_csv(steps: Steps) -> str:
    """The FootSLAM walk format: header `t_s,dx_m,dy_m,dz_m`, one row per stride (exact floats)."""
    return walk_to_csv(steps_to_walk(steps))


def trajectory_csv(traj: Trajectory) -> str:
    """Full-rate trajectory: time, position, velocity, attitude and the zero-velocity flag."""
    cols = np.column_stack((traj.t_s, traj.pos_m, traj.vel_mps, traj.euler_rad, traj.zv.astype(np.float64)))
    buf = io.StringIO()
    header = "t_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,roll_rad,pitch_rad,yaw_rad,zv"
    fmt = ["%.6f"] + ["%.6f"] * 6 + ["%.6f"] * 3 + ["%d"]
    np.savetxt(buf, cols, fmt=fmt, delimiter=",", header=header, comments="")
    return buf.getvalue()


# --------------------------------------------------------------------------------------------
# Validation against a reference trajectory (PyShoe's metric)
# --------------------------------------------------------------------------------------------


def align_start_pose(
    est_m: np.ndarray, ref_m: np.ndarray, min_dist_m: float = 0.8
) -> tuple[np.ndarray, np.ndarray]:
    """Align an estimate to a time-synchronous reference the way PyShoe does (`align_plots`).

    Both are shifted to start at the origin; the estimate is rotated about z so that its
    horizontal position at the first sample that is `min_dist_m` from the start points the same
    way as the reference at that sample (the start position and heading are what INS can't know).
    """
    est = np.asarray(est_m, dtype=np.float64) - est_m[0]
    ref = np.asarray(ref_m, dtype=np.float64) - ref_m[0]
    dist = np.hypot(est[:, 0], est[:, 1])
    far = np.flatnonzero(dist >= min_dist_m)
    k = int(far[0]) if far.size else int(np.argmax(dist))
    ang_rad = math.atan2(ref[k, 1], ref[k, 0]) - math.atan2(est[k, 1], est[k, 0])
    c, s = math.cos(ang_rad), math.sin(ang_rad)
    out = est.copy()
    out[:, 0] = c * est[:, 0] - s * est[:, 1]
    out[:, 1] = s * est[:, 0] + c * est[:, 1]
    return out, ref


def armse_m(est_m: np.ndarray, ref_m: np.ndarray, dims: int = 2) -> float:
    """PyShoe's `compute_error`: mean over samples of sqrt(mean over the first `dims` axes of the
    squared error), i.e. the horizontal error divided by sqrt(2) for dims=2."""
    diff = np.asarray(est_m)[:, :dims] - np.asarray(ref_m)[:, :dims]
    return float(np.mean(np.sqrt(np.mean(diff**2, axis=1))))
