"""Levels of a walk from its heights (app.engine.levels) and the multi-storey simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine.levels import detect_levels
from app.engine.sim.storeys import simulate_storeys


def _profile(parts):
    """Per-step dz and step lengths from (n_steps, dz per step, length per step) pieces."""
    dz = np.concatenate([np.full(n, d) for n, d, _ in parts])
    ln = np.concatenate([np.full(n, s) for n, _, s in parts])
    return dz, ln


def test_flat_walk_and_no_heights_are_one_level():
    for dz in (None, np.random.default_rng(0).normal(0.0, 0.02, 300)):
        lv = detect_levels(dz, np.full(300, 0.7))
        assert lv.n_levels == 1 and lv.changes == () and np.all(lv.level == 0)


def test_stairs_up_lift_down_and_a_ramp():
    # floor 0, stairs up 3.5 m over 10 strides of 0.6 m, floor 1, a lift down 7 m (one step),
    # floor -1, a ramp up 3.5 m over 50 strides of 0.7 m (slope 0.1), back on floor 0
    dz, ln = _profile(
        [(20, 0.0, 0.7), (10, 0.35, 0.6), (30, 0.0, 0.7), (1, -7.0, 0.05), (25, 0.0, 0.7),
         (50, 0.07, 0.7), (20, 0.0, 0.7)]
    )  # fmt: skip
    noise = np.random.default_rng(1).normal(0.0, 0.01, dz.shape)
    lv = detect_levels(dz + noise, ln)
    assert [(c.from_level, c.to_level, c.kind) for c in lv.changes] == [
        (0, 1, "stairs"), (1, -1, "lift"), (-1, 0, "ramp")
    ]  # fmt: skip
    np.testing.assert_allclose(lv.floor_heights_m, [-3.5, 0.0, 3.5], atol=0.05)
    assert lv.start_level == 1
    stairs, lift, ramp = lv.changes
    assert stairs.start == 20 and stairs.end == 30
    assert abs(stairs.dz_m - 3.5) < 0.05 and abs(stairs.horizontal_m - 6.0) < 1e-9
    assert lift.end - lift.start == 1 and abs(lift.dz_m + 7.0) < 0.05
    # a ramp's ends are found to within the settling tolerance (0.25 m of height: 3-4 strides here)
    assert abs(ramp.dz_m - 3.5) < 0.05 and abs(ramp.horizontal_m - 35.0) < 2 * 0.25 / 0.07 * 0.7
    # every position on a floor gets that floor; the last one is back on level 0
    assert np.all(lv.level[:21] == 0) and np.all(lv.level[31:61] == 1) and lv.level[-1] == 0
    doc = lv.to_dict()
    assert [d["level"] for d in doc["levels"]] == [-1, 0, 1]
    assert sum(d["positions"] for d in doc["levels"]) == len(dz) + 1


def test_slow_drift_is_not_a_new_floor():
    # a barometer drifting 0.9 m over the walk, then stairs: still two floors
    n = 400
    dz = np.full(n, 0.9 / n)
    dz[200:210] += 0.32
    lv = detect_levels(dz, np.full(n, 0.7))
    assert lv.n_levels == 2 and len(lv.changes) == 1


def test_walk_ending_mid_flight_stays_on_the_floor_left():
    dz, ln = _profile([(20, 0.0, 0.7), (6, 0.35, 0.6), (1, 0.0, 0.7)])
    lv = detect_levels(dz, ln)
    assert lv.n_levels == 1 and np.all(lv.level == 0)


def test_bad_lengths_are_refused():
    with pytest.raises(ValueError, match="dz_m has 3 values but there are 4 steps"):
        detect_levels(np.zeros(3), np.ones(4))


@pytest.mark.parametrize("kind", ["loop", "hall", "wings", "rooms"])
def test_storey_walker_visits_every_floor_and_levels_match_the_truth(kind):
    sim = simulate_storeys(kind, 3, 1400)
    b = sim.building
    assert b.n_floors == 3 and len(b.stairs) == 2 and b.lift_node not in {s[0] for s in b.stairs}
    assert sim.walk.n_steps == 1400 and sim.walk.dz_m is not None
    assert set(np.unique(sim.floor).tolist()) == {0, 1, 2}
    assert not b.plan.plan.crosses_wall(sim.truth.positions_m()[:-1], sim.truth.positions_m()[1:]).any()
    lv = detect_levels(sim.walk.dz_m, sim.walk.step_lengths_m())
    assert [c.kind for c in lv.changes] == [c[2] for c in sim.changes]
    assert (lv.level == sim.floor).mean() > 0.995
    np.testing.assert_allclose(lv.floor_heights_m, b.floor_heights_m, atol=0.15)


# -- 3-D FootSLAM: each level its own layer, the vertical faces (eight-face prisms) ----------------------
def _brute_force_logw_3d(path_xy, level, radius, alpha, ref_prob):
    """Eq. 18 replayed per level with dicts of counts; a change of level first passes the vertical faces
    of the prism it leaves (given a vertical move: its two vertical faces, against 1/2), then the
    step's crossings in the new level."""
    from app.engine import hexgrid

    counts: dict[tuple[int, int, int], np.ndarray] = {}  # (level, q, r) -> six edge counts
    up: dict[tuple[int, int, int], float] = {}  # (lower level, q, r) -> count of the face above it
    logw = 0.0
    hex_now = None
    for i in range(len(path_xy) - 1):
        if level[i + 1] != level[i]:
            q, r = (int(v) for v in hexgrid.point_to_hex(path_xy[i][0], path_xy[i][1], radius))
            d = int(level[i + 1] - level[i])
            for b in range(abs(d)):
                lo = level[i] + b if d > 0 else level[i] - 1 - b
                dep = lo if d > 0 else lo + 1
                c_face = up.get((lo, q, r), 0.0)
                c_vert = up.get((dep, q, r), 0.0) + up.get((dep - 1, q, r), 0.0)
                logw += math.log(2.0 * (c_face + alpha) / (c_vert + 2 * alpha))
                up[(lo, q, r)] = c_face + 1
        L = int(level[i + 1])
        crossed, hex_now = hexgrid.step_crossings(path_xy[i], path_xy[i + 1], radius, hex_now)
        for q, r, k in crossed:
            c = counts.get((L, q, r), np.zeros(6))
            logw += math.log((c[k] + alpha) / (c.sum() + 6 * alpha) / ref_prob)
        for q, r, k in crossed:
            counts.setdefault((L, q, r), np.zeros(6))[k] += 1
            dq, dr = hexgrid.NEIGHBOUR_OFFSETS[k]
            counts.setdefault((L, q + dq, r + dr), np.zeros(6))[(k + 3) % 6] += 1
    return logw, counts, up


def _lift_walk():
    """A 5.2 m corridor walked back and forth on floor 0, a lift up 3.5 m at its east end, the same on
    floor 1, stairs (3.5 m over 6 strides) down from its west end, floor 0 again back to the lift and
    up again (the lift's hexagon twice): (steps (n, 2), dz (n,))."""
    east, west = [[0.65, 0.0]] * 8, [[-0.65, 0.0]] * 8
    rows, dz = [], []

    def add(steps, h=0.0):
        rows.extend(steps)
        dz.extend([h] * len(steps))

    add(east + west + east)
    add([[0.0, 0.0]], 3.5)  # lift up at x = 5.2 m
    add(west + east + west)
    add([[0.6, 0.0]] * 6, -3.5 / 6)  # stairs down from x = 0 to 3.6 m
    add([[0.4, 0.0]] * 4 + west + east)
    add([[0.0, 0.0]], 3.5)  # lift up at x = 5.2 m again
    add(west + east)
    return np.array(rows, float), np.array(dz, float)


def test_3d_log_weights_are_eq18_per_level_and_the_vertical_faces_over_each_particles_own_path():
    from app.engine.footslam import FootSlam, FootSlamParams
    from app.engine.walk import Walk

    steps, dz = _lift_walk()
    walk = Walk(steps[:, 0], steps[:, 1], dz_m=dz + np.random.default_rng(2).normal(0.0, 0.005, len(dz)))
    p = FootSlamParams(n_particles=40, ess_threshold_frac=0.0, entropy_stride_steps=5)  # never resample
    fs = FootSlam(walk, p, seed=5)
    for _ in fs:
        pass
    assert [c.kind for c in fs.levels.changes] == ["lift", "stairs", "lift"]
    level = fs.levels.level
    for m in (0, 17, 39):
        path = fs.particle_path(m)[:, :2]
        expected, _, _ = _brute_force_logw_3d(path, level, p.hex_radius_m, p.alpha, p.crossing_reference_prob)
        assert fs._logw[m] == pytest.approx(expected, rel=1e-12, abs=1e-9)
    assert np.ptp(fs._logw) > 1.0


def test_3d_error_free_filter_counts_each_level_apart_and_the_vertical_faces():
    from app.engine import entropy
    from app.engine.footslam import FootSlamParams, run_footslam
    from app.engine.transition_map import TransitionMap
    from app.engine.walk import Walk

    steps, dz = _lift_walk()
    walk = Walk(steps[:, 0], steps[:, 1], dz_m=dz)
    p = FootSlamParams(n_particles=5, heading_rw_sigma_rad=0.0, scale_sigma_frac=0.0, step_noise_sigma_m=0.0)
    res = run_footslam(walk, p, seed=0)
    np.testing.assert_allclose(res.best_path[:, :2], walk.positions_m(), atol=1e-9)
    lm = res.level_map
    assert sorted(lm.levels) == [0, 1] and lm.heights_m == {0: 0.0, 1: 3.5}
    _, counts, up = _brute_force_logw_3d(walk.positions_m(), res.levels.level, p.hex_radius_m, p.alpha, 1 / 6)
    for L in (0, 1):
        own = {key[1:]: c for key, c in counts.items() if key[0] == L}
        expected = TransitionMap.from_arrays(list(own), list(own.values()), p.hex_radius_m, p.alpha)
        got = lm.levels[L]
        start = got.lookup([[0, 0]])[0]  # the start hexagon is in level 0's map even if never crossed
        keep = np.ones(got.n_hexes, bool)
        if L == 0 and start >= 0 and got.counts[start].sum() == 0:
            keep[start] = False
        np.testing.assert_array_equal(got.qr[keep], expected.qr)
        np.testing.assert_allclose(got.counts[keep], expected.counts, rtol=1e-12)  # weights 1/5 summed
    # the lift at x = 5.2 m went up twice (the same hexagon), the stairs came down once elsewhere
    faces = {tuple(qr): round(c, 9) for qr, c in zip(lm.up[0][0].tolist(), lm.up[0][1].tolist(), strict=True)}
    assert faces == {(q, r): c for (lo, q, r), c in up.items() if lo == 0}
    assert sorted(faces.values()) == [1.0, 2.0]
    # the eight-face metrics against scipy: prism entropy eq. 28 averaged over all prisms (eq. 26)
    from scipy.stats import dirichlet

    prisms = np.concatenate([lm.prisms(L)[1] for L in (0, 1)])
    want = np.mean([dirichlet(c + p.alpha).entropy() for c in prisms]) / math.log(2)
    assert float(lm.map_entropy()) == pytest.approx(want, rel=1e-12)
    u = prisms + p.alpha
    rate = -(u * np.log2(u / u.sum(axis=1, keepdims=True))).sum() / u.sum()
    assert float(lm.step_entropy_rate()) == pytest.approx(rate, rel=1e-12)
    assert res.entropy_series["map_entropy_bits"][-1] == pytest.approx(want, rel=1e-12)
    # per level: only that level's prisms
    lvl1 = lm.prisms(1)[1]
    assert float(lm.map_entropy(1)) == pytest.approx(float(entropy.map_entropy_from_counts(lvl1, p.alpha)))
    assert lvl1[:, 6].sum() == 0 and lvl1[:, 7].sum() == 3.0  # level 1 has only faces below it


def test_2d_walks_are_unchanged_with_or_without_a_flat_height_column():
    """Regression on fixed seeds: the figures and best path of 332d7c1, before levels existed."""
    from app.engine.footslam import FootSlamParams, run_footslam
    from app.engine.sim import simulate_office
    from app.engine.walk import Walk

    w = simulate_office(300, 3).walkers[0].walk
    w_dz = Walk(w.dx_m, w.dy_m, w.t_s, np.random.default_rng(0).normal(0, 0.01, w.n_steps))
    for walk in (w, w_dz):
        r = run_footslam(walk, FootSlamParams(n_particles=2000), 3)
        assert r.level_map is None
        s = r.entropy_series
        assert float(s["map_entropy_bits"][-1]) == -7.976628341171948
        assert float(s["step_entropy_rate_bits"][-1]) == 2.435394506051752
        assert r.accumulated_map.n_hexes == 552
        assert float(r.log_evidence_nats) == 19.420777198672617
        # the path to 1e-9: its last bits follow the CPU numba compiles for (FMA), 332d7c1's sha did not
        # hold on another machine while every figure above did
        assert r.best_particle == 1659
        np.testing.assert_allclose(
            r.best_path[-1], [23.853763410230645, -1.770019709528521, 0.16005624878295865], rtol=0, atol=1e-9
        )
        np.testing.assert_allclose(
            r.best_path.sum(0),
            [-3665.3622429226903, -1623.1795091743331, -249.5749547377099],
            rtol=1e-12,
            atol=0,
        )


# -- map format version 2 and the command line ------------------------------------------------------------
def _lift_level_map():
    from app.engine.footslam import FootSlamParams, run_footslam
    from app.engine.walk import Walk

    steps, dz = _lift_walk()
    p = FootSlamParams(n_particles=5, heading_rw_sigma_rad=0.0, scale_sigma_frac=0.0, step_noise_sigma_m=0.0)
    return run_footslam(Walk(steps[:, 0], steps[:, 1], dz_m=dz), p, seed=0).level_map


def test_format_v2_round_trip_and_v1_files_still_read():
    from app.engine import entropy
    from app.engine import level_map as lm
    from app.engine import transition_map as tm

    lmap = _lift_level_map()
    back = lm.loads(lm.dumps(lmap))
    assert sorted(back.levels) == [0, 1] and back.heights_m == lmap.heights_m
    for L in (0, 1):
        assert back.levels[L].equals(lmap.levels[L])
        np.testing.assert_array_equal(back.prisms(L)[1], lmap.prisms(L)[1])
    assert float(back.map_entropy()) == float(lmap.map_entropy())
    # a v1 file reads as a one-level map whose figures are the six-face ones of the same map
    flat = lmap.levels[1]
    one = lm.loads(tm.dumps(flat))
    assert one.is_2d and float(one.map_entropy()) == float(entropy.map_entropy(flat))
    assert float(one.step_entropy_rate()) == float(entropy.step_entropy_rate(flat))


@pytest.mark.parametrize(
    "patch, message",
    [
        (lambda d: d.update(version=3), "unsupported 'version' 3; this reader knows 1 and 2"),
        (lambda d: d.update(levels=[]), "'levels' must be a non-empty list"),
        (lambda d: d["levels"].append(dict(d["levels"][0])), "level 0 is listed twice"),
        (lambda d: d["levels"][0].update(level=True), "'level' must be an integer"),
        (lambda d: d["levels"][1].update(height_m=float("nan")), "'height_m' must be a number"),
        (lambda d: d["levels"][0]["hexes"][0].update(counts=[1, 2]), "levels[0]: hexes[0]"),
        (lambda d: d["vertical"][0].update(count=-1), "'count' must be a number from 0"),
        (lambda d: d["vertical"][0].update(level=5), "levels 5 and 6 must both be listed"),
        (lambda d: d["vertical"].append(dict(d["vertical"][0])), "duplicate vertical face"),
        (lambda d: d.update(extra=1), "unknown top-level field(s): extra"),
    ],
)
def test_format_v2_bad_documents_name_the_problem(patch, message):
    import json

    from app.engine import level_map as lm
    from app.engine import transition_map as tm

    doc = lm.to_json_dict(_lift_level_map())
    patch(doc)
    with pytest.raises(tm.MapFormatError) as err:
        lm.loads(json.dumps(doc))
    assert message in str(err.value)


def test_cli_run_of_a_walk_through_floors_writes_v2_maps_and_3d_path(tmp_path, capsys):
    import csv
    import json

    from app.cli import main as cli_main
    from app.engine import level_map as lm
    from app.engine.walk import Walk
    from app.engine.walk_files import write_walk_csv

    steps, dz = _lift_walk()
    walk_csv, map_json, path_csv = tmp_path / "w.csv", tmp_path / "m.json", tmp_path / "p.csv"
    write_walk_csv(Walk(steps[:, 0], steps[:, 1], dz_m=dz), str(walk_csv))
    argv = [
        "run",
        str(walk_csv),
        "--particles",
        "50",
        "--map-out",
        str(map_json),
        "--path-out",
        str(path_csv),
    ]
    assert cli_main([*argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [c["kind"] for c in doc["levels"]["changes"]] == ["lift", "stairs", "lift"]
    assert [d["level"] for d in doc["accumulated_map"]["levels"]] == [0, 1]
    written = lm.loads(map_json.read_text())
    assert doc["accumulated_map"]["map_entropy_bits"] == pytest.approx(
        float(written.map_entropy()), rel=1e-12
    )
    rows = list(csv.DictReader(path_csv.open()))
    assert len(rows) == len(steps) + 1 and rows[-1]["level"] == "1"
    assert float(rows[-1]["z_m"]) == pytest.approx(3.5)  # up, down, up
    assert cli_main(["entropy", str(map_json)]) == 0
    text = capsys.readouterr().out
    assert "level 0:" in text and "level 1:" in text


def test_levels_false_folds_the_walk_onto_one_plane_as_before():
    """Turbo FeetSLAM and the service run walks with heights folded (their maps are 2-D)."""
    from app.engine.footslam import FootSlamParams, run_footslam
    from app.engine.walk import Walk

    steps, dz = _lift_walk()
    p = FootSlamParams(n_particles=60)
    folded = run_footslam(Walk(steps[:, 0], steps[:, 1], dz_m=dz), p, seed=4, levels=False)
    flat = run_footslam(Walk(steps[:, 0], steps[:, 1]), p, seed=4)
    assert folded.level_map is None and folded.accumulated_map.equals(flat.accumulated_map)
    np.testing.assert_array_equal(folded.best_path, flat.best_path)
    layered = run_footslam(Walk(steps[:, 0], steps[:, 1], dz_m=dz), p, seed=4)
    assert sorted(layered.level_map.levels) == [0, 1]


def test_a_v2_document_over_the_hexagon_bound_is_refused_before_it_is_parsed():
    """As version 1 (transition_map.loads): an oversized upload costs no parse. The document below is
    not even valid JSON after its entries, so a parse would name that instead."""
    from app.engine import level_map as lm
    from app.engine.transition_map import MapFormatError

    entry = '{"q": 0, "r": 0, "counts": [0, 0, 0, 0, 0, 0]},'
    face = '{"level": 0, "q": 0, "r": 0, "count": 1},'
    doc = '{"format": "feetslam-hexmap", "version": 2, "levels": [' + entry * 3 + "], " + face * 2 + "!!!"
    with pytest.raises(MapFormatError, match="lists 5 hexagons; this service takes at most 4"):
        lm.loads(doc, max_hexes=4)
    with pytest.raises(MapFormatError, match="not valid JSON"):
        lm.loads(doc, max_hexes=5)
