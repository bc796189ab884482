"""Turbo FeetSLAM: transforms, path alignment on the office, and a small end-to-end run."""

import math

import numpy as np
import pytest

from app.engine import alignment, entropy, hexgrid, turbo
from app.engine import transition_map as tm
from app.engine.footslam import FootSlamParams
from app.engine.sim import simulate_office
from app.engine.transition_map import TransitionMap
from app.engine.turbo import Cancelled, Transform, TurboParams, rounds, run_turbo


def _truth_transform(sim, i, ref):
    """Walk i's frame -> walk ref's frame, from the simulator's start poses."""
    sx, sy, sh = sim.walkers[ref].start_pose
    x, y, h = sim.walkers[i].start_pose
    c, s = math.cos(-sh), math.sin(-sh)
    return Transform(h - sh, c * (x - sx) - s * (y - sy), s * (x - sx) + c * (y - sy))


def _angle_err_deg(a, b):
    return abs(math.degrees((a - b + math.pi) % (2 * math.pi) - math.pi))


def test_transform_inverse_and_poses():
    t = Transform(0.7, 3.0, -2.0)
    xy = np.random.default_rng(0).normal(size=(20, 2))
    back = t.inverse().apply_points(t.apply_points(xy))
    np.testing.assert_allclose(back, xy, atol=1e-12)
    poses = np.column_stack([xy, np.zeros(20)])
    moved = t.apply_poses(poses)
    np.testing.assert_allclose(moved[:, 2], 0.7)
    # rotation about the walk start (the origin), then translation
    np.testing.assert_allclose(t.apply_points(np.zeros((1, 2))), [[3.0, -2.0]])


def test_transform_compose_applies_the_right_one_first():
    a, b = Transform(0.7, 3.0, -2.0), Transform(-2.1, 0.5, 4.0)
    xy = np.random.default_rng(1).normal(size=(10, 2))
    np.testing.assert_allclose(a.compose(b).apply_points(xy), a.apply_points(b.apply_points(xy)), atol=1e-12)
    assert a.compose(b).rotation_rad == pytest.approx(0.7 - 2.1)
    ident = b.inverse().compose(b)
    assert (ident.rotation_rad, ident.tx_m, ident.ty_m) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_transform_of_a_simulated_walk_matches_the_truth_frames():
    sim = simulate_office(200, 3, n_walkers=2)
    t = _truth_transform(sim, 1, 0)
    own = sim.walkers[1].truth_in_walk_frame().poses[:, :2]
    in_ref = sim.walkers[1].truth.in_frame(sim.walkers[0].start_pose).poses[:, :2]
    np.testing.assert_allclose(t.apply_points(own), in_ref, atol=1e-9)


@pytest.mark.slow  # every walker of the office aligned (9 s): scripts/test.sh runs it, plain pytest not
def test_align_path_recovers_every_walker_of_the_office():
    """Truth paths of walkers with unknown start poses: back within 1 m and 3 degrees of the truth."""
    sim = simulate_office(400, 11, n_walkers=3)
    paths = [w.truth_in_walk_frame().poses[:, :2] for w in sim.walkers]
    q = TransitionMap.from_path(paths[0])
    for i in range(1, 3):
        truth = _truth_transform(sim, i, 0)
        res = alignment.align_path(paths[i], q, max_shift_m=70.0)
        assert math.hypot(res.tx_m - truth.tx_m, res.ty_m - truth.ty_m) < 1.0
        assert _angle_err_deg(res.rotation_rad, truth.rotation_rad) < 3.0
        # the search grid (0.5 deg, quarter cells) gets within 20% of the truth's exact score
        moved = TransitionMap.from_path(truth.apply_points(paths[i]))
        assert res.score <= 1.2 * float(entropy.relative_map_entropy(moved, q))


def test_path_alignment_beats_moving_the_map_off_60_degrees():
    """Moving the map re-discretises it; moving the path re-counts it exactly (why Turbo uses paths)."""
    sim = simulate_office(400, 5, n_walkers=2)
    own = sim.walkers[1].truth_in_walk_frame().poses[:, :2]
    q = TransitionMap.from_path(sim.walkers[0].truth_in_walk_frame().poses[:, :2])
    t = _truth_transform(sim, 1, 0)
    via_path = float(entropy.relative_map_entropy(TransitionMap.from_path(t.apply_points(own)), q))
    via_map = float(entropy.relative_map_entropy(t.apply_map(TransitionMap.from_path(own)), q))
    assert via_path < 0.9 * via_map


@pytest.fixture(scope="module")
def small_turbo():
    sim = simulate_office(300, 2, n_walkers=3)
    params = TurboParams(
        rounds=1,
        processes=2,
        tolerance_bits=0.0,
        final_runs_per_walk=2,
        footslam=FootSlamParams(n_particles=400),
    )
    seen = []
    res = run_turbo([w.walk for w in sim.walkers], params, seed=7, progress=lambda f, m: seen.append(f))
    return sim, params, res, seen


@pytest.mark.slow  # a whole Turbo FeetSLAM run (15-35 s): scripts/test.sh runs it, plain pytest not
def test_small_turbo_run_outputs(small_turbo):
    sim, params, res, seen = small_turbo
    assert len(res.rounds) == 2 and [f.round for f in res.rounds] == [0, 1]
    assert res.rounds[0].relative_map_entropy_bits is None
    assert res.rounds[1].relative_map_entropy_bits > 0
    # reported in the reference walk's frame: its transform is the identity, and every round's figures
    # are in that frame too. A transform is the mean of the walk's runs' start poses, its path the
    # likeliest run's, which starts within the runs' spread of that mean
    ref = res.walks[res.reference_walk]
    t = ref.transform
    assert (t.rotation_rad, t.tx_m, t.ty_m) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    np.testing.assert_allclose(res.rounds[0].paths_common[res.reference_walk][0], [0.0, 0.0, 0.0], atol=1e-9)
    for f in res.rounds:
        r = f.transforms[res.reference_walk]
        assert (r.rotation_rad, r.tx_m, r.ty_m) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    for o, tf, p in zip(res.walks, res.rounds[-1].transforms, res.rounds[-1].paths_common, strict=True):
        assert o.transform == tf and np.array_equal(o.best_path, p)
        t = o.transform
        assert math.hypot(o.best_path[0, 0] - t.tx_m, o.best_path[0, 1] - t.ty_m) < 2.0
        assert _angle_err_deg(o.best_path[0, 2], t.rotation_rad) < 10.0
    assert seen == sorted(seen) and seen[-1] == 1.0
    # the merged map is the sum of the walks' maps in the common frame
    merged = tm.sum_maps([o.map_common() for o in res.walks])
    assert merged.equals(res.merged_map)
    for f in res.rounds:
        assert len(f.paths_common) == 3 and all(p.shape == (301, 3) for p in f.paths_common)
    # merged map: lower map entropy than every single walk's map over the same hexagons (5.1.2)
    padded = tm.common_hexes([res.merged_map] + [o.map_common() for o in res.walks])
    h = [float(entropy.map_entropy(m)) for m in padded]
    assert all(h[0] < v for v in h[1:])


@pytest.mark.slow  # a whole Turbo FeetSLAM run (15-35 s): scripts/test.sh runs it, plain pytest not
def test_small_turbo_run_is_deterministic(small_turbo):
    sim, params, res, _ = small_turbo
    again = run_turbo([w.walk for w in sim.walkers], TurboParams(**{**vars(params), "processes": 1}), seed=7)
    assert again.merged_map.equals(res.merged_map)
    for a, b in zip(again.walks, res.walks, strict=True):
        assert a.transform == b.transform
        np.testing.assert_array_equal(a.best_path, b.best_path)


def test_cancellation_between_runs():
    sim = simulate_office(60, 1, n_walkers=2)
    params = TurboParams(rounds=1, processes=1, footslam=FootSlamParams(n_particles=50))
    calls = []

    def cancelled():
        calls.append(1)
        return len(calls) >= 2

    with pytest.raises(Cancelled):
        run_turbo([w.walk for w in sim.walkers], params, seed=0, cancelled=cancelled)
    assert len(calls) == 2


def test_params_from_dict_rejects_unknown_and_bad_values():
    p = TurboParams.from_dict({"rounds": 2, "footslam": {"n_particles": 100}})
    assert p.rounds == 2 and p.footslam.n_particles == 100
    with pytest.raises(ValueError, match="unknown"):
        TurboParams.from_dict({"roundz": 2})
    with pytest.raises(ValueError, match="rounds"):
        TurboParams.from_dict({"rounds": -1})
    with pytest.raises(ValueError, match="prior_weight"):
        TurboParams.from_dict({"prior_weight": 0})


@pytest.mark.slow  # a whole Turbo FeetSLAM run (15-35 s): scripts/test.sh runs it, plain pytest not
def test_round1_keeps_the_likeliest_of_a_walks_candidates():
    """A walk whose round-0 transform is replaced by its half-turn (the Figure 14 minimum) and that keeps
    the true one as an alternative: round 1 runs both and keeps the one whose steps the prior explains."""
    from dataclasses import replace

    sim = simulate_office(300, 4, n_walkers=3)
    walks = [w.walk for w in sim.walkers]
    fs = FootSlamParams(n_particles=2000)
    # (the merge's scale normalisation off: the kept path is then the winning run's, unscaled)
    params = TurboParams(rounds=1, processes=1, final_runs_per_walk=1, normalise_scale=False, footslam=fs)
    results = [rounds.run(walks[x.index], x, params) for x in rounds.round_runs(3, params, 1, None)]
    state, outcomes = rounds.merge(params, None, results)
    i = next(j for j in range(3) if j != state.reference)
    good = state.transforms[i]
    truth = _truth_transform(sim, i, state.reference)
    assert math.hypot(good.tx_m - truth.tx_m, good.ty_m - truth.ty_m) < 3.0
    flipped = Transform(good.rotation_rad + math.pi, good.tx_m, good.ty_m)
    transforms = list(state.transforms)
    transforms[i] = flipped
    alternatives = [[] for _ in range(3)]
    alternatives[i] = [good]
    state = replace(state, transforms=transforms, alternatives=alternatives)
    runs = rounds.round_runs(3, params, 1, state, outcomes)
    assert [(x.index, x.candidate) for x in runs] == [(0, 0), (1, 0), (2, 0), (i, 1)]
    assert runs[3].start == good and runs[3].seed == runs[i].seed
    results = [rounds.run(walks[x.index], x, params) for x in runs]
    assert results[3].log_evidence_nats > results[i].log_evidence_nats + 50.0
    new, outcomes = rounds.merge(params, state, results)
    t = new.transforms[i]
    assert math.hypot(t.tx_m - good.tx_m, t.ty_m - good.ty_m) < 3.0
    assert _angle_err_deg(t.rotation_rad, good.rotation_rad) < 20.0
    assert np.array_equal(outcomes[i].best_path, results[3].best_path)


def test_alternatives_are_far_close_scoring_minima():
    params = TurboParams()  # heading spread 8 deg: alternatives are turned beyond 24 deg from the best
    cands = (
        (0.0, 0.0, 0.0, 100.0),
        (math.pi, 0.5, 0.0, 103.0),  # half a turn, close in score: kept
        (0.2, 1.0, 0.0, 101.0),  # within the start spread: the best's run covers it
        (0.0, 10.0, 0.0, 101.0),  # only shifted: left to the spread and the later rounds
        (-1.0, 3.0, 1.0, 104.9),  # turned by 57 deg, within 5 %: kept
        (2.0, 0.0, 0.0, 106.0),  # turned but 6 % worse: dropped
    )
    res = alignment.PathAlignment(0.0, 0.0, 0.0, 100.0, "bits", np.zeros(1), np.zeros(1), cands)
    alts, spreads = rounds._alternatives(res, params)
    assert alts == [Transform(math.pi, 0.5, 0.0), Transform(-1.0, 3.0, 1.0)]
    assert spreads == [8.0, 8.0]  # a flat profile: no narrower than the primary's
    assert rounds._alternatives(res, TurboParams(max_alternatives=1))[0] == [Transform(math.pi, 0.5, 0.0)]
    assert rounds._alternatives(res, TurboParams(alternative_margin_frac=0.0)) == ([], [])


def test_an_alternatives_heading_spread_is_its_own_basins():
    """An alternative's start heading spread is half the half-width of the arc about it where the coarse
    rotation profile stays within the margin of its score: a sharp flip gets a narrow spread, a broad
    one the primary's 8 deg at most, and never less than one coarse step."""
    rot = np.radians(np.arange(0.0, 360.0, 2.0))
    gap = np.degrees(np.abs(np.angle(np.exp(1j * (rot - math.pi)))))
    sharp = 100.0 + 2.0 * gap  # within 5 % (105 bits) only up to 2.5 deg from pi
    broad = 100.0 + 0.2 * gap  # up to 25 deg
    params = TurboParams()
    for profile, want in ((sharp, 2.0), (broad, 8.0), (100.0 + 0.5 * gap, 6.0)):
        res = alignment.PathAlignment(0.0, 0.0, 0.0, 99.0, "bits", rot, profile, ())
        assert rounds.own_heading_sigma_deg(res, math.pi, 100.0, params) == pytest.approx(want)


def test_realign_brings_a_displaced_path_back_onto_its_prior():
    """Rounds >= 1 re-align each run's whole path to the others' map: a path 3 m and 4 deg off its
    place (beyond what the start spread corrects) comes back within a hexagon and 1 degree, and one
    already in place stays there."""
    sim = simulate_office(500, 8, n_walkers=2)
    prior = TransitionMap.from_path(sim.walkers[0].truth.poses[:, :2])
    truth = sim.walkers[1].truth.poses
    off = Transform(math.radians(4.0), 2.4, -1.8)  # about the origin: the path moves by up to ~6 m
    params = TurboParams()
    fix = rounds.realign(off.apply_poses(truth), prior, params)
    back = fix.compose(off)  # the identity if the correction undoes the displacement
    moved = back.apply_points(truth[:, :2])
    assert float(np.max(np.hypot(*(moved - truth[:, :2]).T))) < 0.5
    assert abs(math.degrees(back.rotation_rad)) < 1.0
    stay = rounds.realign(truth, prior, params)
    assert math.hypot(stay.tx_m, stay.ty_m) < 0.3 and abs(math.degrees(stay.rotation_rad)) < 0.6
    assert rounds.realign(truth, prior, TurboParams(realign_rotation_deg=0, realign_shift_m=0)) == Transform()


def test_round_combines_a_walks_repeats_and_picks_its_likeliest_candidate():
    """The last round: per walk, the candidate of highest mean log evidence over its repeats; its
    repeats' start poses averaged (mean position, circular mean heading), the likeliest repeat's map
    and path kept (the mean of k runs' maps is k times the particles', more uncertain, eq. 26). Rounds
    before the last run each walk once."""
    from dataclasses import replace

    params = TurboParams(rounds=1, final_runs_per_walk=2)
    m = TransitionMap.from_path(np.array([[0.0, 0.0], [3.0, 0.0]]))
    state = rounds.TurboState(
        0, [Transform(), Transform(0.1, 5.0, 0.0)], m, 0, [], False,
        alternatives=[[], [Transform(3.0, 5.0, 0.0)]],
    )  # fmt: skip

    def res(x, y, h, ev, k=1.0, s=0.0):
        path = np.array([[x, y, h], [x + 1.0, y, h]])
        return rounds.RunResult(replace(m, counts=m.counts * k), path, ev, s)

    # the order of round_runs: own starts repeat by repeat, then the alternatives repeat by repeat
    keys = [(i, c, k) for i, c, k, _, _ in rounds.round_keys(1, 2, params, state)]
    assert keys == [(0, 0, 0), (1, 0, 0), (0, 0, 1), (1, 0, 1), (1, 1, 0), (1, 1, 1)]
    not_last = [(i, c, k) for i, c, k, _, _ in rounds.round_keys(1, 2, replace(params, rounds=2), state)]
    assert not_last == [(0, 0, 0), (1, 0, 0), (1, 1, 0)]
    results = [
        res(0.0, 0.0, math.radians(179.0), 10.0, 1.0, 0.01),
        res(5.0, 0.0, 0.1, 50.0),
        res(1.0, 2.0, math.radians(-179.0), 12.0, 3.0, 0.03),
        res(5.0, 0.0, 0.1, 40.0),
        res(5.0, 1.0, 3.0, 60.0, s=-0.02),  # the alternative: mean 45 nats against the own start's 45.0 ...
        res(5.0, 3.0, 3.0, 31.0),  # ... plus 0.5: it wins
    ]
    out, scales = rounds._combine(1, params, state, results)
    assert scales == pytest.approx([0.02, -0.01])
    t = out[0].transform
    assert (t.tx_m, t.ty_m) == pytest.approx((0.5, 1.0))
    assert _angle_err_deg(t.rotation_rad, math.pi) < 1e-9  # 179 and -179 deg average to 180, not 0
    np.testing.assert_allclose(out[0].map.counts, 3.0 * m.counts)  # the likeliest repeat's, not the mean
    assert np.array_equal(out[0].best_path, results[2].best_path)
    assert (out[1].transform.tx_m, out[1].transform.ty_m) == pytest.approx((5.0, 2.0))
    assert np.array_equal(out[1].best_path, results[4].best_path)
    with pytest.raises(ValueError, match="6 runs"):
        rounds._combine(1, params, state, results[:5])


@pytest.mark.slow  # a whole Turbo FeetSLAM run (15-35 s): scripts/test.sh runs it, plain pytest not
def test_cli_turbo_prints_rounds_and_transforms_and_writes_the_merged_map(tmp_path, capsys):
    """`feetslam turbo W1.csv W2.csv ... --json`: the figures of run_turbo for the same seed and
    parameters, the merged map in --map-out; a bad walk file is one line on stderr and exit 2."""
    import json

    from app.cli import main
    from app.engine.walk_files import write_walk_csv

    sim = simulate_office(150, 4, n_walkers=2)
    files = []
    for i, w in enumerate(sim.walkers):
        files.append(str(tmp_path / f"w{i}.csv"))
        write_walk_csv(w.walk, files[-1])
    out = tmp_path / "merged.json"
    argv = ["turbo", *files, "--particles", "200", "--rounds", "1", "--final-runs-per-walk", "2"]
    assert main([*argv, "--seed", "3", "--processes", "1", "--map-out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    fs = FootSlamParams(n_particles=200)
    params = TurboParams(rounds=1, final_runs_per_walk=2, processes=1, footslam=fs)
    direct = run_turbo([w.walk for w in sim.walkers], params, seed=3)
    assert [f["round"] for f in doc["rounds"]] == [0, 1] and doc["units"] == "bits"
    assert doc["rounds"][0]["relative_map_entropy_to_previous"] is None
    for f, g in zip(doc["rounds"], direct.rounds, strict=True):
        assert f["map_entropy"] == pytest.approx(g.map_entropy_bits, abs=1e-12)
        assert f["step_entropy_rate"] == pytest.approx(g.step_entropy_rate_bits, abs=1e-12)
    assert doc["reference_walk"] == files[direct.reference_walk]
    for w, o in zip(doc["walks"], direct.walks, strict=True):
        assert (w["rotation_rad"], w["tx_m"], w["ty_m"]) == pytest.approx(
            (o.transform.rotation_rad, o.transform.tx_m, o.transform.ty_m), abs=1e-12
        )
    assert tm.load(out).equals(direct.merged_map) and doc["hexes"] == direct.merged_map.n_hexes
    (tmp_path / "bad.csv").write_text("dx_m,dy_m\n0.5,nan\n")
    assert main(["turbo", files[0], str(tmp_path / "bad.csv"), "--map-out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.csv" in err


def test_rounds_rescale_each_path_about_its_own_start_by_the_walks_mean_scale_correction():
    """Every walk stretched its steps by 2 % to fit the others: the merge shrinks each path and map by
    1/1.02 about the walk's own start, and leaves the starts where the prior placed them."""

    path = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [6.0, 0.0, 0.0], [6.0, 4.0, 1.5]])
    m = TransitionMap.from_path(path[:, :2])
    outcomes = [
        turbo.WalkOutcome(m, path, Transform(0.0, 0.0, 0.0), native=True),
        turbo.WalkOutcome(m, path + [10.0, 0.0, 0.0], Transform(0.3, 10.0, 0.0), native=True),
    ]
    out = rounds._scaled(outcomes, 0.5)
    assert [o.transform for o in out] == [o.transform for o in outcomes]
    np.testing.assert_allclose(out[1].best_path[:, :2], [10.0, 0.0] + 0.5 * path[:, :2])
    np.testing.assert_array_equal(out[1].best_path[:, 2], path[:, 2])
    np.testing.assert_array_equal(out[0].map.qr, m.scaled(0.5, (0.0, 0.0)).qr)
    np.testing.assert_array_equal(out[1].map.qr, m.scaled(0.5, (10.0, 0.0)).qr)
    assert out[0].map.counts.sum() == pytest.approx(m.counts.sum())
    assert rounds._scaled(outcomes, 1.0) == outcomes
    # a map scaled by 1 is itself; scaled by 2, the counts keep their directions and totals, on the
    # hexagons nearest the scaled centres
    assert m.scaled(1.0).equals(m)
    big = m.scaled(2.0, (1.0, 1.0))
    np.testing.assert_allclose(big.counts.sum(axis=0), m.counts.sum(axis=0))
    x, y = hexgrid.hex_to_point(m.qr[:, 0], m.qr[:, 1], m.hex_radius_m)
    q, r = hexgrid.point_to_hex(1.0 + 2.0 * (x - 1.0), 1.0 + 2.0 * (y - 1.0), m.hex_radius_m)
    assert set(map(tuple, big.qr.tolist())) >= set(zip(q.tolist(), r.tolist(), strict=True))
    with pytest.raises(ValueError, match="scale"):
        m.scaled(0.0)


@pytest.mark.slow  # 10 000-particle FootSLAM runs (5 s): scripts/test.sh runs it, plain pytest not
def test_footslam_reports_the_best_particles_stride_scale_correction():
    """A walk whose steps are 3 % too long, run against the truth map of its own path: the best
    particle corrects the stride by about 1/1.03 - 1 = -2.9 %."""
    from app.engine.footslam import run_footslam
    from app.engine.walk import Walk

    sim = simulate_office(400, 3, n_walkers=1)
    truth = sim.walkers[0].truth_in_walk_frame().poses[:, :2]
    steps_m = np.diff(truth, axis=0) * 1.03
    walk = Walk(steps_m[:, 0], steps_m[:, 1])
    prior = TransitionMap.from_path(truth)
    res = run_footslam(walk, FootSlamParams(n_particles=2000), 4, prior, 1.0)
    assert res.best_scale_error_frac == pytest.approx(1 / 1.03 - 1, abs=0.01)
    assert run_footslam(walk, FootSlamParams(n_particles=2000), 4).best_scale_error_frac != 0.0


def test_turbo_figures_are_the_written_maps_and_each_walks_own(tmp_path, capsys, monkeypatch):
    """Issue 20 items 2-3. `feetslam turbo --json`: the last round's map entropy and step entropy rate
    are `feetslam entropy` of the map written (the walks' maps re-gridded into the common frame and
    summed), not of the round's working-frame merge, which is named apart (``working_*``); per walk its
    round-0 map's entropy, the last round's log evidence (the kept runs' mean), its transform, merged."""
    import json

    from app.cli import main
    from app.engine.walk_files import write_walk_csv

    sim = simulate_office(100, 4, n_walkers=2)
    files = []
    for i, w in enumerate(sim.walkers):
        files.append(str(tmp_path / f"w{i}.csv"))
        write_walk_csv(w.walk, files[-1])
    runs, results = [], []

    def recording(walks, params, seed=0, progress=None, cancelled=None, on_run=None):
        def both(r, x):
            runs.append((r, x))
            on_run(r, x)

        results.append(run_turbo(walks, params, seed, progress, cancelled, both))
        return results[-1]

    monkeypatch.setattr(turbo, "run_turbo", recording)  # the CLI's run, its FootSLAM runs recorded
    out = tmp_path / "merged.json"
    argv = ["turbo", *files, "--particles", "30", "--rounds", "1", "--final-runs-per-walk", "2"]
    argv += ["--rotation-step-deg", "15", "--max-shift-m", "20", "--realign-rotation-deg", "0"]
    argv += ["--realign-shift-m", "0", "--processes", "1", "--seed", "5"]
    assert main([*argv, "--map-out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert main(["entropy", str(out), "--json"]) == 0
    ent = json.loads(capsys.readouterr().out)
    # with 30 particles round 1 ends less certain than round 0 (-7.04 against -7.17 bits): round 0 is
    # the result (the keep-the-best-round rule), and the map written is its
    rr = doc["result_round"]
    assert rr == 0 and doc["result_reason"].startswith("round 0: it has the lowest merged map entropy")
    assert doc["rounds"][1]["map_entropy"] > doc["rounds"][0]["map_entropy"]
    best, last = doc["rounds"][rr], doc["rounds"][-1]
    assert best["map_entropy"] == pytest.approx(ent["map_entropy"], abs=1e-9)
    assert best["step_entropy_rate"] == pytest.approx(ent["step_entropy_rate"], abs=1e-9)
    assert doc["merged_map"]["map_entropy_bits"] == pytest.approx(ent["map_entropy"], abs=1e-9)
    # the working-frame merge is another map (no re-gridding), its figures another number
    assert abs(last["working_map_entropy_bits"] - last["map_entropy"]) > 1e-3

    (direct,) = results
    assert tm.load(out).equals(direct.merged_map)
    f = direct.rounds[rr]
    assert f.map_entropy_bits == float(entropy.map_entropy(direct.merged_map))
    assert f.step_entropy_rate_bits == float(entropy.step_entropy_rate(direct.merged_map))
    assert last["working_map_entropy_bits"] == direct.rounds[-1].working_map_entropy_bits
    for i, (w, o) in enumerate(zip(doc["walks"], direct.walks, strict=True)):
        (own,) = [x.map for r, x in runs if r.round == 0 and r.index == i]
        assert w["round0_map_entropy_bits"] == pytest.approx(float(entropy.map_entropy(own)), abs=1e-12)
        # the evidence is of the result round's runs the merge kept
        mine = [(r.candidate, x) for r, x in runs if r.round == rr and r.index == i]
        kept = rounds.likeliest_candidate([[x for c, x in mine if c == k] for k in {c for c, _ in mine}])
        assert len(kept) == 1
        evidence = np.mean([x.log_evidence_nats for x in kept])
        assert w["last_round_log_evidence_nats"] == pytest.approx(evidence, abs=1e-9)
        assert (w["rotation_rad"], w["tx_m"], w["ty_m"]) == pytest.approx(
            (o.transform.rotation_rad, o.transform.tx_m, o.transform.ty_m), abs=1e-12
        )
        assert w["merged"] is True and w["not_merged_reason"] is None
    assert [x.as_dict() for x in direct.walk_figures()] == [
        {k: v for k, v in w.items() if k not in ("walk", "scale_error_frac", "ess_final", "resamplings")}
        for w in doc["walks"]
    ]


@pytest.fixture(scope="module")
def forced_worse_round():
    """Three office walks, round 1 started with a spread far beyond round 0's errors (20 m, 45 deg) and
    no re-alignment: its runs scatter, so its merged map ends less certain than round 0's."""
    sim = simulate_office(200, 3, n_walkers=3)
    params = TurboParams(
        rounds=1,
        final_runs_per_walk=1,
        processes=1,
        start_position_sigma_m=20.0,
        start_heading_sigma_deg=45.0,
        realign_rotation_deg=0.0,
        realign_shift_m=0.0,
        max_alternatives=0,
        footslam=FootSlamParams(n_particles=200),
    )
    return sim, params, run_turbo([w.walk for w in sim.walkers], params, seed=3)


@pytest.mark.slow  # a Turbo run, 3 walks x 2 rounds: scripts/test.sh runs it
def test_a_round_that_ends_less_certain_is_not_the_result(forced_worse_round):
    """Issue 20 item 4: a round that does not lower the merged map entropy (eq. 26) is not the result:
    the result is the best round's map, paths, transforms and per-walk figures, and says which and why;
    the worse round's figures are still reported."""
    _, _, res = forced_worse_round
    r0, r1 = res.rounds
    assert r1.map_entropy_bits > r0.map_entropy_bits + 0.05
    assert res.result_round == 0
    assert res.merged_map.equals(r0.result_map)
    assert float(entropy.map_entropy(res.merged_map)) == r0.map_entropy_bits
    assert res.last_round_map is not None and res.last_round_map.equals(r1.result_map)
    for w, t, p in zip(res.walks, r0.transforms, r0.paths_common, strict=True):
        assert w.transform == t
        np.testing.assert_array_equal(w.path_common(), p)
    assert [f.transform for f in res.walk_figures()] == r0.transforms
    assert res.result_reason == (
        f"round 0: it has the lowest merged map entropy of rounds 0-1, {r0.map_entropy_bits:.3f} bits; the "
        f"later rounds did not lower it (round 1 {r1.map_entropy_bits:.3f} bits), so round 0's map, paths "
        "and transforms are the result"
    )


def test_the_result_round_is_the_lowest_entropy_one():
    """The rule itself (rounds.merge): the kept round is the one of lowest merged map entropy so far;
    a later better round replaces it, a worse one does not."""
    figs = [
        turbo.RoundFigures(r, h, 1.0, None, [0], [Transform()], [np.zeros((1, 3))])
        for r, h in enumerate([-9.0, -9.5, -9.2])
    ]
    assert rounds.result_reason(figs[:2], 1) == (
        "round 1, the last: it has the lowest merged map entropy of rounds 0-1, -9.500 bits"
    )
    assert "(round 2 -9.200 bits)" in rounds.result_reason(figs, 1)
    assert rounds.result_reason(figs[:1], 0) == "round 0, the only round: merged map entropy -9.000 bits"


@pytest.mark.slow  # a Turbo run through the CLI: scripts/test.sh runs it
def test_cli_turbo_says_which_round_is_the_result(tmp_path, capsys, forced_worse_round):
    """`feetslam turbo --json` names the result round and why; the map written is that round's."""
    import json

    from app.cli import main
    from app.engine.walk_files import write_walk_csv

    sim, params, direct = forced_worse_round
    files = []
    for i, w in enumerate(sim.walkers):
        files.append(str(tmp_path / f"w{i}.csv"))
        write_walk_csv(w.walk, files[-1])
    out = tmp_path / "merged.json"
    argv = ["turbo", *files, "--particles", "200", "--rounds", "1", "--final-runs-per-walk", "1"]
    argv += ["--start-position-sigma-m", "20", "--start-heading-sigma-deg", "45", "--max-alternatives", "0"]
    argv += ["--realign-rotation-deg", "0", "--realign-shift-m", "0", "--processes", "1", "--seed", "3"]
    assert main([*argv, "--map-out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["result_round"] == 0 and doc["result_reason"] == direct.result_reason
    assert tm.load(out).equals(direct.merged_map)
    assert doc["merged_map"]["map_entropy_bits"] == pytest.approx(doc["rounds"][0]["map_entropy"], abs=1e-12)
    assert main([*argv, "--map-out", str(out)]) == 0
    assert f"result: {direct.result_reason}" in capsys.readouterr().out


@pytest.mark.slow  # two Turbo runs of 3-4 walks (30-60 s): scripts/test.sh runs it
def test_a_walk_of_another_building_is_left_out_and_changes_nothing():
    """Issue 20 item 5: a walk of another building given with three office walks shares no area with
    them (round 0's criterion, eq. 35/37 per shared hexagon): it is reported as not merged, with why,
    and the office walks' figures (paths, transforms, merged map and its entropy per round) are those
    of the run without it, for the same seed."""
    from app.engine.sim import simulate_building

    sim = simulate_office(300, 2, n_walkers=3)
    walks = [w.walk for w in sim.walkers]
    foreign = simulate_building("loop", 1003, 300).walk
    params = TurboParams(
        rounds=1, final_runs_per_walk=1, processes=1, footslam=FootSlamParams(n_particles=300)
    )
    alone = run_turbo(walks, params, seed=4)
    both = run_turbo([*walks, foreign], params, seed=4)
    figs = both.walk_figures()
    assert [f.merged for f in figs] == [True, True, True, False]
    reason = figs[3].not_merged_reason
    assert reason is not None and reason.startswith(
        "shares no area with the other walks: best alignment overlap"
    )
    assert all(f.not_merged_reason is None for f in figs[:3])
    assert both.merged_map.equals(alone.merged_map)
    assert both.result_round == alone.result_round
    for a, b in zip(alone.rounds, both.rounds, strict=True):
        assert b.map_entropy_bits == a.map_entropy_bits and b.merge_order == a.merge_order
        assert b.transforms[:3] == a.transforms
    for a, b in zip(alone.walks, both.walks[:3], strict=True):
        np.testing.assert_array_equal(b.path_common(), a.path_common())
    # the walk left out stays in its own frame
    assert figs[3].transform == Transform()
