"""ZUPT-aided INS: SHOE detector, attitude initialisation, the numba EKF kernel, segmentation,
the synthetic-foot recovery, the PyShoe Vicon trials and the `feetslam imu` command."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.io import loadmat
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from app.cli import main as cli_main
from app.engine.imu import ins, zupt
from app.engine.imu.imu_io import ImuFormatError, recording_from_arrays
from app.engine.sim import imu_signal
from app.engine.walk_files import parse_walk

VICON_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "imu" / "pyshoe-vicon"
TRIALS = [
    "2017-11-22-11-22-03",
    "2017-11-22-11-22-46",
    "2017-11-22-11-23-25",
    "2017-11-22-11-25-20",
    "2017-11-27-11-11-24",
    "2017-11-27-11-12-18",
    "2017-12-15-17-59-19",
    "2018-02-09-11-16-53",
]
needs_vicon = pytest.mark.skipif(not VICON_DIR.is_dir(), reason=f"PyShoe Vicon data not found at {VICON_DIR}")


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# ---------------------------------------------------------------------------------------------
# SHOE detector
# ---------------------------------------------------------------------------------------------


def _shoe_brute_force(acc, gyr, w, sa, sw, g, starts):
    """The SHOE statistic of Skog et al. (2010) literally: one window per start, plain loops."""
    out = []
    for k in starts:
        mean = [sum(acc[j][i] for j in range(k, k + w)) / w for i in range(3)]
        norm = math.sqrt(sum(m * m for m in mean))
        total = 0.0
        for j in range(k, k + w):
            total += sum((acc[j][i] - g * mean[i] / norm) ** 2 for i in range(3)) / sa**2
            total += sum(gyr[j][i] ** 2 for i in range(3)) / sw**2
        out.append(total / w)
    return np.array(out)


@pytest.mark.parametrize("w", [1, 3, 5, 8])
def test_shoe_statistic_matches_brute_force_in_both_modes(w):
    rng = np.random.default_rng(10 + w)
    n = 53
    acc = rng.normal([0.3, -0.2, 9.7], 0.5, (n, 3))
    gyr = rng.normal(0.0, 0.3, (n, 3))
    kw = dict(window_samples=w, sigma_accel_mps2=0.02, sigma_gyro_radps=0.003, gravity_mps2=9.81)
    brute_all = _shoe_brute_force(acc.tolist(), gyr.tolist(), w, 0.02, 0.003, 9.81, range(n - w + 1))
    sliding = zupt.shoe_statistic(acc, gyr, mode="sliding", **kw)
    centre = np.clip(np.arange(n) - w // 2, 0, n - w)  # window centred on each sample
    np.testing.assert_allclose(sliding, brute_all[centre], rtol=1e-12)
    block = zupt.shoe_statistic(acc, gyr, mode="block", **kw)
    n_full = (n // w) * w
    np.testing.assert_allclose(block[:n_full], np.repeat(brute_all[0:n_full:w], w), rtol=1e-12)
    assert np.all(block[n_full:] == 0.0)  # PyShoe's tail: no full window, statistic 0


def test_shoe_statistic_rejects_bad_arguments():
    a = np.zeros((4, 3)) + [0, 0, 9.8]
    with pytest.raises(ValueError, match="at least window_samples=5"):
        zupt.shoe_statistic(a, a * 0, window_samples=5)
    with pytest.raises(ValueError, match="mode"):
        zupt.shoe_statistic(a, a * 0, window_samples=2, mode="centred")


# ---------------------------------------------------------------------------------------------
# Attitude
# ---------------------------------------------------------------------------------------------


def test_rotation_and_initial_attitude_agree_with_scipy():
    rng = np.random.default_rng(20)
    for _ in range(50):
        roll, yaw = rng.uniform(-math.pi, math.pi, 2)
        pitch = rng.uniform(-1.5, 1.5)
        c = ins.rotation_from_euler(roll, pitch, yaw)
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        np.testing.assert_allclose(c, ref, atol=1e-14)
        # a sensor at rest measures the gravity reaction, +g up, in its own axes
        f_body = ref.T @ np.array([0.0, 0.0, 9.79])
        r_est, p_est = ins.initial_attitude_rad(f_body)
        assert r_est == pytest.approx(roll, abs=1e-12)
        assert p_est == pytest.approx(pitch, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# The EKF kernel against a dense textbook implementation
# ---------------------------------------------------------------------------------------------


def _reference_ins(t_s, acc, gyr, zv, c0, p: zupt.ZuptParams, record=None):
    """The same filter with dense 9x9 matrices, scipy's matrix exponential and np.linalg.inv;
    ``record`` (a dict) receives per sample the predicted and updated covariances, F and the update."""
    n = t_s.size
    c = c0.copy()
    cov = np.diag([p.init_pos_sigma_m**2] * 3 + [p.init_vel_sigma_mps**2] * 3 + [p.init_att_sigma_rad**2] * 3)
    h = np.zeros((3, 9))
    h[:, 3:6] = np.eye(3)
    r = p.zupt_sigma_mps**2 * np.eye(3)
    pos, vel = np.zeros(3), np.zeros(3)
    out_p, out_v, out_e = (np.zeros((n, 3)) for _ in range(3))
    out_var = np.zeros((n, 4))
    out_var[0] = np.diag(cov)[[0, 1, 2, 8]]
    out_e[0] = Rotation.from_matrix(c).as_euler("ZYX")[::-1]
    fn_prev = c @ acc[0]
    for k in range(1, n):
        dt = t_s[k] - t_s[k - 1]
        c = c @ expm(_skew(0.5 * (gyr[k - 1] + gyr[k]) * dt))
        fn = c @ acc[k]
        a = 0.5 * (fn_prev + fn) - [0.0, 0.0, p.gravity_mps2]
        v_new = vel + a * dt
        pos = pos + 0.5 * (vel + v_new) * dt
        vel = v_new
        f = np.eye(9)
        f[0:3, 3:6] = dt * np.eye(3)
        f[3:6, 6:9] = -dt * _skew(fn)
        q = np.diag(
            [0.0] * 3
            + [p.accel_noise_density_mps2_rthz**2 * dt] * 3
            + [p.gyro_noise_density_radps_rthz**2 * dt] * 3
        )
        cov = f @ cov @ f.T + q
        dx = np.zeros(9)
        if record is not None:
            record.setdefault("pp", {})[k] = cov.copy()
            record.setdefault("f", {})[k] = f
        if zv[k]:
            gain = cov @ h.T @ np.linalg.inv(h @ cov @ h.T + r)
            dx = gain @ (np.zeros(3) - vel)
            pos, vel = pos + dx[:3], vel + dx[3:6]
            c = expm(_skew(dx[6:9])) @ c
            cov = (np.eye(9) - gain @ h) @ cov
            fn = c @ acc[k]
        fn_prev = fn
        if record is not None:
            record.setdefault("pf", {})[k] = cov.copy()
            record.setdefault("dx", {})[k] = dx
        out_p[k], out_v[k], out_var[k] = pos, vel, np.diag(cov)[[0, 1, 2, 8]]
        out_e[k] = Rotation.from_matrix(c).as_euler("ZYX")[::-1]
    return out_p, out_v, out_e, out_var


def test_kernel_matches_dense_reference_on_a_synthetic_walk():
    rng = np.random.default_rng(30)
    w = imu_signal.simulate_walk_imu(rng, 2, rate_hz=100.0, initial_rest_s=0.5)  # 290 samples
    t = w.t_s.copy()
    t[1:] += rng.uniform(-0.002, 0.002, t.size - 1)  # jittered stamps: dt varies per sample
    zv = zupt.detect_zero_velocity(w.accel_mps2, w.gyro_radps, rate_hz=100.0)
    assert 0.2 < zv.mean() < 0.8
    p = zupt.ZuptParams(timing="timestamps", smoother=False, integration_rate_hz=1.0)  # no substeps
    roll, pitch = ins.initial_attitude_rad(w.accel_mps2[:20].mean(axis=0))
    c0 = ins.rotation_from_euler(roll, pitch, 0.0)
    got = ins.run_ins(t, w.accel_mps2, w.gyro_radps, zv, c0, p)
    ref = _reference_ins(t, w.accel_mps2, w.gyro_radps, zv, c0, p)
    for g, r, name in zip(got, ref, ("pos", "vel", "euler", "pos_and_heading_var"), strict=True):
        scale = max(1.0, float(np.abs(r).max()))
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-9 * scale, err_msg=name)
    assert np.abs(ref[0]).max() > 1.0  # the walk moved: the comparison is not of zeros


def test_smoother_matches_a_dense_rts_pass_between_stance_ends():
    """The kernel's smoothing equals a textbook Rauch-Tung-Striebel pass (np.linalg.solve) over each
    stretch between stance ends, on the dense reference filter's own covariances: x_s(j) = x_f(j) +
    P_f(j) F^T P_p(j+1)^-1 (x_s(j+1) - x_p(j+1)), from smooth_into_stance_s into the next stance
    (taken as filtered there) back to the stance end before."""
    rng = np.random.default_rng(31)
    w = imu_signal.simulate_walk_imu(rng, 3, rate_hz=100.0, initial_rest_s=0.5)
    zv = zupt.detect_zero_velocity(w.accel_mps2, w.gyro_radps, rate_hz=100.0)
    roll, pitch = ins.initial_attitude_rad(w.accel_mps2[:20].mean(axis=0))
    c0 = ins.rotation_from_euler(roll, pitch, 0.0)
    p = zupt.ZuptParams(timing="timestamps", integration_rate_hz=1.0)
    record: dict = {}
    pos_f, vel_f, _, _ = _reference_ins(w.t_s, w.accel_mps2, w.gyro_radps, zv, c0, p, record)
    pos_s, vel_s = pos_f.copy(), vel_f.copy()
    ends = np.flatnonzero(zv & ~np.append(zv[1:], False))
    starts = np.flatnonzero(zv & ~np.concatenate(([False], zv[:-1])))
    into = int(round(p.smooth_into_stance_s * 100.0))  # the pass starts this far into the stance
    start = 0
    for end, stance in zip(ends, starts, strict=True):
        e = np.zeros(9)
        for j in range(min(end, stance + into) - 1, start, -1):
            gain_t = np.linalg.solve(record["pp"][j + 1], record["f"][j + 1] @ record["pf"][j])
            e = gain_t.T @ (e + record["dx"][j + 1])
            pos_s[j] += e[:3]
            vel_s[j] += e[3:6]
        start = end
    got_pos, got_vel, _, _ = ins.run_ins(w.t_s, w.accel_mps2, w.gyro_radps, zv, c0, p)
    np.testing.assert_allclose(got_pos, pos_s, rtol=0, atol=1e-8)
    np.testing.assert_allclose(got_vel, vel_s, rtol=0, atol=1e-8)
    assert np.abs(pos_s - pos_f).max() > 1e-4  # the smoothing moved the swings


def test_smoothing_brings_the_swings_closer_to_the_truth():
    """Within each swing, measured from the stance end before it (the heading drift of the whole walk
    is the filter's and stays), the smoothed track is closer to the truth; the strides are unchanged."""
    rng = np.random.default_rng(32)
    w = imu_signal.simulate_walk_imu(rng, 12, accel_noise_mps2=0.2, gyro_noise_radps=1e-3)
    rec = recording_from_arrays(w.t_s, w.accel_mps2, w.gyro_radps)
    yaw0 = Rotation.from_matrix(w.c_world_sensor[0]).as_euler("ZYX")[0]
    true_pos = (w.pos_m - w.pos_m[0]) @ Rotation.from_euler("z", -yaw0).as_matrix().T
    swing_error_m, strides = {}, {}
    for smoother in (False, True):
        steps, traj = zupt.process_recording(rec, zupt.ZuptParams(smoother=smoother))
        err = traj.pos_m - true_pos[traj.start_index :]
        ends = np.flatnonzero(traj.zv & ~np.append(traj.zv[1:], False))
        last_end = np.searchsorted(ends, np.arange(traj.zv.size), side="right") - 1
        swing = (last_end >= 0) & ~traj.zv
        rel = err[swing] - err[ends[last_end[swing]]]
        swing_error_m[smoother] = float(np.mean(np.linalg.norm(rel, axis=1)))
        strides[smoother] = steps.d_m
    assert swing_error_m[True] < 0.75 * swing_error_m[False]  # measured 2.8 mm against 4.5 mm
    np.testing.assert_allclose(strides[True], strides[False], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Synthetic foot: the generator is right, and the filter recovers the trajectory
# ---------------------------------------------------------------------------------------------


def test_synthetic_imu_is_consistent_with_its_trajectory():
    """Noise-free samples at 2 kHz against finite differences of the true trajectory: the gyro
    against scipy's rotation between neighbours, the accelerometer against the second difference
    of position plus gravity."""
    rng = np.random.default_rng(40)
    w = imu_signal.simulate_walk_imu(
        rng,
        3,
        rate_hz=2000.0,
        accel_noise_mps2=0.0,
        gyro_noise_radps=0.0,
        accel_bias_mps2=(0, 0, 0),
        gyro_bias_radps=(0, 0, 0),
    )
    dt = w.t_s[1] - w.t_s[0]
    rot = Rotation.from_matrix(w.c_world_sensor)
    rate_fd = (rot[:-2].inv() * rot[2:]).as_rotvec() / (2 * dt)
    np.testing.assert_allclose(w.gyro_radps[1:-1], rate_fd, atol=2e-4)
    assert np.abs(w.gyro_radps).max() > 3.0  # the foot really rotates
    acc_fd = (w.pos_m[2:] - 2 * w.pos_m[1:-1] + w.pos_m[:-2]) / dt**2
    f_world = np.einsum("nij,nj->ni", w.c_world_sensor[1:-1], w.accel_mps2[1:-1])
    np.testing.assert_allclose(f_world - [0, 0, 9.80665], acc_fd, atol=2e-4)
    np.testing.assert_allclose(w.pos_m[-1] - w.pos_m[0], w.stride_d_m.sum(axis=0), atol=1e-12)


def test_filter_recovers_a_known_foot_trajectory():
    rng = np.random.default_rng(41)
    w = imu_signal.simulate_walk_imu(rng, 14)  # 200 Hz, noise and biases, sensor nearly upside down
    steps, traj = zupt.process_recording(recording_from_arrays(w.t_s, w.accel_mps2, w.gyro_radps))
    # the navigation frame: origin at the first sample, heading 0 = the sensor's initial yaw
    yaw0 = Rotation.from_matrix(w.c_world_sensor[0]).as_euler("ZYX")[0]
    to_nav = Rotation.from_euler("z", -yaw0).as_matrix()
    true_pos = (w.pos_m - w.pos_m[0]) @ to_nav.T
    true_steps = w.stride_d_m @ to_nav.T
    assert traj.start_index == 0
    assert len(steps) == len(true_steps) == 14
    np.testing.assert_allclose(steps.d_m, true_steps, atol=0.005)  # measured 1.2 mm
    np.testing.assert_allclose(traj.pos_m, true_pos, atol=0.02)  # measured 0.9 cm over 17 m
    assert float(np.mean(traj.zv == w.stance)) > 0.97
    # the stride ends at the heel strike: within 4 samples of the true touch-down (measured 3:
    # the smooth touch-down is slow enough for the detector to call it rest a little early)
    touchdowns = w.t_s[np.flatnonzero(np.diff(w.stance.astype(int)) == 1) + 1]
    np.testing.assert_allclose(steps.t_s, touchdowns, atol=0.021)
    # Euler roll/pitch at rest equal the truth (yaw relative to the start)
    true_eul = Rotation.from_matrix(w.c_world_sensor).as_euler("ZYX")
    np.testing.assert_allclose(traj.euler_rad[-1, :2], true_eul[-1, [2, 1]], atol=5e-3)


def test_nominal_timing_removes_timestamp_jitter():
    """A steadily clocked IMU with jittery (+-1.5 ms) host stamps: integrating over each pair of
    stamps costs millimetres per stride, the mean interval recovers the clean result."""
    rng = np.random.default_rng(70)
    w = imu_signal.simulate_walk_imu(rng, 10)
    yaw0 = Rotation.from_matrix(w.c_world_sensor[0]).as_euler("ZYX")[0]
    true_steps = w.stride_d_m @ Rotation.from_euler("z", -yaw0).as_matrix().T
    t_jit = w.t_s + rng.uniform(-0.0015, 0.0015, w.t_s.size)
    rec = recording_from_arrays(t_jit, w.accel_mps2, w.gyro_radps)
    err = {}
    for timing in ("timestamps", "nominal"):
        steps, _ = zupt.process_recording(rec, dataclasses.replace(zupt.ZuptParams(), timing=timing))
        assert len(steps) == 10
        err[timing] = float(np.abs(steps.d_m - true_steps).max())
    assert err["nominal"] < 0.0015  # measured 0.65 mm
    assert err["timestamps"] < 0.01  # measured 3.3 mm
    assert err["nominal"] < err["timestamps"] / 2


def test_nominal_intervals_keep_gaps():
    t = np.array([0.0, 0.011, 0.019, 0.030, 0.5, 0.511, 0.520])
    dt = ins._dt_array(t, "nominal")
    ordinary = np.mean([0.011, 0.008, 0.011, 0.011, 0.009])
    np.testing.assert_allclose(dt, [0.0, ordinary, ordinary, ordinary, 0.47, ordinary, ordinary], rtol=1e-12)
    np.testing.assert_allclose(ins._dt_array(t, "timestamps")[1:], np.diff(t), rtol=0)


def test_without_zupts_the_same_walk_drifts_far():
    """The recovery above is the ZUPTs' doing: with updates only in the initial rest, the free
    inertial solution of the same walk ends about a metre off (measured 1.10 m; 1 cm with ZUPTs)."""
    rng = np.random.default_rng(41)
    w = imu_signal.simulate_walk_imu(rng, 14)
    zv = np.zeros(w.t_s.size, dtype=bool)
    zv[:200] = True
    roll, pitch = ins.initial_attitude_rad(w.accel_mps2[:200].mean(axis=0))
    pos, *_ = ins.run_ins(w.t_s, w.accel_mps2, w.gyro_radps, zv, ins.rotation_from_euler(roll, pitch, 0.0))
    yaw0 = Rotation.from_matrix(w.c_world_sensor[0]).as_euler("ZYX")[0]
    true_end = Rotation.from_euler("z", -yaw0).apply(w.pos_m[-1] - w.pos_m[0])
    assert np.linalg.norm(pos[-1] - true_end) > 0.5


# ---------------------------------------------------------------------------------------------
# Stride segmentation and the pipeline's input checks
# ---------------------------------------------------------------------------------------------


def test_segment_strides_on_a_hand_made_walk():
    t = np.arange(400) * 0.01  # 100 Hz, min_swing 0.1 s = 10 samples
    zv = np.zeros(400, dtype=bool)
    stances = [(0, 50), (80, 100), (103, 110), (150, 170), (200, 260), (300, 320), (350, 400)]
    for a, b in stances:
        zv[a:b] = True
    anchors = np.array(
        [
            [0, 0, 0],
            [1.0, 0.2, 0.0],
            [2.2, 0.1, 0.17],
            [2.21, 0.12, 0.17],
            [3.0, -0.5, 0.17],
            [3.0, -1.5, 0.0],
        ]
    )
    # foot positions: constant in each (merged) stance, anything in between
    merged = [(0, 50), (80, 110), (150, 170), (200, 260), (300, 320), (350, 400)]
    pos = np.full((400, 3), np.nan)
    for (a, b), x in zip(merged, anchors, strict=True):
        pos[a:b] = x
    gaps = np.isnan(pos[:, 0])
    pos[gaps] = 7.0  # swing values never matter
    p = dataclasses.replace(zupt.ZuptParams(), min_stride_m=0.05)
    steps = zupt.segment_strides(t, pos, zv, p)
    np.testing.assert_array_equal(np.asarray(steps.stance_intervals), merged)
    # stride 3 (2.2 -> 2.21 m) is under 5 cm: carried into the next stride
    expect = np.diff(anchors, axis=0)
    expect = np.vstack((expect[:2], expect[2] + expect[3], expect[4]))
    np.testing.assert_allclose(steps.d_m, expect, atol=1e-15)
    np.testing.assert_allclose(steps.t_s, t[[80, 150, 300, 350]])
    np.testing.assert_allclose(steps.d_m.sum(axis=0), anchors[-1] - anchors[0], atol=1e-15)
    # with the merging off every stance-to-stance interval is a step
    steps_all = zupt.segment_strides(t, pos, zv, dataclasses.replace(p, min_stride_m=0.0))
    np.testing.assert_allclose(steps_all.d_m, np.diff(anchors, axis=0), atol=1e-15)


def test_pipeline_rejects_recordings_it_cannot_use():
    rng = np.random.default_rng(50)
    w = imu_signal.simulate_walk_imu(rng, 3)
    rec_g = recording_from_arrays(w.t_s, w.accel_mps2 / 9.80665, w.gyro_radps)
    with pytest.raises(ImuFormatError, match="accelerometer unit"):
        zupt.process_recording(rec_g)
    rec_deg = recording_from_arrays(w.t_s, w.accel_mps2, np.rad2deg(w.gyro_radps))
    with pytest.raises(ImuFormatError, match="gyroscope unit"):
        zupt.process_recording(rec_deg)
    # never at rest: a sensor shaken hard the whole time (no quiet valley in any cycle)
    shake = np.random.default_rng(1)
    moving = recording_from_arrays(
        w.t_s,
        w.accel_mps2 + shake.normal(0, 3.0, w.accel_mps2.shape),
        shake.normal(0, 2.0, w.gyro_radps.shape),
    )
    with pytest.raises(zupt.NoStaticIntervalError, match="no static interval"):
        zupt.process_recording(moving)


def test_filter_starts_at_the_first_static_interval():
    rng = np.random.default_rng(51)
    w = imu_signal.simulate_walk_imu(rng, 4)
    gyr = w.gyro_radps.copy()
    gyr[:60] += [0.0, 1.0, 0.0]  # the first 0.3 s are not at rest
    steps, traj = zupt.process_recording(recording_from_arrays(w.t_s, w.accel_mps2, gyr))
    assert 59 <= traj.start_index <= 66  # within the detector's half window (25 ms) of the motion
    assert traj.t_s[0] == w.t_s[traj.start_index]
    assert len(steps) == 4


def test_outputs_round_trip_through_the_walk_format():
    rng = np.random.default_rng(52)
    w = imu_signal.simulate_walk_imu(rng, 5)
    steps, traj = zupt.process_recording(recording_from_arrays(w.t_s, w.accel_mps2, w.gyro_radps))
    text = zupt.walk_csv(steps)
    assert text.splitlines()[0] == "t_s,dx_m,dy_m,dz_m,heading_sigma_rad,pos_sigma_m,flag"
    walk = parse_walk(text)
    np.testing.assert_array_equal(walk.heading_sigma_rad, steps.heading_sigma_rad)
    np.testing.assert_array_equal(walk.pos_sigma_m, steps.pos_sigma_m)
    np.testing.assert_array_equal(walk.flag, steps.flag)
    assert np.all(steps.heading_sigma_rad > 0) and np.all(steps.pos_sigma_m > 0)
    np.testing.assert_array_equal(walk.dx_m, steps.d_m[:, 0])
    np.testing.assert_array_equal(walk.dz_m, steps.d_m[:, 2])
    np.testing.assert_array_equal(walk.t_s, steps.t_s)
    tab = np.loadtxt(zupt.trajectory_csv(traj).splitlines(), delimiter=",", skiprows=1)
    assert tab.shape == (traj.t_s.size, 11)
    np.testing.assert_allclose(tab[:, 1:4], traj.pos_m, atol=5e-7)
    np.testing.assert_array_equal(tab[:, 10].astype(bool), traj.zv)


def test_alignment_and_error_metric():
    rng = np.random.default_rng(53)
    ref = np.cumsum(rng.normal(0, 0.1, (300, 3)), axis=0)
    ang = 1.1
    rz = np.array([[math.cos(ang), -math.sin(ang), 0], [math.sin(ang), math.cos(ang), 0], [0, 0, 1]])
    est = (ref - ref[0]) @ rz.T + [5.0, -2.0, 1.0]
    aligned, ref0 = zupt.align_start_pose(est, ref)
    np.testing.assert_allclose(aligned, ref - ref[0], atol=1e-12)
    assert zupt.armse_m(aligned, ref0) == pytest.approx(0.0, abs=1e-12)
    # the metric: mean over samples of sqrt(mean of squared x, y errors)
    err = rng.normal(0, 0.05, (300, 3))
    expected = np.mean([math.sqrt((e[0] ** 2 + e[1] ** 2) / 2) for e in err])
    assert zupt.armse_m(ref + err, ref) == pytest.approx(expected, rel=1e-12)
    expected3 = np.mean([math.sqrt((e @ e) / 3) for e in err])
    assert zupt.armse_m(ref + err, ref, dims=3) == pytest.approx(expected3, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# The PyShoe Vicon trials
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def vicon_trials():
    return {name: loadmat(VICON_DIR / f"{name}.mat") for name in TRIALS}


def _pyshoe_params(trial) -> zupt.ZuptParams:
    return dataclasses.replace(
        zupt.ZuptParams(), **zupt.PYSHOE_VICON_DETECTOR, threshold=float(trial["G_shoe_opt"].item())
    )


def _vicon_error(trial, params: zupt.ZuptParams) -> tuple[float, int]:
    """PyShoe's 2-D ARMSE of our trajectory against Vicon after aligning the start pose.

    The dataset's Vicon positions have the opposite handedness to its (right-handed) IMU axes;
    PyShoe's own output is left-handed too (NED with z negated), so its published errors compare
    like with like. We flip Vicon's y axis to get a right-handed, z-up reference.
    """
    imu = trial["imu"]
    rec = recording_from_arrays(trial["ts"].ravel(), imu[:, :3], imu[:, 3:])
    steps, traj = zupt.process_recording(rec, params)
    ref = trial["gt"][traj.start_index :] * [1.0, -1.0, 1.0]
    est, ref = zupt.align_start_pose(traj.pos_m, ref)
    return zupt.armse_m(est, ref), len(steps)


@needs_vicon
@pytest.mark.parametrize("name", TRIALS)
def test_detector_reproduces_pyshoe_labels(vicon_trials, name):
    trial = vicon_trials[name]
    labels = trial["zv_shoe_opt"].ravel().astype(bool)
    imu = trial["imu"]
    p = _pyshoe_params(trial)
    block = zupt.detect_zero_velocity(imu[:, :3], imu[:, 3:], p)
    assert np.mean(block == labels) >= 0.999  # measured: 1.0 on every trial
    sliding = zupt.detect_zero_velocity(imu[:, :3], imu[:, 3:], p, detector_mode="sliding")
    assert np.mean(sliding == labels) >= 0.95  # measured: 0.985 .. 0.9998


@needs_vicon
@pytest.mark.parametrize("name", TRIALS)
def test_trajectory_stays_close_to_vicon(vicon_trials, name):
    """At PyShoe's optimal SHOE threshold our ARMSE is within 30% of the published one (measured
    ratios 0.82 .. 1.16); with the default (adaptive) detector within a factor 2.5 (0.67 .. 2.05)."""
    trial = vicon_trials[name]
    published_m = float(trial["trial_error"].ravel()[0])
    err_m, n_steps = _vicon_error(trial, _pyshoe_params(trial))
    assert err_m / published_m <= 1.3
    assert err_m <= 0.08
    if name != "2018-02-09-11-16-53":  # the slow trial: the foot barely leaves the ground
        assert n_steps >= 14
    err_default_m, _ = _vicon_error(trial, zupt.ZuptParams())
    assert err_default_m / published_m <= 2.5


RUNNING = {
    "2017-12-15-18-03-05",
    "2017-11-27-11-13-41",
    "2017-11-27-11-18-11",
    "2017-11-27-11-11-53",
    "2017-11-27-11-22-22",
    "2017-12-15-18-02-28",
    "2017-11-27-11-25-12",
}


def _decimate(trial, factor: int, average: bool):
    """Every ``factor``-th sample (the data README's decimation) or the mean of each block of
    ``factor`` (what a sensor with its own anti-alias filter records at the lower rate)."""
    ts, imu, gt = trial["ts"].ravel(), trial["imu"], trial["gt"] * [1.0, -1.0, 1.0]
    if not average:
        return ts[::factor], imu[::factor], gt[::factor]
    n = ts.size // factor * factor
    return (
        ts[:n].reshape(-1, factor).mean(axis=1),
        imu[:n].reshape(-1, factor, 6).mean(axis=1),
        gt[:n].reshape(-1, factor, 3).mean(axis=1),
    )


@pytest.mark.slow
@needs_vicon
def test_every_vicon_trial_converts_at_every_rate_with_the_defaults():
    """All 20 trials (walking, running, slow) at 200, 100 and 50 Hz with default settings: every one
    converts, and the ratios of our 2-D ARMSE to the published SHOE error hold the measured means
    (bench/zupt_bench.py gives the per-trial table): 200 Hz mean 0.99, every running trial <= 1.5
    (at most 1.42); 100 Hz block-averaged 1.00, every 2nd sample 1.45 (the loss is aliasing, not
    detection: see bench/RESULTS.md)."""
    ratios: dict[tuple[int, bool], dict[str, float]] = {}
    for path in sorted(VICON_DIR.glob("*.mat")):
        trial = loadmat(path)
        published_m = float(trial["trial_error"].ravel()[0])
        for factor, average in ((1, False), (2, False), (2, True), (4, False), (4, True)):
            t, imu, gt = _decimate(trial, factor, average)
            steps, traj = zupt.process_recording(recording_from_arrays(t, imu[:, :3], imu[:, 3:]))
            assert len(steps) >= 2, (path.stem, factor)
            zupt.steps_to_walk(steps)  # a valid walk: no stride over the limit
            est, ref = zupt.align_start_pose(traj.pos_m, gt[traj.start_index :])
            ratios.setdefault((factor, average), {})[path.stem] = zupt.armse_m(est, ref) / published_m
    assert len(ratios[(1, False)]) == 20
    at_200 = ratios[(1, False)]
    assert np.mean(list(at_200.values())) <= 1.0
    assert max(at_200[name] for name in RUNNING) <= 1.5
    assert np.mean(list(ratios[(2, True)].values())) <= 1.05
    assert np.mean(list(ratios[(2, False)].values())) <= 1.5
    assert np.mean(list(ratios[(4, True)].values())) <= 1.1


# ---------------------------------------------------------------------------------------------
# The `feetslam imu` command
# ---------------------------------------------------------------------------------------------


def _write_recording(
    path: Path, w: imu_signal.SyntheticWalk, names=("t_s", "ax", "ay", "az", "gx", "gy", "gz")
) -> None:
    acc_g = w.accel_mps2 / 9.80665
    gyr_deg = np.rad2deg(w.gyro_radps)
    with open(path, "w") as fh:
        fh.write(",".join(names) + "\n")
        for t, a, g in zip(w.t_s, acc_g, gyr_deg, strict=True):
            fh.write(f"{t:.5f},{a[0]:.7f},{a[1]:.7f},{a[2]:.7f},{g[0]:.5f},{g[1]:.5f},{g[2]:.5f}\n")


def test_cli_converts_a_recording(tmp_path, capsys):
    rng = np.random.default_rng(60)
    w = imu_signal.simulate_walk_imu(rng, 6)
    rec_path = tmp_path / "rec.csv"
    _write_recording(rec_path, w, names=("time", "ax", "ay", "az", "wx", "wy", "wz"))
    walk_path, traj_path = tmp_path / "walk.csv", tmp_path / "traj.csv"
    code = cli_main(
        [
            "imu",
            str(rec_path),
            "--accel-units",
            "g",
            "--gyro-units",
            "deg/s",
            "--time-col",
            "time",
            "--gyro-cols",
            "wx,wy,wz",
            "--walk-out",
            str(walk_path),
            "--trajectory-out",
            str(traj_path),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "6 strides" in out
    walk = parse_walk(walk_path.read_bytes())
    assert walk.n_steps == 6
    yaw0 = Rotation.from_matrix(w.c_world_sensor[0]).as_euler("ZYX")[0]
    true_len_m = np.hypot(w.stride_d_m[:, 0], w.stride_d_m[:, 1])
    np.testing.assert_allclose(walk.step_lengths_m(), true_len_m, atol=0.01)
    true_heading = np.arctan2(w.stride_d_m[:, 1], w.stride_d_m[:, 0]) - yaw0
    dh = np.angle(np.exp(1j * (walk.step_headings_rad() - true_heading)))
    assert np.abs(dh).max() < 0.02
    traj = np.loadtxt(traj_path, delimiter=",", skiprows=1)
    assert traj.shape == (w.t_s.size, 11)


def test_cli_errors_exit_2_with_one_line(tmp_path, capsys):
    rng = np.random.default_rng(61)
    w = imu_signal.simulate_walk_imu(rng, 2)
    rec_path = tmp_path / "rec.csv"
    _write_recording(rec_path, w)
    lines = rec_path.read_text().splitlines()
    lines[40] = "0.195,0.1,0.2,bad,1,2,3"
    bad_path = tmp_path / "bad.csv"
    bad_path.write_text("\n".join(lines) + "\n")
    walk_path = str(tmp_path / "walk.csv")
    assert (
        cli_main(
            ["imu", str(bad_path), "--accel-units", "g", "--gyro-units", "deg/s", "--walk-out", walk_path]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "line 41: column 'az' is not a number" in err
    # wrong units: g data read as m/s^2
    assert cli_main(["imu", str(rec_path), "--walk-out", walk_path]) == 2
    assert "accelerometer unit" in capsys.readouterr().err
    assert cli_main(["imu", str(tmp_path / "missing.csv"), "--walk-out", walk_path]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not Path(walk_path).exists()
