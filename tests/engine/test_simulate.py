"""The office simulator: floor plan and its asymmetry, routes that never cross walls, strides, INS errors,
frames, CLI."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from app.cli import main
from app.cli.simulate import indexed_path
from app.engine.alignment import align_maps
from app.engine.sim import SYMMETRIC_LAYOUT, InsErrorModel, OfficeLayout, office_floor, simulate_office
from app.engine.sim.routes import door_corner_cut_m, walk_polyline
from app.engine.transition_map import TransitionMap
from app.engine.walk_files import load_walk


@pytest.fixture(scope="module")
def runs():
    """Five seeds of the default 1,400-step walk, two walkers each (about 0.3 s in all)."""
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


def _overlap_area(a, b):
    """Pairwise intersection areas of two sets of rectangles x0, y0, x1, y1: (len(a), len(b))."""
    w = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    h = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    return np.clip(w, 0, None) * np.clip(h, 0, None)


def test_floor_plan_matches_the_layout():
    plan = office_floor()
    walls = plan.walls
    assert walls.shape[1:] == (2, 2)
    # the 60 m x 25 m main building and the 15 m wing east of it
    assert walls[..., 0].min() == 0.0 and walls[..., 0].max() == 75.0
    assert walls[..., 1].min() == 0.0 and walls[..., 1].max() == 25.0
    widths = plan.rooms[:, 2] - plan.rooms[:, 0]
    depths = plan.rooms[:, 3] - plan.rooms[:, 1]
    # rows of ~4 m rooms: south 60 m -> 15; north 31 m + 29 m (east of the step) -> 8 + 7; block parts
    # 17 m, 8 m and 29 m (two 14.5 m segments) -> 4, 2 and 2 x 4 per row, two rows; wing 15 m -> 4 a side
    assert len(plan.rooms) == 15 + 8 + 7 + 2 * (4 + 2 + 2 * 4) + 2 * 4
    # not a regular comb: widths 3-6 m with a spread, many different depths (outer rooms east of the
    # step 9 m deep)
    assert widths.min() >= 3.0 - 1e-9 and widths.max() <= 6.0 and widths.std() > 0.4
    assert len(set(np.round(depths, 6))) >= 6 and depths.min() >= 3.0 - 1e-9
    assert np.isclose(depths, 9.0).sum() == 7
    # rooms overlap neither each other nor the corridors
    area = _overlap_area(plan.rooms, plan.rooms)
    np.fill_diagonal(area, 0.0)
    assert area.max() < 1e-9 and _overlap_area(plan.rooms, plan.corridors).max() < 1e-9
    # corridors 2 m wide: the loop (with the step's connector), the cross corridor, the wing
    np.testing.assert_allclose(np.minimum(*(plan.corridors[:, 2:] - plan.corridors[:, :2]).T), 2.0)
    assert plan.corridor_kinds == ("loop",) * 6 + ("cross", "wing")
    cross, wing = plan.corridors[6], plan.corridors[7]
    assert 0.5 * (cross[0] + cross[2]) == pytest.approx(20.0) and cross[3] - cross[1] == pytest.approx(11.0)
    assert wing[2] - wing[0] == pytest.approx(15.0) and wing[0] == 60.0
    # one 1 m door per room, on the room's boundary, away from its side walls, opening onto a corridor
    door_len = np.linalg.norm(plan.doors[:, 1] - plan.doors[:, 0], axis=1)
    np.testing.assert_allclose(door_len, 1.0)
    mid = plan.doors.mean(axis=1)
    on_y = np.isclose(mid[:, 1], plan.rooms[:, 1]) | np.isclose(mid[:, 1], plan.rooms[:, 3])
    assert on_y.all()
    assert np.all(plan.doors[:, :, 0].min(axis=1) >= plan.rooms[:, 0] + 0.5 - 1e-9)
    assert np.all(plan.doors[:, :, 0].max(axis=1) <= plan.rooms[:, 2] - 0.5 + 1e-9)
    outside = mid - 0.5 * plan.door_inward
    assert np.all(plan.region_index(outside[:, 0], outside[:, 1]) >= 0)
    assert np.all(plan.region_index(outside[:, 0], outside[:, 1]) < len(plan.corridors))
    # the same layout gives the same plan; another door seed moves the doors only, another room seed
    # the rooms
    assert np.array_equal(office_floor().walls, walls)
    other = office_floor(OfficeLayout(door_seed=7))
    assert np.array_equal(other.rooms, plan.rooms) and not np.allclose(other.doors, plan.doors)
    assert not np.array_equal(office_floor(OfficeLayout(room_seed=7)).rooms, plan.rooms)


def test_symmetric_layout_is_the_plain_rectangle():
    plan = office_floor(SYMMETRIC_LAYOUT)
    assert plan.walls[..., 0].max() == 60.0 and plan.walls[..., 1].max() == 25.0
    assert plan.corridor_kinds == ("loop",) * 4 and set(plan.graph_edge_kinds) == {"loop"}
    np.testing.assert_allclose(plan.loop_corners_m, [[1, 6], [59, 6], [59, 19], [1, 19]])
    # regular rooms: 4 m outer rooms 5 m deep, block rooms of one width per 18.7 m segment, 5.5 m deep
    widths = plan.rooms[:, 2] - plan.rooms[:, 0]
    depths = plan.rooms[:, 3] - plan.rooms[:, 1]
    assert len(plan.rooms) == 15 + 15 + 2 * 3 * 5
    assert set(np.round(widths, 6)) == {4.0, round(56.0 / 15.0, 6)} and set(np.round(depths, 6)) == {5.0, 5.5}


def _walkable_side(plan, p, n_corridors):
    """Index of the rectangle (corridors first) holding p, by a plain loop; -1 outside."""
    for k, (x0, y0, x1, y1) in enumerate(plan.regions.tolist()):
        if x0 <= p[0] <= x1 and y0 <= p[1] <= y1:
            return k
    return -1


def test_walls_are_the_region_boundaries_minus_doors_and_corridor_junctions():
    """Tiny segments across every rectangle's edges, sampled every 0.1 m, hit a wall unless the crossing
    is through a door or (for a corridor) leads into another corridor; segments inside one rectangle never
    hit one. Computed by point-in-rectangle tests, independent of the interval arithmetic of the plan."""
    plan = office_floor()
    n_corr = len(plan.corridors)
    events_x = np.concatenate([plan.doors[:, :, 0].ravel(), plan.corridors[:, [0, 2]].ravel()])
    events_y = np.concatenate([plan.doors[:, :, 1].ravel(), plan.corridors[:, [1, 3]].ravel()])
    n_checked = n_open = 0
    for idx, (x0, y0, x1, y1) in enumerate(plan.regions.tolist()):
        for horizontal, c, lo, hi, normal in (
            (True, y0, x0, x1, (0.0, -1.0)),
            (True, y1, x0, x1, (0.0, 1.0)),
            (False, x0, y0, y1, (-1.0, 0.0)),
            (False, x1, y0, y1, (1.0, 0.0)),
        ):
            t = np.arange(lo + 0.05, hi - 0.05, 0.1)
            t = t[np.abs(t[:, None] - (events_x if horizontal else events_y)[None, :]).min(axis=1) > 0.02]
            p = (
                np.column_stack([t, np.full_like(t, c)])
                if horizontal
                else np.column_stack([np.full_like(t, c), t])
            )
            p_in, p_out = p - 0.05 * np.array(normal), p + 0.05 * np.array(normal)
            expected = []
            for q, q_out in zip(p, p_out, strict=True):
                in_door = any(
                    min(d[0, 0], d[1, 0]) <= q[0] <= max(d[0, 0], d[1, 0])
                    and min(d[0, 1], d[1, 1]) <= q[1] <= max(d[0, 1], d[1, 1])
                    for d in plan.doors
                )
                far = _walkable_side(plan, q_out, n_corr)
                into_corridor = idx < n_corr and 0 <= far < n_corr
                expected.append(not (in_door or into_corridor))
            np.testing.assert_array_equal(plan.crosses_wall(p_in, p_out), expected)
            n_checked += len(expected)
            n_open += len(expected) - sum(expected)
    assert n_checked > 10_000 and 300 < n_open < n_checked / 2
    rng = np.random.default_rng(14)
    for x0, y0, x1, y1 in plan.regions.tolist():
        a = rng.uniform([x0 + 0.01, y0 + 0.01], [x1 - 0.01, y1 - 0.01], (200, 2))
        b = rng.uniform([x0 + 0.01, y0 + 0.01], [x1 - 0.01, y1 - 0.01], (200, 2))
        assert not plan.crosses_wall(a, b).any()


def test_corridor_graph_follows_the_corridor_centrelines():
    plan = office_floor()
    nodes, edges, kinds = plan.graph_nodes_m, plan.graph_edges, plan.graph_edge_kinds
    assert kinds.count("cross") == 1 and kinds.count("wing") == 1
    t = np.linspace(0.0, 1.0, 401)[:, None]
    for (a, b), kind in zip(edges, kinds, strict=True):
        pts = nodes[a] + t * (nodes[b] - nodes[a])
        idx = plan.region_index(pts[:, 0], pts[:, 1])
        assert np.all((idx >= 0) & (idx < len(plan.corridors)))
        if kind != "loop":  # beyond the 1 m where it leaves the loop corridor
            length = np.hypot(*(nodes[b] - nodes[a]))
            inner = (t[:, 0] * length > 1.01) & ((1 - t[:, 0]) * length > 1.01)
            assert {plan.corridor_kinds[i] for i in idx[inner]} == {kind}
        # on the centreline: 1 m from the nearest wall (more where doors or junctions open)
        dist = _point_segment_distance(pts[:, None, :], plan.walls[None, :, 0], plan.walls[None, :, 1])
        assert dist.min() >= 1.0 - 1e-9
    # the loop edges form one cycle through every loop node; the wing ends in a dead end
    loop = np.array([e for e, k in zip(edges.tolist(), kinds, strict=True) if k == "loop"])
    degree = np.bincount(loop.ravel(), minlength=len(nodes))
    assert set(degree[degree > 0].tolist()) == {2} and len(loop) == (degree > 0).sum()
    wing_end = edges[kinds.index("wing"), 1]
    assert np.bincount(edges.ravel(), minlength=len(nodes))[wing_end] == 1
    np.testing.assert_allclose(nodes[wing_end], [74.0, 8.7])
    # the loop's centreline corners: counter-clockwise, stepping south by 4 m half way along the north side
    np.testing.assert_allclose(plan.loop_corners_m, [[1, 6], [59, 6], [59, 15], [30, 15], [30, 19], [1, 19]])
    x, y = plan.loop_corners_m.T
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(58 * 13 - 29 * 4)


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
    p0 = rng.uniform([-2, -2], [77, 27], (3000, 2))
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
    x, y = rng.uniform(-3, 78, 4000), rng.uniform(-3, 28, 4000)
    np.testing.assert_array_equal(plan.contains(x, y), _in_rectangles(x, y, plan.regions.tolist()))
    assert plan.contains([30.0, 1.0, 30.0, 70.0], [6.0, 12.0, 2.5, 8.7]).tolist() == [True] * 4
    assert plan.contains([-0.5, 30.0, 61.0, 76.0], [6.0, 26.0, 20.0, 8.7]).tolist() == [False] * 4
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
    with pytest.raises(ValueError, match="north_step_m"):
        OfficeLayout(north_step_m=6.0)  # the block (11 m) would keep less than two 3 m rooms
    with pytest.raises(ValueError, match="north_step_frac"):
        OfficeLayout(north_step_frac=0.05)
    with pytest.raises(ValueError, match="cross_corridor_frac"):
        OfficeLayout(cross_corridor_frac=0.52)  # at the step
    with pytest.raises(ValueError, match="cross_corridor_frac"):
        OfficeLayout(cross_corridor_frac=0.97)
    with pytest.raises(ValueError, match="wing_length_m"):
        OfficeLayout(wing_length_m=2.0)
    with pytest.raises(ValueError, match="wing_position_frac"):
        OfficeLayout(wing_position_frac=0.05)
    with pytest.raises(ValueError, match="room_width_jitter"):
        OfficeLayout(room_width_jitter=0.6)
    # every switch-off and a cross corridor east of the step build and walk
    for layout in (SYMMETRIC_LAYOUT, OfficeLayout(cross_corridor_frac=0.75), OfficeLayout(north_step_m=0.0)):
        result = simulate_office(300, 1, n_walkers=2, layout=layout)
        xy = result.truth.positions_m()
        assert not result.floor_plan.crosses_wall(xy[:-1], xy[1:]).any()


# -- walking a polyline ---------------------------------------------------------------------------------


def test_walk_polyline_takes_the_first_point_at_the_stride_distance():
    rng = np.random.default_rng(13)
    points = np.cumsum(rng.normal(0.0, 1.0, (60, 2)), axis=0)
    strides = rng.uniform(0.5, 1.5, 40)
    xy = walk_polyline(points, strides)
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
    short = walk_polyline(np.array([[0.0, 0.0], [3.0, 0.0]]), np.full(5, 1.0))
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
            assert laps > 5.0  # about 1.9 km on a 142 m loop, minus room visits and shortcuts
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


def _longest_gap_steps(flags: np.ndarray) -> int:
    """Longest run of poses without the flag, counting from the start and to the end."""
    idx = np.flatnonzero(flags)
    return int(np.diff(np.concatenate([[-1], idx, [len(flags)]])).max() - 1)


def test_every_walker_uses_the_cross_corridor_and_the_wing_regularly(runs):
    """The symmetry breakers show in every walker's map: each walker is in the cross corridor and more
    than 5 m into the wing within every 300 steps, and through the north corridor's step within every
    400 (80 walks of 1,400 steps: longest gaps 205, 221 and 327 steps)."""
    gaps = []
    for result in runs:
        plan = result.floor_plan
        kinds = np.array(plan.corridor_kinds + ("room",) * len(plan.rooms))
        for w in result.walkers:
            xy = w.truth.positions_m()
            kind = kinds[plan.region_index(xy[:, 0], xy[:, 1])]
            in_cross = kind == "cross"
            deep_in_wing = (kind == "wing") & (xy[:, 0] > 65.0)
            connector = plan.corridors[5]
            in_step = (np.abs(xy[:, 0] - 30.0) < 0.9) & (xy[:, 1] > 15.5) & (xy[:, 1] < 18.5)
            assert np.all(plan.region_index(xy[in_step, 0], xy[in_step, 1]) >= 0)
            assert connector[0] <= xy[in_step, 0].min() and xy[in_step, 0].max() <= connector[2]
            gaps.append([_longest_gap_steps(in_cross), _longest_gap_steps(deep_in_wing)])
            assert in_cross.mean() > 0.03 and deep_in_wing.mean() > 0.03
            assert _longest_gap_steps(in_step) < 400
    gaps = np.array(gaps)
    assert gaps.max() < 300, gaps
    assert np.median(gaps) < 200


def _rotated(xy, angle_rad):
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])


def _placement_scores(result, mirrors: bool) -> list[dict[str, float]]:
    """Relative map entropy (bits) of each walker i >= 1's truth map placed onto walker 0's, at the true
    relative rotation and at the alternatives a symmetric building would make equally good.

    Walker i's truth path in its walk frame is rotated about its origin and mapped; ``align_maps`` with
    the single rotation 0 then searches every lattice translation within 60 m (Turbo FeetSLAM's map
    alignment, paper 5.2.2). True rotation a* = heading_i - heading_0 (start poses). A reflection of
    the building about a horizontal line maps walker i's path (l) to R(-(h_i + h_0)) M l + t in walker
    0's frame (M: y -> -y), about a vertical line to R(pi - h_i - h_0) M l + t.
    """
    q0 = TransitionMap.from_path(result.walkers[0].truth_in_walk_frame().poses[:, :2])
    x0, y0, h0 = result.walkers[0].start_pose
    out = []
    for w in result.walkers[1:]:
        local = w.truth_in_walk_frame().poses[:, :2]
        xi, yi, hi = w.start_pose
        a_true = hi - h0
        # a* and the start offset place the path exactly where walker 0's frame sees it
        seen_by_0 = _rotated(w.truth.positions_m() - [x0, y0], -h0)
        offset = _rotated(np.array([[xi - x0, yi - y0]]), -h0)
        np.testing.assert_allclose(_rotated(local, a_true) + offset, seen_by_0, atol=1e-9)
        placements = {
            "true": _rotated(local, a_true),
            "+180": _rotated(local, a_true + math.pi),
            "+90": _rotated(local, a_true + 0.5 * math.pi),
            "-90": _rotated(local, a_true - 0.5 * math.pi),
        }
        if mirrors:
            placements["mirror_x"] = _rotated(local * [1.0, -1.0], -(hi + h0))
            placements["mirror_y"] = _rotated(local * [1.0, -1.0], math.pi - (hi + h0))
        one = np.array([0.0])
        out.append(
            {
                name: align_maps(TransitionMap.from_path(xy), q0, max_shift_m=60.0, rotations_rad=one).score
                for name, xy in placements.items()
            }
        )
    return out


def test_truth_maps_fit_best_at_the_true_rotation_by_a_clear_margin():
    """Six walkers, 500 steps: every walker's truth map fits walker 0's at least 10 % better (relative
    map entropy, eqs. 35/37) at the true relative rotation than rotated by 180 or +/-90 deg or reflected
    (the paper's Figure 14: the pi minimum is only a secondary one). Over seeds 0-39 (200 pairs) the
    +180 deg margin has median 50 %; 198 pairs clear 10 % against every alternative, one is -6 % (seed 6
    walker 1, whose true placement scores 2,369 bits: its lattice residual) and one 4 % (a reflection).
    In the plain rectangular office the +180 deg median is -0.3 %."""
    margins = []
    for seed in (0, 1):
        for scores in _placement_scores(simulate_office(500, seed, n_walkers=6), mirrors=True):
            assert 300.0 < scores["true"] < 3000.0
            margins.append({k: v / scores["true"] - 1.0 for k, v in scores.items() if k != "true"})
    worst = {k: min(m[k] for m in margins) for k in margins[0]}
    assert min(worst.values()) >= 0.10, worst
    assert np.median([m["+180"] for m in margins]) > 0.25


def test_plain_rectangular_office_leaves_the_rotation_ambiguous():
    """The contrast that motivates the layout: without step, cross corridor and wing the 180 deg
    placement scores about as well as the true one, and better for some walkers."""
    scores = _placement_scores(simulate_office(500, 0, n_walkers=6, layout=SYMMETRIC_LAYOUT), mirrors=False)
    m180 = np.array([s["+180"] / s["true"] - 1.0 for s in scores])
    m90 = np.array([min(s["+90"], s["-90"]) / s["true"] - 1.0 for s in scores])
    assert m180.min() < 0.0 and abs(np.median(m180)) < 0.1
    assert m90.min() > 0.5  # a quarter turn never fits a 60 m x 25 m loop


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


def test_door_corner_cut_against_sampled_strides():
    """Strides from a point e deep on a door's normal to the corridor centreline h from the wall, s along
    it, with s^2 + (e + h)^2 = stride^2, cross the wall line s e / (e + h) from the door's centre."""
    rng = np.random.default_rng(15)
    for h, stride in ((1.0, 1.5), (0.75, 1.5), (1.0, 2.2), (1.5, 2.5), (1.0, 0.9)):
        e = rng.uniform(0.0, stride, 200_000)
        s = np.sqrt(np.clip(stride**2 - (e + h) ** 2, 0.0, None))
        sampled = (s * e / (e + h)).max()
        assert door_corner_cut_m(h, stride) == pytest.approx(sampled, abs=2e-3)
    assert door_corner_cut_m(1.0, 1.5) == pytest.approx(0.173, abs=1e-3)


def test_strides_and_corridors_that_would_cut_walls_are_refused():
    # 2 m corridors and 1 m doors take strides up to 2 m; 1.5 m corridors need doors wider than 0.6 m
    with pytest.raises(ValueError, match="at most 1.99 m"):
        simulate_office(10, 1, stride_min_m=1.5, stride_max_m=2.2)
    with pytest.raises(ValueError, match="too long"):
        simulate_office(10, 1, layout=OfficeLayout(corridor_width_m=1.5, door_width_m=0.6))
    for layout, lo, hi in (
        (None, 1.8, 1.99),
        (OfficeLayout(corridor_width_m=1.5, door_width_m=0.8), 1.2, 1.5),
        (OfficeLayout(door_width_m=0.6), 1.2, 1.5),
    ):
        result = simulate_office(1400, 2, n_walkers=3, layout=layout, stride_min_m=lo, stride_max_m=hi)
        for w in result.walkers:
            xy = w.truth.positions_m()
            clearance = _segment_wall_clearance_m(xy[:-1], xy[1:], result.floor_plan.walls)
            assert clearance.min() > 0.02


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


def test_cli_symmetric_office_and_plan_kinds(tmp_path, capsys):
    plain, default = tmp_path / "plain.json", tmp_path / "default.json"
    assert main(["simulate", "--steps", "80", "--seed", "4", "--symmetric", "--plan-out", str(plain)]) == 0
    assert main(["simulate", "--steps", "80", "--seed", "4", "--plan-out", str(default)]) == 0
    a, b = json.loads(plain.read_text()), json.loads(default.read_text())
    assert np.array(a["walls_m"])[..., 0].max() == 60.0 and np.array(b["walls_m"])[..., 0].max() == 75.0
    assert a["corridor_kinds"] == ["loop"] * 4 and b["corridor_kinds"][-2:] == ["cross", "wing"]
    sym = simulate_office(80, 4, layout=SYMMETRIC_LAYOUT)
    assert a["walkers"][0]["start_pose"]["heading_rad"] == sym.start_pose[2]
    assert "walker 1: start pose" in capsys.readouterr().out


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
