"""app/engine/localize.py and the filter's particle spread: the spread of particles started with a
known Gaussian spread against its expectation, and a localisation from a given start that leaves the
site map's arrays untouched, with its mapped fraction recomputed here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine import hexgrid
from app.engine import transition_map as tm
from app.engine.footslam import FootSlam, FootSlamParams
from app.engine.localize import LocalizeParams, localize
from app.engine.sim.building_walks import simulate_building_walkers
from app.engine.transition_map import MapMismatchError, TransitionMap
from app.engine.walk import Walk


def test_position_spread_of_particles_started_spread():
    """20 000 particles at N(start, sigma^2 I): the weighted spread sqrt(E|x - mean|^2) is
    sigma sqrt(2 (1 - 1/n)) within a few standard errors (equal weights before any step)."""
    sigma, n = 2.0, 20_000
    params = FootSlamParams(n_particles=n, initial_position_sigma_m=sigma)
    fs = FootSlam(np.array([[0.7, 0.0]]), params, seed=3)
    want = sigma * math.sqrt(2 * (1 - 1 / n))
    # |x - mean|^2 is sigma^2 chi^2_2: relative standard error of its mean 1 / sqrt(n), of the root half
    assert fs.position_spread_m() == pytest.approx(want, rel=4 / math.sqrt(n) / 2 + 1e-3)


def test_localize_from_a_given_start_leaves_the_map_as_it_was():
    sims = simulate_building_walkers("rooms", 1, 400, 3)
    site = tm.sum_maps([TransitionMap.from_path(s.truth.positions_m()) for s in sims[1:]])
    qr, counts = site.qr.copy(), site.counts.copy()
    walker = sims[0]
    n = 150
    walk = Walk(walker.walk.dx_m[:n], walker.walk.dy_m[:n])
    params = LocalizeParams(start_position_sigma_m=0.3, footslam=FootSlamParams(n_particles=200))
    loc = localize(walk, site, params, seed=0, start=walker.start_pose)
    assert np.array_equal(site.qr, qr) and np.array_equal(site.counts, counts)
    assert loc.start_from == "given" and loc.transform is None
    assert loc.start == pytest.approx(walker.start_pose)
    err = np.hypot(*(loc.path[:, :2] - walker.truth.positions_m()[: n + 1]).T)
    print(f"given start, 150 steps: mean error {err.mean():.3f} m, max {err.max():.3f} m")
    assert err.mean() < 0.6  # measured 0.27
    q, r = hexgrid.point_to_hex(loc.path[:, 0], loc.path[:, 1], site.hex_radius_m)
    mapped = site.lookup(np.stack([q, r], 1)) >= 0
    assert loc.in_mapped_hex.tolist() == mapped.tolist()
    assert loc.mapped_step_frac == pytest.approx(float(mapped[1:].mean()))
    with pytest.raises(MapMismatchError, match="hexagon radius"):
        localize(walk, site, LocalizeParams(footslam=FootSlamParams(hex_radius_m=1.0)), start=(0, 0, 0))
    with pytest.raises(ValueError, match="no hexagons"):
        localize(walk, TransitionMap.empty(), params, start=(0, 0, 0))
    with pytest.raises(ValueError, match="finite"):
        localize(walk, site, params, start=(math.nan, 0, 0))
