"""The long commands' summaries and progress bars (issue 17): `run`, `turbo`, `imu`, `simulate` and
`align` run through `app.cli.main`; their ``--json`` figures are checked against the files they wrote
(read back with `feetslam entropy`) and against the engine run directly with the same seed; the
progress bar is looked for in a pseudo-terminal, and not found on a pipe or with ``--quiet``. Walks
given as headerless files with ``--columns``."""

from __future__ import annotations

import csv
import json
import math
import os
import pty
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.engine import transition_map as tm
from app.engine.footslam import FootSlamParams, run_footslam
from app.engine.sim import imu_signal, simulate_office
from app.engine.turbo import TurboParams, run_turbo
from app.engine.walk_files import load_walk, write_walk_csv

REPO = Path(__file__).resolve().parents[2]


def _main(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _entropy_json(capsys, path) -> dict:
    code, out, _ = _main(capsys, "entropy", path, "--json")
    assert code == 0
    return json.loads(out)


@pytest.fixture(scope="module")
def walks(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("walks")
    sim = simulate_office(120, 4, n_walkers=2)
    paths = []
    for i, w in enumerate(sim.walkers):
        paths.append(d / f"w{i}.csv")
        write_walk_csv(w.walk, paths[-1])
    return {"dir": d, "paths": paths, "walks": [w.walk for w in sim.walkers]}


# -- run --------------------------------------------------------------------------------------------------
def test_run_json_summary_is_the_written_maps_and_the_filters_figures(tmp_path, capsys, walks):
    walk_file = walks["paths"][0]
    out, best = tmp_path / "m.json", tmp_path / "b.json"
    t0 = time.perf_counter()
    code, text, err = _main(
        capsys, "run", walk_file, "--particles", "200", "--seed", "3", "--map-out", out,
        "--best-map-out", best, "--entropy-out", tmp_path / "s.csv", "--scale-sigma-frac", "0.02", "--json",
    )  # fmt: skip
    elapsed_s = time.perf_counter() - t0
    assert code == 0 and err == ""  # no bar: stderr is not a terminal
    doc = json.loads(text)
    assert doc["command"] == "run" and doc["walk"] == str(walk_file)
    assert [w["path"] for w in doc["written"]] == [str(out), str(best), str(tmp_path / "s.csv")]
    # the map figures are `feetslam entropy` of the files written
    for key, path in (("accumulated_map", out), ("best_map", best)):
        ent = _entropy_json(capsys, path)
        fig = doc[key]
        assert fig["path"] == str(path) and ent["units"] == "bits"
        assert fig["hexes"] == ent["hexes"] == tm.load(path).n_hexes
        assert fig["map_entropy_bits"] == ent["map_entropy"]
        assert fig["step_entropy_rate_bits"] == ent["step_entropy_rate"]
    # ESS, resamplings and the estimated stride scale are the filter's own, run here with the same seed
    res = run_footslam(walks["walks"][0], FootSlamParams(n_particles=200, scale_sigma_frac=0.02), seed=3)
    assert doc["steps"] == res.steps_done == 120 and doc["particles"] == 200
    assert doc["resamplings"] == len(res.resample_steps) > 0
    assert doc["ess_final"] == pytest.approx(float(res.ess[-1]), rel=1e-12)
    assert doc["ess_min"] == pytest.approx(float(res.ess.min()), rel=1e-12)
    assert doc["ess_mean"] == pytest.approx(float(res.ess.mean()), rel=1e-12)
    assert 0 < doc["ess_min"] <= doc["ess_mean"] <= 200
    assert doc["odometry"]["scale_error_frac"] == pytest.approx(res.best_scale_error_frac, abs=1e-15)
    assert doc["odometry"]["scale_error_frac"] != 0.0
    assert 0 < doc["wall_time_s"] < elapsed_s


def test_run_text_summary_says_the_same_in_words(tmp_path, capsys, walks):
    argv = ["run", walks["paths"][0], "--particles", "150", "--seed", "5", "--map-out", tmp_path / "m.json"]
    argv += ["--self-calibrate", "--scale-sigma-frac", "0.02"]
    code, text, _ = _main(capsys, *argv)
    assert code == 0
    _, js, _ = _main(capsys, *argv, "--json")
    doc = json.loads(js)
    lines = text.splitlines()
    acc = doc["accumulated_map"]
    assert lines[0] == f"wrote {tmp_path / 'm.json'} (accumulated map)"
    assert lines[1] == (
        f"accumulated map: {acc['hexes']:,} hexagons, map entropy {acc['map_entropy_bits']:.4f} bits, "
        f"step entropy rate {acc['step_entropy_rate_bits']:.4f} bits"
    )
    assert f"{doc['resamplings']:,} resamplings over 120 steps" in lines[3]
    assert (
        f"final {doc['ess_final']:,.0f}, lowest {doc['ess_min']:,.0f}" in lines[3]
        and "of 150 particles" in lines[3]
    )
    s = doc["odometry"]["scale_error_frac"]
    assert lines[4] == f"odometry: best particle's stride scale error {100 * s:+.2f} % (steps x {1 + s:.4f})"
    c = doc["calibration"]
    assert lines[5].startswith("learnt odometry errors: heading noise ")
    assert lines[5].endswith(f"stride scale {100 * c['scale_error_frac']:+.2f} %")
    assert lines[6].startswith("wall time: ") and lines[6].endswith(" s")
    # without a scale error in the model there is no scale estimate to report
    _, js, _ = _main(capsys, *argv[:-2], "--scale-sigma-frac", "0", "--json")
    doc = json.loads(js)
    assert doc["odometry"] is None and doc["calibration"]["scale_error_frac"] is None
    _, text, _ = _main(capsys, *argv[:-2], "--scale-sigma-frac", "0")
    assert text.splitlines()[4].endswith("stride scale not observed (a walk alone; a prior map observes it)")


def test_quiet_prints_no_summary_but_json_still_prints(tmp_path, capsys, walks):
    out = tmp_path / "m.json"
    code, text, err = _main(
        capsys, "run", walks["paths"][0], "--particles", "50", "--map-out", out, "--quiet"
    )
    assert (code, text, err) == (0, "", "") and out.exists()
    code, text, _ = _main(
        capsys, "run", walks["paths"][0], "--particles", "50", "--map-out", out, "-q", "--json"
    )
    assert code == 0 and json.loads(text)["accumulated_map"]["hexes"] == tm.load(out).n_hexes


# -- turbo ------------------------------------------------------------------------------------------------
@pytest.mark.slow  # a whole Turbo FeetSLAM run (15-35 s): scripts/test.sh runs it, plain pytest not
def test_turbo_json_summary_has_the_merged_map_and_every_runs_figures(tmp_path, capsys, walks):
    out = tmp_path / "merged.json"
    paths_out = tmp_path / "paths.csv"
    argv = ["turbo", *walks["paths"], "--particles", "120", "--rounds", "1", "--final-runs-per-walk", "2"]
    argv += ["--paths-out", paths_out]
    code, text, _ = _main(capsys, *argv, "--processes", "1", "--seed", "2", "--map-out", out, "--json")
    assert code == 0
    doc = json.loads(text)
    ent = _entropy_json(capsys, out)
    merged = doc["merged_map"]
    assert (merged["hexes"], merged["map_entropy_bits"], merged["step_entropy_rate_bits"]) == (
        ent["hexes"], ent["map_entropy"], ent["step_entropy_rate"]
    )  # fmt: skip
    assert doc["written"] == [
        {"path": str(out), "what": "merged map"},
        {"path": str(paths_out), "what": "paths"},
    ]
    runs = []
    params = TurboParams(
        rounds=1, final_runs_per_walk=2, processes=1, footslam=FootSlamParams(n_particles=120)
    )
    direct = run_turbo(walks["walks"], params, seed=2, on_run=lambda r, res: runs.append((r, res)))
    assert tm.load(out).equals(direct.merged_map)
    # --paths-out: every walk's path in the common frame, the file names as given, step 0 the start
    with open(paths_out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["walk", "step", "x_m", "y_m", "heading_rad"]
    for name, w in zip(walks["paths"], direct.walks, strict=True):
        mine = [r for r in rows if r["walk"] == str(name)]
        assert [int(r["step"]) for r in mine] == list(range(len(mine)))
        got = np.array([[float(r["x_m"]), float(r["y_m"]), float(r["heading_rad"])] for r in mine])
        np.testing.assert_array_equal(got, w.path_common())
    results = [res for _, res in runs]
    assert doc["runs"] == len(runs) >= 4 and doc["particles"] == 120
    assert doc["resamplings"] == sum(r.resamplings for r in results) > 0
    assert doc["ess_min"] == pytest.approx(min(r.ess_min for r in results), rel=1e-12)
    assert doc["ess_final_min"] == pytest.approx(min(r.ess_final for r in results), rel=1e-12)
    last = max(r.round for r, _ in runs)
    for i, w in enumerate(doc["walks"]):
        groups: dict[int, list] = {}
        for r, res in runs:
            if r.round == last and r.index == i:
                groups.setdefault(r.candidate, []).append(res)
        # the candidate the merge keeps: highest mean log marginal likelihood, over its 2 repeats
        own = max(groups.values(), key=lambda g: np.mean([x.log_evidence_nats for x in g]))
        assert len(own) == 2  # final_runs_per_walk
        assert w["scale_error_frac"] == pytest.approx(np.mean([x.scale_error_frac for x in own]), abs=1e-15)
        assert w["resamplings"] == sum(x.resamplings for x in own)
        t = direct.walks[i].transform
        assert (w["rotation_rad"], w["tx_m"], w["ty_m"]) == (t.rotation_rad, t.tx_m, t.ty_m)
    assert doc["wall_time_s"] > 0


# -- imu, simulate, align ---------------------------------------------------------------------------------
def _write_recording(path: Path, w) -> None:
    with open(path, "w") as fh:
        fh.write("t_s,ax,ay,az,gx,gy,gz\n")
        for t, a, g in zip(w.t_s, w.accel_mps2, w.gyro_radps, strict=True):
            fh.write(f"{t:.5f},{a[0]:.7f},{a[1]:.7f},{a[2]:.7f},{g[0]:.7f},{g[1]:.7f},{g[2]:.7f}\n")


def test_imu_json_summary_is_the_walk_it_wrote(tmp_path, capsys):
    w = imu_signal.simulate_walk_imu(np.random.default_rng(60), 6)
    rec, walk_path, traj_path = tmp_path / "rec.csv", tmp_path / "walk.csv", tmp_path / "traj.csv"
    _write_recording(rec, w)
    code, text, _ = _main(
        capsys, "imu", rec, "--walk-out", walk_path, "--trajectory-out", traj_path, "--json"
    )
    assert code == 0
    doc = json.loads(text)
    walk = load_walk(walk_path)
    assert doc["written"] == [
        {"path": str(walk_path), "what": "walk"},
        {"path": str(traj_path), "what": "trajectory"},
    ]
    assert doc["strides"] == walk.n_steps == 6
    assert doc["length_m"] == pytest.approx(float(walk.step_lengths_m().sum()), rel=1e-12)
    assert doc["climb_m"] == pytest.approx(float(walk.dz_m.sum()), abs=1e-12)
    traj = np.loadtxt(traj_path, delimiter=",", skiprows=1)
    assert doc["samples"] == w.t_s.size == traj.shape[0]
    assert doc["zero_velocity_frac"] == pytest.approx(traj[:, -1].mean(), rel=1e-12)
    assert (doc["initial_roll_rad"], doc["initial_pitch_rad"]) == pytest.approx(tuple(traj[0, 7:9]), abs=1e-6)
    assert doc["sample_rate_hz"] == pytest.approx(1 / np.median(np.diff(w.t_s)), rel=1e-3)


def test_simulate_json_summary_is_each_walkers_walk_and_drawn_errors(tmp_path, capsys):
    walk_path = tmp_path / "w.csv"
    code, text, _ = _main(capsys, "simulate", "--steps", "80", "--seed", "6", "--walkers", "2",
                          "--walk-out", walk_path, "--json")  # fmt: skip
    assert code == 0
    doc = json.loads(text)
    sim = simulate_office(80, 6, n_walkers=2)
    assert [w["path"] for w in doc["written"]] == [str(tmp_path / "w_1.csv"), str(tmp_path / "w_2.csv")]
    for entry, walker in zip(doc["walkers"], sim.walkers, strict=True):
        walk = load_walk(entry["walk_file"])
        assert entry["steps"] == walk.n_steps == 80
        assert entry["length_m"] == pytest.approx(walk.length_m, rel=1e-12)
        assert entry["ins_scale_factor"] == walker.scale_factor
        assert entry["ins_heading_error_final_rad"] == float(walker.heading_error_rad[-1])
        err = walker.dead_reckoning_errors_m()
        assert (entry["dead_reckoning_error_mean_m"], entry["dead_reckoning_error_final_m"]) == (
            err.mean(),
            err[-1],
        )
        assert tuple(entry["start_pose"].values()) == walker.start_pose


def test_align_json_summary_has_the_moved_maps_entropies(tmp_path, capsys, walks):
    maps = []
    for i, path in enumerate(walks["paths"]):
        maps.append(tmp_path / f"m{i}.json")
        assert _main(capsys, "run", path, "--particles", "60", "--map-out", maps[-1], "-q")[0] == 0
    out = tmp_path / "aligned.json"
    code, text, _ = _main(capsys, "align", *maps, "--rotation-step-deg", "30", "--max-shift-m", "4",
                          "--out", out, "--json")  # fmt: skip
    assert code == 0
    doc = json.loads(text)
    ent = _entropy_json(capsys, out)
    assert doc["written"] == [{"path": str(out), "what": "map P moved into Q's frame"}]
    assert doc["aligned_map"]["map_entropy_bits"] == ent["map_entropy"]
    assert doc["aligned_map"]["hexes"] == ent["hexes"]
    assert {"rotation_rad", "tx_m", "ty_m", "relative_map_entropy"} <= set(doc) and doc["wall_time_s"] > 0
    # without --out: nothing written, no moved map
    code, text, _ = _main(capsys, "align", *maps, "--rotation-step-deg", "30", "--max-shift-m", "4", "--json")
    assert json.loads(text)["written"] == [] and json.loads(text)["aligned_map"] is None


# -- progress bars ----------------------------------------------------------------------------------------
def _run_with_stderr_on_a_pty(argv: list[str], cwd: Path) -> tuple[int, str, str]:
    """Run ``python -m app ARGV`` with stderr on a pseudo-terminal (stdout a pipe): exit code, what
    the terminal received, stdout."""
    master, slave = pty.openpty()
    chunks: list[bytes] = []

    def drain():
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # the slave side closed
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    env = {**os.environ, "COLUMNS": "120", "TERM": "xterm"}
    proc = subprocess.run(
        [sys.executable, "-m", "app", *argv],
        stdout=subprocess.PIPE,
        stderr=slave,
        cwd=cwd,
        env=env,
        timeout=300,
    )
    os.close(slave)
    reader.join(timeout=10)
    os.close(master)
    return proc.returncode, b"".join(chunks).decode("utf-8", "replace"), proc.stdout.decode()


def _commands(walks, tmp: Path) -> dict[str, tuple[list[str], str]]:
    w0, w1 = (str(p) for p in walks["paths"])
    return {
        "run": (["run", w0, "--particles", "100", "--map-out", str(tmp / "m.json")], "120/120"),
        "turbo": (
            [
                "turbo",
                w0,
                w1,
                "--particles",
                "60",
                "--rounds",
                "1",
                "--final-runs-per-walk",
                "1",
                "--processes",
                "1",
                "--map-out",
                str(tmp / "t.json"),
            ],
            "Turbo FeetSLAM",
        ),  # fmt: skip
        "simulate": (
            ["simulate", "--steps", "50", "--walkers", "2", "--walk-out", str(tmp / "s.csv")],
            "3/3",
        ),
    }


@pytest.mark.parametrize(
    "command",
    [pytest.param("run", marks=pytest.mark.slow), pytest.param("turbo", marks=pytest.mark.slow), "simulate"],
)
def test_a_progress_bar_goes_to_a_terminal_and_never_to_a_pipe(tmp_path, walks, command):
    argv, done = _commands(walks, tmp_path)[command]
    code, terminal, stdout = _run_with_stderr_on_a_pty([*argv, "--json"], REPO)
    assert code == 0, terminal
    assert done in terminal and "━" in terminal and "\x1b[" in terminal  # drawn by rich, with its ETA
    assert json.loads(stdout)["command"] == command  # the summary on stdout is untouched by the bar
    # --quiet: nothing on the terminal
    code, terminal, stdout = _run_with_stderr_on_a_pty([*argv, "--quiet"], REPO)
    assert code == 0 and terminal == "" and stdout == ""
    # stderr a pipe: no bar, no control characters
    proc = subprocess.run([sys.executable, "-m", "app", *argv], capture_output=True, cwd=REPO, timeout=300)
    assert proc.returncode == 0 and proc.stderr == b""
    assert b"\x1b" not in proc.stdout and "wall time: " in proc.stdout.decode()


# -- headerless walks -------------------------------------------------------------------------------------
def test_run_reads_a_walk_of_headerless_files_named_by_columns(tmp_path, capsys, walks):
    """Step lengths and headings in two files of one value a line give the map of the same walk as a
    CSV with a header (same seed: the same file)."""
    walk = walks["walks"][0]
    (tmp_path / "len.txt").write_text("".join(f"{v!r}\n" for v in walk.step_lengths_m().tolist()))
    (tmp_path / "head.txt").write_text("".join(f"{v!r}\n" for v in walk.step_headings_rad().tolist()))
    polar = tmp_path / "polar.csv"
    rows = zip(walk.step_lengths_m().tolist(), walk.step_headings_rad().tolist(), strict=True)
    polar.write_text("length_m,heading_rad\n" + "".join(f"{a!r},{b!r}\n" for a, b in rows))
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert _main(capsys, "run", polar, "--particles", "80", "--map-out", a, "-q")[0] == 0
    files = [tmp_path / "len.txt", tmp_path / "head.txt"]
    code, text, _ = _main(
        capsys,
        "run",
        *files,
        "--columns",
        "length_m,heading_rad",
        "--particles",
        "80",
        "--map-out",
        b,
        "--json",
    )
    assert code == 0 and a.read_text() == b.read_text()
    assert json.loads(text)["walk"] == [str(tmp_path / "len.txt"), str(tmp_path / "head.txt")]
    # turbo: each walk one headerless two-column file
    for i, w in enumerate(walks["walks"]):
        pairs = zip(w.dx_m.tolist(), w.dy_m.tolist(), strict=True)
        (tmp_path / f"d{i}.csv").write_text("".join(f"{x!r},{y!r}\n" for x, y in pairs))
    argv = ["turbo", tmp_path / "d0.csv", tmp_path / "d1.csv", "--columns", "dx_m,dy_m", "--particles", "60"]
    argv += [
        "--rounds",
        "1",
        "--final-runs-per-walk",
        "1",
        "--processes",
        "1",
        "--map-out",
        tmp_path / "t.json",
    ]
    code, text, _ = _main(capsys, *argv, "--json")
    assert code == 0 and json.loads(text)["merged_map"]["hexes"] > 0


@pytest.mark.parametrize(
    "files, extra, fragments",
    [
        (
            ["4.2039e-01\n0.5\n"],
            [],
            ["line 1: no header row", "one file per column", "--columns length_m,heading_rad"],
        ),
        (
            ["0.4,0.1\n0.5,0.2\n"],
            [],
            ["no header row", "or name its 2 columns with --columns length_m,heading_rad"],
        ),
        (["0.4\n", "0.1\n"], [], ["2 files for one walk", "--columns"]),
        (["0.4\n", "0.1\n0.2\n"], ["--columns", "length_m,heading_rad"], ["different numbers of rows"]),
        (["0.4\n", "0.1\n"], ["--columns", "length,heading_rad"], ["unknown column 'length'"]),
    ],
)
def test_headerless_walk_errors_say_what_to_do(tmp_path, capsys, files, extra, fragments):
    paths = []
    for i, text in enumerate(files):
        paths.append(tmp_path / f"f{i}.txt")
        paths[-1].write_text(text)
    out = tmp_path / "m.json"
    code, text, err = _main(capsys, "run", *paths, *extra, "--map-out", out)
    assert code == 2 and text == "" and err.count("\n") == 1 and err.startswith("feetslam run: error: ")
    for fragment in fragments:
        assert fragment in err
    assert "unknown column '4.2039e-01'" not in err and not out.exists()


def test_the_summary_never_holds_nan(tmp_path, capsys):
    """A one-step walk: one ESS value, no resampling; the JSON is strict (no NaN)."""
    (tmp_path / "w.csv").write_text("dx_m,dy_m\n0.7,0.0\n")
    out = tmp_path / "m.json"
    code, text, _ = _main(capsys, "run", tmp_path / "w.csv", "--particles", "20", "--map-out", out, "--json")
    doc = json.loads(text)
    assert code == 0 and doc["steps"] == 1 and doc["resamplings"] == 0
    assert doc["ess_final"] == doc["ess_min"] and math.isfinite(doc["ess_final"])
