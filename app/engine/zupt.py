"""Raw foot-mounted IMU -> steps: SHOE zero-velocity detection, a ZUPT-aided error-state EKF and
stride segmentation, producing the FootSLAM walk format (`t_s,dx_m,dy_m,dz_m`).

The paper (Sec. 5.1.1) pre-processes its IMU logs with a ZUPT-aided Kalman filter and feeds the
steps to FootSLAM; this module does the same so that a raw sensor recording can be uploaded.

Frames: the sensor ("body") frame is the IMU's; the navigation frame is local-level, right-handed,
x and y horizontal, z up, origin at the first sample of the initial static interval and heading 0
equal to the sensor's initial yaw (its x axis projected onto the horizontal plane).

Entry points: `process_recording` (recording -> (steps, trajectory)), built from
`shoe_statistic` / `detect_zero_velocity`, `initial_attitude_rad`, `run_ins` and `segment_strides`;
`walk_csv` / `trajectory_csv` write the outputs. Parsing lives in `app.engine.imu_io`.
"""

from __future__ import annotations

import dataclasses
import io
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from app.engine.imu_io import GAP_FACTOR, ImuFormatError, ImuRecording
from app.engine.walk import Walk, walk_to_csv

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
    "initial_attitude_rad",
    "process_recording",
    "rotation_from_euler",
    "run_ins",
    "segment_strides",
    "SyntheticWalk",
    "shoe_statistic",
    "simulate_walk_imu",
    "stance_intervals",
    "steps_to_walk",
    "trajectory_csv",
    "walk_csv",
]

STANDARD_GRAVITY_MPS2 = 9.80665
_PYSHOE_DT_S = 1.0 / 200.0  # PyShoe's process noise is tuned per 200 Hz sample


class NoStaticIntervalError(ImuFormatError):
    """The recording never holds still long enough to initialise roll and pitch from gravity."""


@dataclass(frozen=True)
class ZuptParams:
    """All tunables of the pipeline, in explicit units; the defaults and where they come from.

    Detector (SHOE, the GLRT of Skog et al., IEEE T-BME 2010): the statistic of a window of W
    samples is T = (1/W) sum_k [ |a_k - g a_bar/|a_bar||^2 / sigma_a^2 + |w_k|^2 / sigma_w^2 ],
    zero velocity when T < threshold. sigma_a = 0.01 m/s^2 and sigma_w = 0.1 deg/s are Skog's
    (OpenShoe's) noise figures; W = 5 samples (25 ms at 200 Hz) is PyShoe's. Threshold 1e5
    (dimensionless, for these sigmas): of 3e4 .. 2e6 it gave the lowest mean ratio of our error to
    PyShoe's published per-trial errors on its eight Vicon trials (1.23, worst 1.58; see
    bench/zupt_bench.py). PyShoe's own thresholds (`G_shoe_opt`) refer to its sigmas, sigma_a =
    0.00098 m/s^2 and sigma_w = 0.005 deg/s: use PYSHOE_VICON_DETECTOR with them.
    Filter: PyShoe's tuning (process noise, ZUPT std, initial covariance), see the comments.
    """

    # --- zero-velocity detector (SHOE / GLRT) ---
    window_samples: int = 5
    sigma_accel_mps2: float = 0.01
    sigma_gyro_radps: float = math.radians(0.1)
    detector_gravity_mps2: float = STANDARD_GRAVITY_MPS2
    threshold: float = 1.0e5
    detector_mode: str = "sliding"  # "sliding": centred window per sample; "block": PyShoe's
    # --- ZUPT-aided error-state EKF ---
    gravity_mps2: float = STANDARD_GRAVITY_MPS2
    # white-noise densities of the specific force and angular rate (velocity / angle random walk);
    # the defaults equal PyShoe's per-sample 0.5 m/s^2 and 0.5 deg/s at 200 Hz
    accel_noise_density_mps2_rthz: float = 0.5 * math.sqrt(_PYSHOE_DT_S)
    gyro_noise_density_radps_rthz: float = math.radians(0.5) * math.sqrt(_PYSHOE_DT_S)
    zupt_sigma_mps: float = 0.01  # std of the zero-velocity pseudo-measurement
    init_pos_sigma_m: float = 1e-5
    init_vel_sigma_mps: float = 1e-5
    init_att_sigma_rad: float = math.radians(0.1)
    timing: str = "timestamps"  # "timestamps": dt from each pair of stamps; "nominal": mean dt
    # --- initialisation and segmentation ---
    min_static_s: float = 0.1  # the initial static interval must last at least this long
    min_swing_s: float = 0.1  # shorter breaks in a stance are not a step (closed for segmentation)
    min_stride_m: float = 0.05  # shorter strides are merged into the next one (fidgets, shuffles)


# PyShoe's detector settings for the LORD MicroStrain 3DM-GX3-25 in its Vicon trials
# (`INS(imu, sigma_a=0.00098, sigma_w=8.7266463e-5)`, g = 9.8029, W = 5, block windows): its
# published `G_shoe_opt` thresholds and `zv_shoe_opt` labels refer to this statistic.
PYSHOE_VICON_DETECTOR = {
    "window_samples": 5,
    "sigma_accel_mps2": 0.00098,
    "sigma_gyro_radps": 8.7266463e-5,
    "detector_gravity_mps2": 9.8029,
    "detector_mode": "block",
}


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


def _shoe_windows(accel_w: np.ndarray, gyro_w: np.ndarray, gravity_mps2: float, sa2: float,
                  sw2: float) -> np.ndarray:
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
        t = _shoe_windows(acc[: n_win * w].reshape(n_win, w, 3),
                          gyr[: n_win * w].reshape(n_win, w, 3), gravity_mps2, sa2, sw2)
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
        accel_mps2, gyro_radps, window_samples=p.window_samples,
        sigma_accel_mps2=p.sigma_accel_mps2, sigma_gyro_radps=p.sigma_gyro_radps,
        gravity_mps2=p.detector_gravity_mps2, mode=p.detector_mode,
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
# Attitude helpers
# --------------------------------------------------------------------------------------------


def initial_attitude_rad(mean_accel_mps2: np.ndarray) -> tuple[float, float]:
    """Roll and pitch (rad) of a sensor at rest from its mean specific force (gravity reaction).

    With C = Rz(yaw) Ry(pitch) Rx(roll) mapping sensor to navigation (z up), a resting sensor
    measures f = C^T [0, 0, g], i.e. f = g (-sin pitch, sin roll cos pitch, cos roll cos pitch).
    """
    fx, fy, fz = (float(v) for v in mean_accel_mps2)
    return math.atan2(fy, fz), math.atan2(-fx, math.hypot(fy, fz))


def rotation_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Sensor-to-navigation rotation matrix C = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


# --------------------------------------------------------------------------------------------
# The ZUPT-aided error-state EKF (numba kernel)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _rodrigues(wx: float, wy: float, wz: float, out: np.ndarray) -> None:
    """exp([w x]) for a rotation vector w (rad), written into the 3x3 `out`."""
    th2 = wx * wx + wy * wy + wz * wz
    if th2 < 1e-12:  # series: the dropped th^4 terms are below 1e-26
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    out[0, 0] = 1.0 - b * (wy * wy + wz * wz)
    out[1, 1] = 1.0 - b * (wx * wx + wz * wz)
    out[2, 2] = 1.0 - b * (wx * wx + wy * wy)
    out[0, 1] = b * wx * wy - a * wz
    out[1, 0] = b * wx * wy + a * wz
    out[0, 2] = b * wx * wz + a * wy
    out[2, 0] = b * wx * wz - a * wy
    out[1, 2] = b * wy * wz - a * wx
    out[2, 1] = b * wy * wz + a * wx


@njit(cache=True)
def _matmul3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True)
def _predict_cov(P: np.ndarray, M: np.ndarray, dt: float, fn: np.ndarray, q_v: float,
                 q_a: float) -> None:
    """P <- F P F^T + Q for F = [[I, dt I, 0], [0, I, S], [0, 0, I]], S = -dt [fn x].

    Written as F = I + N with the two non-zero 3x3 blocks of N, so both products touch only the
    rows/columns that change; Q = diag(0, q_v I, q_a I) (random walks of velocity and attitude).
    """
    # S = -dt * skew(fn)
    s01, s02, s12 = dt * fn[2], -dt * fn[1], dt * fn[0]
    # skew(f) = [[0, -f2, f1], [f2, 0, -f0], [-f1, f0, 0]];  S = -dt skew(f)
    # S[0,1] = dt f2, S[0,2] = -dt f1, S[1,0] = -dt f2, S[1,2] = dt f0, S[2,0] = dt f1,
    # S[2,1] = -dt f0: antisymmetric with the three values above.
    for j in range(9):
        p6, p7, p8 = P[6, j], P[7, j], P[8, j]
        for i in range(3):
            M[i, j] = P[i, j] + dt * P[3 + i, j]
        M[3, j] = P[3, j] + s01 * p7 + s02 * p8
        M[4, j] = P[4, j] - s01 * p6 + s12 * p8
        M[5, j] = P[5, j] - s02 * p6 - s12 * p7
        M[6, j] = p6
        M[7, j] = p7
        M[8, j] = p8
    for i in range(9):
        m6, m7, m8 = M[i, 6], M[i, 7], M[i, 8]
        for j in range(3):
            P[i, j] = M[i, j] + dt * M[i, 3 + j]
        P[i, 3] = M[i, 3] + s01 * m7 + s02 * m8
        P[i, 4] = M[i, 4] - s01 * m6 + s12 * m8
        P[i, 5] = M[i, 5] - s02 * m6 - s12 * m7
        P[i, 6] = m6
        P[i, 7] = m7
        P[i, 8] = m8
    for i in range(3):
        P[3 + i, 3 + i] += q_v
        P[6 + i, 6 + i] += q_a
    for i in range(9):
        for j in range(i + 1, 9):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


@njit(cache=True)
def _zupt_update(P: np.ndarray, K: np.ndarray, G: np.ndarray, v: np.ndarray, r_var: float,
                 dx: np.ndarray) -> None:
    """Kalman update with z = 0 - v, H = [0 I 0], R = r I; writes the error state into dx.

    K = P H^T (H P H^T + R)^-1 with the 3x3 inverse by cofactors; P <- P - K H P.
    """
    a, b, c = P[3, 3] + r_var, P[3, 4], P[3, 5]
    d, e = P[4, 4] + r_var, P[4, 5]
    f = P[5, 5] + r_var
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    inv_det = 1.0 / (a * c00 + b * c01 + c * c02)
    i00, i01, i02 = c00 * inv_det, c01 * inv_det, c02 * inv_det
    i11, i12, i22 = c11 * inv_det, c12 * inv_det, c22 * inv_det
    for i in range(9):
        p3, p4, p5 = P[i, 3], P[i, 4], P[i, 5]
        K[i, 0] = p3 * i00 + p4 * i01 + p5 * i02
        K[i, 1] = p3 * i01 + p4 * i11 + p5 * i12
        K[i, 2] = p3 * i02 + p4 * i12 + p5 * i22
        dx[i] = -(K[i, 0] * v[0] + K[i, 1] * v[1] + K[i, 2] * v[2])
    for m in range(3):
        for j in range(9):
            G[m, j] = P[3 + m, j]
    for i in range(9):
        for j in range(i, 9):
            s = P[i, j] - (K[i, 0] * G[0, j] + K[i, 1] * G[1, j] + K[i, 2] * G[2, j])
            P[i, j] = s
            P[j, i] = s


@njit(cache=True)
def _euler_of(C: np.ndarray, out: np.ndarray) -> None:
    out[0] = math.atan2(C[2, 1], C[2, 2])
    out[1] = -math.asin(min(1.0, max(-1.0, C[2, 0])))
    out[2] = math.atan2(C[1, 0], C[0, 0])


@njit(cache=True)
def _ins_kernel(dt_s, acc, gyr, zv, c0, gravity, q_acc, q_gyr, r_var, p0_diag,
                pos, vel, euler, pos_var):  # pragma: no cover - compiled
    """Strapdown mechanisation + 9-state error EKF with ZUPTs over all samples.

    Attitude by the exact rotation of the mean rate over each interval, velocity by the
    trapezoidal mean of the navigation-frame specific force plus gravity, position by the
    trapezoidal mean velocity. Error state [dp, dv, phi] with C_true = (I + [phi x]) C.
    """
    n = dt_s.shape[0]
    C = c0.copy()
    E = np.empty((3, 3))
    T = np.empty((3, 3))
    P = np.zeros((9, 9))
    M = np.empty((9, 9))
    K = np.empty((9, 3))
    G = np.empty((3, 9))
    dx = np.zeros(9)
    fn = np.empty(3)
    fn_prev = np.empty(3)
    p = np.zeros(3)
    v = np.zeros(3)
    v_new = np.empty(3)
    ang = np.empty(3)
    for i in range(9):
        P[i, i] = p0_diag[i]
    for i in range(3):
        fn_prev[i] = C[i, 0] * acc[0, 0] + C[i, 1] * acc[0, 1] + C[i, 2] * acc[0, 2]
        pos[0, i] = 0.0
        vel[0, i] = 0.0
        pos_var[0, i] = P[i, i]
    _euler_of(C, ang)
    euler[0, 0], euler[0, 1], euler[0, 2] = ang[0], ang[1], ang[2]
    for k in range(1, n):
        dt = dt_s[k]
        _rodrigues(0.5 * (gyr[k - 1, 0] + gyr[k, 0]) * dt, 0.5 * (gyr[k - 1, 1] + gyr[k, 1]) * dt,
                   0.5 * (gyr[k - 1, 2] + gyr[k, 2]) * dt, E)
        _matmul3(C, E, T)
        C[:, :] = T
        if (k & 1023) == 0:  # re-orthonormalise: C <- C (3 I - C^T C) / 2
            _matmul3(C.T, C, E)
            for i in range(3):
                for j in range(3):
                    E[i, j] = -0.5 * E[i, j]
                E[i, i] += 1.5
            _matmul3(C, E, T)
            C[:, :] = T
        for i in range(3):
            fn[i] = C[i, 0] * acc[k, 0] + C[i, 1] * acc[k, 1] + C[i, 2] * acc[k, 2]
        for i in range(3):
            a_i = 0.5 * (fn_prev[i] + fn[i])
            if i == 2:
                a_i -= gravity
            v_new[i] = v[i] + a_i * dt
            p[i] += 0.5 * (v[i] + v_new[i]) * dt
            v[i] = v_new[i]
        _predict_cov(P, M, dt, fn, q_acc * dt, q_gyr * dt)
        if zv[k]:
            _zupt_update(P, K, G, v, r_var, dx)
            for i in range(3):
                p[i] += dx[i]
                v[i] += dx[3 + i]
            _rodrigues(dx[6], dx[7], dx[8], E)
            _matmul3(E, C, T)
            C[:, :] = T
            for i in range(3):
                fn[i] = C[i, 0] * acc[k, 0] + C[i, 1] * acc[k, 1] + C[i, 2] * acc[k, 2]
        for i in range(3):
            fn_prev[i] = fn[i]
            pos[k, i] = p[i]
            vel[k, i] = v[i]
            pos_var[k, i] = P[i, i]
        _euler_of(C, ang)
        euler[k, 0], euler[k, 1], euler[k, 2] = ang[0], ang[1], ang[2]


def _dt_array(t_s: np.ndarray, timing: str) -> np.ndarray:
    """Interval before each sample (dt[0] unused), from the stamps or, for "nominal", the mean of
    the ordinary intervals (gaps over 3 median periods keep their length): jittery host stamps
    on a steadily clocked IMU then cost nothing. The mean, not the median: the median of jittery
    intervals is off by a fraction of the jitter, a scale error of the whole trajectory."""
    dt_s = np.empty_like(t_s)
    dt_s[0] = 0.0
    dt_s[1:] = np.diff(t_s)
    if timing == "nominal" and t_s.size > 1:
        ordinary = dt_s[1:] <= GAP_FACTOR * np.median(dt_s[1:])
        dt_s[1:][ordinary] = dt_s[1:][ordinary].mean()
    elif timing not in ("timestamps", "nominal"):
        raise ValueError(f"timing must be 'timestamps' or 'nominal', got {timing!r}")
    return dt_s


def run_ins(
    t_s: np.ndarray,
    accel_mps2: np.ndarray,
    gyro_radps: np.ndarray,
    zv: np.ndarray,
    c0: np.ndarray,
    params: ZuptParams | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Run the ZUPT-aided INS from the first sample with initial attitude `c0` (sensor->nav).

    Returns position (m), velocity (m/s), Euler angles (rad) and position variance (m^2), each
    (N, 3). `zv` selects the samples that receive a zero-velocity pseudo-measurement.
    """
    p = params or ZuptParams()
    t_s = np.ascontiguousarray(t_s, dtype=np.float64)
    n = t_s.size
    acc = np.ascontiguousarray(accel_mps2, dtype=np.float64)
    gyr = np.ascontiguousarray(gyro_radps, dtype=np.float64)
    zv_u8 = np.ascontiguousarray(zv, dtype=np.uint8)
    p0 = np.array([p.init_pos_sigma_m] * 3 + [p.init_vel_sigma_mps] * 3
                  + [p.init_att_sigma_rad] * 3) ** 2
    pos, vel, eul, pvar = (np.empty((n, 3)) for _ in range(4))
    _ins_kernel(_dt_array(t_s, p.timing), acc, gyr, zv_u8, np.ascontiguousarray(c0, dtype=float),
                float(p.gravity_mps2), p.accel_noise_density_mps2_rthz**2,
                p.gyro_noise_density_radps_rthz**2, p.zupt_sigma_mps**2, p0, pos, vel, eul, pvar)
    return pos, vel, eul, pvar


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
        return Steps(np.zeros(0), np.zeros((0, 3)), [tuple(map(int, s)) for s in stances])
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
    return Steps(np.asarray(keep_t), np.asarray(keep_d).reshape(-1, 3),
                 [tuple(map(int, s)) for s in stances])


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


def process_recording(
    recording: ImuRecording, params: ZuptParams | None = None
) -> tuple[Steps, Trajectory]:
    """Recording -> (steps, full-rate trajectory): detect, initialise, filter, segment.

    Roll and pitch come from the mean specific force of the first static interval (yaw 0); the
    filter starts at that interval's first sample, which is the navigation origin.
    """
    p = params or ZuptParams()
    _check_units(recording)
    zv_all = detect_zero_velocity(recording.accel_mps2, recording.gyro_radps, p)
    period_s = recording.sample_period_s
    start, stop = first_static_interval(zv_all, max(1, int(round(p.min_static_s / period_s))))
    roll, pitch = initial_attitude_rad(recording.accel_mps2[start:stop].mean(axis=0))
    c0 = rotation_from_euler(roll, pitch, 0.0)
    sl = slice(start, None)
    t_s = recording.t_s[sl]
    zv = zv_all[sl]
    pos, vel, eul, _ = run_ins(t_s, recording.accel_mps2[sl], recording.gyro_radps[sl], zv, c0, p)
    traj = Trajectory(t_s=t_s, pos_m=pos, vel_mps=vel, euler_rad=eul, zv=zv, start_index=start)
    return segment_strides(t_s, pos, zv, p), traj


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
    cols = np.column_stack((traj.t_s, traj.pos_m, traj.vel_mps, traj.euler_rad,
                            traj.zv.astype(np.float64)))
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


# --------------------------------------------------------------------------------------------
# Synthetic recordings from a known foot trajectory (tests and benchmarks)
# --------------------------------------------------------------------------------------------

_P = np.polynomial.Polynomial
# 0 -> 1 with zero rate, acceleration and jerk at both ends (so the IMU signals are smooth)
_MIN_SNAP = _P([0, 0, 0, 0, 35, -84, 70, -20])
_LIFT = _P([0, 0, 0, 0, 256]) * _P([1, -1]) ** 4  # 256 t^4 (1-t)^4: peak 1 at t = 1/2
# heel-off then toe-up, peak |.| = 1; like _LIFT, flat to second order at both ends
_ROCK = 268.8867 * _P([0, 0, 0, 1]) * _P([1, -1]) ** 3 * _P([1, -2])


@dataclass
class SyntheticWalk:
    """A simulated foot-mounted IMU recording and the trajectory that produced it."""

    t_s: np.ndarray  # (N,)
    accel_mps2: np.ndarray  # (N, 3) measured specific force, sensor frame (with noise)
    gyro_radps: np.ndarray  # (N, 3) measured angular rate, sensor frame (with noise)
    pos_m: np.ndarray  # (N, 3) true sensor position, world frame (z up)
    c_world_sensor: np.ndarray  # (N, 3, 3) true sensor-to-world rotation
    stance: np.ndarray  # (N,) bool, the foot is flat and still
    stride_d_m: np.ndarray  # (K, 3) true stride displacements, world frame


def _euler_rates_to_body(roll, pitch, droll, dpitch, dyaw):
    """Z-Y-X Euler angle rates -> body angular rate (columns x, y, z)."""
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    return np.column_stack((droll - dyaw * sp, dpitch * cr + dyaw * cp * sr,
                            -dpitch * sr + dyaw * cp * cr))


def _rot_zyx(roll, pitch, yaw) -> np.ndarray:
    """Stack of Rz(yaw) Ry(pitch) Rx(roll) for arrays of angles, shape (n, 3, 3)."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1),
    ], -2)


def simulate_walk_imu(
    rng: np.random.Generator,
    n_strides: int = 10,
    *,
    rate_hz: float = 200.0,
    swing_s: float = 0.7,
    stance_s: float = 0.5,
    initial_rest_s: float = 1.0,
    lift_m: float = 0.12,
    pitch_amp_rad: float = 0.6,
    mount_euler_rad: tuple[float, float, float] = (math.pi - 0.15, 0.1, 0.4),
    accel_noise_mps2: float = 0.01,
    gyro_noise_radps: float = 1e-3,
    accel_bias_mps2: tuple[float, float, float] = (0.004, -0.003, 0.006),
    gyro_bias_radps: tuple[float, float, float] = (1e-4, -5e-5, 5e-5),
    gravity_mps2: float = STANDARD_GRAVITY_MPS2,
) -> SyntheticWalk:
    """Simulate a foot: rest, then strides of random length, turn and rise, each a swing (smooth
    translation with a lift and a heel-off / toe-up pitch) and a flat stance.

    The sensor is mounted with a fixed rotation (by default nearly upside down, as in PyShoe); the
    IMU measures f = C^T (a + [0, 0, g]) and the body rate, plus white noise and constant biases.
    """
    dt_s = 1.0 / rate_hz
    n_sw, n_st, n_0 = (int(round(x * rate_hz)) for x in (swing_s, stance_s, initial_rest_s))
    lengths_m = rng.uniform(0.8, 1.5, n_strides)
    turns_rad = rng.uniform(-0.5, 0.5, n_strides)
    rises_m = np.where(rng.random(n_strides) < 0.2, rng.choice([-0.17, 0.17], n_strides), 0.0)
    yaw0 = 0.0
    pos = np.zeros(3)
    segs = {k: [] for k in ("p", "v", "a", "roll", "pitch", "yaw", "droll", "dpitch", "dyaw",
                            "stance")}

    def rest(n, yaw):
        segs["p"].append(np.tile(pos, (n, 1)))
        for k in ("v", "a"):
            segs[k].append(np.zeros((n, 3)))
        for k, val in (("roll", 0.0), ("pitch", 0.0), ("yaw", yaw), ("droll", 0.0),
                       ("dpitch", 0.0), ("dyaw", 0.0)):
            segs[k].append(np.full(n, val))
        segs["stance"].append(np.ones(n, dtype=bool))

    rest(n_0, yaw0)
    strides = []
    tau = np.arange(1, n_sw + 1) / n_sw  # swing samples, ending at touch-down
    for length, turn, rise in zip(lengths_m, turns_rad, rises_m, strict=True):
        yaw1 = yaw0 + turn
        d = np.array([length * math.cos(yaw1), length * math.sin(yaw1), rise])
        s, ds, dds = (_MIN_SNAP.deriv(m)(tau) for m in range(3))
        b, db, ddb = (_LIFT.deriv(m)(tau) for m in range(3))
        segs["p"].append(pos + np.outer(s, d) + np.outer(b, [0, 0, lift_m]))
        segs["v"].append((np.outer(ds, d) + np.outer(db, [0, 0, lift_m])) / swing_s)
        segs["a"].append((np.outer(dds, d) + np.outer(ddb, [0, 0, lift_m])) / swing_s**2)
        segs["roll"].append(0.1 * pitch_amp_rad * _LIFT(tau))
        segs["droll"].append(0.1 * pitch_amp_rad * _LIFT.deriv()(tau) / swing_s)
        segs["pitch"].append(pitch_amp_rad * _ROCK(tau))
        segs["dpitch"].append(pitch_amp_rad * _ROCK.deriv()(tau) / swing_s)
        segs["yaw"].append(yaw0 + turn * s)
        segs["dyaw"].append(turn * ds / swing_s)
        segs["stance"].append(np.zeros(n_sw, dtype=bool))
        segs["stance"][-1][-1] = True  # touch-down sample: at rest
        pos = pos + d
        yaw0 = yaw1
        strides.append(d)
        rest(n_st, yaw0)
    cat = {k: np.concatenate(v) for k, v in segs.items()}
    n = cat["roll"].size
    c_motion = _rot_zyx(cat["roll"], cat["pitch"], cat["yaw"])
    c_mount = rotation_from_euler(*mount_euler_rad)
    c_ws = c_motion @ c_mount
    w_motion = _euler_rates_to_body(cat["roll"], cat["pitch"], cat["droll"], cat["dpitch"],
                                    cat["dyaw"])
    gyro = w_motion @ c_mount  # C_mount^T w for each row
    f_world = cat["a"] + np.array([0.0, 0.0, gravity_mps2])
    accel = np.einsum("nji,nj->ni", c_ws, f_world)
    accel += np.asarray(accel_bias_mps2) + accel_noise_mps2 * rng.standard_normal((n, 3))
    gyro = gyro + np.asarray(gyro_bias_radps) + gyro_noise_radps * rng.standard_normal((n, 3))
    return SyntheticWalk(np.arange(n) * dt_s, accel, gyro, cat["p"], c_ws, cat["stance"],
                         np.asarray(strides).reshape(-1, 3))
