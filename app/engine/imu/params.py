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
from app.engine.params import Real

_PYSHOE_DT_S = 1.0 / 200.0  # PyShoe's process noise is tuned per 200 Hz sample
#: Gravity on the Earth's surface lies within this range, m/s^2.
GRAVITY_RANGE_MPS2 = (9.7, 9.9)


@dataclass(frozen=True, config=pt.CONFIG)
class ZuptParams:
    """All tunables of the pipeline, in explicit units; the defaults and where they come from.

    Detector (:mod:`app.engine.imu.detector`): the SHOE statistic of Skog et al. (IEEE T-BME 2010)
    over a window in seconds, normalised by the sensor's own noise (estimated from the recording's
    quietest windows unless given), against a threshold chosen per stance from the valleys of its
    logarithm, or a fixed ``threshold``. The adaptive constants (``*_dec``: decades of log10 T) were
    tuned on half of the PyShoe Vicon trials and validated on the other half (bench/RESULTS.md,
    zupt_bench.py). PyShoe's own thresholds (``G_shoe_opt``) refer to its sigmas and 5-sample
    block windows: use PYSHOE_VICON_DETECTOR with them.
    Filter: PyShoe's tuning (process noise, ZUPT std, initial covariance), see the descriptions.
    """

    LABEL: ClassVar[str] = "ZUPT"

    # --- zero-velocity detector (SHOE / GLRT) ---
    window_s: Annotated[
        Real, Gt(0), Le(2), Field(description="SHOE window length, s (at least one sample)")
    ] = 0.05
    sigma_accel_mps2: Annotated[
        Annotated[Real, Gt(0), Le(10)] | None,
        Field(description="SHOE: accelerometer noise sigma_a, m/s^2; null: estimated from the recording"),
    ] = None
    sigma_gyro_radps: Annotated[
        Annotated[Real, Gt(0), Le(1)] | None,
        Field(description="SHOE: gyroscope noise sigma_w, rad/s; null: estimated from the recording"),
    ] = None
    detector_gravity_mps2: Annotated[
        Annotated[Real, Ge(GRAVITY_RANGE_MPS2[0] * 0.5), Le(GRAVITY_RANGE_MPS2[1] * 2)] | None,
        Field(
            description="SHOE: gravity g of the statistic, m/s^2 (the sensor's own reading of 1 g); null: "
            "estimated from the recording"
        ),
    ] = None
    threshold: Annotated[
        Annotated[Real, Gt(0), Le(1e12)] | None,
        Field(
            description="fixed SHOE zero-velocity threshold (dimensionless, for the sigmas in force): "
            "statistic below it = foot at rest; null: chosen per stance from the data"
        ),
    ] = None
    detector_mode: Annotated[
        Literal["sliding", "block"],
        Field(description="SHOE windows centred on each sample, or PyShoe's non-overlapping blocks"),
    ] = "sliding"
    noise_window_s: Annotated[
        Real, Gt(0), Le(10), Field(description="noise estimate: window length, s (at least 3 samples)")
    ] = 0.1
    noise_quantile_pct: Annotated[
        Real,
        Gt(0),
        Le(100),
        Field(description="noise estimate: the quietest this many percent of the windows are at rest, %"),
    ] = 1.0
    valley_prominence_dec: Annotated[
        Real,
        Gt(0),
        Le(10),
        Field(description="adaptive: a stance is a valley of log10 T at least this prominent, decades"),
    ] = 1.75
    valley_margin_dec: Annotated[
        Real,
        Ge(0),
        Le(10),
        Field(description="adaptive: samples within this much of a valley's minimum are at rest, decades"),
    ] = 0.5
    min_cycle_s: Annotated[
        Real, Ge(0), Le(10), Field(description="adaptive: valleys (stances) are at least this far apart, s")
    ] = 0.3
    stance_cap_dec: Annotated[
        Real, Le(20), Field(description="adaptive: a stance never reaches above log10 T = this, decades")
    ] = 5.5
    rest_floor_dec: Annotated[
        Real, Le(20), Field(description="adaptive: below log10 T = this the foot is always at rest, decades")
    ] = 3.0
    peak_window_s: Annotated[
        Real, Gt(0), Le(600), Field(description="adaptive: window of the local swing-peak level, s")
    ] = 10.0
    peak_percentile: Annotated[
        Real,
        Gt(50),
        Le(100),
        Field(description="adaptive: the swing-peak level is this percentile of log10 T"),
    ] = 98.0
    cap_below_peak_dec: Annotated[
        Real,
        Ge(0),
        Le(20),
        Field(description="adaptive: a stance stays this far below the local swing peaks, decades"),
    ] = 1.5
    floor_below_peak_dec: Annotated[
        Real,
        Ge(0),
        Le(20),
        Field(description="adaptive: the always-at-rest level stays this far below the swing peaks, decades"),
    ] = 3.5
    # --- gait-cycle check ---
    max_stride_m: Annotated[
        Real,
        Gt(0),
        Le(10),
        Field(description="gait check: a longer stride is re-detected, else split, else flagged, m"),
    ] = 4.0
    max_stride_duration_factor: Annotated[
        Real,
        Gt(1),
        Le(100),
        Field(
            description="gait check: a stride lasting this many times its neighbours' median is re-detected "
            "(a missed stance joins two strides)"
        ),
    ] = 1.8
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
    smoother: Annotated[
        pt.Bool,
        Field(
            description="EKF: Rauch-Tung-Striebel smoothing of the full-rate trajectory between stance ends "
            "(the strides, from stance end to stance end, are the filter's)"
        ),
    ] = True
    smooth_max_s: Annotated[
        Real,
        Ge(0),
        Le(600),
        Field(description="EKF: stretches between stance ends longer than this are not smoothed, s"),
    ] = 30.0
    smooth_into_stance_s: Annotated[
        Real,
        Ge(0),
        Le(60),
        Field(
            description="EKF: the smoothing of a swing starts this far into the next stance (its first "
            "ZUPTs carry what the swing needs), s"
        ),
    ] = 0.1
    integration_rate_hz: Annotated[
        Real,
        Gt(0),
        Le(10_000),
        Field(
            description="EKF: a recording sampled slower is integrated on cubic-spline substeps at this rate "
            "at least, Hz"
        ),
    ] = 200.0
    timing: Annotated[
        Literal["auto", "timestamps", "nominal"],
        Field(
            description="integrate over each pair of timestamps, or over their mean interval (for jittery "
            "stamps of a steadily clocked IMU); auto: nominal when the stamps jitter by over 2 % of the "
            "period"
        ),
    ] = "auto"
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
    "window_s": 0.025,
    "sigma_accel_mps2": 0.00098,
    "sigma_gyro_radps": 8.7266463e-5,
    "detector_gravity_mps2": 9.8029,
    "detector_mode": "block",
}
