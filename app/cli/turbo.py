"""`feetslam turbo WALK1.csv WALK2.csv ...`: merge several walks of one building with Turbo FeetSLAM."""

from __future__ import annotations

import json
import math
import sys

from app.cli import UsageError
from app.cli import params as cli_params

#: Parameters without an option here: snapshots are not written; the start spread of rounds >= 1 is
#: set by start_position_sigma_m and start_heading_sigma_deg.
EXCLUDED = frozenset({"snapshot_steps"})
#: Old flags kept working (hidden): tests and scripts use them.
ALIASES = {"n_particles": "--particles"}


def add_parser(sub) -> None:
    from app.engine.turbo import TurboParams

    p = sub.add_parser("turbo", help="merge walks of one building with Turbo FeetSLAM")
    p.add_argument("walks", nargs="+", metavar="WALK", help="walk files (CSV or JSON)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--map-out", required=True, metavar="MERGED.json")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    group = p.add_argument_group(
        "Turbo FeetSLAM and per-walk FootSLAM parameters (app/engine/turbo/model.py; the API's params, "
        "FootSLAM's under params.footslam)"
    )
    p.set_defaults(func=run, param_options=cli_params.add_options(group, TurboParams, EXCLUDED, ALIASES))


def run(args) -> int:
    from app.engine import transition_map as tm
    from app.engine.turbo import TurboParams, run_turbo
    from app.engine.walk import WalkFormatError, load_walk

    walks = []
    for path in args.walks:
        try:
            walks.append(load_walk(path))
        except WalkFormatError as exc:
            raise UsageError(f"{path}: {exc}") from None
        except OSError as exc:
            raise UsageError(f"{path}: {exc.strerror}") from None
    params = cli_params.build(TurboParams, args, args.param_options)

    def progress(frac, msg):
        if sys.stderr.isatty() and not args.json:
            print(f"\r[{frac * 100:5.1f}%] {msg:<40}", end="", file=sys.stderr, flush=True)

    result = run_turbo(walks, params, seed=args.seed, progress=progress)
    if sys.stderr.isatty() and not args.json:
        print(file=sys.stderr)
    tm.save(result.merged_map, args.map_out)
    doc = {
        "reference_walk": args.walks[result.reference_walk],
        "rounds": [
            {
                "round": f.round,
                "map_entropy": f.map_entropy_bits,
                "step_entropy_rate": f.step_entropy_rate_bits,
                "relative_map_entropy_to_previous": f.relative_map_entropy_bits,
            }
            for f in result.rounds
        ],
        "walks": [
            {"walk": path, **w.transform.as_dict()} for path, w in zip(args.walks, result.walks, strict=True)
        ],
        "hexes": result.merged_map.n_hexes,
        "units": "bits",
    }
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"common frame: {doc['reference_walk']}; merged map: {doc['hexes']} hexagons -> {args.map_out}")
    for f in doc["rounds"]:
        rel = f["relative_map_entropy_to_previous"]
        rel_s = "" if rel is None else f", relative map entropy to previous {rel:.4f} bits"
        print(
            f"round {f['round']}: map entropy {f['map_entropy']:.4f} bits, "
            f"step entropy rate {f['step_entropy_rate']:.4f} bits{rel_s}"
        )
    for w in doc["walks"]:
        print(
            f"{w['walk']}: rotation {math.degrees(w['rotation_rad']):.1f} deg, "
            f"shift ({w['tx_m']:.2f}, {w['ty_m']:.2f}) m"
        )
    return 0
