"""The `feetslam` command line: one module per sub-command in this package.

Each module `app/cli/<name>.py` defines `add_parser(subparsers)` (which registers the command and
sets `func` to the function that runs it) and is imported and listed in `build_parser`. A command
returns its exit code; user errors (bad files, bad arguments) raise `UsageError` and exit with code 2
and one line.
"""

from __future__ import annotations

import argparse
import json
import sys


class UsageError(Exception):
    """A problem with the user's input: printed as one line, exit code 2."""


def print_figures(doc: dict, as_json: bool) -> None:
    """Print a command's figures: the JSON document, or one ``name: value unit`` line each.

    ``doc`` holds counts (ints), figures (floats, printed to 6 decimals with ``doc["units"]``) and
    ``units`` itself, which the text form folds into each figure's line.
    """
    if as_json:
        print(json.dumps(doc))
        return
    for key, value in doc.items():
        if key == "units":
            continue
        label = key.replace("_", " ")
        print(f"{label}: {value}" if isinstance(value, int) else f"{label}: {value:.6f} {doc['units']}")


def build_parser() -> argparse.ArgumentParser:
    # the command modules import UsageError and print_figures from this module, so they are imported
    # once it is complete
    from app.cli import (
        align,
        compare,
        entropy,
        imu,
        keys,
        migrate,
        openapi,
        run,
        serve,
        simulate,
        turbo,
        worker,
    )

    parser = argparse.ArgumentParser(prog="feetslam", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (entropy, compare, simulate, run, align, turbo, imu, serve, worker, migrate, openapi, keys):
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except UsageError as exc:
        print(f"feetslam {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
