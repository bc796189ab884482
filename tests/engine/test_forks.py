"""Map forks (app/engine/forks.py): a map holding a turned copy of its corridors is told from a
correct one by how much it overlaps itself under a turn and a shift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine import forks
from app.engine.sim import simulate_office
from app.engine.transition_map import TransitionMap


def _paths(seed: int, turn_deg: float = 35.0):
    truth = simulate_office(1200, 300 + seed).walkers[0].truth_in_walk_frame().positions_m()
    half = len(truth) // 2
    pivot = truth[half]
    a = math.radians(turn_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    forked = np.vstack((truth[:half], (truth[half:] - pivot) @ rot.T + pivot))
    return truth, forked


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_a_map_walked_twice_with_a_turn_halfway_is_a_fork_and_the_truth_is_not(seed):
    """The second half of a 1,200-step office walk turned by 35 deg: the fork check finds the turn
    (within 4 deg) and an overlap over 25 % (measured 33-38 %); the same walk untouched overlaps its
    turned self by under 20 % (measured 7-17 %)."""
    truth, forked = _paths(seed)
    clean = forks.check_fork(TransitionMap.from_path(truth))
    assert not clean.forked and clean.overlap_frac < 0.2 and clean.warning() is None
    fork = forks.check_fork(TransitionMap.from_path(forked))
    assert fork.forked and fork.overlap_frac > 0.25
    assert abs(abs(math.degrees(fork.rotation_rad)) - 35.0) <= 4.0
    assert "duplicated corridor" in fork.warning()
    # the overlap is the share of the moved map's hexagons that are the map's own: count it directly
    from app.engine import alignment

    m = TransitionMap.from_path(forked)
    moved = m.transformed(fork.rotation_rad, 0.0, 0.0, _centroid(m))
    moved = alignment._shifted(moved, *_lattice_shift(m, fork))
    own = set(map(tuple, m.qr.tolist()))
    assert fork.overlap_frac == pytest.approx(
        np.mean([tuple(h) in own for h in moved.qr.tolist()]), abs=1e-12
    )


def _centroid(m: TransitionMap) -> tuple[float, float]:
    from app.engine import hexgrid

    x, y = hexgrid.hex_to_point(m.qr[:, 0], m.qr[:, 1], m.hex_radius_m)
    return float(np.mean(x)), float(np.mean(y))


def _lattice_shift(m: TransitionMap, fork: forks.ForkCheck) -> tuple[int, int]:
    from app.engine import hexgrid

    q, r = hexgrid.point_to_hex(fork.tx_m, fork.ty_m, m.hex_radius_m)
    return int(q), int(r)


def test_small_maps_are_not_checked_and_a_plain_loop_is_no_fork():
    truth, _ = _paths(0)
    small = forks.check_fork(TransitionMap.from_path(truth[:2]))
    assert not small.forked and not small.checked and small.overlap_frac == 0.0
    t = np.linspace(0.0, 1.0, 600)
    loop = np.concatenate(
        [np.column_stack((36 * t, 0 * t)), np.column_stack((36 + 0 * t, 18 * t)),
         np.column_stack((36 - 36 * t, 18 + 0 * t)), np.column_stack((0 * t, 18 - 18 * t))]
    )  # fmt: skip
    check = forks.check_fork(TransitionMap.from_path(loop))  # a 36 m x 18 m loop walked once
    assert check.checked and not check.forked
