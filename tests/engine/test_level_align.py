"""Aligning and merging multi-level maps (issue 22 item 4, app/engine/level_align.py): the level
offset and the height offset between two walks numbering the floors from different start floors, the
plane's transform from the folded maps, the eight-face relative entropy against a plain loop over the
prisms, and the merge summing matched levels and vertical faces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine import entropy
from app.engine.footslam import FootSlamParams, run_footslam
from app.engine.level_align import align_levels, merge_levels, moved, relative_prism_entropy_bits
from app.engine.level_map import LevelMap
from app.engine.sim.storeys import simulate_storeys
from app.engine.turbo.model import Transform, wrap_rad
from app.engine.walk import Walk

EXACT = FootSlamParams(n_particles=5, heading_rw_sigma_rad=0.0, scale_sigma_frac=0.0, step_noise_sigma_m=0.0)


@pytest.fixture(scope="module")
def building() -> LevelMap:
    """The error-free 3-D FootSLAM map of a true walk through three floors (truth as odometry)."""
    sim = simulate_storeys("wings", 11, 700)
    xy = sim.truth.positions_m()
    d = np.diff(xy, axis=0)
    walk = Walk(d[:, 0], d[:, 1], dz_m=np.diff(sim.z_m))
    lmap = run_footslam(walk, EXACT, seed=0).level_map
    assert lmap is not None and len(lmap.levels) == 3
    return lmap


def _renumbered(lmap: LevelMap, t: Transform, offset: int, floor: int) -> LevelMap:
    """The map as a walk starting on level ``floor`` would make it: moved by ``t``, levels renumbered by
    ``offset``, heights above that floor."""
    m = moved(lmap, t, offset)
    h0 = lmap.heights_m[floor]
    return LevelMap(m.levels, m.up, {L: h - h0 for L, h in m.heights_m.items()})


def test_relative_prism_entropy_is_the_sum_over_the_union_of_prisms(building):
    other = _renumbered(building, Transform(0.0, 0.87, 0.0), -1, 1)
    want = 0.0
    table_p = {
        (L, *qr): c
        for L in building.levels
        for qr, c in zip(*map(np.ndarray.tolist, building.prisms(L)), strict=True)
    }
    table_q = {
        (L, *qr): c
        for L in other.levels
        for qr, c in zip(*map(np.ndarray.tolist, other.prisms(L)), strict=True)
    }
    for key in set(table_p) | set(table_q):
        u = np.asarray(table_p.get(key, [0.0] * 8)) + building.alpha
        v = np.asarray(table_q.get(key, [0.0] * 8)) + other.alpha
        want += float(entropy.dirichlet_kl_nats(u[None], v[None])[0])
    assert relative_prism_entropy_bits(building, other) == pytest.approx(want / math.log(2), rel=1e-12)
    assert relative_prism_entropy_bits(building, building) == 0.0


def test_align_levels_finds_the_level_and_height_offsets_and_the_plane(building):
    """A walk that started on floor 1 (its level 0) in a frame turned by 0.4 rad and moved: P's level L
    is the building's L + 1, at the building's floor-1 height above; the transform is the inverse."""
    t0 = Transform(0.4, 6.0, -3.5)
    p = _renumbered(building, t0, -1, 1)
    got = align_levels(p, building, rotation_step_deg=1.0, max_shift_m=30.0)
    assert got.level_offset == 1
    assert got.height_offset_m == pytest.approx(building.heights_m[1], abs=1e-9)
    # t maps P's frame back to the building's: compose with t0 and the result is the identity
    probe = np.array([[0.0, 0.0], [10.0, 5.0], [-8.0, 12.0]])
    back = got.transform.apply_points(t0.apply_points(probe))
    assert np.hypot(*(back - probe).T).max() < 0.87  # one lattice spacing (align_maps shifts by the lattice)
    assert abs(math.degrees(wrap_rad(got.transform.rotation_rad + t0.rotation_rad))) < 1.0
    # every other offset scores worse (the levels overlap less, the vertical faces do not meet)
    assert all(v > got.score_bits for s, v in got.scores_bits.items() if s != 1)


def test_merge_levels_sums_matched_levels_and_vertical_faces(building):
    p = moved(_renumbered(building, Transform(), -1, 1), Transform(), 1)  # back in the building's numbering
    m = merge_levels([building, p])
    for L in building.levels:
        np.testing.assert_allclose(m.levels[L].counts, 2 * building.levels[L].counts)
    for L, (qr, c) in building.up.items():
        got_qr, got_c = m.up[L]
        order = np.lexsort((qr[:, 1], qr[:, 0]))
        np.testing.assert_array_equal(got_qr, qr[order])
        np.testing.assert_allclose(got_c, 2 * c[order])
    assert m.heights_m == building.heights_m


def test_cli_align_of_two_multi_level_maps_reports_the_level_offset(building, tmp_path, capsys):
    import json

    from app.cli import main as cli_main
    from app.engine import level_map as lm

    p = _renumbered(building, Transform(0.4, 6.0, -3.5), -1, 1)
    (tmp_path / "p.json").write_text(lm.dumps(p))
    (tmp_path / "q.json").write_text(lm.dumps(building))
    out = tmp_path / "aligned.json"
    argv = ["align", str(tmp_path / "p.json"), str(tmp_path / "q.json"), "--max-shift-m", "30"]
    assert cli_main([*argv, "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["levels"]["level_offset"] == 1
    assert doc["levels"]["height_offset_m"] == pytest.approx(building.heights_m[1], abs=1e-9)
    aligned = lm.loads(out.read_text())
    assert sorted(aligned.levels) == sorted(building.levels)
    for L, h in building.heights_m.items():
        assert aligned.heights_m[L] == pytest.approx(h, abs=1e-9)
    # moved back onto the building (moved twice by 0.4 rad: each move re-discretises, 5.1.1)
    assert relative_prism_entropy_bits(aligned, building) < 0.8 * relative_prism_entropy_bits(p, building)
    assert cli_main(argv) == 0
    assert "P's level L is Q's level L +1" in capsys.readouterr().out
