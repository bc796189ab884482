"""Tests of `feetslam entropy` and `feetslam compare`: figures against scipy, errors as one line, exit 2."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from scipy.special import digamma

from app.cli import main
from app.engine.transition_map import TransitionMap, save

LN2 = math.log(2.0)


def _walk_map(seed: int, n_steps: int = 60, alpha: float = 0.8, radius_m: float = 0.5) -> TransitionMap:
    rng = np.random.default_rng(seed)
    xy_m = np.cumsum(np.vstack([[0.0, 0.0], rng.normal(0.0, 0.45, (n_steps, 2))]), axis=0)
    return TransitionMap.from_path(xy_m, hex_radius_m=radius_m, alpha=alpha)


def _kl_reference_nats(u, v) -> float:
    """KL(Dir(u)||Dir(v)) = cross entropy - entropy, with scipy's Dirichlet entropy."""
    e_log_x = digamma(u) - digamma(u.sum())
    log_b_v = sum(math.lgamma(x) for x in v) - math.lgamma(v.sum())
    return log_b_v - float(np.dot(v - 1.0, e_log_x)) - stats.dirichlet(u).entropy()


def _union_rows(p: TransitionMap, q: TransitionMap):
    """Both maps' u and v on the union of their hexagons, by dictionaries (independent padding)."""
    rows_p = {tuple(h): c for h, c in zip(p.qr.tolist(), p.counts, strict=True)}
    rows_q = {tuple(h): c for h, c in zip(q.qr.tolist(), q.counts, strict=True)}
    union = sorted(set(rows_p) | set(rows_q))
    zero = np.zeros(6)
    u = np.array([rows_p.get(h, zero) + p.alpha for h in union])
    v = np.array([rows_q.get(h, zero) + q.alpha for h in union])
    return union, u, v


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    maps = {
        "unvisited_alpha1": TransitionMap.from_arrays([[0, 0]], [[0.0] * 6], alpha=1.0),
        "walk": _walk_map(1),
        "walk2": _walk_map(2, alpha=1.3),
        "walk_r025": _walk_map(3, radius_m=0.25),
        "empty": TransitionMap.empty(),
    }
    paths = {}
    for name, tmap in maps.items():
        paths[name] = tmp_path / f"{name}.json"
        save(tmap, paths[name])
    paths["garbage"] = tmp_path / "garbage.json"
    paths["garbage"].write_text("{not json")
    paths["asymmetric"] = tmp_path / "asymmetric.json"
    doc = json.loads(paths["unvisited_alpha1"].read_text())
    doc["hexes"][0]["counts"][2] = 3.0  # an edge crossed into a neighbour that is not listed
    paths["asymmetric"].write_text(json.dumps(doc))
    return paths


# -- entropy ---------------------------------------------------------------------------------------------
def test_entropy_json_reference_values(capsys, files):
    code, out, err = _run(capsys, "entropy", str(files["unvisited_alpha1"]), "--json")
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert set(doc) == {"hexes", "map_entropy", "step_entropy_rate", "units"}
    assert doc["hexes"] == 1 and doc["units"] == "bits"
    assert doc["map_entropy"] == pytest.approx(-math.log(120.0) / LN2, abs=1e-12)  # -6.9069 bits
    assert doc["step_entropy_rate"] == pytest.approx(math.log2(6.0), abs=1e-12)
    code, out, _ = _run(capsys, "entropy", str(files["unvisited_alpha1"]), "--json", "--units", "nats")
    doc = json.loads(out)
    assert doc["units"] == "nats"
    assert doc["map_entropy"] == pytest.approx(-math.log(120.0), abs=1e-12)
    assert doc["step_entropy_rate"] == pytest.approx(math.log(6.0), abs=1e-12)


def test_entropy_of_a_walk_matches_scipy(capsys, files):
    tmap = _walk_map(1)
    u = tmap.counts + tmap.alpha
    map_h_bits = np.mean([stats.dirichlet(row).entropy() for row in u]) / LN2
    row_h_bits = np.array([stats.entropy(row, base=2) for row in u])
    rate_bits = float(np.dot(u.sum(axis=1) / u.sum(), row_h_bits))
    code, out, _ = _run(capsys, "entropy", str(files["walk"]), "--json")
    doc = json.loads(out)
    assert code == 0
    assert doc["hexes"] == tmap.n_hexes
    assert doc["map_entropy"] == pytest.approx(map_h_bits, abs=1e-12)
    assert doc["step_entropy_rate"] == pytest.approx(rate_bits, abs=1e-12)
    code, out, _ = _run(capsys, "entropy", str(files["walk"]))
    assert code == 0
    assert out.splitlines() == [
        f"hexes: {tmap.n_hexes}",
        f"map entropy: {map_h_bits:.6f} bits",
        f"step entropy rate: {rate_bits:.6f} bits",
    ]


def test_entropy_of_an_empty_map_is_a_usage_error(capsys, files):
    code, out, err = _run(capsys, "entropy", str(files["empty"]))
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert err.startswith(f"feetslam entropy: error: {files['empty']}: the map has no hexagons")


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("missing", "cannot read the map: No such file or directory"),
        ("garbage", "not valid JSON"),
        ("asymmetric", "hexes[0] (q=0, r=0): counts[2] = 3 but its neighbour (q=-1, r=1) is not listed"),
    ],
)
def test_entropy_invalid_files_exit_2_with_one_line(capsys, files, tmp_path, name, message):
    path = files.get(name, tmp_path / "missing.json")
    code, out, err = _run(capsys, "entropy", str(path))
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert err.startswith(f"feetslam entropy: error: {path}: ")
    assert message in err


def test_entropy_rejects_unknown_units(capsys, files):
    with pytest.raises(SystemExit) as exc:
        main(["entropy", str(files["walk"]), "--units", "dits"])
    assert exc.value.code == 2
    assert "invalid choice: 'dits'" in capsys.readouterr().err


# -- compare ---------------------------------------------------------------------------------------------
def test_compare_json_matches_reference(capsys, files):
    p, q = _walk_map(1), _walk_map(2, alpha=1.3)
    union, u, v = _union_rows(p, q)
    rel_h_bits = sum(_kl_reference_nats(a, b) for a, b in zip(u, v, strict=True)) / LN2
    pi = u.sum(axis=1) / u.sum()
    rel_rate_bits = float(np.dot(pi, [stats.entropy(a, b, base=2) for a, b in zip(u, v, strict=True)]))
    code, out, err = _run(capsys, "compare", str(files["walk"]), str(files["walk2"]), "--json")
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert set(doc) == {"common_hexes", "relative_map_entropy", "relative_step_entropy_rate", "units"}
    assert doc["common_hexes"] == len(union) > max(p.n_hexes, q.n_hexes)
    assert doc["relative_map_entropy"] == pytest.approx(rel_h_bits, rel=1e-12)
    assert doc["relative_step_entropy_rate"] == pytest.approx(rel_rate_bits, rel=1e-12)
    assert doc["units"] == "bits"
    code, out, _ = _run(capsys, "compare", str(files["walk"]), str(files["walk2"]), "--units", "nats")
    assert code == 0
    assert out.splitlines() == [
        f"common hexes: {len(union)}",
        f"relative map entropy: {rel_h_bits * LN2:.6f} nats",
        f"relative step entropy rate: {rel_rate_bits * LN2:.6f} nats",
    ]


def test_compare_a_map_with_itself_and_empty_maps(capsys, files):
    code, out, _ = _run(capsys, "compare", str(files["walk"]), str(files["walk"]), "--json")
    doc = json.loads(out)
    assert code == 0
    assert doc["common_hexes"] == _walk_map(1).n_hexes
    assert doc["relative_map_entropy"] == 0.0 and doc["relative_step_entropy_rate"] == 0.0
    code, out, _ = _run(capsys, "compare", str(files["empty"]), str(files["empty"]), "--json")
    assert code == 0
    assert json.loads(out) == {
        "common_hexes": 0,
        "relative_map_entropy": 0.0,
        "relative_step_entropy_rate": 0.0,
        "units": "bits",
    }


def test_compare_different_radii_exit_2(capsys, files):
    code, out, err = _run(capsys, "compare", str(files["walk"]), str(files["walk_r025"]))
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert err.startswith(f"feetslam compare: error: {files['walk']} vs {files['walk_r025']}: ")
    assert "different hexagon radii [0.25, 0.5] m" in err


@pytest.mark.parametrize("which", [0, 1])
def test_compare_invalid_file_names_the_file(capsys, files, which):
    args = [str(files["walk"]), str(files["garbage"])][:: 1 if which else -1]
    code, out, err = _run(capsys, "compare", *args)
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert err.startswith(f"feetslam compare: error: {files['garbage']}: not valid JSON")


def test_entry_point_runs_as_a_module(files):
    """The real `python -m app` entry point, in a subprocess."""
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-m", "app", "entropy", str(files["unvisited_alpha1"]), "--json", "--units", "nats"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["map_entropy"] == pytest.approx(-math.log(120.0), abs=1e-12)
    bad = subprocess.run(
        [sys.executable, "-m", "app", "compare", str(files["walk"]), str(files["asymmetric"])],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.count("\n") == 1 and str(files["asymmetric"]) in bad.stderr
