"""Engine and session factory: SQLite in WAL mode with a busy timeout and foreign keys on; PostgreSQL
with connect and TCP timeouts, so that a worker whose network breaks notices within seconds instead of
hanging on a dead socket for the kernel's many minutes, and an idle-in-transaction timeout, so that
the server ends the transaction of such a worker and frees the job rows it had locked."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker


def _ensure_sqlite_dir(url: str) -> None:
    database = make_url(url).database
    if database and database != ":memory:" and not database.startswith("file:"):
        Path(database).expanduser().parent.mkdir(parents=True, exist_ok=True)


def make_engine(
    url: str,
    busy_timeout_s: float = 30.0,
    connect_timeout_s: float = 10.0,
    tcp_timeout_s: float = 20.0,
    idle_in_transaction_s: float = 60.0,
) -> Engine:
    """A SQLAlchemy engine for ``url``; SQLite connections get WAL, busy_timeout and foreign_keys,
    PostgreSQL ones a connect timeout, TCP keepalives, a TCP user timeout of ``tcp_timeout_s`` and
    the server-side ``idle_in_transaction_session_timeout``."""
    backend = make_url(url).get_backend_name()
    if backend == "postgresql":
        connect_args = {
            "options": f"-c idle_in_transaction_session_timeout={round(idle_in_transaction_s * 1000)}",
            "connect_timeout": max(1, round(connect_timeout_s)),
            "keepalives": 1,
            "keepalives_idle": max(1, round(tcp_timeout_s / 4)),
            "keepalives_interval": max(1, round(tcp_timeout_s / 8)),
            "keepalives_count": 3,
            "tcp_user_timeout": round(tcp_timeout_s * 1000),
        }
        return create_engine(url, pool_pre_ping=True, connect_args=connect_args)
    if backend != "sqlite":
        return create_engine(url, pool_pre_ping=True)
    _ensure_sqlite_dir(url)
    engine = create_engine(url, connect_args={"timeout": busy_timeout_s, "check_same_thread": False})

    @event.listens_for(engine, "connect")
    def _sqlite_pragmas(dbapi_conn, _record):
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute(f"PRAGMA busy_timeout={int(busy_timeout_s * 1000)}")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    return engine


def engine_for(settings) -> Engine:
    """The engine of ``settings.database_url`` with the settings' timeouts."""
    return make_engine(
        settings.database_url,
        settings.sqlite_busy_timeout_s,
        settings.db_connect_timeout_s,
        settings.db_tcp_timeout_s,
        settings.db_idle_in_transaction_s,
    )


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions that keep loaded objects usable after commit (the API serialises them afterwards)."""
    return sessionmaker(bind=engine, expire_on_commit=False)
