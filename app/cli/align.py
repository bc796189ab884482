"""`feetslam align P.json Q.json`: the rigid transform of map P that best fits map Q (paper 5.2.2).

Searches every rotation step about the pivot (default (0, 0), a FootSLAM map's start hexagon) and every
lattice translation within --max-shift-m (a disk), minimising the relative map entropy (eqs. 35/37) or
the relative step entropy rate (eq. 40); see app/engine/alignment.py.
"""

from __future__ import annotations

import json
import math

from app.cli import UsageError
from app.cli.entropy import UNITS_HELP, load_map

METRIC_CHOICES = ("relative_map_entropy", "relative_step_entropy_rate")


def add_parser(sub) -> None:
    p = sub.add_parser("align", help="best rotation + translation of map P onto map Q (relative entropy)")
    p.add_argument("p", metavar="P.json", help="the map to move (feetslam-hexmap file)")
    p.add_argument("q", metavar="Q.json", help="the map it is fitted to; the result is in Q's frame")
    p.add_argument("--rotation-step-deg", type=float, default=1.0, help="rotation step (default 1 deg)")
    p.add_argument(
        "--max-shift-m", type=float, default=20.0, help="translations with |t| <= this (default 20 m)"
    )
    p.add_argument(
        "--pivot-m",
        type=float,
        nargs=2,
        default=(0.0, 0.0),
        metavar=("X", "Y"),
        help="rotation centre in P's frame (default 0 0: the start of a FootSLAM walk)",
    )
    p.add_argument(
        "--metric", choices=METRIC_CHOICES, default="relative_map_entropy", help="score to minimise"
    )
    p.add_argument("--units", choices=("bits", "nats"), default="bits", help=UNITS_HELP)
    p.add_argument("--out", metavar="ALIGNED.json", help="also write P moved into Q's frame to this file")
    p.add_argument("--json", action="store_true", help="print transform, score and profiles as JSON")
    p.set_defaults(func=run)


def _check_numbers(args) -> None:
    step, shift = args.rotation_step_deg, args.max_shift_m
    if not (math.isfinite(step) and 0 < step <= 360):
        raise UsageError(f"--rotation-step-deg must be in (0, 360], got {step:g}")
    if not (math.isfinite(shift) and shift >= 0):
        raise UsageError(f"--max-shift-m must be a finite number >= 0, got {shift:g}")
    if not all(math.isfinite(v) for v in args.pivot_m):
        raise UsageError("--pivot-m must be two finite numbers")


def run(args) -> int:
    from app.engine import alignment
    from app.engine import transition_map as tm

    _check_numbers(args)
    p = load_map(args.p)
    q = load_map(args.q)
    try:
        result = alignment.align_maps(
            p,
            q,
            rotation_step_deg=args.rotation_step_deg,
            max_shift_m=args.max_shift_m,
            pivot_m=tuple(args.pivot_m),
            metric=args.metric,
            units=args.units,
        )
    except tm.MapMismatchError as exc:
        raise UsageError(f"{args.p} vs {args.q}: {exc}") from None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.out:
        try:
            tm.save(alignment.apply_alignment(p, result), args.out)
        except OSError as exc:
            raise UsageError(f"{args.out}: cannot write the map: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(result.to_json_dict()))
        return 0
    px, py = result.pivot_m
    print(
        f"rotation: {math.degrees(result.rotation_rad):.3f} deg ({result.rotation_rad:.6f} rad) "
        f"about ({px:g}, {py:g}) m"
    )
    print(
        f"translation: tx = {result.tx_m:.3f} m, ty = {result.ty_m:.3f} m "
        f"(lattice shift dq = {result.dq}, dr = {result.dr})"
    )
    print(f"{result.metric.replace('_', ' ')}: {result.score:.6f} {result.units}")
    return 0
