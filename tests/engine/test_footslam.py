"""FootSLAM filter: eq. 18 weights and counts against brute force, map sharing, eq. 9, determinism,
cancellation, the entropy series, parameters, the CLI, and accuracy on a simulated office walk."""

import csv
import math

import numba
import numpy as np
import pytest
from scipy.stats import dirichlet

from app.cli import main as cli_main
from app.engine import hexgrid
from app.engine import transition_map as tm
from app.engine.footslam import FootSlam, FootSlamParams, run_footslam
from app.engine.transition_map import MapMismatchError, TransitionMap
from app.engine.walk import Walk
from app.engine.walk_files import write_walk_csv


def _loop_walk(laps=2, seed=0, stride_m=0.8, heading_drift_deg=0.4):
    """Measured steps (n, 2) and true positions (n+1, 2) of a 12 m x 6 m rectangle walked `laps` times."""
    rng = np.random.default_rng(seed)
    corners = np.array([[0, 0], [12, 0], [12, 6], [0, 6], [0, 0]], float)
    pts = [corners[0]]
    for _ in range(laps):
        for a, b in zip(corners[:-1], corners[1:], strict=True):
            n = int(round(np.linalg.norm(b - a) / stride_m))
            pts.extend(a + t * (b - a) + rng.normal(0, 0.05, 2) for t in np.linspace(0, 1, n + 1)[1:])
    truth = np.array(pts)
    d = np.diff(truth, axis=0)
    err = np.cumsum(rng.normal(0, np.radians(heading_drift_deg), len(d)))
    c, s = np.cos(err), np.sin(err)
    meas = np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1) * 1.01
    return meas, truth


def _params(**kw):
    base = dict(n_particles=200, entropy_stride_steps=5)
    base.update(kw)
    return FootSlamParams(**base)


def _brute_force_logw(path_xy, radius, alpha, prior=None, prior_weight=0.0, ref_prob=1.0):
    """Eq. 18 replayed with a dict of counts: product over crossings, counts from before each step."""
    counts: dict[tuple[int, int], np.ndarray] = {}
    prior_rows = (
        {} if prior is None else {tuple(qr): prior.counts[i] for i, qr in enumerate(prior.qr.tolist())}
    )
    logw = 0.0
    hex_now = None
    for i in range(len(path_xy) - 1):
        crossed, hex_now = hexgrid.step_crossings(path_xy[i], path_xy[i + 1], radius, hex_now)
        for q, r, k in crossed:
            c = counts.get((q, r), np.zeros(6))
            p = prior_weight * prior_rows.get((q, r), np.zeros(6))
            logw += math.log((c[k] + p[k] + alpha) / (c.sum() + p.sum() + 6 * alpha) / ref_prob)
        for q, r, k in crossed:
            counts.setdefault((q, r), np.zeros(6))[k] += 1
            dq, dr = hexgrid.NEIGHBOUR_OFFSETS[k]
            counts.setdefault((q + dq, r + dr), np.zeros(6))[(k + 3) % 6] += 1
    return logw


# -- eq. 18 and the particle maps against brute force -------------------------------------------------
@pytest.mark.parametrize("ref_prob", [1.0, 1 / 6])
def test_log_weights_are_eq18_over_each_particles_own_path(ref_prob):
    meas, _ = _loop_walk(laps=2)
    p = _params(n_particles=40, ess_threshold_frac=0.0, crossing_reference_prob=ref_prob)  # never resample
    fs = FootSlam(meas, p, seed=3)
    for _ in fs:
        pass
    assert len(fs.result().resample_steps) == 0
    for m in (0, 7, 39):
        path = fs.particle_path(m)[:, :2]
        expected = _brute_force_logw(path, p.hex_radius_m, p.alpha, ref_prob=ref_prob)
        assert fs._logw[m] == pytest.approx(expected, rel=1e-12, abs=1e-9)
    # the particles differ, so the weights do too (the test can see a wrong particle)
    assert np.ptp(fs._logw) > 1.0


def test_log_evidence_is_the_mean_weight_product_over_resampling_epochs():
    """Without resampling it is log mean_j exp(eq. 18 log-weight_j); resampling at every step estimates the
    same marginal likelihood (a product of per-step mean incremental weights), within Monte Carlo error."""
    from scipy.special import logsumexp

    meas, truth = _loop_walk(laps=2, seed=4)
    prior = TransitionMap.from_path(truth)
    never = FootSlam(meas, _params(n_particles=30_000, ess_threshold_frac=0.0), seed=2, prior_map=prior)
    for _ in never:
        pass
    paths = [never.particle_path(m)[:, :2] for m in range(0, 30_000, 500)]
    sub = [
        _brute_force_logw(pth, 0.5, never.params.alpha, prior, 1.0, never.params.crossing_reference_prob)
        for pth in paths
    ]
    assert never._logw[::500] == pytest.approx(sub, rel=1e-12, abs=1e-9)
    expected = float(logsumexp(never._logw) - math.log(30_000))
    assert never.result().log_evidence_nats == pytest.approx(expected, rel=1e-12)
    always = run_footslam(meas, _params(n_particles=3000, ess_threshold_frac=1.0), seed=2, prior_map=prior)
    assert len(always.resample_steps) >= len(meas) - 3  # every step that changed a weight
    # (over seeds both estimates spread by about 0.1 nats here)
    assert always.log_evidence_nats == pytest.approx(expected, abs=0.5)
    # a prior that does not fit (the loop mirrored) makes the same steps far less likely
    mirrored = TransitionMap.from_path(truth * [1.0, -1.0])
    worse = run_footslam(meas, _params(n_particles=3000), seed=2, prior_map=mirrored)
    assert worse.log_evidence_nats < expected - 20.0


def test_prior_map_counts_times_weight_enter_eq18():
    meas, truth = _loop_walk(laps=1, seed=1)
    prior = TransitionMap.from_path(truth)
    p = _params(n_particles=30, ess_threshold_frac=0.0)
    fs = FootSlam(meas, p, seed=5, prior_map=prior, prior_weight=2.5)
    for _ in fs:
        pass
    for m in (0, 29):
        path = fs.particle_path(m)[:, :2]
        expected = _brute_force_logw(path, p.hex_radius_m, p.alpha, prior, 2.5, p.crossing_reference_prob)
        assert fs._logw[m] == pytest.approx(expected, rel=1e-12, abs=1e-9)
    # the prior is not part of the output maps
    res = fs.result()
    assert res.best_map.equals(TransitionMap.from_path(res.best_path[:, :2]))


def test_shared_maps_stay_correct_through_resampling_copy_on_write():
    """Resampling at every step: each particle's map must still be exactly the map of its own path."""
    meas, _ = _loop_walk(laps=2, seed=2)
    fs = FootSlam(meas, _params(n_particles=300, ess_threshold_frac=1.0), seed=11)
    for _ in fs:
        pass
    res = fs.result()
    assert len(res.resample_steps) > 0.8 * len(meas)
    for m in (0, 1, 150, 299, res.best_particle):
        path = fs.particle_path(m)
        expected = TransitionMap.from_path(path[:, :2])
        assert fs.particle_map(m).equals(expected)
    # copies share: far fewer live leaves than particles x leaves of one map
    stats = fs.pool_stats()
    assert stats["leaves_copied"] > 0
    one_map_leaves = len({(q >> 2, r >> 2) for q, r in res.best_map.qr.tolist()})
    assert stats["leaves_live_at_last_collection"] < 0.5 * 300 * one_map_leaves


def test_pools_roots_and_crossing_buffers_grow_without_changing_the_maps():
    """A 300 m straight walk crosses many blocks (root growth) and fills the pools (collections);
    huge step noise overflows the crossing buffer sized from the measured steps (retry)."""
    meas = np.tile([[0.9, 0.05]], (330, 1))
    fs = FootSlam(meas, _params(n_particles=64, ess_threshold_frac=1.0, step_noise_sigma_m=0.0), seed=1)
    for _ in fs:
        pass
    stats = fs.pool_stats()
    assert stats["root_capacity"] > 16 and stats["collections"] > 1
    for m in (0, 63):
        assert fs.particle_map(m).equals(TransitionMap.from_path(fs.particle_path(m)[:, :2]))
    noisy = FootSlam(meas[:20], _params(n_particles=32, step_noise_sigma_m=3.0), seed=2)
    cap0 = noisy._cap
    for _ in noisy:
        pass
    assert noisy._cap > cap0
    for m in (0, 31):
        assert noisy.particle_map(m).equals(TransitionMap.from_path(noisy.particle_path(m)[:, :2]))


def test_count_overflow_is_an_error_not_a_wrap():
    meas = np.array([[0.9, 0.0], [-0.9, 0.0], [0.9, 0.0]])
    p = _params(n_particles=1, heading_rw_sigma_rad=0.0, scale_sigma_frac=0.0, step_noise_sigma_m=0.0)
    fs = FootSlam(meas, p, seed=0)
    next(fs)
    assert fs.particle_map(0).counts.max() == 1
    fs._leaf_counts[fs._leaf_counts == 1] = 65535  # as if the edge had been crossed 65535 times
    with pytest.raises(OverflowError, match="65535"):
        next(fs)


def test_accumulated_map_is_eq9_weighted_sum_of_particle_maps():
    meas, _ = _loop_walk(laps=1, seed=4)
    fs = FootSlam(meas, _params(n_particles=120), seed=2)
    for _ in range(len(meas) - 3):  # stop at a step where the weights are not uniform
        next(fs)
    W = fs._W.copy()
    maps = [fs.particle_map(m) for m in range(120)]
    expected = tm.weighted_sum(maps, W)
    got = fs.accumulated_map()
    assert np.array_equal(got.qr, expected.qr)
    np.testing.assert_allclose(got.counts, expected.counts, rtol=1e-12, atol=1e-12)
    assert got.total_crossings() == pytest.approx(expected.total_crossings())


def test_error_free_filter_reproduces_dead_reckoning_path_and_headings():
    meas, _ = _loop_walk(laps=1)
    p = _params(n_particles=5, heading_rw_sigma_rad=0.0, scale_sigma_frac=0.0, step_noise_sigma_m=0.0)
    walk = Walk(meas[:, 0], meas[:, 1], start_x_m=2.0, start_y_m=-1.0, start_heading_rad=0.3)
    res = run_footslam(walk, p, seed=0)
    np.testing.assert_allclose(res.best_path[:, :2], walk.positions_m(), atol=1e-9)
    np.testing.assert_allclose(res.mean_path[:, :2], walk.positions_m(), atol=1e-9)
    expected_heading = np.concatenate([[0.3], walk.step_headings_rad()])
    np.testing.assert_allclose(np.cos(res.best_path[:, 2] - expected_heading), 1.0, atol=1e-12)
    assert res.accumulated_map.equals(TransitionMap.from_path(walk.positions_m()))


# -- determinism, threads, cancellation -------------------------------------------------------------------
def test_same_seed_same_result_regardless_of_threads_and_different_seed_differs():
    meas, _ = _loop_walk(laps=2, seed=6)
    p = _params(n_particles=600)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = run_footslam(meas, p, seed=9)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        b = run_footslam(meas, p, seed=9)
    finally:
        numba.set_num_threads(before)
    c = run_footslam(meas, p, seed=10)
    assert a.accumulated_map.equals(b.accumulated_map) and a.best_map.equals(b.best_map)
    assert np.array_equal(a.best_path, b.best_path) and np.array_equal(a.ess, b.ess)
    assert np.array_equal(a.entropy_series, b.entropy_series)
    assert not np.array_equal(a.best_path, c.best_path)


def test_cancel_between_steps_gives_the_result_so_far():
    meas, _ = _loop_walk(laps=2, seed=7)
    p = _params(n_particles=300, snapshot_steps=(0, 20))
    fs = FootSlam(meas, p, seed=1)
    for status in fs:
        assert status.n_steps == len(meas) and 1 <= status.ess <= 300 * (1 + 1e-9)
        if status.step == 25:
            break  # cancellation
    res = fs.result()
    assert res.steps_done == 25 and res.best_path.shape == (26, 3) and res.mean_path.shape == (26, 3)
    assert res.ess.shape == (25,) and res.entropy_series["step"][-1] == 25
    # the same as a run of the first 25 steps only (same seed: same random draws)
    short = run_footslam(meas[:25], _params(n_particles=300, snapshot_steps=(0, 20)), seed=1)
    assert short.accumulated_map.equals(res.accumulated_map)
    assert np.array_equal(short.best_path, res.best_path)
    assert sorted(res.snapshots) == [0, 20] and res.snapshots[20].equals(short.snapshots[20])


def test_snapshot_is_the_accumulated_map_at_that_step():
    meas, _ = _loop_walk(laps=1, seed=8)
    # snapshots are taken after the step's weight update, before resampling: compare without resampling
    res = run_footslam(meas, _params(n_particles=150, snapshot_steps=(10,), ess_threshold_frac=0.0), seed=4)
    fs = FootSlam(meas, _params(n_particles=150, ess_threshold_frac=0.0), seed=4)
    for _ in range(10):
        next(fs)
    assert res.snapshots[10].equals(fs.accumulated_map())
    assert res.snapshots[10].n_hexes < res.accumulated_map.n_hexes


# -- entropy series (Figs. 9-10) ------------------------------------------------------------------------
def test_entropy_series_starts_unvisited_and_falls_when_the_loop_is_revisited():
    meas, _ = _loop_walk(laps=3, seed=0)
    res = run_footslam(meas, _params(n_particles=1000, entropy_stride_steps=1), seed=2)
    s = res.entropy_series
    assert s["step"][0] == 0 and s["hexes"][0] == 1
    assert s["map_entropy_bits"][0] == pytest.approx(dirichlet(np.full(6, 0.8)).entropy() / math.log(2))
    assert s["map_entropy_bits"][0] == pytest.approx(-7.0403, abs=1e-4)
    assert s["step_entropy_rate_bits"][0] == pytest.approx(math.log2(6))
    assert np.array_equal(s["step"], np.arange(len(meas) + 1))
    lap = len(meas) // 3
    h = s["map_entropy_bits"]
    rate = s["step_entropy_rate_bits"]
    # revisits add counts to the same hexagons: entropy after 3 laps well below that after 1 lap
    assert h[-1] < h[lap] - 0.5 and rate[-1] < rate[lap] - 0.1
    assert np.mean(h[2 * lap :]) < np.mean(h[lap : 2 * lap]) < np.mean(h[1:lap])
    # the last point is the map returned
    from app.engine import entropy

    assert h[-1] == pytest.approx(float(entropy.map_entropy(res.accumulated_map)))
    assert s["hexes"][-1] == res.accumulated_map.n_hexes


@pytest.mark.parametrize(
    ("n_steps", "stride"), [(1400, 40), (10_000, 40), (10_001, 41), (12_600, 51), (20_000, 80)]
)
def test_the_default_series_stride_is_40_steps_and_keeps_250_points_on_long_walks(n_steps, stride):
    p = FootSlamParams()
    assert p.entropy_stride_steps is None and p.stride_steps(n_steps) == stride
    assert FootSlamParams(entropy_stride_steps=7).stride_steps(n_steps) == 7
    assert n_steps // stride <= 250


def test_a_long_walks_series_has_its_points_at_the_default_stride():
    rng = np.random.default_rng(3)
    meas = rng.normal(0.0, 0.4, size=(12_600, 2))  # a random walk about the start
    res = run_footslam(meas, FootSlamParams(n_particles=8), seed=1)
    steps = res.entropy_series["step"]
    np.testing.assert_array_equal(steps, np.append(np.arange(0, 12_600, 51), 12_600))


def test_a_run_without_its_series_gives_the_same_results_and_keeps_the_first_and_last_points():
    """without_series (Turbo's and the localising runs) only skips the intermediate series points: the
    maps, paths, weights and evidence are those of the run with its series, bit for bit."""
    meas, _ = _loop_walk(laps=2, seed=5)
    prior = TransitionMap.from_path(np.cumsum(np.asarray(meas, float), axis=0))
    p = _params(n_particles=400)
    for kw in ({}, {"prior_map": prior}):
        full = run_footslam(meas, p, seed=3, **kw)
        bare = run_footslam(meas, p.without_series(), seed=3, **kw)
        assert len(full.entropy_series) > 2 and list(bare.entropy_series["step"]) == [0, len(meas)]
        assert bare.entropy_series[-1] == full.entropy_series[-1]
        assert bare.accumulated_map.equals(full.accumulated_map) and bare.best_map.equals(full.best_map)
        assert np.array_equal(bare.best_path, full.best_path) and np.array_equal(bare.weights, full.weights)
        assert bare.log_evidence_nats == full.log_evidence_nats
        assert np.array_equal(bare.resample_steps, full.resample_steps)


# -- parameters and inputs ----------------------------------------------------------------------------------
def test_params_from_dict_validate_and_name_the_field():
    p = FootSlamParams.from_dict({"n_particles": 50, "alpha": 1, "snapshot_steps": [5, 3, 5]})
    assert p.n_particles == 50 and isinstance(p.alpha, float) and p.snapshot_steps == (3, 5)
    assert FootSlamParams.from_dict(p.to_dict()) == p
    assert FootSlamParams.from_dict(None) == FootSlamParams()
    for bad, field in [
        ({"n_particle": 5}, "n_particle"),
        ({"n_particles": 0}, "n_particles"),
        ({"n_particles": 2.5}, "n_particles"),
        ({"alpha": -1}, "alpha"),
        ({"hex_radius_m": "big"}, "hex_radius_m"),
        ({"heading_rw_sigma_rad": float("nan")}, "heading_rw_sigma_rad"),
        ({"ess_threshold_frac": 1.5}, "ess_threshold_frac"),
        ({"resampling": "magic"}, "resampling"),
        ({"entropy_stride_steps": 0}, "entropy_stride_steps"),
        ({"snapshot_steps": [-1]}, "snapshot_steps"),
        ({"snapshot_steps": 4}, "snapshot_steps"),
        ({"crossing_reference_prob": 0}, "crossing_reference_prob"),
    ]:
        with pytest.raises(ValueError, match=field):
            FootSlamParams.from_dict(bad)


def test_bad_inputs_are_rejected():
    meas, truth = _loop_walk(laps=1)
    with pytest.raises(ValueError, match="steps"):
        FootSlam(np.zeros((5, 3)), _params())
    with pytest.raises(ValueError, match="no steps"):
        FootSlam(np.zeros((0, 2)), _params())
    with pytest.raises(ValueError, match="snapshot_steps"):
        FootSlam(meas, _params(snapshot_steps=(len(meas) + 1,)))
    prior = TransitionMap.from_path(truth, hex_radius_m=0.7)
    with pytest.raises(MapMismatchError):
        FootSlam(meas, _params(), prior_map=prior)
    with pytest.raises(ValueError, match="prior_weight"):
        FootSlam(meas, _params(), prior_map=TransitionMap.from_path(truth), prior_weight=-1.0)
    fs = FootSlam(meas[:2], _params(n_particles=10))
    assert [s.step for s in fs] == [1, 2]
    with pytest.raises(RuntimeError, match="finished"):
        fs.step()


# -- command line ------------------------------------------------------------------------------------
def test_cli_run_writes_all_outputs(tmp_path, capsys):
    meas, _ = _loop_walk(laps=1)
    walk_file = tmp_path / "walk.csv"
    write_walk_csv(Walk(meas[:, 0], meas[:, 1]), walk_file)
    prior = tmp_path / "prior.json"
    tm.save(TransitionMap.from_path(_loop_walk(laps=1)[1]), prior)
    out = {k: tmp_path / f"{k}" for k in ("map.json", "best.json", "path.csv", "series.csv")}
    argv = ["run", str(walk_file), "--particles", "300", "--seed", "1", "--map-out", str(out["map.json"]),
            "--best-map-out", str(out["best.json"]), "--path-out", str(out["path.csv"]),
            "--entropy-out", str(out["series.csv"]), "--prior", str(prior),
            "--prior-weight", "0.5"]  # fmt: skip
    assert cli_main(argv) == 0
    assert capsys.readouterr().err == ""  # no progress bar when stderr is not a terminal
    acc = tm.load(out["map.json"])
    best = tm.load(out["best.json"])
    with open(out["path.csv"]) as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["step", "x_m", "y_m", "heading_rad"] and len(rows) == len(meas) + 1
    path = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows])
    assert best.equals(TransitionMap.from_path(path))
    assert acc.total_crossings() == pytest.approx(best.total_crossings(), rel=0.2)
    with open(out["series.csv"]) as fh:
        series = list(csv.DictReader(fh))
    assert list(series[0]) == ["step", "map_entropy_bits", "step_entropy_rate_bits", "hexes"]
    assert float(series[0]["map_entropy_bits"]) == pytest.approx(-7.0403, abs=1e-4)
    # same seed, same files
    again = tmp_path / "again.json"
    argv2 = ["run", str(walk_file), "--particles", "300", "--seed", "1", "--map-out", str(again),
             "--prior", str(prior), "--prior-weight", "0.5", "--threads", "1"]  # fmt: skip
    assert cli_main(argv2) == 0
    assert again.read_text() == out["map.json"].read_text()


@pytest.mark.parametrize(
    "content, message",
    [
        ("dx_m,dy_m\n0.5,0.1\nfoo,0.2\n", "line 3"),
        ("dx_m\n0.5\n", "dy_m"),
        ("", "empty"),
    ],
)
def test_cli_run_bad_walk_exit_2_and_nothing_written(tmp_path, capsys, content, message):
    walk_file = tmp_path / "bad.csv"
    walk_file.write_text(content)
    out = tmp_path / "map.json"
    code = cli_main(["run", str(walk_file), "--particles", "50", "--map-out", str(out), "--path-out",
                     str(tmp_path / "p.csv")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]


def test_cli_run_bad_options_exit_2(tmp_path, capsys):
    meas, _ = _loop_walk(laps=1)
    walk_file = tmp_path / "walk.csv"
    write_walk_csv(Walk(meas[:, 0], meas[:, 1]), walk_file)
    out = str(tmp_path / "m.json")
    for extra, message in [
        (["--particles", "0"], "--n-particles: Input should be greater than or equal to 1"),
        (["--prior-weight", "2"], "--prior"),
        (["--prior", str(tmp_path / "missing.json")], "missing.json"),
        (["--threads", "0"], "--threads"),
    ]:
        assert cli_main(["run", str(walk_file), "--map-out", out, *extra]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "m.json").exists()


# -- accuracy on the simulated office (the paper's D6-like walk) ---------------------------------------
@pytest.mark.slow
def test_accuracy_on_a_simulated_office_walk_at_10000_particles():
    """One seed of bench/footslam_accuracy.py: best path < 1.5 m mean error and <= 1/3 of dead reckoning."""
    from app.engine.sim import simulate_office

    sim = simulate_office(1400, seed=5)
    walker = sim.walkers[0]
    truth = walker.truth_in_walk_frame().positions_m()
    res = run_footslam(walker.walk, FootSlamParams(n_particles=10_000), seed=5)
    err = np.hypot(*(res.best_path[:, :2] - truth).T).mean()
    dr = walker.dead_reckoning_errors_m().mean()
    assert err < 1.5 and err <= dr / 3
    # the accumulated map lies in the corridors and rooms (building frame)
    x0, y0, h0 = walker.start_pose
    cx, cy = hexgrid.hex_to_point(res.accumulated_map.qr[:, 0], res.accumulated_map.qr[:, 1])
    bx = x0 + math.cos(h0) * cx - math.sin(h0) * cy
    by = y0 + math.sin(h0) * cx + math.cos(h0) * cy
    mass = res.accumulated_map.counts.sum(axis=1)
    assert (sim.floor_plan.contains(bx, by) * mass).sum() / mass.sum() > 0.9


# -- per-step noise from an IMU walk's own sigmas -------------------------------------------------------
def test_walk_sigmas_shape_the_per_step_noise_and_equal_ones_change_nothing():
    """heading_sigma_rad / pos_sigma_m of an IMU walk scale each step's noise relative to their median
    (the parameters keep the level); a walk whose sigmas are all equal runs exactly like one without."""
    from app.engine.footslam.filter import FLAGGED_NOISE_FACTOR, step_noise

    meas, _ = _loop_walk(laps=1, seed=3)
    n = len(meas)
    plain = Walk(meas[:, 0], meas[:, 1])
    flat = Walk(meas[:, 0], meas[:, 1], heading_sigma_rad=np.full(n, 1e-3), pos_sigma_m=np.full(n, 4e-3))
    p = _params(n_particles=300)
    a, b = FootSlam(plain, p, seed=5), FootSlam(flat, p, seed=5)
    for _ in range(n):
        a.step()
        b.step()
    np.testing.assert_array_equal(a.result().best_path, b.result().best_path)

    sig = np.full(n, 1e-3)
    sig[4], sig[7] = 3e-3, 1e-5  # three times the median, and far below the 0.25 floor
    flag = np.zeros(n)
    flag[9] = 1
    walk = Walk(meas[:, 0], meas[:, 1], heading_sigma_rad=sig, pos_sigma_m=sig * 2, flag=flag)
    heading, step = step_noise(walk, p, n)
    assert heading[0] == p.heading_rw_sigma_rad and step[0] == p.step_noise_sigma_m
    assert heading[4] == pytest.approx(3 * p.heading_rw_sigma_rad) and step[4] == pytest.approx(
        3 * p.step_noise_sigma_m
    )
    assert heading[7] == pytest.approx(0.25 * p.heading_rw_sigma_rad)
    assert heading[9] == pytest.approx(FLAGGED_NOISE_FACTOR * p.heading_rw_sigma_rad)
    off = step_noise(walk, FootSlamParams(use_walk_sigmas=False), n)
    assert np.all(off[0] == FootSlamParams().heading_rw_sigma_rad)
    c = FootSlam(walk, p, seed=5)
    for _ in range(n):
        c.step()
    assert not np.array_equal(c.result().best_path, a.result().best_path)  # the shaped noise is used


def test_self_calibration_learns_the_heading_noise_and_drift_of_the_walk():
    """With self_calibrate, particles carry their own heading-noise factor and drift (Liu-West): on a
    4-lap loop walked with 0.8 deg/step of heading noise the learnt noise is near 0.8 deg (prior
    median 0.3); with a constant drift of 0.5 deg/step added the learnt drift is near it."""
    noisy, truth = _loop_walk(laps=4, seed=2, heading_drift_deg=0.8)
    res = run_footslam(noisy, FootSlamParams(n_particles=2000, self_calibrate=True), seed=1)
    assert math.degrees(res.calibration["heading_rw_sigma_rad"]) > 0.6  # measured 0.88
    ang = np.cumsum(np.full(len(noisy), math.radians(0.5)))
    c, s = np.cos(ang), np.sin(ang)
    drifted = np.stack([c * noisy[:, 0] - s * noisy[:, 1], s * noisy[:, 0] + c * noisy[:, 1]], axis=1)
    p = FootSlamParams(n_particles=2000, self_calibrate=True, heading_drift_prior_sigma_rad=math.radians(0.5))
    res = run_footslam(drifted, p, seed=1)
    assert 0.25 < math.degrees(res.calibration["heading_drift_rad_per_step"]) < 0.75  # measured 0.38
    assert np.hypot(*(res.best_path[:, :2] - truth).T).mean() < 1.0  # measured 0.45 m
    off = run_footslam(drifted, FootSlamParams(n_particles=2000, self_calibrate=False), seed=1)
    assert off.calibration["heading_drift_rad_per_step"] == 0.0  # off: nothing carried


def test_scale_spread_only_with_a_prior_map_unless_given():
    """A walk alone does not observe its stride scale (its map scaled about the start explains the
    revisits as well), so with scale_sigma_frac null its particles keep the measured scale; with a
    prior map they draw it with PRIOR_SCALE_SIGMA_FRAC; an explicit scale_sigma_frac is used as given."""
    from app.engine.footslam.params import PRIOR_SCALE_SIGMA_FRAC

    meas, truth = _loop_walk(laps=1, seed=1)
    prior = TransitionMap.from_path(truth)
    alone = FootSlam(meas, _params(n_particles=4000, scale_sigma_frac=None), seed=3)
    assert np.all(alone._sc == 0.0)
    with_prior = FootSlam(meas, _params(n_particles=4000, scale_sigma_frac=None), seed=3, prior_map=prior)
    assert np.std(with_prior._sc) == pytest.approx(PRIOR_SCALE_SIGMA_FRAC, rel=0.05)
    given = FootSlam(meas, _params(n_particles=4000, scale_sigma_frac=0.05), seed=3)
    assert np.std(given._sc) == pytest.approx(0.05, rel=0.05)
    auto = FootSlamParams(scale_sigma_frac=None)
    assert auto.scale_sigma(False) == 0.0 and auto.scale_sigma(True) == 0.02
    assert FootSlamParams(scale_sigma_frac=0.0).scale_sigma(True) == 0.0
    assert FootSlamParams().scale_sigma(False) == 0.02  # the default draws it
    # the best path of a walk alone is then at the measured scale: error-free otherwise, it is the DR path
    p = _params(n_particles=1, heading_rw_sigma_rad=0.0, step_noise_sigma_m=0.0, scale_sigma_frac=None)
    res = run_footslam(meas, p, seed=0)
    np.testing.assert_allclose(res.best_path[1:, :2], np.cumsum(meas, axis=0), atol=1e-9)
