"""One rigid fit of several walks' paths (bench figures of placement in a common frame)."""

import math

import numpy as np
import pytest

from app.engine.rigid_fit import fit_paths, rigid_fit_2d


def test_fit_paths_undoes_one_transform_and_gives_each_paths_error():
    rng = np.random.default_rng(4)
    truths = [rng.normal(0, 5, (40, 2)), rng.normal(3, 5, (25, 2))]
    a, t = 0.7, np.array([4.0, -2.0])
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    paths = [tr @ rot.T + t for tr in truths]  # both walks in one frame, turned and shifted
    fit, errors = fit_paths(paths, truths)
    assert errors == pytest.approx([0.0, 0.0], abs=1e-9)
    assert fit.rotation_rad == pytest.approx(-a)
    np.testing.assert_allclose(fit.apply(paths[1]), truths[1], atol=1e-9)
    # one walk off by 1 m: the per-path errors are those of the one fit of both, path by path
    paths[1] = paths[1] + [1.0, 0.0]
    fit, errors = fit_paths(paths, truths)
    whole = rigid_fit_2d(np.vstack(paths), np.vstack(truths))
    np.testing.assert_allclose(fit.apply(np.vstack(paths)), whole.fitted_m, atol=1e-12)
    d0 = np.hypot(*(whole.fitted_m[:40] - truths[0]).T).mean()
    d1 = np.hypot(*(whole.fitted_m[40:] - truths[1]).T).mean()
    assert errors == pytest.approx([d0, d1], rel=1e-12) and d1 > d0
