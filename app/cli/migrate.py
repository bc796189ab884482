"""`feetslam migrate`: bring the database to the latest schema (Alembic upgrade head)."""

from __future__ import annotations

from app.cli import UsageError
from app.config import Settings


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("migrate", help="apply the database migrations", description=__doc__)
    p.add_argument(
        "--database-url", help="SQLAlchemy URL (default: FEETSLAM_DATABASE_URL or ./var/feetslam.db)"
    )
    p.set_defaults(func=run)


def settings_from(args) -> Settings:
    """Settings from the environment with the command line's --database-url on top."""
    overrides = {}
    if getattr(args, "database_url", None):
        overrides["database_url"] = args.database_url
    return Settings(**overrides)


def migrate(url: str) -> str:
    """Upgrade ``url`` to head; returns the revision now applied."""
    from alembic.runtime.migration import MigrationContext
    from sqlalchemy.exc import SQLAlchemyError

    from app.db.migrate import upgrade
    from app.db.session import make_engine

    try:
        upgrade(url)
        engine = make_engine(url)
        with engine.connect() as conn:
            revision = MigrationContext.configure(conn).get_current_revision()
        engine.dispose()
    except SQLAlchemyError as exc:
        raise UsageError(
            f"cannot migrate {url}: {exc.__class__.__name__}: {str(exc).splitlines()[0]}"
        ) from None
    return revision or "none"


def run(args) -> int:
    settings = settings_from(args)
    revision = migrate(settings.database_url)
    print(f"database {settings.database_url} is at revision {revision}")
    return 0
