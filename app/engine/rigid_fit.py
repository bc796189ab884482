"""The least-squares rigid 2-D fit of one point sequence onto another (Kabsch / Umeyama without scale),
to measure a path's *shape* error: what is left once the one rotation and shift that a single walk
cannot observe (its start heading error, its start offset) are fitted away."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RigidFit:
    """``fitted = R(rotation_rad) @ source + translation_m`` minimises the summed squared distances to
    the target; ``mean_error_m`` is the mean distance left, ``rms_error_m`` its root mean square."""

    rotation_rad: float
    translation_m: np.ndarray
    fitted_m: np.ndarray
    mean_error_m: float
    rms_error_m: float


def rigid_fit_2d(source_m, target_m) -> RigidFit:
    """Fit the points ``source_m`` (n, 2) onto ``target_m`` (n, 2), pair by pair, by the rotation and
    translation (no scale, no reflection) of least summed squared distance: the SVD of the centred
    cross-covariance, its sign fixed so that the result is a rotation."""
    src = np.asarray(source_m, np.float64)
    dst = np.asarray(target_m, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2 or len(src) < 1:
        raise ValueError("source_m and target_m must both be (n, 2) with n >= 1")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    cov = (dst - mu_d).T @ (src - mu_s)  # sum of d s^T
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = u @ np.diag([1.0, d]) @ vt
    t = mu_d - rot @ mu_s
    fitted = src @ rot.T + t
    err = np.hypot(*(fitted - dst).T)
    return RigidFit(
        rotation_rad=math.atan2(rot[1, 0], rot[0, 0]),
        translation_m=t,
        fitted_m=fitted,
        mean_error_m=float(err.mean()),
        rms_error_m=float(np.sqrt(np.mean(err**2))),
    )
