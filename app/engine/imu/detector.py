"""Zero-velocity (stance) detection for a foot-mounted IMU at any sample rate and gait.

The statistic is SHOE, the generalised likelihood ratio test of Skog, Handel, Nilsson and Rantakokko,
"Zero-velocity detection: an algorithm evaluation", IEEE Trans. Biomed. Eng. 57(11), 2010, eq. 10:
for a window of W samples, T = (1/W) sum_k [|a_k - g a_bar/|a_bar||^2 / sigma_a^2 + |w_k|^2 / sigma_w^2].
Three choices make one threshold mean the same for every sensor and rate:

- the window is given in seconds (W = window_s x rate), and sigma_a, sigma_w and g are the sensor's
  own, estimated from the quietest windows of the recording (:func:`estimate_noise`) unless given,
  so that T is about 6 (its degrees of freedom) wherever the foot rests, whatever the rate;
- the decision works on log10 T, in decades above that rest level;
- the threshold is chosen from the data, per stance (:func:`adaptive_zero_velocity`). Walking,
  running, stairs and shuffling differ by orders of magnitude in how still a stance is: PyShoe's
  per-trial optimal thresholds span a factor 400 (Wagstaff, Peretroukhin and Kelly, "Robust
  data-driven zero-velocity detection for foot-mounted inertial navigation", IEEE Sensors J.
  20(2), 2020; their 2017 IPIN paper classifies the motion to pick one of several thresholds). Here
  every valley of log T that stands out of its gait cycle (a prominence of ``valley_prominence_dec``
  decades, cycles at least ``min_cycle_s`` apart) is a stance, and the samples around it within
  ``valley_margin_dec`` of its minimum are at rest. Two levels from the local swing peaks (the
  ``peak_percentile`` percentile of log T over ``peak_window_s``) bound it: a valley never reaches
  above ``min(stance_cap_dec, peak - cap_below_peak_dec)``, and everything below
  ``min(rest_floor_dec, peak - floor_below_peak_dec)`` is at rest (standing still, long stances).
  In slow motion, whose swings hardly rise above rest, both levels fall with the peaks. The bimodal
  split of stance and swing is thus found per gait cycle, not fixed per recording.

The constants were tuned on half of the PyShoe Vicon trials and validated on the other half
(bench/zupt_bench.py, bench/RESULTS.md). The gait-cycle check that re-detects a missed stance is in
:mod:`app.engine.imu.zupt`, which needs the INS velocities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.signal import find_peaks

from app.engine.imu.params import ZuptParams

__all__ = [
    "Detection",
    "NoiseEstimate",
    "adaptive_zero_velocity",
    "detect",
    "estimate_noise",
    "shoe_statistic",
    "window_samples",
]

#: bounds of the noise estimate: a quantised sensor at rest can read exactly constant values, and a
#: sensor whose quietest windows turn faster than 1 deg/s or shake by 0.5 m/s^2 is never at rest
MIN_SIGMA_ACCEL_MPS2, MAX_SIGMA_ACCEL_MPS2 = 1e-4, 0.5
MIN_SIGMA_GYRO_RADPS, MAX_SIGMA_GYRO_RADPS = 1e-5, math.radians(1.0)


#: the noise estimate takes the median of at least this many windows (a short, slow recording)
MIN_NOISE_WINDOWS = 8


@dataclass(frozen=True)
class NoiseEstimate:
    """The sensor's noise and gravity as seen in its quietest windows (or as given)."""

    sigma_accel_mps2: float
    sigma_gyro_radps: float
    gravity_mps2: float
    estimated: bool


@dataclass
class Detection:
    """Per-sample zero-velocity decision, the statistic it came from and the threshold used."""

    zv: np.ndarray  # (N,) bool, foot at rest
    log10_statistic: np.ndarray  # (N,) log10 of the SHOE statistic
    log10_threshold: np.ndarray  # (N,) the threshold in force at each sample (adaptive or fixed)
    noise: NoiseEstimate
    window_samples: int


def window_samples(window_s: float, rate_hz: float) -> int:
    """The SHOE window in samples for a length in seconds: at least one sample."""
    return max(1, int(round(window_s * rate_hz)))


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


@njit(cache=True)
def _shoe_sliding(acc, gyr, w, gravity, sa2, sw2, out):  # pragma: no cover - compiled
    """The statistic of every window [j, j + w) into out[j]: the same sums as :func:`_shoe_windows`,
    one window at a time (no (n, w, 3) temporaries)."""
    for j in range(out.shape[0]):
        m0 = m1 = m2 = 0.0
        g2 = 0.0
        for k in range(j, j + w):
            m0 += acc[k, 0]
            m1 += acc[k, 1]
            m2 += acc[k, 2]
            g2 += gyr[k, 0] * gyr[k, 0] + gyr[k, 1] * gyr[k, 1] + gyr[k, 2] * gyr[k, 2]
        norm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        if norm == 0.0:
            out[j] = np.nan  # no direction for gravity: "moving"
            continue
        u0, u1, u2 = gravity * m0 / norm, gravity * m1 / norm, gravity * m2 / norm
        a2 = 0.0
        for k in range(j, j + w):
            d0, d1, d2 = acc[k, 0] - u0, acc[k, 1] - u1, acc[k, 2] - u2
            a2 += d0 * d0 + d1 * d1 + d2 * d2
        out[j] = (a2 / sa2 + g2 / sw2) / w


def shoe_statistic(
    accel_mps2: np.ndarray,
    gyro_radps: np.ndarray,
    *,
    window_samples: int = 5,
    sigma_accel_mps2: float = 0.01,
    sigma_gyro_radps: float = math.radians(0.1),
    gravity_mps2: float = 9.80665,
    mode: str = "sliding",
) -> np.ndarray:
    """The SHOE / GLRT zero-velocity statistic of Skog et al. (2010, eq. 10) for every sample.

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
    t = np.empty(n - w + 1)  # window [j, j+w) -> sample j+w//2
    _shoe_sliding(np.ascontiguousarray(acc), np.ascontiguousarray(gyr), w, float(gravity_mps2), sa2, sw2, t)
    first = w // 2
    idx = np.clip(np.arange(n) - first, 0, t.size - 1)
    return t[idx]


def estimate_noise(
    accel_mps2: np.ndarray, gyro_radps: np.ndarray, rate_hz: float, params: ZuptParams | None = None
) -> NoiseEstimate:
    """sigma_a, sigma_w and g of the sensor from its quietest windows (:func:`detect` lets the
    parameters given override them).

    The recording is cut into windows of ``noise_window_s``, each into two halves. The first halves
    rank the windows (accelerometer variance and mean squared angular rate, ranks added: quiet on
    both); the second halves of the quietest ``noise_quantile_pct`` percent (at least
    :data:`MIN_NOISE_WINDOWS`) give the medians of the
    unbiased accelerometer variance (mean over the axes), of the mean squared rate (the SHOE gyro
    term keeps the bias) and of |mean specific force| (g). Ranking and measuring on different
    samples keeps the choice of the quietest windows from biasing the estimate low.
    """
    p = params or ZuptParams()
    acc = np.asarray(accel_mps2, dtype=np.float64)
    gyr = np.asarray(gyro_radps, dtype=np.float64)
    w = max(6, 2 * int(round(p.noise_window_s * rate_hz / 2)))
    n = acc.shape[0] // w
    if n == 0:
        w, n = 2 * (acc.shape[0] // 2), 1
    h = w // 2
    a = acc[: n * w].reshape(n, 2, h, 3)
    g = gyr[: n * w].reshape(n, 2, h, 3)
    var_a = a.var(axis=2, ddof=1).mean(axis=2)  # (n, 2): each half
    ms_g = (g**2).mean(axis=(2, 3))
    rank = np.argsort(np.argsort(var_a[:, 0])) + np.argsort(np.argsort(ms_g[:, 0]))
    k = max(int(n * p.noise_quantile_pct / 100.0), min(n, MIN_NOISE_WINDOWS))
    still = np.argsort(rank, kind="stable")[:k]
    sa = math.sqrt(float(np.median(var_a[still, 1])))
    sw = math.sqrt(float(np.median(ms_g[still, 1])))
    sa = min(max(sa, MIN_SIGMA_ACCEL_MPS2), MAX_SIGMA_ACCEL_MPS2)
    sw = min(max(sw, MIN_SIGMA_GYRO_RADPS), MAX_SIGMA_GYRO_RADPS)
    grav = float(np.median(np.linalg.norm(a[still, 1].mean(axis=1), axis=1)))
    return NoiseEstimate(sa, sw, grav, estimated=True)


def _local_peak_level(log_t: np.ndarray, rate_hz: float, p: ZuptParams) -> np.ndarray:
    """The ``peak_percentile`` percentile of log T in a window of ``peak_window_s`` around each sample,
    computed every half second on the window thinned to at most 256 samples (every step-th sample)
    and linearly interpolated in between."""
    n = log_t.size
    span = max(2, int(round(p.peak_window_s * rate_hz)))
    if n <= span:
        return np.full(n, float(np.percentile(log_t, p.peak_percentile)))
    step = max(1, span // 256)
    thin = log_t[::step]
    width = max(2, span // step)
    hop = max(1, int(round(0.5 * rate_hz / step)))
    starts = np.arange(0, thin.size - width + 1, hop)
    windows = np.lib.stride_tricks.sliding_window_view(thin, width)[starts]
    levels = np.percentile(windows, p.peak_percentile, axis=1)
    return np.interp(np.arange(n), (starts + width // 2) * step, levels)


@njit(cache=True)
def _grow_stances(log_t, peaks, level_at, zv, thr):  # pragma: no cover - compiled
    """Mark, around each valley minimum, the contiguous samples whose log T is below its level."""
    n = log_t.shape[0]
    for j in range(peaks.shape[0]):
        k = peaks[j]
        lvl = level_at[j]
        if log_t[k] >= lvl:
            continue
        s = k
        while s > 0 and log_t[s - 1] < lvl:
            s -= 1
        e = k + 1
        while e < n and log_t[e] < lvl:
            e += 1
        for i in range(s, e):
            zv[i] = True
            if lvl > thr[i]:
                thr[i] = lvl


def adaptive_zero_velocity(
    log_t: np.ndarray, rate_hz: float, params: ZuptParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Stance per gait cycle from the valleys of log10 T (see the module docstring).

    Returns the decision and the threshold in force at each sample (decades).
    """
    p = params or ZuptParams()
    log_t = np.ascontiguousarray(log_t, dtype=np.float64)
    peak = _local_peak_level(log_t, rate_hz, p)
    floor = np.minimum(p.rest_floor_dec, peak - p.floor_below_peak_dec)
    cap = np.minimum(p.stance_cap_dec, peak - p.cap_below_peak_dec)
    zv = log_t < floor
    thr = floor.copy()
    valleys, _ = find_peaks(
        -log_t, prominence=p.valley_prominence_dec, distance=max(1, int(round(p.min_cycle_s * rate_hz)))
    )
    valleys = valleys.astype(np.int64)
    level = np.minimum(log_t[valleys] + p.valley_margin_dec, cap[valleys])
    _grow_stances(log_t, valleys, level, zv, thr)
    return zv, thr


def detect(
    accel_mps2: np.ndarray,
    gyro_radps: np.ndarray,
    rate_hz: float,
    params: ZuptParams | None = None,
    estimate: NoiseEstimate | None = None,
) -> Detection:
    """Zero-velocity decision per sample: the noise-normalised SHOE statistic against a fixed
    ``threshold`` (decades above nothing: log10 T < log10 threshold) or, by default, the adaptive one.
    ``estimate``: the recording's :func:`estimate_noise` with these parameters, if already made
    (sigmas and gravity given in the parameters take precedence)."""
    p = params or ZuptParams()
    if estimate is None:
        estimate = estimate_noise(accel_mps2, gyro_radps, rate_hz, p)
    given = (p.sigma_accel_mps2, p.sigma_gyro_radps, p.detector_gravity_mps2)
    measured = (estimate.sigma_accel_mps2, estimate.sigma_gyro_radps, estimate.gravity_mps2)
    sa, sw, g = (m if v is None else v for v, m in zip(given, measured, strict=True))
    noise = NoiseEstimate(sa, sw, g, estimated=any(v is None for v in given))
    w = window_samples(p.window_s, rate_hz)
    t = shoe_statistic(
        accel_mps2,
        gyro_radps,
        window_samples=min(w, len(accel_mps2)),
        sigma_accel_mps2=noise.sigma_accel_mps2,
        sigma_gyro_radps=noise.sigma_gyro_radps,
        gravity_mps2=noise.gravity_mps2,
        mode=p.detector_mode,
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        log_t = np.log10(t)
    log_t = np.nan_to_num(log_t, nan=np.inf, neginf=-np.inf)  # NaN (a zero mean): moving
    if p.threshold is not None:
        thr = np.full(log_t.size, math.log10(p.threshold))
        return Detection(log_t < thr, log_t, thr, noise, w)
    finite = np.where(np.isfinite(log_t), log_t, np.where(log_t > 0, 12.0, -12.0))
    zv, thr = adaptive_zero_velocity(finite, rate_hz, p)
    return Detection(zv, log_t, thr, noise, w)
