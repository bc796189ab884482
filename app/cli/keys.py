"""`feetslam keys`: access keys on the database itself (no server needed): create one (printed once),
list them, revoke one.

    feetslam keys create --site S --role reader|contributor|admin [--name TEXT]
    feetslam keys create --global --role admin        # every site; creates sites and keys for any site
    feetslam keys list [--site S]
    feetslam keys revoke KEY_ID

``S`` is a site id or a site's exact name. Keys are stored hashed: a lost key cannot be shown again,
only revoked and replaced.
"""

from __future__ import annotations

import argparse

from app.cli import UsageError
from app.cli.migrate import settings_from


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "keys",
        help="create, list and revoke access keys",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    c = sub.add_parser("create", help="create a key and print it (once)")
    where = c.add_mutually_exclusive_group(required=True)
    where.add_argument("--site", metavar="S", help="the key's site: id or exact name")
    where.add_argument("--global", dest="global_", action="store_true", help="a key of every site")
    c.add_argument("--role", required=True, choices=("reader", "contributor", "admin"))
    c.add_argument("--name", default="", help="what the key is for (shown in lists)")
    ls = sub.add_parser("list", help="list the keys (never their secrets)")
    ls.add_argument("--site", metavar="S", help="only the keys of this site (id or name)")
    rv = sub.add_parser("revoke", help="revoke a key: its next request gets 401")
    rv.add_argument("key_id", help="the key's id (the 12 hex digits after fs_)")
    for action in (c, ls, rv):
        action.add_argument(
            "--database-url", help="SQLAlchemy URL (default: FEETSLAM_DATABASE_URL or ./var/feetslam.db)"
        )
    p.set_defaults(func=run)


def _site_id(session, text: str) -> int:
    from sqlalchemy import select

    from app.db.models import Site

    row = session.get(Site, int(text)) if text.isdigit() else None
    row = row or session.scalar(select(Site).where(Site.name == text))
    if row is None:
        raise UsageError(f"no site with id or name {text!r}")
    return row.id


def run(args) -> int:
    from sqlalchemy.exc import SQLAlchemyError

    from app.db.session import engine_for, make_session_factory
    from app.services import keys, scope
    from app.services.errors import ServiceError

    settings = settings_from(args)
    engine = engine_for(settings)
    try:
        with scope.internal(), make_session_factory(engine)() as session:
            if args.action == "create":
                site_id = None if args.global_ else _site_id(session, args.site)
                row, text = keys.create_key(session, site_id, args.role, args.name)
                where = "every site" if site_id is None else f"site {site_id}"
                print(f"created key {row.id} ({args.role}, {where}); it is shown only now:")
                print(text)
            elif args.action == "list":
                site_id = _site_id(session, args.site) if args.site else None
                rows, _ = keys.list_keys(session, 10_000, 0, site_id)
                for k in rows:
                    site = "global" if k.site_id is None else f"site {k.site_id}"
                    state = f"revoked {k.revoked_at:%Y-%m-%d %H:%M}" if k.revoked_at else "active"
                    print(f"{k.id}  {k.role:<11}  {site:<10}  {state:<22}  {k.name}")
            else:
                row = keys.revoke_key(session, args.key_id)
                print(f"revoked key {row.id}")
    except ServiceError as exc:
        raise UsageError(exc.detail) from None
    except SQLAlchemyError as exc:
        raise UsageError(f"cannot use {settings.database_url}: {str(exc).splitlines()[0]}") from None
    finally:
        engine.dispose()
    return 0
