"""Migrations and commands: the Alembic head matches the models, downgrades cleanly, `feetslam migrate`
works on a fresh path, and `feetslam serve` defaults to 127.0.0.1:8000."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from app.cli import build_parser
from app.cli import main as cli_main
from app.config import Settings
from app.db import models  # noqa: F401
from app.db.base import Base
from app.db.migrate import downgrade, upgrade
from app.db.session import make_engine


def test_head_matches_the_models_and_round_trips(db_url):
    engine = make_engine(db_url)
    try:
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True})
            assert compare_metadata(ctx, Base.metadata) == []
            assert ctx.get_current_revision() == "0007"
        downgrade(db_url, "0001")
        assert "api_keys" not in inspect(engine).get_table_names()
        assert "parent_id" not in {c["name"] for c in inspect(engine).get_columns("jobs")}
        upgrade(db_url)
        with engine.connect() as conn:
            assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
        downgrade(db_url, "base")
        assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
        upgrade(db_url)
        assert {"sites", "walks", "maps", "jobs", "job_artifacts", "api_keys"} <= set(
            inspect(engine).get_table_names()
        )
    finally:
        engine.dispose()


def test_sqlite_connections_use_wal_busy_timeout_and_foreign_keys(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'a' / 'b.db'}", busy_timeout_s=7.5)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 7500
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    engine.dispose()


def test_migrate_command_creates_the_database(tmp_path, capsys):
    url = f"sqlite:///{tmp_path / 'new' / 'feetslam.db'}"
    assert cli_main(["migrate", "--database-url", url]) == 0
    assert capsys.readouterr().out.strip() == f"database {url} is at revision 0007"
    assert (tmp_path / "new" / "feetslam.db").exists()
    assert cli_main(["migrate", "--database-url", url]) == 0  # idempotent


def test_migrate_command_reports_an_unreachable_database(capsys):
    code = cli_main(["migrate", "--database-url", "postgresql+psycopg://nobody@127.0.0.1:1/none"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("feetslam migrate: error: cannot migrate") and err.count("\n") == 1


def test_serve_defaults_bind_loopback_port_8000(monkeypatch):
    for var in ("FEETSLAM_HOST", "FEETSLAM_PORT", "FEETSLAM_DATABASE_URL"):
        monkeypatch.delenv(var, raising=False)
    args = build_parser().parse_args(["serve"])
    assert args.workers == 1 and args.host is None and args.port is None
    s = Settings()
    assert (s.host, s.port, s.database_url) == ("127.0.0.1", 8000, "sqlite:///./var/feetslam.db")
    assert s.max_upload_bytes == 50 * 1024 * 1024 and s.lease_s == 30 and s.heartbeat_s == 1
