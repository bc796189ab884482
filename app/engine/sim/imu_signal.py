"""Synthetic foot-mounted IMU recordings from a known foot trajectory (tests and benchmarks of the
ZUPT-aided INS): strides of smooth swing and flat stance, a mounted sensor, noise and biases."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.engine.imu.imu_io import STANDARD_GRAVITY_MPS2
from app.engine.imu.ins import rotation_from_euler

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
    return np.column_stack((droll - dyaw * sp, dpitch * cr + dyaw * cp * sr, -dpitch * sr + dyaw * cp * cr))


def _rot_zyx(roll, pitch, yaw) -> np.ndarray:
    """Stack of Rz(yaw) Ry(pitch) Rx(roll) for arrays of angles, shape (n, 3, 3)."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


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
    stride_range_m: tuple[float, float] = (0.8, 1.5),
) -> SyntheticWalk:
    """Simulate a foot: rest, then strides of random length (uniform in ``stride_range_m``), turn and
    rise, each a swing (smooth translation with a lift and a heel-off / toe-up pitch) and a flat stance.
    :func:`simulate_run_imu` gives running gait (short stance, long fast swing).

    The sensor is mounted with a fixed rotation (by default nearly upside down, as in PyShoe); the
    IMU measures f = C^T (a + [0, 0, g]) and the body rate, plus white noise and constant biases.
    """
    dt_s = 1.0 / rate_hz
    n_sw, n_st, n_0 = (int(round(x * rate_hz)) for x in (swing_s, stance_s, initial_rest_s))
    swing_s = n_sw * dt_s  # the swing as sampled: its derivatives must match its samples at any rate
    lengths_m = rng.uniform(*stride_range_m, n_strides)
    turns_rad = rng.uniform(-0.5, 0.5, n_strides)
    rises_m = np.where(rng.random(n_strides) < 0.2, rng.choice([-0.17, 0.17], n_strides), 0.0)
    yaw0 = 0.0
    pos = np.zeros(3)
    names = ("p", "v", "a", "roll", "pitch", "yaw", "droll", "dpitch", "dyaw", "stance")
    segs: dict[str, list[np.ndarray]] = {k: [] for k in names}

    def rest(n, yaw):
        segs["p"].append(np.tile(pos, (n, 1)))
        for k in ("v", "a"):
            segs[k].append(np.zeros((n, 3)))
        for k, val in (
            ("roll", 0.0),
            ("pitch", 0.0),
            ("yaw", yaw),
            ("droll", 0.0),
            ("dpitch", 0.0),
            ("dyaw", 0.0),
        ):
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
    w_motion = _euler_rates_to_body(cat["roll"], cat["pitch"], cat["droll"], cat["dpitch"], cat["dyaw"])
    gyro = w_motion @ c_mount  # C_mount^T w for each row
    f_world = cat["a"] + np.array([0.0, 0.0, gravity_mps2])
    accel = np.einsum("nji,nj->ni", c_ws, f_world)
    accel += np.asarray(accel_bias_mps2) + accel_noise_mps2 * rng.standard_normal((n, 3))
    gyro = gyro + np.asarray(gyro_bias_radps) + gyro_noise_radps * rng.standard_normal((n, 3))
    return SyntheticWalk(
        np.arange(n) * dt_s, accel, gyro, cat["p"], c_ws, cat["stance"], np.asarray(strides).reshape(-1, 3)
    )


def simulate_run_imu(rng: np.random.Generator, n_strides: int = 10, **kwargs) -> SyntheticWalk:
    """Running gait: strides of 2-3.5 m, a 0.2 s stance (the foot is on the ground for a fifth of the
    cycle; both feet are in the air between the two feet's stances), a 0.45 s swing with a 0.25 m
    lift and a large pitch swing. Keywords override these as in :func:`simulate_walk_imu`."""
    run = {
        "stride_range_m": (2.0, 3.5),
        "stance_s": 0.2,
        "swing_s": 0.45,
        "lift_m": 0.25,
        "pitch_amp_rad": 1.0,
    }
    return simulate_walk_imu(rng, n_strides, **{**run, **kwargs})
