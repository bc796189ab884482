"""The ZUPT-aided strapdown INS: attitude from gravity, the 9-state error EKF (numba kernel) and
:func:`run_ins`, which runs it over a recording's samples."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from app.engine.imu.imu_io import GAP_FACTOR
from app.engine.imu.params import ZuptParams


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
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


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
def _predict_cov(P: np.ndarray, M: np.ndarray, dt: float, fn: np.ndarray, q_v: float, q_a: float) -> None:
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
def _zupt_update(
    P: np.ndarray, K: np.ndarray, G: np.ndarray, v: np.ndarray, r_var: float, dx: np.ndarray
) -> None:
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
def _cholesky_solve9(A: np.ndarray, L: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = A^-1 b for a symmetric positive (semi-)definite 9x9 A by Cholesky (a tiny diagonal
    load keeps a singular direction, e.g. an unobservable one never excited, solvable)."""
    for i in range(9):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(max(s, 0.0) + 1e-30)
            else:
                L[i, j] = s / L[j, j]
    for i in range(9):  # L y = b
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(8, -1, -1):  # L^T x = y
        s = out[i]
        for k in range(i + 1, 9):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@njit(cache=True)
def _smooth_segment(n_seg, pp_buf, pf_buf, fn_buf, dt_buf, dx_buf, pos, vel, k0):  # pragma: no cover
    """Rauch-Tung-Striebel pass backwards over one segment (samples k0 .. k0 + n_seg - 1, ending at a
    stance end where the smoothed error is taken as 0), in error-state form with feedback:
    e_j = P_f(j) F_{j+1}^T P_p(j+1)^-1 (e_{j+1} + dx_{j+1}), dx the update applied at a sample."""
    e = np.zeros(9)
    v = np.empty(9)
    w = np.empty(9)
    u = np.empty(9)
    L = np.empty((9, 9))
    for j in range(n_seg - 2, 0, -1):  # the segment's first sample (the previous stance end) stays
        for i in range(9):
            v[i] = e[i] + dx_buf[j + 1, i]
        _cholesky_solve9(pp_buf[j + 1], L, v, w)
        dt = dt_buf[j + 1]
        f0, f1, f2 = fn_buf[j + 1, 0], fn_buf[j + 1, 1], fn_buf[j + 1, 2]
        s01, s02, s12 = dt * f2, -dt * f1, dt * f0  # S = -dt [f x], as in _predict_cov
        for i in range(9):
            u[i] = w[i]
        for i in range(3):
            u[3 + i] += dt * w[i]
        # (S^T w3)[c] = sum_r S[r, c] w[3 + r] with S = [[0, s01, s02], [-s01, 0, s12], [-s02, -s12, 0]]
        u[6] += -s01 * w[4] - s02 * w[5]
        u[7] += s01 * w[3] - s12 * w[5]
        u[8] += s02 * w[3] + s12 * w[4]
        for i in range(9):
            acc_ = 0.0
            for c in range(9):
                acc_ += pf_buf[j, i, c] * u[c]
            e[i] = acc_
        k = k0 + j
        for i in range(3):
            pos[k, i] += e[i]
            vel[k, i] += e[3 + i]


@njit(cache=True)
def _ins_kernel(
    dt_s, acc, gyr, zv, c0, gravity, q_acc, q_gyr, r_var, p0_diag, pos, vel, euler, pos_var, anchor, cap
):  # pragma: no cover - compiled
    """Strapdown mechanisation + 9-state error EKF with ZUPTs over all samples.

    Attitude by the exact rotation of the mean rate over each interval, velocity by the
    trapezoidal mean of the navigation-frame specific force plus gravity, position by the
    trapezoidal mean velocity. Error state [dp, dv, phi] with C_true = (I + [phi x]) C.
    With ``cap`` > 0 the positions and velocities are smoothed (:func:`_smooth_segment`) over each
    segment that ends at an anchor sample k (a stance end, ``anchor[k]`` > 0) and is at most ``cap``
    samples long, backwards from sample ``anchor[k] - 1`` (early in that stance: its first ZUPTs
    hold what the swing before it needs).
    """
    pp_buf = np.empty((max(cap, 1), 9, 9))
    pf_buf = np.empty((max(cap, 1), 9, 9))
    fn_buf = np.zeros((max(cap, 1), 3))
    dt_buf = np.zeros(max(cap, 1))
    dx_buf = np.zeros((max(cap, 1), 9))
    seg0 = 0
    seg_ok = cap > 0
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
    if seg_ok:
        pf_buf[0, :, :] = P
        pp_buf[0, :, :] = P
    for i in range(3):
        fn_prev[i] = C[i, 0] * acc[0, 0] + C[i, 1] * acc[0, 1] + C[i, 2] * acc[0, 2]
        pos[0, i] = 0.0
        vel[0, i] = 0.0
        pos_var[0, i] = P[i, i]
    pos_var[0, 3] = P[8, 8]
    _euler_of(C, ang)
    euler[0, 0], euler[0, 1], euler[0, 2] = ang[0], ang[1], ang[2]
    for k in range(1, n):
        dt = dt_s[k]
        _rodrigues(
            0.5 * (gyr[k - 1, 0] + gyr[k, 0]) * dt,
            0.5 * (gyr[k - 1, 1] + gyr[k, 1]) * dt,
            0.5 * (gyr[k - 1, 2] + gyr[k, 2]) * dt,
            E,
        )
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
        j = k - seg0
        store = seg_ok and j < cap
        if store:
            pp_buf[j, :, :] = P
            dt_buf[j] = dt
            for i in range(3):
                fn_buf[j, i] = fn[i]
            for i in range(9):
                dx_buf[j, i] = 0.0
        elif seg_ok:
            seg_ok = False  # a segment longer than the buffer: left unsmoothed
        if zv[k]:
            _zupt_update(P, K, G, v, r_var, dx)
            if store:
                for i in range(9):
                    dx_buf[j, i] = dx[i]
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
        pos_var[k, 3] = P[8, 8]
        _euler_of(C, ang)
        euler[k, 0], euler[k, 1], euler[k, 2] = ang[0], ang[1], ang[2]
        if store:
            pf_buf[j, :, :] = P
        if anchor[k]:
            jb = anchor[k] - 1 - seg0  # the backward pass starts here (e = 0), in the next stance
            if seg_ok and jb >= 2:
                _smooth_segment(jb + 1, pp_buf, pf_buf, fn_buf, dt_buf, dx_buf, pos, vel, seg0)
            seg0 = k
            seg_ok = cap > 0
            if seg_ok:
                pf_buf[0, :, :] = P


#: "auto" timing integrates over the nominal period when the stamps jitter by more than this
#: fraction of it (rms of the ordinary intervals about their mean)
AUTO_NOMINAL_JITTER = 0.02


def _dt_array(t_s: np.ndarray, timing: str) -> np.ndarray:
    """Interval before each sample (dt[0] unused), from the stamps or, for "nominal", the mean of
    the ordinary intervals (gaps over 3 median periods keep their length): jittery host stamps
    on a steadily clocked IMU then cost nothing. The mean, not the median: the median of jittery
    intervals is off by a fraction of the jitter, a scale error of the whole trajectory. "auto" is
    "nominal" when the ordinary intervals jitter by more than :data:`AUTO_NOMINAL_JITTER`."""
    dt_s = np.empty_like(t_s)
    dt_s[0] = 0.0
    dt_s[1:] = np.diff(t_s)
    if timing == "auto" and t_s.size > 2:
        ordinary = dt_s[1:][dt_s[1:] <= GAP_FACTOR * np.median(dt_s[1:])]
        timing = "nominal" if ordinary.std() > AUTO_NOMINAL_JITTER * ordinary.mean() else "timestamps"
    if timing == "nominal" and t_s.size > 1:
        ordinary = dt_s[1:] <= GAP_FACTOR * np.median(dt_s[1:])
        dt_s[1:][ordinary] = dt_s[1:][ordinary].mean()
    elif timing not in ("timestamps", "nominal", "auto"):
        raise ValueError(f"timing must be 'timestamps' or 'nominal', got {timing!r}")
    return dt_s


#: the largest smoothing buffer, samples (two 9x9 covariances a sample: 83 MB)
MAX_SMOOTH_SAMPLES = 1 << 16


def _anchors(zv_u8: np.ndarray, m: int, max_samples: float, into_stance: int) -> tuple[np.ndarray, int]:
    """The stance ends (last zero-velocity sample of each stance, on the substep grid of ``m``), each
    holding 1 + the sample ``into_stance`` samples after its stance's start where smoothing begins,
    and the smoothing buffer: the longest segment between them, at most ``max_samples`` and
    :data:`MAX_SMOOTH_SAMPLES`, else 0 (no smoothing)."""
    zv = zv_u8[::m].astype(bool) if m > 1 else zv_u8.astype(bool)
    edge = np.diff(np.concatenate(([0], zv.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edge == 1), np.flatnonzero(edge == -1) - 1
    n = (zv.size - 1) * m + 1 if m > 1 else zv.size
    anchor = np.zeros(n, dtype=np.int64)
    anchor[ends * m] = np.minimum(ends, starts + into_stance) * m + 1
    ends = ends * m
    if ends.size == 0:
        return anchor, 0
    longest = int(np.max(np.diff(np.concatenate(([0], ends))))) + 1
    limit = min(int(max_samples), MAX_SMOOTH_SAMPLES)
    return anchor, min(longest, limit) if limit >= 2 else 0


def substeps(t_s: np.ndarray, integration_rate_hz: float) -> int:
    """Integration substeps per sample interval so that the mechanisation runs at least at
    ``integration_rate_hz``."""
    if t_s.size < 4:
        return 1
    rate_hz = 1.0 / float(np.median(np.diff(t_s)))
    return max(1, math.ceil(integration_rate_hz / rate_hz - 1e-9))


def _substeps(dt_s, acc, gyr, zv_u8, m: int):
    """The samples refined ``m``-fold by cubic-spline interpolation of the specific force and the
    angular rate (a higher-order integration of the strapdown equations: a running foot at 50 Hz
    turns by 0.2 rad per sample); ZUPTs stay on the original samples."""
    from scipy.interpolate import make_interp_spline

    t_eff = np.cumsum(dt_s)  # dt_s[0] is 0: the times the kernel integrates over
    spline = make_interp_spline(t_eff, np.column_stack((acc, gyr)), k=3)
    frac = np.arange(m) / m
    t_f = np.concatenate(((t_eff[:-1, None] + np.diff(t_eff)[:, None] * frac).ravel(), t_eff[-1:]))
    x = spline(t_f)
    dt_f = np.empty_like(t_f)
    dt_f[0] = 0.0
    dt_f[1:] = np.diff(t_f)
    zv_f = np.zeros(t_f.size, dtype=np.uint8)
    zv_f[::m] = zv_u8
    return dt_f, np.ascontiguousarray(x[:, :3]), np.ascontiguousarray(x[:, 3:]), zv_f


def run_ins(
    t_s: np.ndarray,
    accel_mps2: np.ndarray,
    gyro_radps: np.ndarray,
    zv: np.ndarray,
    c0: np.ndarray,
    params: ZuptParams | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Run the ZUPT-aided INS from the first sample with initial attitude `c0` (sensor->nav).

    Returns position (m), velocity (m/s) and Euler angles (rad), each (N, 3), and the variances
    (N, 4) of the position error (m^2, x y z) and of the heading error phi_z (rad^2). `zv` selects
    the samples that receive a zero-velocity pseudo-measurement. Below ``integration_rate_hz`` the
    mechanisation runs on cubic-spline substeps (:func:`_substeps`); the outputs are at the samples.
    """
    p = params or ZuptParams()
    t_s = np.ascontiguousarray(t_s, dtype=np.float64)
    acc = np.ascontiguousarray(accel_mps2, dtype=np.float64)
    gyr = np.ascontiguousarray(gyro_radps, dtype=np.float64)
    zv_u8 = np.ascontiguousarray(zv, dtype=np.uint8)
    dt_s = _dt_array(t_s, p.timing)
    m = substeps(t_s, p.integration_rate_hz)
    if m > 1:
        dt_s, acc, gyr, zv_u8 = _substeps(dt_s, acc, gyr, zv_u8, m)
    n = dt_s.size
    period_s = float(np.median(dt_s[1:])) * m if n > 2 else 1.0
    anchor, cap = _anchors(
        zv_u8, m, p.smooth_max_s / period_s * m, int(round(p.smooth_into_stance_s / period_s))
    )
    if not p.smoother:
        cap = 0
    p0 = np.array([p.init_pos_sigma_m] * 3 + [p.init_vel_sigma_mps] * 3 + [p.init_att_sigma_rad] * 3) ** 2
    pos, vel, eul = (np.empty((n, 3)) for _ in range(3))
    pvar = np.empty((n, 4))
    _ins_kernel(
        dt_s,
        acc,
        gyr,
        zv_u8,
        np.ascontiguousarray(c0, dtype=float),
        float(p.gravity_mps2),
        p.accel_noise_density_mps2_rthz**2,
        p.gyro_noise_density_radps_rthz**2,
        p.zupt_sigma_mps**2,
        p0,
        pos,
        vel,
        eul,
        pvar,
        anchor,
        cap,
    )
    if m > 1:
        return pos[::m].copy(), vel[::m].copy(), eul[::m].copy(), pvar[::m].copy()
    return pos, vel, eul, pvar
