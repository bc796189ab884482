"""The least-squares rigid 2-D fit of one point sequence onto another (Kabsch / Umeyama without scale),
to measure a path's *shape* error: what is left once the one rotation and shift that a single walk
cannot observe (its start heading error, its start offset) are fitted away; with ``scale=True`` the
similarity fit (Umeyama 1991), which also removes the stride scale error that no map observes (a map
scaled about the start explains the walk's revisits as well as the true one)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RigidFit:
    """``fitted = scale R(rotation_rad) @ source + translation_m`` minimises the summed squared distances to
    the target; ``mean_error_m`` is the mean distance left, ``rms_error_m`` its root mean square."""

    rotation_rad: float
    translation_m: np.ndarray
    #: the fitted scale factor (1.0 unless the fit was asked for one)
    scale: float
    fitted_m: np.ndarray
    mean_error_m: float
    rms_error_m: float

    def apply(self, points_m) -> np.ndarray:
        """Other points (n, 2) moved by the fitted transform."""
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        rot = self.scale * np.array([[c, -s], [s, c]])
        return np.asarray(points_m, np.float64) @ rot.T + self.translation_m


def fit_paths(paths_m, truths_m) -> tuple[RigidFit, list[float]]:
    """One rigid fit of several paths onto their truths (each (n_i, 2), pair by pair, all concatenated)
    and each path's mean distance left: how well walks placed in one common frame agree with the
    building, up to the one transform no walk observes."""
    fit = rigid_fit_2d(np.vstack(paths_m), np.vstack(truths_m))
    errors, k = [], 0
    for truth in truths_m:
        d = fit.fitted_m[k : k + len(truth)] - truth
        errors.append(float(np.hypot(d[:, 0], d[:, 1]).mean()))
        k += len(truth)
    return fit, errors


def rigid_fit_2d(source_m, target_m, scale: bool = False) -> RigidFit:
    """Fit the points ``source_m`` (n, 2) onto ``target_m`` (n, 2), pair by pair, by the rotation and
    translation (no reflection; a scale factor too if ``scale``) of least summed squared distance: the
    SVD of the centred cross-covariance, its sign fixed so that the result is a rotation; the scale is
    the trace of the fitted cross-covariance over the source's centred sum of squares (Umeyama 1991)."""
    src = np.asarray(source_m, np.float64)
    dst = np.asarray(target_m, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2 or len(src) < 1:
        raise ValueError("source_m and target_m must both be (n, 2) with n >= 1")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    cov = (dst - mu_d).T @ (src - mu_s)  # sum of d s^T
    u, sv, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = u @ np.diag([1.0, d]) @ vt
    k = 1.0
    if scale:
        var_s = float(np.sum((src - mu_s) ** 2))
        k = float(np.sum(sv * [1.0, d]) / var_s) if var_s > 0 else 1.0
    rot = k * rot
    t = mu_d - rot @ mu_s
    fitted = src @ rot.T + t
    err = np.hypot(*(fitted - dst).T)
    return RigidFit(
        rotation_rad=math.atan2(rot[1, 0], rot[0, 0]),
        translation_m=t,
        scale=k,
        fitted_m=fitted,
        mean_error_m=float(err.mean()),
        rms_error_m=float(np.sqrt(np.mean(err**2))),
    )
