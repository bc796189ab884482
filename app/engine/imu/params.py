"""Settings of the raw-IMU pipeline (detector, ZUPT-aided EKF, segmentation) with their sources."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, ClassVar, Literal

from annotated_types import Ge, Gt, Le
from pydantic import Field
from pydantic.dataclasses import dataclass

from app.engine import params as pt
from app.engine.imu.imu_io import STANDARD_GRAVITY_MPS2
from app.engine.params import Int, Real

_PYSHOE_DT_S = 1.0 / 200.0  # PyShoe's process noise is tuned per 200 Hz sample
#: Gravity on the Earth's surface lies within this range, m/s^2.
GRAVITY_RANGE_MPS2 = (9.7, 9.9)


@dataclass(frozen=True, config=pt.CONFIG)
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
    Filter: PyShoe's tuning (process noise, ZUPT std, initial covariance), see the descriptions.
    """

    LABEL: ClassVar[str] = "ZUPT"

    # --- zero-velocity detector (SHOE / GLRT) ---
    window_samples: Annotated[
        Int, Ge(1), Le(1000), Field(description="SHOE window length, samples (5: 25 ms at 200 Hz, PyShoe's)")
    ] = 5
    sigma_accel_mps2: Annotated[
        Real, Gt(0), Le(10), Field(description="SHOE: accelerometer noise sigma_a, m/s^2")
    ] = 0.01
    sigma_gyro_radps: Annotated[
        Real, Gt(0), Le(1), Field(description="SHOE: gyroscope noise sigma_w, rad/s")
    ] = math.radians(0.1)
    detector_gravity_mps2: Annotated[
        Real,
        Ge(GRAVITY_RANGE_MPS2[0]),
        Le(GRAVITY_RANGE_MPS2[1]),
        Field(description="SHOE: gravity g of the statistic, m/s^2"),
    ] = STANDARD_GRAVITY_MPS2
    threshold: Annotated[
        Real,
        Gt(0),
        Le(1e12),
        Field(
            description="SHOE zero-velocity threshold (dimensionless, for these sigmas): statistic below "
            "it = foot at rest"
        ),
    ] = 1.0e5
    detector_mode: Annotated[
        Literal["sliding", "block"],
        Field(description="SHOE windows centred on each sample, or PyShoe's non-overlapping blocks"),
    ] = "sliding"
    # --- ZUPT-aided error-state EKF ---
    gravity_mps2: Annotated[
        Real,
        Ge(GRAVITY_RANGE_MPS2[0]),
        Le(GRAVITY_RANGE_MPS2[1]),
        Field(description="EKF: local gravity, m/s^2"),
    ] = STANDARD_GRAVITY_MPS2
    accel_noise_density_mps2_rthz: Annotated[
        Real,
        Gt(0),
        Le(10),
        Field(
            description="EKF: white-noise density of the specific force (velocity random walk), "
            "m/s^2/sqrt(Hz); PyShoe's 0.5 m/s^2 per sample at 200 Hz"
        ),
    ] = 0.5 * math.sqrt(_PYSHOE_DT_S)
    gyro_noise_density_radps_rthz: Annotated[
        Real,
        Gt(0),
        Le(1),
        Field(
            description="EKF: white-noise density of the angular rate (angle random walk), rad/s/sqrt(Hz); "
            "PyShoe's 0.5 deg/s per sample at 200 Hz"
        ),
    ] = math.radians(0.5) * math.sqrt(_PYSHOE_DT_S)
    zupt_sigma_mps: Annotated[
        Real, Gt(0), Le(1), Field(description="EKF: std of the zero-velocity pseudo-measurement, m/s")
    ] = 0.01
    init_pos_sigma_m: Annotated[Real, Ge(0), Le(10), Field(description="EKF: initial position std, m")] = 1e-5
    init_vel_sigma_mps: Annotated[
        Real, Ge(0), Le(10), Field(description="EKF: initial velocity std, m/s")
    ] = 1e-5
    init_att_sigma_rad: Annotated[
        Real, Ge(0), Le(math.pi), Field(description="EKF: initial attitude std, rad")
    ] = math.radians(0.1)
    timing: Annotated[
        Literal["timestamps", "nominal"],
        Field(
            description="integrate over each pair of timestamps, or over their mean interval (for jittery "
            "stamps of a steadily clocked IMU)"
        ),
    ] = "timestamps"
    # --- initialisation and segmentation ---
    min_static_s: Annotated[
        Real, Ge(0), Le(60), Field(description="the initial static interval must last at least this long, s")
    ] = 0.1
    min_swing_s: Annotated[
        Real,
        Ge(0),
        Le(10),
        Field(description="shorter breaks in a stance are not a step (closed for segmentation), s"),
    ] = 0.1
    min_stride_m: Annotated[
        Real,
        Ge(0),
        Le(3),
        Field(description="shorter strides are merged into the next one (fidgets, shuffles), m"),
    ] = 0.05

    @classmethod
    def from_dict(cls, data: Mapping | None) -> ZuptParams:
        return pt.from_dict(cls, data)

    def to_dict(self) -> dict:
        return pt.to_dict(self)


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
