"""`feetslam turbo WALK1.csv WALK2.csv ...`: merge several walks of one building with Turbo FeetSLAM.

A progress bar of the FootSLAM runs on a terminal; at the end a summary (app/cli/report.py): the merged
map written and its entropies (the last round's figures are of that map), each round's figures, each
walk's transform into the common frame, own map entropy, log evidence and stride scale correction, the
runs' ESS and resamplings, wall time (``--json``: as JSON).
"""

from __future__ import annotations

import math

from app.cli import params as cli_params
from app.cli import report, walkfiles

#: Parameters without an option here: snapshots are not written; the start spread of rounds >= 1 is
#: set by start_position_sigma_m and start_heading_sigma_deg.
EXCLUDED = frozenset({"snapshot_steps"})
#: Old flags kept working (hidden): tests and scripts use them.
ALIASES = {"n_particles": "--particles"}


def add_parser(sub) -> None:
    from app.engine.turbo import TurboParams

    p = sub.add_parser("turbo", help="merge walks of one building with Turbo FeetSLAM")
    p.add_argument(
        "walks", nargs="+", metavar="WALK", help="walk files (CSV or JSON; headerless CSV with --columns)"
    )
    walkfiles.add_columns_option(p)
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--map-out", required=True, metavar="MERGED.json")
    p.add_argument(
        "--paths-out",
        metavar="PATHS.csv",
        help="write every walk's best path in the common frame: walk,step,x_m,y_m,heading_rad (walk: the "
        "file name as given, step 0 the start)",
    )
    report.add_output_options(p)
    group = p.add_argument_group(
        "Turbo FeetSLAM and per-walk FootSLAM parameters (app/engine/turbo/model.py; the API's params, "
        "FootSLAM's under params.footslam)"
    )
    p.set_defaults(func=run, param_options=cli_params.add_options(group, TurboParams, EXCLUDED, ALIASES))


def run(args) -> int:
    from app.engine import transition_map as tm
    from app.engine.turbo import TurboParams, run_turbo

    walks = [walkfiles.load([path], args.columns) for path in args.walks]
    params = cli_params.build(TurboParams, args, args.param_options)
    clock = report.Clock()
    runs: list = []  # (run, result) of every FootSLAM run, in order

    with report.Bar(report.bar_wanted(args), 1.0, "Turbo FeetSLAM") as bar:

        def progress(frac, msg):
            bar.update(round(frac, 3), msg)

        def on_run(run_, result):
            runs.append((run_, result))

        result = run_turbo(walks, params, seed=args.seed, progress=progress, on_run=on_run)
    tm.save(result.merged_map, args.map_out)
    if args.paths_out:
        _write_paths(args.paths_out, args.walks, result)
    doc = summary(args, params, result, runs, clock.seconds())
    report.emit(args, doc, summary_lines(doc, args.map_out))
    return 0


def paths_csv(names: list[str], result) -> str:
    """Every walk's best path in the common frame as CSV: walk,step,x_m,y_m,heading_rad (exact floats)."""
    import csv
    import io

    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(["walk", "step", "x_m", "y_m", "heading_rad"])
    for name, walk in zip(names, result.walks, strict=True):
        for k, (x, y, h) in enumerate(walk.path_common().tolist()):
            out.writerow([name, k, repr(x), repr(y), repr(h)])
    return buf.getvalue()


def _write_paths(path: str, names: list[str], result) -> None:
    from app.cli import UsageError

    try:
        with open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(paths_csv(names, result))
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror}") from None


def summary(args, params, result, runs: list, wall_time_s: float) -> dict:
    """The figures of ``run_turbo``, the merged map's entropies, all runs' ESS and resamplings, and per
    walk its figures (round-0 map entropy, last round's log evidence, transform, merged) and the last
    round's runs the merge kept (its likeliest candidate): their mean stride scale correction, ESS and
    resamplings. A round's ``map_entropy`` and ``step_entropy_rate`` are of its merged map in the common
    frame, the result round's (``result_round``, lowest merged map entropy, ``result_reason``) being
    the map written (``merged_map``); its ``working_*`` figures and
    relative map entropy (eq. 35/37) are of its merge in the working frame (the first map's)."""
    from app.engine.turbo.rounds import likeliest_candidate

    last = max((r.round for r, _ in runs), default=0)
    walks = []
    figures = result.walk_figures()
    for i, path in enumerate(args.walks):
        candidates: dict[int, list] = {}
        for r, res in runs:
            if r.round == last and r.index == i:
                candidates.setdefault(r.candidate, []).append(res)
        own = likeliest_candidate(list(candidates.values())) if candidates else []
        walks.append(
            {
                "walk": path,
                **figures[i].as_dict(),
                "scale_error_frac": _mean([x.scale_error_frac for x in own]),
                "ess_final": _mean([x.ess_final for x in own]),
                "resamplings": sum(x.resamplings for x in own),
            }
        )
    results = [res for _, res in runs]
    return {
        "command": "turbo",
        "written": [{"path": args.map_out, "what": "merged map"}]
        + ([{"path": args.paths_out, "what": "paths"}] if args.paths_out else []),
        "merged_map": report.map_figures(result.merged_map, args.map_out),
        "reference_walk": args.walks[result.reference_walk],
        "result_round": result.result_round,
        "result_reason": result.result_reason,
        "rounds": [
            {
                "round": f.round,
                "map_entropy": f.map_entropy_bits,
                "step_entropy_rate": f.step_entropy_rate_bits,
                "relative_map_entropy_to_previous": f.relative_map_entropy_bits,
                "working_map_entropy_bits": f.working_map_entropy_bits,
                "working_step_entropy_rate_bits": f.working_step_entropy_rate_bits,
            }
            for f in result.rounds
        ],
        "walks": walks,
        "runs": len(results),
        "particles": int(params.footslam.n_particles),
        "ess_final_min": min((x.ess_final for x in results), default=None),
        "ess_min": min((x.ess_min for x in results), default=None),
        "resamplings": sum(x.resamplings for x in results),
        "hexes": result.merged_map.n_hexes,
        "units": "bits",
        "wall_time_s": wall_time_s,
    }


def _mean(values: list[float]) -> float | None:
    return math.fsum(values) / len(values) if values else None


def summary_lines(doc: dict, map_out: str) -> list[str]:
    lines = [
        report.written_line(doc["written"]),
        report.map_line("merged map", doc["merged_map"]),
        f"common frame: {doc['reference_walk']}",
        f"result: {doc['result_reason']}",
    ]
    for f in doc["rounds"]:
        rel = f["relative_map_entropy_to_previous"]
        rel_s = "" if rel is None else f", relative map entropy to previous {rel:.4f} bits"
        lines.append(
            f"round {f['round']}: map entropy {f['map_entropy']:.4f} bits, "
            f"step entropy rate {f['step_entropy_rate']:.4f} bits{rel_s}"
        )
    for w in doc["walks"]:
        scale = (
            ""
            if w["scale_error_frac"] is None
            else f", stride scale error {100 * w['scale_error_frac']:+.2f} %"
        )
        own = w["round0_map_entropy_bits"]
        own_s = "" if own is None else f", own map entropy (round 0) {own:.4f} bits"
        ev = w["last_round_log_evidence_nats"]
        ev_s = "" if ev is None else f", log evidence {ev:.1f} nats"
        merged = "" if w["merged"] else f", not merged: {w['not_merged_reason']}"
        lines.append(
            f"{w['walk']}: rotation {math.degrees(w['rotation_rad']):.1f} deg, "
            f"shift ({w['tx_m']:.2f}, {w['ty_m']:.2f}) m{scale}{own_s}{ev_s}{merged}"
        )
    if doc["runs"]:
        lines.append(
            f"ESS: lowest final {doc['ess_final_min']:,.0f}, lowest {doc['ess_min']:,.0f} of "
            f"{doc['particles']:,} particles; {doc['resamplings']:,} resamplings in "
            f"{doc['runs']} FootSLAM runs"
        )
    lines.append(f"wall time: {doc['wall_time_s']:.1f} s")
    return lines
