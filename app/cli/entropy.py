"""`feetslam entropy MAP.json`: hexagon count, map entropy (eq. 26) and step entropy rate (eq. 32)."""

from __future__ import annotations

from app.cli import UsageError, print_figures

UNITS_HELP = "unit of the entropies: bits (default) or nats"


def add_parser(sub) -> None:
    p = sub.add_parser("entropy", help="map entropy and step entropy rate of a map file")
    p.add_argument("map", metavar="MAP.json", help="a feetslam-hexmap file")
    p.add_argument("--units", choices=("bits", "nats"), default="bits", help=UNITS_HELP)
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.set_defaults(func=run)


def load_map(path: str):
    """Read a map file; format and I/O problems become a one-line UsageError naming the file."""
    from app.engine import transition_map as tm

    try:
        return tm.load(path)
    except tm.MapFormatError as exc:
        raise UsageError(f"{path}: {_one_line(exc)}") from None
    except OSError as exc:
        raise UsageError(f"{path}: cannot read the map: {_one_line(exc.strerror or exc)}") from None


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def run(args) -> int:
    from app.engine import entropy

    tmap = load_map(args.map)
    try:
        map_h = entropy.map_entropy(tmap, args.units)
        rate = entropy.step_entropy_rate(tmap, args.units)
    except entropy.EmptyMapError:
        raise UsageError(
            f"{args.map}: the map has no hexagons; its map entropy and step entropy rate are undefined"
        ) from None
    doc = {
        "hexes": tmap.n_hexes,
        "map_entropy": float(map_h),
        "step_entropy_rate": float(rate),
        "units": args.units,
    }
    print_figures(doc, args.json)
    return 0
