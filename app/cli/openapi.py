"""`feetslam openapi`: write the API's OpenAPI document to openapi/openapi.json (or check it is current)."""

from __future__ import annotations

import json
from pathlib import Path

from app.cli import UsageError

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "openapi" / "openapi.json"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("openapi", help="export the OpenAPI document", description=__doc__)
    p.add_argument(
        "--output", type=Path, default=DEFAULT_PATH, help="file to write (default openapi/openapi.json)"
    )
    p.add_argument("--check", action="store_true", help="exit 1 if the file differs from the current API")
    p.set_defaults(func=run)


def render() -> str:
    """The OpenAPI document as stable text (sorted keys, two-space indent, final newline)."""
    from app.config import Settings
    from app.main import create_app

    app = create_app(Settings(database_url="sqlite://"))
    return json.dumps(app.openapi(), indent=2, sort_keys=True) + "\n"


def run(args) -> int:
    text = render()
    if args.check:
        try:
            current = args.output.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise UsageError(f"{args.output} does not exist; run `feetslam openapi`") from None
        if current != text:
            print(f"{args.output} is stale; run `feetslam openapi` to regenerate it")
            return 1
        print(f"{args.output} is up to date")
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}")
    return 0
