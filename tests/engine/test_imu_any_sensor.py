"""Raw IMU recordings from any sensor, rate and gait (issue 18): each failure a user met, made on
synthetic data, and the strides recovered at 50-800 Hz for walking and running."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.cli import main as cli_main
from app.engine import walk_files
from app.engine.imu import detector, imu_io, zupt
from app.engine.imu.imu_io import recording_from_arrays
from app.engine.imu.params import ZuptParams
from app.engine.params import field_infos
from app.engine.sim import imu_signal

RATES_HZ = (50.0, 100.0, 200.0, 400.0, 800.0)


def _true_strides(w: imu_signal.SyntheticWalk) -> np.ndarray:
    """The simulated strides in the filter's navigation frame (heading 0 = the sensor's first yaw)."""
    yaw0 = Rotation.from_matrix(w.c_world_sensor[0]).as_euler("ZYX")[0]
    return w.stride_d_m @ Rotation.from_euler("z", -yaw0).as_matrix().T


def _mixed(rng: np.random.Generator, rate_hz: float) -> tuple[imu_signal.SyntheticWalk, np.ndarray]:
    """Walking, a pause, then running, in one recording (the two simulations joined at rest; the
    running part's strides turned into the walking part's frame)."""
    walk = imu_signal.simulate_walk_imu(rng, 8, rate_hz=rate_hz)
    run = imu_signal.simulate_run_imu(rng, 8, rate_hz=rate_hz, initial_rest_s=0.8)
    turn = walk.c_world_sensor[-1] @ run.c_world_sensor[0].T  # both at rest: a rotation about z
    t_s = np.concatenate((walk.t_s, walk.t_s[-1] + (run.t_s + 1.0 / rate_hz)))
    joined = imu_signal.SyntheticWalk(
        t_s,
        np.concatenate((walk.accel_mps2, run.accel_mps2)),
        np.concatenate((walk.gyro_radps, run.gyro_radps)),
        np.concatenate((walk.pos_m, walk.pos_m[-1] + run.pos_m @ turn.T)),
        np.concatenate((walk.c_world_sensor, turn @ run.c_world_sensor)),
        np.concatenate((walk.stance, run.stance)),
        np.concatenate((walk.stride_d_m, run.stride_d_m @ turn.T)),
    )
    return joined, _true_strides(joined)


@pytest.mark.parametrize("gait", ["walk", "run"])
@pytest.mark.parametrize("rate_hz", RATES_HZ)
def test_every_stride_recovered_within_2_cm_at_any_rate_and_gait(gait, rate_hz):
    """Default settings at 50-800 Hz: walking (0.5 s stance) and running (0.2 s stance, 2-3.5 m
    strides, the foot in the air 70 % of the cycle); measured at most 0.6 cm."""
    sim = imu_signal.simulate_walk_imu if gait == "walk" else imu_signal.simulate_run_imu
    w = sim(np.random.default_rng(7), 12, rate_hz=rate_hz)
    steps, _ = zupt.process_recording(recording_from_arrays(w.t_s, w.accel_mps2, w.gyro_radps))
    truth = _true_strides(w)
    assert len(steps) == len(truth) == 12
    np.testing.assert_allclose(steps.d_m, truth, atol=0.02)
    assert steps.flag_counts() == {"redetected": 0, "split": 0, "long": 0}


@pytest.mark.parametrize("rate_hz", [100.0, 200.0])
def test_walking_then_running_in_one_recording_needs_no_setting(rate_hz):
    """The failure: no single --threshold served walking, running and mixed recordings. One default
    recording of both gaits gives every stride (the threshold follows the stances)."""
    w, truth = _mixed(np.random.default_rng(11), rate_hz)
    steps, _ = zupt.process_recording(recording_from_arrays(w.t_s, w.accel_mps2, w.gyro_radps))
    assert len(steps) == len(truth) == 16
    np.testing.assert_allclose(steps.d_m, truth, atol=0.02)


def test_running_at_100_hz_converts_and_its_walk_is_written():
    """The failure: 'step 0: step length 11.072 m exceeds the 3.0 m limit' for every running
    recording at 100 Hz, and nothing written. Running strides up to 3.5 m now make a walk."""
    w = imu_signal.simulate_run_imu(np.random.default_rng(12), 10, rate_hz=100.0)
    steps, _ = zupt.process_recording(recording_from_arrays(w.t_s, w.accel_mps2, w.gyro_radps))
    walk = walk_files.parse_walk(zupt.walk_csv(steps))
    assert walk.n_steps == 10 and walk.step_lengths_m().max() > 3.0


def test_a_missed_stance_is_redetected_and_flagged_never_a_rejection():
    """A stance the detector cannot see (the foot shaken where it rests) joins two strides; the
    gait-cycle check finds the swing twice as long as its neighbours, marks a stance at its
    quietest sample and filters again: the strides come back, flagged, and the walk is written."""
    w = imu_signal.simulate_walk_imu(np.random.default_rng(13), 10)
    stances = zupt.stance_intervals(w.stance, 1)
    a, b = stances[5]  # the fifth stance between strides and the slow ends of its swings, shaken:
    a, b = a - 30, b + 30  # they stay above the stance cap
    gyr = w.gyro_radps.copy()
    gyr[a:b] += np.random.default_rng(1).normal(0.0, 0.6, (b - a, 3))
    rec = recording_from_arrays(w.t_s, w.accel_mps2, gyr)
    plain = zupt.process_recording(rec, ZuptParams(max_stride_duration_factor=100.0))[0]
    steps, _ = zupt.process_recording(rec)
    assert len(plain) == 9  # without the check two strides are one
    assert len(steps) == 10 and steps.flag_counts()["redetected"] >= 1
    truth = _true_strides(w)
    np.testing.assert_allclose(steps.d_m[:4], truth[:4], atol=0.02)
    # after it the heading is off by what the shaking did to the gyro; the stride lengths are not
    length = np.linalg.norm(steps.d_m[6:, :2], axis=1)
    np.testing.assert_allclose(length, np.linalg.norm(truth[6:, :2], axis=1), atol=0.02)
    # the two strides around the shaken stance: 1 s without a ZUPT under 0.6 rad/s of gyro noise
    joined = np.linalg.norm(steps.d_m[4:6].sum(axis=0) - truth[4:6].sum(axis=0))
    assert joined < 0.3  # measured 0.19 m
    assert steps.flag[4] & zupt.FLAG_REDETECTED or steps.flag[5] & zupt.FLAG_REDETECTED
    zupt.steps_to_walk(steps)  # a valid walk


def test_a_stride_still_over_the_limit_is_split_not_refused():
    """A stretch with no stance at all for 6 m (a sensor carried, not worn) is cut at velocity
    minima or into equal parts under max_stride_m, flagged: the recording still converts."""
    w = imu_signal.simulate_walk_imu(np.random.default_rng(14), 8)
    stances = zupt.stance_intervals(w.stance, 1)
    gyr = w.gyro_radps.copy()
    for a, b in stances[3:7]:  # four stances in a row never still
        gyr[a:b] += np.random.default_rng(int(a)).normal(0.0, 3.0, (b - a, 3))
    steps, _ = zupt.process_recording(recording_from_arrays(w.t_s, w.accel_mps2, gyr))
    walk = zupt.steps_to_walk(steps)
    assert np.hypot(walk.dx_m, walk.dy_m).max() <= ZuptParams().max_stride_m
    counts = steps.flag_counts()
    assert counts["split"] >= 2
    assert math.isclose(np.sum(steps.d_m[:, 0]) ** 2 + np.sum(steps.d_m[:, 1]) ** 2 > 0, True)


def test_one_threshold_means_the_same_at_every_rate():
    """Detection in physical units: the noise-normalised statistic of the same motion at 50 and 800
    Hz (a 0.05 s window, noise estimated per recording) rests at the same level, and its stance
    decision agrees with the truth at every rate."""
    levels = []
    for rate_hz in RATES_HZ:
        w = imu_signal.simulate_walk_imu(np.random.default_rng(15), 6, rate_hz=rate_hz)
        det = detector.detect(w.accel_mps2, w.gyro_radps, rate_hz)
        levels.append(float(np.median(det.log10_statistic[w.stance])))
        assert np.mean(det.zv == w.stance) > 0.95, rate_hz
    assert (
        max(levels) - min(levels) < 0.2
    )  # decades (measured 0.13: the 2-sample window at 50 Hz has fewer degrees of freedom)


def test_noise_is_estimated_from_the_still_periods():
    w = imu_signal.simulate_walk_imu(
        np.random.default_rng(16), 8, accel_noise_mps2=0.03, gyro_noise_radps=2e-3, gyro_bias_radps=(0, 0, 0)
    )
    est = detector.estimate_noise(w.accel_mps2, w.gyro_radps, 200.0)
    # per-axis sample std: the window variance underestimates it by (w-1)/w = 0.95 for 20 samples
    assert est.sigma_accel_mps2 == pytest.approx(0.03, rel=0.1)
    assert est.sigma_gyro_radps == pytest.approx(2e-3, rel=0.1)
    assert est.gravity_mps2 == pytest.approx(imu_io.STANDARD_GRAVITY_MPS2, abs=0.01)


def test_jittery_stamps_are_not_gaps_but_a_real_gap_is():
    """The failure: dozens of 'gap' warnings on a 400 Hz file whose stamps only jitter. A late stamp
    followed by early ones is jitter; stamps that stay late after a long interval are a gap."""
    rng = np.random.default_rng(17)
    n, period = 40_000, 1 / 400
    t = np.arange(n) * period + rng.uniform(0, 2.6 * period, n)  # late by up to 2.6 periods
    t = np.maximum.accumulate(t + np.arange(n) * 1e-12)
    assert np.sum(np.diff(t) > 3 * np.median(np.diff(t))) > 20  # what the old rule called gaps
    body = np.column_stack((t, np.zeros((n, 2)), np.full(n, 9.81), np.zeros((n, 3))))
    text = "t_s,ax,ay,az,gx,gy,gz\n" + "\n".join(",".join(f"{v:.9f}" for v in row) for row in body)
    assert imu_io.parse_imu_csv(text).gaps == []
    t_gap = t.copy()
    t_gap[20_000:] += 0.5
    body[:, 0] = t_gap
    text = "t_s,ax,ay,az,gx,gy,gz\n" + "\n".join(",".join(f"{v:.9f}" for v in row) for row in body)
    gaps = imu_io.parse_imu_csv(text).gaps
    assert len(gaps) == 1 and gaps[0].line == 20_002 and gaps[0].duration_s > 0.5


def test_jittery_stamps_integrate_over_the_nominal_period_by_default():
    w = imu_signal.simulate_walk_imu(np.random.default_rng(18), 10, rate_hz=400.0)
    t = w.t_s + np.random.default_rng(2).uniform(-0.4, 0.4, w.t_s.size) / 400.0
    truth = _true_strides(w)
    rec = recording_from_arrays(t, w.accel_mps2, w.gyro_radps)
    auto, _ = zupt.process_recording(rec)
    stamps, _ = zupt.process_recording(rec, ZuptParams(timing="timestamps"))
    assert np.abs(auto.d_m - truth).max() < 0.02
    assert np.abs(auto.d_m - truth).max() < 0.5 * np.abs(stamps.d_m - truth).max()


def _write_no_time(path, w) -> None:
    rows = np.column_stack((w.accel_mps2, w.gyro_radps))
    path.write_text(
        "ax,ay,az,gx,gy,gz\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n"
    )


def test_cli_reads_a_file_without_timestamps_at_its_rate(tmp_path, capsys):
    """The failure: a file without a time column was refused with no way to give its rate."""
    w = imu_signal.simulate_walk_imu(np.random.default_rng(19), 6, rate_hz=820.0)
    rec = tmp_path / "openshoe.csv"
    _write_no_time(rec, w)
    out = tmp_path / "walk.csv"
    assert cli_main(["imu", str(rec), "--walk-out", str(out)]) == 2
    assert "rate_hz" in capsys.readouterr().err
    assert cli_main(["imu", str(rec), "--walk-out", str(out), "--rate-hz", "820", "--json"]) == 0
    walk = walk_files.load_walk(out)
    assert walk.n_steps == 6
    np.testing.assert_allclose(np.column_stack((walk.dx_m, walk.dy_m)), _true_strides(w)[:, :2], atol=0.02)
    assert walk.heading_sigma_rad is not None and walk.pos_sigma_m is not None and walk.flag is not None


def test_cli_sets_every_detector_and_filter_constant(tmp_path, capsys):
    """The failure: not every detector constant (noise sigmas, gravity, window) could be set from the
    command line. Every ZuptParams field has its option, and the options reach the filter."""
    with pytest.raises(SystemExit):
        cli_main(["imu", "--help"])
    help_text = capsys.readouterr().out
    for name in field_infos(ZuptParams):
        assert f"--{name.replace('_', '-')}" in help_text, name
    w = imu_signal.simulate_walk_imu(np.random.default_rng(20), 6)
    rec = tmp_path / "rec.csv"
    _write_no_time(rec, w)
    out_a, out_b = tmp_path / "a.csv", tmp_path / "b.csv"
    base = ["imu", str(rec), "--rate-hz", "200", "--walk-out"]
    assert cli_main([*base, str(out_a)]) == 0
    given = ["--window-s", "0.02", "--sigma-accel-mps2", "0.01", "--sigma-gyro-radps", "0.002"]
    given += ["--detector-gravity-mps2", "9.81", "--threshold", "20000", "--zupt-sigma-mps", "0.02"]
    assert cli_main([*base, str(out_b), *given]) == 0
    a, b = walk_files.load_walk(out_a), walk_files.load_walk(out_b)
    assert a.n_steps == b.n_steps == 6 and not np.array_equal(a.dx_m, b.dx_m)
    assert cli_main([*base, str(out_b), "--window-s", "0"]) == 2
    assert "--window-s" in capsys.readouterr().err
