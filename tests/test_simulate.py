"""The office simulator: floor plan, routes that never cross walls, strides, INS errors, frames, CLI."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from app.cli import main
from app.cli.simulate import indexed_path
from app.engine.simulate import (
    InsErrorModel,
    OfficeLayout,
    _walk_polyline,
    office_floor,
    simulate_office,
)
from app.engine.walk import load_walk


@pytest.fixture(scope="module")
def runs():
    """Five seeds of the default 1,400-step walk, two walkers each (about 0.5 s in all)."""
    return [simulate_office(1400, seed, n_walkers=2) for seed in range(5)]


# -- independent geometry helpers -----------------------------------------------------------------------


def _point_segment_distance(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.linalg.norm(p - q, axis=-1)


def _segment_wall_clearance_m(p0, p1, walls):
    """Distance between each step segment and the nearest wall: 0 if they intersect (linear solve of
    p0 + t (p1 - p0) = a + u (b - a)), otherwise the smallest endpoint-to-segment distance."""
    p0, p1 = p0[:, None, :], p1[:, None, :]
    a, b = walls[None, :, 0, :], walls[None, :, 1, :]
    d, e = np.broadcast_arrays(p1 - p0, b - a)
    m = np.stack([d, -e], axis=-1)  # (..., 2, 2): columns d, -e
    det = np.linalg.det(m)
    ok = np.abs(det) > 1e-12
    safe = np.where(ok[..., None, None], m, np.eye(2))
    tu = np.linalg.solve(safe, (a - p0)[..., None])[..., 0]
    hit = ok & np.all((tu >= 0.0) & (tu <= 1.0), axis=-1)
    dist = np.minimum.reduce(
        [
            _point_segment_distance(p0, a, b),
            _point_segment_distance(p1, a, b),
            _point_segment_distance(a, p0, p1),
            _point_segment_distance(b, p0, p1),
        ]
    )
    return np.where(hit, 0.0, dist).min(axis=1)


def _in_rectangles(x, y, rects):
    """Point-in-union-of-rectangles by a plain loop."""
    return np.array(
        [any(r[0] <= px <= r[2] and r[1] <= py <= r[3] for r in rects) for px, py in zip(x, y, strict=True)]
    )


# -- floor plan -----------------------------------------------------------------------------------------


def test_floor_plan_matches_the_layout():
    plan = office_floor()
    walls = plan.walls
    assert walls.shape[1:] == (2, 2)
    assert walls[..., 0].min() == 0.0 and walls[..., 0].max() == 60.0
    assert walls[..., 1].min() == 0.0 and walls[..., 1].max() == 25.0
    widths = plan.rooms[:, 2] - plan.rooms[:, 0]
    depths = plan.rooms[:, 3] - plan.rooms[:, 1]
    assert len(plan.rooms) == 15 + 14 + 14 + 15
    np.testing.assert_allclose(widths, 4.0)
    assert set(np.round(depths, 6)) == {5.0, 5.5}
    # corridors 2 m wide around the central block
    np.testing.assert_allclose(np.minimum(*(plan.corridors[:, 2:] - plan.corridors[:, :2]).T), 2.0)
    # one 1 m door per room, on the room's boundary, away from its side walls
    door_len = np.linalg.norm(plan.doors[:, 1] - plan.doors[:, 0], axis=1)
    np.testing.assert_allclose(door_len, 1.0)
    mid = plan.doors.mean(axis=1)
    on_y = np.isclose(mid[:, 1], plan.rooms[:, 1]) | np.isclose(mid[:, 1], plan.rooms[:, 3])
    assert on_y.all()
    assert np.all(plan.doors[:, :, 0].min(axis=1) >= plan.rooms[:, 0] + 0.5 - 1e-9)
    assert np.all(plan.doors[:, :, 0].max(axis=1) <= plan.rooms[:, 2] - 0.5 + 1e-9)
    # the same layout gives the same plan; another door seed moves the doors only
    assert np.array_equal(office_floor().walls, walls)
    other = office_floor(OfficeLayout(door_seed=7))
    assert np.array_equal(other.rooms, plan.rooms) and not np.allclose(other.doors, plan.doors)


def test_doors_are_the_only_openings():
    """A short segment straight through each door centre crosses no wall; shifted by a door width
    along the wall it crosses one (independent clearance computation)."""
    plan = office_floor()
    mid = plan.doors.mean(axis=1)
    into = plan.door_inward
    along = np.column_stack([into[:, 1], -into[:, 0]])
    p0, p1 = mid - 0.5 * into, mid + 0.5 * into
    assert _segment_wall_clearance_m(p0, p1, plan.walls).min() >= 0.5 - 1e-9
    assert not plan.crosses_wall(p0, p1).any()
    for shift in (-1.0, 1.0):
        q0, q1 = p0 + shift * along, p1 + shift * along
        assert np.all(_segment_wall_clearance_m(q0, q1, plan.walls) == 0.0)
        assert plan.crosses_wall(q0, q1).all()


def test_crosses_wall_agrees_with_an_independent_test():
    plan = office_floor()
    rng = np.random.default_rng(11)
    p0 = rng.uniform([-2, -2], [62, 27], (3000, 2))
    p1 = p0 + rng.normal(0.0, 1.5, (3000, 2))
    expected = _segment_wall_clearance_m(p0, p1, plan.walls) == 0.0
    got = plan.crosses_wall(p0, p1)
    assert 200 < expected.sum() < 2800  # both outcomes are well represented
    np.testing.assert_array_equal(got, expected)


def test_crosses_wall_counts_touching_and_collinear_overlap():
    plan = office_floor()
    p0 = np.array([[1.0, 1.0], [1.0, -1.0], [61.0, 1.0], [-1.0, 0.0], [-1.0, 0.0], [30.0, 6.0]])
    p1 = np.array([[1.0, 0.0], [1.0, -0.5], [62.0, 1.0], [-0.5, 0.0], [0.5, 0.0], [31.0, 6.0]])
    # ends on the outer wall; outside; outside; collinear but apart; collinear overlap; corridor
    assert plan.crosses_wall(p0, p1).tolist() == [True, False, False, False, True, False]


def test_contains_agrees_with_a_plain_loop():
    plan = office_floor()
    rng = np.random.default_rng(12)
    x, y = rng.uniform(-3, 63, 4000), rng.uniform(-3, 28, 4000)
    np.testing.assert_array_equal(plan.contains(x, y), _in_rectangles(x, y, plan.regions.tolist()))
    assert plan.contains([30.0, 1.0, 30.0], [6.0, 12.0, 2.5]).tolist() == [True, True, True]
    assert plan.contains([-0.5, 30.0, 61.0], [6.0, 26.0, 12.0]).tolist() == [False, False, False]
    assert plan.contains(np.zeros((3, 4)), np.full((3, 4), 6.0)).shape == (3, 4)
    idx = plan.region_index([30.0, 30.0, -1.0], [6.0, 2.5, 0.0])
    assert idx[0] == 0 and idx[1] >= len(plan.corridors) and idx[2] == -1


def test_layout_is_validated():
    with pytest.raises(ValueError, match="door_width_m"):
        OfficeLayout(door_width_m=3.5)
    with pytest.raises(ValueError, match="deep"):
        OfficeLayout(width_m=15.0)
    with pytest.raises(ValueError, match="corridor_width_m"):
        OfficeLayout(corridor_width_m=1.0)


# -- walking a polyline ---------------------------------------------------------------------------------


def test_walk_polyline_takes_the_first_point_at_the_stride_distance():
    rng = np.random.default_rng(13)
    points = np.cumsum(rng.normal(0.0, 1.0, (60, 2)), axis=0)
    strides = rng.uniform(0.5, 1.5, 40)
    xy = _walk_polyline(points, strides)
    # dense sampling of the polyline by arc length (independent of the root solving)
    seg = np.diff(points, axis=0)
    t = np.linspace(0.0, 1.0, 2001)[:-1]
    dense = (points[:-1, None, :] + t[None, :, None] * seg[:, None, :]).reshape(-1, 2)
    dense = np.vstack([dense, points[-1:]])
    np.testing.assert_allclose(np.linalg.norm(np.diff(xy, axis=0), axis=1), strides[: len(xy) - 1], rtol=1e-9)
    pos = 0
    for k in range(1, len(xy)):
        # the next position lies on the polyline, after the previous one
        d_to = np.linalg.norm(dense[pos:] - xy[k], axis=1)
        j = pos + int(np.argmin(d_to))
        assert d_to.min() < 2e-3
        # every polyline point in between is inside the stride circle around the previous position
        between = np.linalg.norm(dense[pos : j - 2] - xy[k - 1], axis=1)
        assert np.all(between <= strides[k - 1] + 1e-9)
        pos = j
    # a polyline too short for all strides gives fewer positions, each still a full stride
    short = _walk_polyline(np.array([[0.0, 0.0], [3.0, 0.0]]), np.full(5, 1.0))
    np.testing.assert_allclose(short, [[0, 0], [1, 0], [2, 0], [3, 0]], atol=1e-12)


# -- the simulated walks --------------------------------------------------------------------------------


def test_same_seed_same_walk_and_other_seed_differs():
    a = simulate_office(300, 42, n_walkers=2)
    b = simulate_office(300, 42, n_walkers=2)
    c = simulate_office(300, 43, n_walkers=2)
    for wa, wb in zip(a.walkers, b.walkers, strict=True):
        assert wa.walk.equals(wb.walk)
        assert np.array_equal(wa.truth.poses, wb.truth.poses)
        assert wa.start_pose == wb.start_pose
    assert not np.allclose(a.walk.dx_m, c.walk.dx_m)
    # a Generator works as the seed too
    g = simulate_office(300, np.random.default_rng(42), n_walkers=2)
    assert g.walk.equals(a.walk)


def test_truth_never_crosses_a_wall_and_stays_walkable(runs):
    for result in runs:
        plan = result.floor_plan
        for w in result.walkers:
            xy = w.truth.positions_m()
            assert xy.shape == (1401, 2)
            clearance = _segment_wall_clearance_m(xy[:-1], xy[1:], plan.walls)
            assert clearance.min() > 0.05, clearance.min()
            t = np.linspace(0.0, 1.0, 9)[:, None, None]
            along = (xy[:-1] + t * (xy[1:] - xy[:-1])).reshape(-1, 2)
            assert _in_rectangles(along[:, 0], along[:, 1], plan.regions.tolist()).all()


def test_strides_are_within_range(runs):
    lengths = np.concatenate(
        [np.linalg.norm(np.diff(w.truth.positions_m(), axis=0), axis=1) for r in runs for w in r.walkers]
    )
    assert lengths.min() >= 1.2 - 1e-9 and lengths.max() <= 1.5 + 1e-9
    assert lengths.min() < 1.21 and lengths.max() > 1.49
    assert 1.33 < lengths.mean() < 1.37  # uniform in [1.2, 1.5]


def test_route_loops_the_corridor_and_visits_rooms(runs):
    for result in runs:
        plan = result.floor_plan
        centre = np.array([30.0, 12.5])
        for w in result.walkers:
            xy = w.truth.positions_m()
            angle = np.unwrap(np.arctan2(xy[:, 1] - centre[1], xy[:, 0] - centre[0]))
            laps = np.abs(np.diff(angle)).sum() / (2 * math.pi)
            assert laps > 5.0  # about 1.9 km on a 142 m loop, minus room visits
            region = plan.region_index(xy[:, 0], xy[:, 1])
            rooms = set(region[region >= len(plan.corridors)].tolist())
            assert len(rooms) >= 5
            # revisits: most corridor cells (2 m) are passed in several separate visits
            in_corridor = region < len(plan.corridors)
            cell = np.floor(xy[in_corridor] / 2.0).astype(int)
            steps = np.flatnonzero(in_corridor)
            visits = {}
            for c, s in zip(map(tuple, cell), steps, strict=True):
                last = visits.setdefault(c, [])
                if not last or s - last[-1] > 30:
                    last.append(s)
            assert np.median([len(v) for v in visits.values()]) >= 3


def test_walk_has_times_about_one_second_per_step(runs):
    for result in runs:
        for w in result.walkers:
            dt = np.diff(np.concatenate([[0.0], w.walk.t_s]))
            assert np.all(dt > 0)
            assert 0.95 < dt.mean() < 1.05
            np.testing.assert_array_equal(w.truth.t_s[1:], w.walk.t_s)


def test_dead_reckoning_error_grows_to_several_metres(runs):
    errors = np.array([w.dead_reckoning_errors_m() for r in runs for w in r.walkers])
    assert errors.shape == (10, 1401)
    assert np.all(errors[:, 0] == 0.0)
    mean_error = errors.mean(axis=1)
    assert 3.0 < mean_error.mean() < 30.0
    assert errors[:, :100].mean() < 0.3 * errors[:, 700:].mean()
    # the same walks with a perfect INS have no error at all
    perfect = simulate_office(1400, 0, ins=InsErrorModel.perfect())
    assert perfect.walkers[0].dead_reckoning_errors_m().max() < 1e-9


def test_walkers_start_at_different_places_and_headings():
    result = simulate_office(50, 5, n_walkers=4)
    poses = np.array([w.start_pose for w in result.walkers])
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.hypot(*(poses[i, :2] - poses[j, :2])) > 5.0
            dh = abs((poses[i, 2] - poses[j, 2] + math.pi) % (2 * math.pi) - math.pi)
            assert dh > 1e-3
    # every walk starts at its own origin with heading 0
    for w in result.walkers:
        assert (w.walk.start_x_m, w.walk.start_y_m, w.walk.start_heading_rad) == (0.0, 0.0, 0.0)
        np.testing.assert_allclose(w.truth.poses[0], w.start_pose)


def test_truth_is_the_start_pose_applied_to_the_noise_free_walk():
    result = simulate_office(400, 9, n_walkers=3, ins=InsErrorModel.perfect())
    for w in result.walkers:
        x0, y0, h0 = w.start_pose
        # independent: complex numbers
        z = np.concatenate([[0.0], np.cumsum(w.walk.dx_m + 1j * w.walk.dy_m)])
        building = complex(x0, y0) + np.exp(1j * h0) * z
        np.testing.assert_allclose(w.truth.poses[:, 0], building.real, atol=1e-9)
        np.testing.assert_allclose(w.truth.poses[:, 1], building.imag, atol=1e-9)
        np.testing.assert_allclose(
            w.walk.with_start(x0, y0, h0).positions_m(), w.truth.positions_m(), atol=1e-9
        )
        local = w.truth_in_walk_frame()
        np.testing.assert_allclose(local.positions_m(), w.walk.positions_m(), atol=1e-9)
        assert local.poses[0, 2] == pytest.approx(0.0, abs=1e-12)
        # pose headings are the step directions, in both frames
        np.testing.assert_allclose(
            np.exp(1j * local.poses[1:, 2]), np.exp(1j * np.angle(np.diff(z))), atol=1e-9
        )


def test_ins_heading_drift_and_scale_are_as_modelled():
    rate = math.radians(3.0) / 60.0
    drift_only = InsErrorModel(heading_rw_sigma_rad=0.0, heading_drift_rad_per_s=rate, scale_sigma=0.0,
                               step_noise_sigma_m=0.0)  # fmt: skip
    w = simulate_office(500, 3, ins=drift_only).walkers[0]
    true = w.truth_in_walk_frame().positions_m()
    true_steps = np.diff(true[:, 0] + 1j * true[:, 1])
    meas_steps = w.walk.dx_m + 1j * w.walk.dy_m
    err = np.angle(meas_steps / true_steps)
    np.testing.assert_allclose(err, rate * w.walk.t_s, atol=1e-9)
    np.testing.assert_allclose(np.abs(meas_steps), np.abs(true_steps), rtol=1e-12)

    rw = InsErrorModel(heading_rw_sigma_rad=math.radians(0.3), heading_drift_rad_per_s=0.0, scale_sigma=0.0,
                       step_noise_sigma_m=0.0)  # fmt: skip
    w = simulate_office(1400, 4, ins=rw).walkers[0]
    true = w.truth_in_walk_frame().positions_m()
    err = np.unwrap(np.angle((w.walk.dx_m + 1j * w.walk.dy_m) / np.diff(true[:, 0] + 1j * true[:, 1])))
    np.testing.assert_allclose(err, w.heading_error_rad, atol=1e-9)
    increments = np.diff(np.concatenate([[0.0], err]))
    # sample sd of 1,400 normal increments: standard error about 1.9 %
    assert np.std(increments) == pytest.approx(math.radians(0.3), rel=0.1)
    assert abs(np.mean(increments)) < 4 * math.radians(0.3) / math.sqrt(1400)


def test_ins_scale_and_noise_statistics():
    scale_only = InsErrorModel(0.0, 0.0, 0.02, 0.0)
    result = simulate_office(20, 21, n_walkers=100, ins=scale_only)
    factors = []
    for w in result.walkers:
        true = np.diff(w.truth_in_walk_frame().positions_m(), axis=0)
        ratio = w.walk.step_lengths_m() / np.linalg.norm(true, axis=1)
        np.testing.assert_allclose(ratio, w.scale_factor, rtol=1e-12)
        factors.append(w.scale_factor)
    factors = np.array(factors)
    assert np.std(factors - 1.0) == pytest.approx(0.02, rel=0.3)  # 100 draws: sd standard error 7 %
    assert abs(np.mean(factors - 1.0)) < 4 * 0.02 / 10

    noise_only = InsErrorModel(0.0, 0.0, 0.0, 0.05)
    w = simulate_office(2000, 22, ins=noise_only).walkers[0]
    true = np.diff(w.truth_in_walk_frame().positions_m(), axis=0)
    resid = np.column_stack([w.walk.dx_m, w.walk.dy_m]) - true
    assert np.std(resid, axis=0) == pytest.approx([0.05, 0.05], rel=0.1)
    assert abs(np.corrcoef(resid.T)[0, 1]) < 0.1


def test_simulator_arguments_are_checked():
    with pytest.raises(ValueError):
        simulate_office(0, 1)
    with pytest.raises(ValueError):
        simulate_office(10, 1, n_walkers=0)
    with pytest.raises(ValueError):
        simulate_office(10, 1, stride_min_m=1.6, stride_max_m=1.5)
    custom = simulate_office(100, 1, stride_min_m=0.6, stride_max_m=0.8)
    lengths = np.linalg.norm(np.diff(custom.truth.positions_m(), axis=0), axis=1)
    assert lengths.min() >= 0.6 - 1e-9 and lengths.max() <= 0.8 + 1e-9


# -- the CLI --------------------------------------------------------------------------------------------


def _read_truth(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["step", "x_m", "y_m", "heading_rad"]
    return np.array(rows[1:], dtype=np.float64)


def test_cli_writes_walk_truth_and_plan(tmp_path, capsys):
    walk_path, truth_path, plan_path = tmp_path / "WALK.csv", tmp_path / "TRUTH.csv", tmp_path / "PLAN.json"
    code = main(["simulate", "--steps", "200", "--seed", "1", "--walk-out", str(walk_path),
                 "--truth-out", str(truth_path), "--plan-out", str(plan_path)])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "walker 1: start pose x_m=" in out and "dead-reckoning error mean" in out
    walk = load_walk(walk_path)
    expected = simulate_office(200, 1)
    assert walk.n_steps == 200
    np.testing.assert_allclose(walk.dx_m, expected.walk.dx_m, rtol=0, atol=0)
    truth = _read_truth(truth_path)
    np.testing.assert_array_equal(truth[:, 0], np.arange(201))
    np.testing.assert_allclose(truth[:, 1:], expected.walkers[0].truth_in_walk_frame().poses, atol=0)
    x0, y0, h0 = expected.start_pose
    assert f"x_m={x0:.3f} y_m={y0:.3f} heading_rad={h0:.4f}" in out
    plan = json.loads(plan_path.read_text())
    assert plan["format"] == "feetslam-floor-plan"
    assert np.array(plan["walls_m"]).shape == expected.floor_plan.walls.shape
    assert plan["walkers"][0]["start_pose"] == {"x_m": x0, "y_m": y0, "heading_rad": h0}


def test_cli_perfect_ins_truth_equals_walk(tmp_path, capsys):
    walk_path, truth_path = tmp_path / "w.json", tmp_path / "t.csv"
    assert main(["simulate", "--steps", "150", "--seed", "3", "--perfect-ins", "--walk-out", str(walk_path),
                 "--truth-out", str(truth_path)]) == 0  # fmt: skip
    assert json.loads(walk_path.read_text())["format"] == "feetslam-walk"
    walk = load_walk(walk_path)
    truth = _read_truth(truth_path)
    np.testing.assert_allclose(walk.positions_m(), truth[:, 1:3], atol=1e-9)
    assert "error mean 0.00 m" in capsys.readouterr().out


def test_cli_several_walkers_get_indexed_files(tmp_path, capsys):
    walk_path, truth_path = tmp_path / "run.walk.csv", tmp_path / "truth.csv"
    assert main(["simulate", "--steps", "60", "--seed", "2", "--walkers", "3", "--walk-out", str(walk_path),
                 "--truth-out", str(truth_path)]) == 0  # fmt: skip
    for i in (1, 2, 3):
        assert load_walk(tmp_path / f"run.walk_{i}.csv").n_steps == 60
        assert _read_truth(tmp_path / f"truth_{i}.csv").shape == (61, 4)
    assert not walk_path.exists()
    assert capsys.readouterr().out.count("start pose") == 3
    assert indexed_path("a/b.c.csv", 2, 5) == "a/b.c_2.csv" and indexed_path("x.csv", 1, 1) == "x.csv"
    assert indexed_path("noext", 4, 9) == "noext_4"


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["--steps", "0"], "--steps must be between 1"),
        (["--walkers", "0"], "--walkers must be between 1"),
        (["--noise-m", "-1"], "not negative"),
        (["--scale-sigma", "0.5"], "implausible"),
        (["--walk-out", "/nonexistent-dir/w.csv"], "does not exist"),
    ],
)
def test_cli_user_errors_exit_2_with_one_line(argv, fragment, capsys):
    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("feetslam simulate: error: ") and fragment in err
    assert err.count("\n") == 1
