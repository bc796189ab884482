"""Raw foot-mounted IMU -> steps: zero-velocity detection, the ZUPT-aided INS, the gait-cycle check
and stride segmentation, producing the FootSLAM walk format (`t_s,dx_m,dy_m,dz_m` and per stride
`heading_sigma_rad,pos_sigma_m,flag`).

The paper (Sec. 5.1.1) pre-processes its IMU logs with a ZUPT-aided Kalman filter and feeds the
steps to FootSLAM; this module does the same so that a raw sensor recording can be uploaded.

Frames: the sensor ("body") frame is the IMU's; the navigation frame is local-level, right-handed,
x and y horizontal, z up, origin at the first sample of the initial static interval and heading 0
equal to the sensor's initial yaw (its x axis projected onto the horizontal plane).

Entry points: `process_recording` (recording -> (steps, trajectory)), built from
`app.engine.imu.detector` (the noise-normalised SHOE statistic and its per-stance threshold),
`ins.initial_attitude_rad`, `ins.run_ins` (the EKF, its smoother and substeps),
`implausible_strides` (the gait-cycle check) and `segment_strides`; `walk_csv` / `trajectory_csv`
write the outputs. Parsing lives in `app.engine.imu.imu_io`, the settings in `app.engine.imu.params`.
"""

from __future__ import annotations

import dataclasses
import io
import math
from dataclasses import dataclass, field

import numpy as np

from app.engine.cancel import CancelCheck, check
from app.engine.imu import detector
from app.engine.imu.detector import shoe_statistic
from app.engine.imu.imu_io import STANDARD_GRAVITY_MPS2, ImuFormatError, ImuRecording
from app.engine.imu.ins import initial_attitude_rad, rotation_from_euler, run_ins
from app.engine.imu.params import PYSHOE_VICON_DETECTOR, ZuptParams
from app.engine.walk import Walk
from app.engine.walk_files import walk_to_csv

__all__ = [
    "PYSHOE_VICON_DETECTOR",
    "NoStaticIntervalError",
    "FLAG_LONG",
    "FLAG_REDETECTED",
    "FLAG_SPLIT",
    "Steps",
    "Trajectory",
    "ZuptParams",
    "align_start_pose",
    "check_units",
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
    noise: detector.NoiseEstimate | None = None  # the detector's sensor noise and gravity


#: bits of the per-stride ``flag``: a stance was re-detected inside it (the gait-cycle check found
#: it too long), it was split at a velocity minimum, it is still implausibly long and kept as it is
FLAG_REDETECTED = 1
FLAG_SPLIT = 2
FLAG_LONG = 4
FLAG_NAMES = {FLAG_REDETECTED: "redetected", FLAG_SPLIT: "split", FLAG_LONG: "long"}


@dataclass
class Steps:
    """One row per stride (stance to stance) in the navigation frame; `t_s` at the stride's end.

    ``heading_sigma_rad`` is the EKF's standard deviation of the heading change over the stride (the
    square root of its yaw-variance increment), ``pos_sigma_m`` that of the stride's horizontal
    displacement per axis; ``flag`` holds the FLAG_* bits of the gait-cycle check.
    """

    t_s: np.ndarray  # (K,) time of the heel strike that ends the stride
    d_m: np.ndarray  # (K, 3) displacement of the foot between consecutive stance ends
    stance_intervals: list[tuple[int, int]] = field(default_factory=list)  # trajectory indices
    heading_sigma_rad: np.ndarray | None = None  # (K,)
    pos_sigma_m: np.ndarray | None = None  # (K,)
    flag: np.ndarray | None = None  # (K,) int

    def __len__(self) -> int:
        return int(self.t_s.size)

    def flag_counts(self) -> dict[str, int]:
        """How many strides carry each flag (by name)."""
        flags = self.flag if self.flag is not None else np.zeros(0, dtype=np.int64)
        return {name: int(np.count_nonzero(flags & bit)) for bit, name in FLAG_NAMES.items()}


# --------------------------------------------------------------------------------------------
# Zero-velocity detection (the statistic and the adaptive threshold: app.engine.imu.detector)
# --------------------------------------------------------------------------------------------


def detect_zero_velocity(
    accel_mps2: np.ndarray,
    gyro_radps: np.ndarray,
    params: ZuptParams | None = None,
    rate_hz: float = 200.0,
    **overrides,
) -> np.ndarray:
    """Boolean zero-velocity decision per sample (:func:`app.engine.imu.detector.detect`)."""
    p = dataclasses.replace(params or ZuptParams(), **overrides)
    return detector.detect(accel_mps2, gyro_radps, rate_hz, p).zv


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


def _split_anchors(
    ends: np.ndarray, starts_next: np.ndarray, pos_m: np.ndarray, speed: np.ndarray, max_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The anchor samples (stance ends) with the velocity minima of over-long swings inserted, until
    no stride is longer than ``max_m``; and per stride whether it came from a split."""
    out = [int(ends[0])]
    split = []
    too_long = np.linalg.norm(np.diff(pos_m[ends, :2], axis=0), axis=1) > max_m
    for i in range(ends.size - 1):
        if not too_long[i]:
            out.append(int(ends[i + 1]))
            split.append(False)
            continue
        pieces = [(int(ends[i]), int(ends[i + 1]), int(starts_next[i]))]
        done = []
        while pieces:
            a, b, swing_end = pieces.pop()
            if np.linalg.norm(pos_m[b, :2] - pos_m[a, :2]) <= max_m or swing_end - a < 3:
                done.append(b)
                continue
            k = a + 1 + int(np.argmin(speed[a + 1 : swing_end - 1]))
            pieces.append((k, b, swing_end))
            pieces.append((a, k, k))
        done.sort()
        out.extend(done)
        split.extend([len(done) > 1] * len(done))
    return np.asarray(out), np.asarray(split, dtype=bool)


def segment_strides(
    t_s: np.ndarray,
    pos_m: np.ndarray,
    zv: np.ndarray,
    params: ZuptParams | None = None,
    var: np.ndarray | None = None,
    vel_mps: np.ndarray | None = None,
) -> Steps:
    """One step per stance-to-stance interval: the foot's displacement between stance ends.

    The stride from stance i to stance i+1 is pos[end of stance i+1] - pos[end of stance i] (the
    ZUPT-settled positions) and is stamped with the heel strike, the first sample of stance i+1.
    Strides shorter than `min_stride_m` are carried into the next stride, so the sum of the
    steps is unchanged and equals the displacement from the first to the last stance end.
    ``var`` (N, 4), the EKF's position and heading variances, gives the per-stride sigmas; with
    ``vel_mps`` a stride longer than ``max_stride_m`` is split at its swing's velocity minimum
    (FLAG_SPLIT), stamped there.
    """
    p = params or ZuptParams()
    t_s = np.asarray(t_s, dtype=np.float64)
    period_s = float(np.median(np.diff(t_s))) if t_s.size > 1 else 1.0
    stances = stance_intervals(zv, int(round(p.min_swing_s / period_s)))
    if stances.shape[0] < 2:
        return Steps(np.zeros(0), np.zeros((0, 3)), [(int(s[0]), int(s[1])) for s in stances])
    ends = stances[:, 1] - 1
    stamp_at = stances[1:, 0]  # heel strike ending each stride
    split = np.zeros(ends.size - 1, dtype=bool)
    if vel_mps is not None:
        speed = np.linalg.norm(np.asarray(vel_mps)[:, :2], axis=1)
        anchors, split = _split_anchors(ends, stances[1:, 0], pos_m, speed, p.max_stride_m)
        stamp_map = {int(e): int(h) for e, h in zip(ends[1:], stances[1:, 0], strict=True)}
        stamp_at = np.asarray([stamp_map.get(int(a), int(a)) for a in anchors[1:]])
        ends = anchors
    d_m = np.diff(pos_m[ends], axis=0)
    t_end = t_s[stamp_at]
    if var is None:
        var = np.zeros((t_s.size, 4))
    var_h = np.diff(var[ends, 3])
    var_p = np.diff(0.5 * (var[ends, 0] + var[ends, 1]))
    if np.all(np.linalg.norm(d_m, axis=1) >= p.min_stride_m):  # nothing to merge (the usual case)
        flags = (split * FLAG_SPLIT).tolist()
        keep = list(zip(t_end.tolist(), d_m, var_h.tolist(), var_p.tolist(), flags, strict=True))
    else:
        keep = _merge_short(t_end, d_m, var_h, var_p, split, p.min_stride_m)
    if vel_mps is not None:
        keep = _cut_to_limit(keep, p.max_stride_m, float(t_s[stances[0, 1] - 1]))
    return Steps(
        np.asarray([k[0] for k in keep]),
        np.asarray([k[1] for k in keep]).reshape(-1, 3),
        [(int(s[0]), int(s[1])) for s in stances],
        np.sqrt(np.maximum([k[2] for k in keep], 0.0)),
        np.sqrt(np.maximum([k[3] for k in keep], 0.0)),
        np.asarray([k[4] for k in keep], dtype=np.int64),
    )


def _merge_short(t_end, d_m, var_h, var_p, split, min_m: float) -> list:
    """Strides shorter than ``min_m`` carried into the next one (the last into the one before)."""
    keep: list[tuple[float, np.ndarray, float, float, int]] = []
    carry = np.zeros(3)
    carry_h = carry_p = 0.0
    carry_f = 0
    for t, d, vh, vp, sp in zip(t_end, d_m, var_h, var_p, split, strict=True):
        carry, carry_h, carry_p = carry + d, carry_h + vh, carry_p + vp
        carry_f |= FLAG_SPLIT if sp else 0
        if np.linalg.norm(carry) >= min_m:
            keep.append((float(t), carry, carry_h, carry_p, carry_f))
            carry = np.zeros(3)
            carry_h = carry_p = 0.0
            carry_f = 0
    if np.any(carry != 0.0):  # a short last stride: fold it into the previous one, or keep it
        if keep:
            t0, d0, h0, p0, f0 = keep[-1]
            keep[-1] = (t0, d0 + carry, h0 + carry_h, p0 + carry_p, f0 | carry_f)
        else:
            keep.append((float(t_end[-1]), carry, carry_h, carry_p, carry_f))
    return keep


def _cut_to_limit(keep: list, max_m: float, t0_s: float) -> list:
    """A stride still over ``max_m`` (no velocity minimum left to split at, e.g. drift in a swing
    too short to cut) becomes equal parts under the limit, evenly spaced in time, flagged
    FLAG_SPLIT | FLAG_LONG; their variances share the stride's."""
    out = []
    t_prev = t0_s
    for t, d, vh, vp, f in keep:
        n = int(math.ceil(max(float(np.linalg.norm(d[:2])), abs(float(d[2]))) / max_m * (1 + 1e-9)))
        if n <= 1:
            out.append((t, d, vh, vp, f))
        else:
            for j in range(1, n + 1):
                out.append((t_prev + (t - t_prev) * j / n, d / n, vh / n, vp / n, f | FLAG_SPLIT | FLAG_LONG))
        t_prev = t
    return out


def _neighbour_median(x: np.ndarray, half: int = 5) -> np.ndarray:
    """The median of each element's neighbours within ``half`` on either side (itself left out)."""
    n = x.size
    if n < 2:
        return np.full(n, np.inf)
    padded = np.concatenate((np.full(half, np.nan), np.asarray(x, dtype=np.float64), np.full(half, np.nan)))
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    neighbours = np.delete(windows, half, axis=1)
    return np.nanmedian(neighbours, axis=1)


def implausible_strides(
    t_s: np.ndarray, zv: np.ndarray, pos_m: np.ndarray, params: ZuptParams
) -> list[tuple[int, int]]:
    """The swings (trajectory index ranges between two stances) that the gait-cycle check refuses:
    longer than ``max_stride_m``, or whose swing lasts ``max_stride_duration_factor`` times the
    median of the neighbouring swings (a missed stance joins two swings; a pause only lengthens a
    stance)."""
    period_s = float(np.median(np.diff(t_s))) if t_s.size > 1 else 1.0
    stances = stance_intervals(zv, int(round(params.min_swing_s / period_s)))
    if stances.shape[0] < 2:
        return []
    swing = np.stack((stances[:-1, 1], stances[1:, 0]), axis=1)
    swing_s = t_s[stances[1:, 0]] - t_s[stances[:-1, 1] - 1]
    length_m = np.linalg.norm((pos_m[stances[1:, 1] - 1] - pos_m[stances[:-1, 1] - 1])[:, :2], axis=1)
    bad = (length_m > params.max_stride_m) | (
        swing_s > params.max_stride_duration_factor * _neighbour_median(swing_s)
    )
    return [(int(a), int(b)) for a, b in swing[bad]]


def _redetect(log_t: np.ndarray, zv: np.ndarray, swings: list[tuple[int, int]], half_window: int) -> int:
    """Mark a stance at the quietest sample of each refused swing (away from its ends): the
    most likely place of the stance that was missed. Returns how many were added."""
    added = 0
    for a, b in swings:
        lo, hi = a + 2 * half_window, b - 2 * half_window
        if hi - lo < 1:
            continue
        k = lo + int(np.argmin(log_t[lo:hi]))
        zv[max(0, k - half_window) : k + half_window + 1] = True
        added += 1
    return added


def check_units(recording: ImuRecording, noise: detector.NoiseEstimate | None = None) -> None:
    """Catch the usual unit mistakes (g read as m/s^2, deg/s read as rad/s) before filtering.

    Where the foot rests (the quietest windows) the specific force is 1 g whatever the gait; a
    foot's angular rate stays below about 35 rad/s (2000 deg/s, the usual gyro range), so a 99th
    percentile above 40 means deg/s.
    """
    if noise is None:
        noise = detector.estimate_noise(recording.accel_mps2, recording.gyro_radps, recording.sample_rate_hz)
    g = noise.gravity_mps2
    if not 0.5 * STANDARD_GRAVITY_MPS2 <= g <= 2.0 * STANDARD_GRAVITY_MPS2:
        raise ImuFormatError(
            f"the accelerometer magnitude where the sensor is quietest is {g:.3g} m/s^2, not about 9.8: "
            "check the accelerometer unit (m/s^2 or g) and columns"
        )
    gyr_norm = float(np.percentile(np.linalg.norm(recording.gyro_radps, axis=1), 99.0))
    if gyr_norm > 40.0:
        raise ImuFormatError(
            f"the 99th percentile angular rate is {gyr_norm:.3g} rad/s, too high for a foot: "
            "check the gyroscope unit (rad/s or deg/s)"
        )


#: the stages of :func:`process_recording`, in order, as its ``progress`` callback names them
STAGES = ("zero-velocity detection", "ZUPT filter", "gait-cycle check and stride segmentation")


def process_recording(
    recording: ImuRecording,
    params: ZuptParams | None = None,
    progress=None,
    cancelled: CancelCheck = None,
) -> tuple[Steps, Trajectory]:
    """Recording -> (steps, full-rate trajectory): detect, initialise, filter, check, segment.

    Roll and pitch come from the mean specific force of the first static interval (yaw 0); the
    filter starts at that interval's first sample, which is the navigation origin. The gait-cycle
    check (:func:`implausible_strides`) re-detects a stance in each refused swing and filters once
    more; strides still over ``max_stride_m`` are split at a velocity minimum, and strides still
    too long in time are kept with FLAG_LONG: a recording is never refused for its strides.
    ``progress(i, stage)`` is called before each of the :data:`STAGES` (i = 0, 1, 2) and with
    (3, "done") at the end. ``cancelled`` is asked between the stages (raises
    :class:`app.engine.cancel.Cancelled`).
    """
    p = params or ZuptParams()
    report = progress or (lambda i, stage: None)
    rate_hz = recording.sample_rate_hz
    check(cancelled)
    report(0, STAGES[0])
    noise = detector.estimate_noise(recording.accel_mps2, recording.gyro_radps, rate_hz, p)
    check_units(recording, noise)
    det = detector.detect(recording.accel_mps2, recording.gyro_radps, rate_hz, p, noise)
    check(cancelled)
    period_s = recording.sample_period_s
    start, stop = first_static_interval(det.zv, max(1, int(round(p.min_static_s / period_s))))
    roll, pitch = initial_attitude_rad(recording.accel_mps2[start:stop].mean(axis=0))
    c0 = rotation_from_euler(roll, pitch, 0.0)
    sl = slice(start, None)
    t_s = recording.t_s[sl]
    zv = det.zv[sl].copy()
    acc, gyr = recording.accel_mps2[sl], recording.gyro_radps[sl]
    report(1, STAGES[1])
    pos, vel, eul, var = run_ins(t_s, acc, gyr, zv, c0, p)
    check(cancelled)
    report(2, STAGES[2])
    refused = implausible_strides(t_s, zv, pos, p)
    redetected = np.zeros(t_s.size, dtype=bool)
    if refused:
        before = zv.copy()
        if _redetect(det.log10_statistic[sl], zv, refused, max(1, det.window_samples // 2)):
            redetected = zv & ~before
            pos, vel, eul, var = run_ins(t_s, acc, gyr, zv, c0, p)
            check(cancelled)
            refused = implausible_strides(t_s, zv, pos, p)  # what the check still refuses
    traj = Trajectory(
        t_s=t_s, pos_m=pos, vel_mps=vel, euler_rad=eul, zv=zv, start_index=start, noise=det.noise
    )
    steps = segment_strides(t_s, pos, zv, p, var=var, vel_mps=vel)
    _flag_strides(steps, t_s, redetected, refused)
    report(3, "done")
    return steps, traj


def _flag_strides(
    steps: Steps, t_s: np.ndarray, redetected: np.ndarray, refused: list[tuple[int, int]]
) -> None:
    """Set FLAG_REDETECTED on the strides that end at or contain a re-detected stance, and FLAG_LONG
    on those whose swing the gait-cycle check still ``refused``."""
    if not len(steps) or steps.flag is None:
        return
    edges = np.concatenate(([t_s[0] - 1.0], steps.t_s))
    for times, bit in (
        (t_s[redetected], FLAG_REDETECTED),
        (t_s[[b for _, b in refused]], FLAG_LONG),
    ):
        if times.size:
            i = np.clip(np.searchsorted(edges, times, side="left") - 1, 0, len(steps) - 1)
            steps.flag[np.unique(i)] |= bit


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------


def steps_to_walk(steps: Steps) -> Walk:
    """The strides as a FootSLAM `Walk` with their sigmas and flags (raises `WalkFormatError` if
    there are none)."""
    return Walk(
        steps.d_m[:, 0],
        steps.d_m[:, 1],
        steps.t_s,
        steps.d_m[:, 2],
        heading_sigma_rad=steps.heading_sigma_rad,
        pos_sigma_m=steps.pos_sigma_m,
        flag=steps.flag,
    )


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
