"""One name and one default per parameter across the command line, the API, the site's forms and the
README (issue 16 item 6, issue 17): the CLI options of `feetslam run`, `turbo`, `align` and `imu` are
made from the engine's parameter classes, the API documents the same classes, the forms post their
fields with their defaults."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from pathlib import Path

import pytest

from app.cli import build_parser
from app.cli import params as cli_params
from app.cli.openapi import DEFAULT_PATH
from app.engine.alignment_params import AlignParams
from app.engine.footslam import FootSlamParams
from app.engine.imu.params import ZuptParams
from app.engine.params import field_infos
from app.engine.turbo import TurboParams
from app.web import views

README = Path(__file__).resolve().parents[2] / "README.md"
#: command -> (parameter class, fields without an option (with the reason in the command's module))
COMMANDS = {
    "run": (FootSlamParams, {"snapshot_steps"}),
    "turbo": (TurboParams, {"snapshot_steps"}),
    "align": (AlignParams, set()),
    "imu": (ZuptParams, set()),
}


def _subparser(name: str) -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _leaves(cls: type, prefix: tuple[str, ...] = ()) -> dict[tuple[str, ...], object]:
    """Every parameter (nested classes flattened) by its path, with its default."""
    out: dict[tuple[str, ...], object] = {}
    for name, info in field_infos(cls).items():
        if dataclasses.is_dataclass(info.annotation):
            out.update(_leaves(info.annotation, (*prefix, name)))
        else:
            out[(*prefix, name)] = info.default
    return out


def _show(value) -> str:
    if isinstance(value, tuple):
        return " ".join(_show(v) for v in value) or "none"
    if value is None:
        return "none"
    return f"{value:.6g}" if isinstance(value, float) else str(value)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_cli_options_are_the_parameter_fields_with_their_defaults(command):
    cls, excluded = COMMANDS[command]
    parser = _subparser(command)
    visible = {o: a for a in parser._actions for o in a.option_strings if a.help != argparse.SUPPRESS}
    for path, default in _leaves(cls).items():
        flag = "--" + path[-1].replace("_", "-")
        if path[-1] in excluded:
            assert flag not in visible
            continue
        action = visible[flag]
        assert action.dest == "param__" + "__".join(path)
        assert f"(default {_show(default)}" in action.help, (flag, action.help)
    # nothing given: the class's defaults; each option sets its own field
    required = {"run": ["W", "--map-out", "M"], "turbo": ["W", "--map-out", "M"], "align": ["P", "Q"]}
    options = parser.get_default("param_options")
    args = parser.parse_args(required.get(command, ["R", "--walk-out", "W"]))
    assert cli_params.build(cls, args, options) == cls()


def test_cli_option_values_reach_the_parameters_and_old_names_are_hidden_aliases():
    run = _subparser("run")
    opts = run.get_default("param_options")
    args = run.parse_args(
        ["W", "--map-out", "M", "--n-particles", "123", "--alpha", "2", "--resampling", "residual"]
    )
    p = cli_params.build(FootSlamParams, args, opts)
    assert (p.n_particles, p.alpha, p.resampling) == (123, 2.0, "residual") and type(p.alpha) is float
    args = run.parse_args(["W", "--map-out", "M", "--particles", "77"])
    assert cli_params.build(FootSlamParams, args, opts).n_particles == 77
    assert "--particles" not in run.format_help()
    turbo = _subparser("turbo")
    args = turbo.parse_args(
        ["W", "--map-out", "M", "--n-particles", "50", "--rounds", "1", "--no-normalise-scale"]
    )
    t = cli_params.build(TurboParams, args, turbo.get_default("param_options"))
    assert (t.footslam.n_particles, t.rounds, t.normalise_scale) == (50, 1, False)
    align = _subparser("align")
    args = align.parse_args(["P", "Q", "--pivot-m", "1", "-2"])
    assert cli_params.build(AlignParams, args, align.get_default("param_options")).pivot_m == (1.0, -2.0)


def test_api_documents_the_same_names_and_defaults_as_the_cli():
    schemas = json.loads(DEFAULT_PATH.read_text())["components"]["schemas"]
    for command, (cls, _) in COMMANDS.items():
        if cls is ZuptParams:  # the IMU conversion job is internal: its parameters are not posted
            continue
        for path, default in _leaves(cls).items():
            schema = (
                schemas[cls.__name__]
                if len(path) == 1
                else schemas[field_infos(cls)[path[0]].annotation.__name__]
            )
            prop = schema["properties"][path[-1]]
            if default is not None:
                assert prop["default"] == (list(default) if isinstance(default, tuple) else default), (
                    command,
                    path,
                )


def _inputs(html: str) -> dict[str, str]:
    return dict(re.findall(r'<input name="([a-z_]+)" type="number" value="([^"]*)"', html))


def test_forms_post_parameter_names_with_the_api_defaults():
    walk = type("W", (), {"id": 1, "name": "w"})()
    fmap = type("M", (), {"id": 1, "n_hexes": 5, "name": "m"})()
    footslam = _inputs(views.run_footslam_form(walk))
    assert footslam == {"n_particles": str(FootSlamParams().n_particles)}
    turbo = _inputs(views.run_turbo_form([walk]))
    t = TurboParams()
    assert turbo == {
        "n_particles": str(t.footslam.n_particles),  # posted as params.footslam.n_particles (web.js)
        "rounds": str(t.rounds),
        "rotation_step_deg": f"{t.rotation_step_deg:g}",  # Turbo's own coarse step: 2 deg
    }
    align = _inputs(views.align_form([fmap]))
    a = AlignParams()
    assert align == {"rotation_step_deg": f"{a.rotation_step_deg:g}", "max_shift_m": f"{a.max_shift_m:g}"}
    assert f'<option value="{a.metric}" selected>' in views.align_form([fmap])
    # the form limits are the parameters' bounds
    assert 'name="n_particles" type="number" value="10000" min="1" max="200000"' in views.run_footslam_form(
        walk
    )
    assert 'min="0.1" max="90"' in views.align_form([fmap])
    # and the page script posts each field under its parameter's name
    js = (Path(views.__file__).parent / "static" / "web.js").read_text()
    for name in ("n_particles", "rounds", "rotation_step_deg", "max_shift_m", "metric"):
        assert f"{name}:" in js


def test_readme_names_only_existing_options_of_the_parameter_commands():
    text = README.read_text()
    for command in COMMANDS:
        lines = [ln for ln in text.splitlines() if ln.strip().startswith(f"feetslam {command} ")]
        assert lines, command
        parser = _subparser(command)
        visible = {o for a in parser._actions for o in a.option_strings if a.help != argparse.SUPPRESS}
        for line in lines:
            for flag in re.findall(r"--[a-z][a-z-]*", line):
                assert flag in visible, (command, flag)


def test_prior_weight_has_one_bound_in_the_api_turbo_and_the_cli(tmp_path, capsys):
    from app.cli import main
    from app.engine import transition_map as tm
    from app.engine.footslam.params import MAX_PRIOR_WEIGHT
    from app.engine.transition_map import TransitionMap

    schemas = json.loads(DEFAULT_PATH.read_text())["components"]["schemas"]
    for schema in (schemas["FootSlamRequest"], schemas["TurboParams"]):
        prop = schema["properties"]["prior_weight"]
        assert (prop["exclusiveMinimum"], prop["maximum"], prop["default"]) == (0.0, MAX_PRIOR_WEIGHT, 1.0)
    walk, prior = tmp_path / "w.csv", tmp_path / "p.json"
    walk.write_text("dx_m,dy_m\n0.7,0\n0.7,0\n")
    tm.save(TransitionMap.from_path([[0.0, 0.0], [1.4, 0.0]]), prior)
    for weight in ("0", "2e6"):
        argv = ["run", str(walk), "--map-out", str(tmp_path / "m.json"), "--prior", str(prior)]
        assert main([*argv, "--prior-weight", weight]) == 2
        assert f"--prior-weight must be > 0 and at most {MAX_PRIOR_WEIGHT:g}" in capsys.readouterr().err
