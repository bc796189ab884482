"""Settings of the raw-IMU pipeline (detector, ZUPT-aided EKF, segmentation) with their sources."""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.engine.imu.imu_io import STANDARD_GRAVITY_MPS2

_PYSHOE_DT_S = 1.0 / 200.0  # PyShoe's process noise is tuned per 200 Hz sample


@dataclass(frozen=True)
class ZuptParams:
    """All tunables of the pipeline, in explicit units; the defaults and where they come from.

    Detector (SHOE, the GLRT of Skog et al., IEEE T-BME 2010): the statistic of a window of W
    samples is T = (1/W) sum_k [ |a_k - g a_bar/|a_bar||^2 / sigma_a^2 + |w_k|^2 / sigma_w^2 ], zero
    velocity when T < threshold. sigma_a = 0.01 m/s^2 and sigma_w = 0.1 deg/s are Skog's
    (OpenShoe's) noise figures; W = 5 samples (25 ms at 200 Hz) is PyShoe's. Threshold 1e5
    (dimensionless, for these sigmas): of 3e4 .. 2e6 it gave the lowest mean ratio of our error to
    PyShoe's published per-trial errors on its eight Vicon trials (bench/RESULTS.md, zupt_bench.py).
    PyShoe's own thresholds (`G_shoe_opt`) refer to its sigmas, sigma_a = 0.00098 m/s^2 and
    sigma_w = 0.005 deg/s: use PYSHOE_VICON_DETECTOR with them.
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
