"""`feetslam compare P.json Q.json`: relative map entropy (eqs. 35, 37) and step entropy rate (eq. 40)."""

from __future__ import annotations

from app.cli import UsageError, print_figures
from app.cli.entropy import UNITS_HELP, load_map


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="relative entropies d_KL(P || Q) of two map files")
    p.add_argument("p", metavar="P.json", help="the map P (feetslam-hexmap file)")
    p.add_argument("q", metavar="Q.json", help="the map Q it is compared with")
    p.add_argument("--units", choices=("bits", "nats"), default="bits", help=UNITS_HELP)
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from app.engine import entropy
    from app.engine.transition_map import MapMismatchError

    p = load_map(args.p)
    q = load_map(args.q)
    try:
        keys, _, _ = entropy.union_params(p, q)
        rel_h = entropy.relative_map_entropy(p, q, args.units)
        rel_rate = entropy.relative_step_entropy_rate(p, q, args.units)
    except MapMismatchError as exc:
        raise UsageError(f"{args.p} vs {args.q}: {exc}") from None
    doc = {
        "common_hexes": len(keys),
        "relative_map_entropy": float(rel_h),
        "relative_step_entropy_rate": float(rel_rate),
        "units": args.units,
    }
    print_figures(doc, args.json)
    return 0
