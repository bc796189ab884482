"""Shared fixtures: a migrated database per test (SQLite file copied from a migrated template, or the
PostgreSQL database of FEETSLAM_TEST_POSTGRES_URL truncated), settings with short leases, the API
client and an in-process worker, and small real inputs (walk CSVs, maps)."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from sqlalchemy import text

from app.config import Settings
from app.db.migrate import upgrade
from app.db.session import make_engine, make_session_factory

POSTGRES_URL = os.environ.get("FEETSLAM_TEST_POSTGRES_URL")
_BACKENDS = ["sqlite"] + (["postgres"] if POSTGRES_URL else [])
_TABLES = ("job_artifacts", "maps", "jobs", "walks", "sites")


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("template") / "template.db"
    upgrade(f"sqlite:///{path}")
    return str(path)


@pytest.fixture(scope="session")
def postgres_migrated() -> str:
    upgrade(POSTGRES_URL)
    return POSTGRES_URL


@pytest.fixture(params=_BACKENDS)
def db_url(request, tmp_path, sqlite_template) -> str:
    """A freshly migrated, empty database for one test."""
    if request.param == "sqlite":
        path = tmp_path / "feetslam.db"
        shutil.copyfile(sqlite_template, path)
        return f"sqlite:///{path}"
    url = request.getfixturevalue("postgres_migrated")
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.execute(text(f"TRUNCATE {', '.join(_TABLES)} RESTART IDENTITY CASCADE"))
    engine.dispose()
    return url


@pytest.fixture
def settings(db_url) -> Settings:
    return Settings(
        database_url=db_url,
        lease_s=2.0,
        heartbeat_s=0.1,
        poll_interval_s=0.05,
        max_attempts=3,
        max_upload_bytes=2_000_000,
    )


@pytest.fixture
def engine(settings):
    eng = make_engine(settings.database_url, settings.sqlite_busy_timeout_s)
    yield eng
    eng.dispose()


@pytest.fixture
def session_factory(engine):
    return make_session_factory(engine)


@pytest.fixture
def app(settings, session_factory):
    from app.main import create_app

    return create_app(settings, session_factory)


@pytest.fixture
def client(app):
    from fastapi.testclient import TestClient

    with TestClient(app) as c:
        yield c


@pytest.fixture
def worker(session_factory, settings):
    """A real worker on the test database; call ``worker.run_once()`` to run the next job."""
    from app.worker import Worker

    return Worker(session_factory, settings, worker_id="test-worker")


def random_walk_steps(rng: np.random.Generator, n_steps: int, step_m: float = 0.7) -> np.ndarray:
    """(n, 2) step displacements of a random walk with smoothly turning heading."""
    heading_rad = np.cumsum(rng.normal(0.0, 0.3, n_steps))
    return step_m * np.stack([np.cos(heading_rad), np.sin(heading_rad)], axis=1)


def steps_csv(steps_m: np.ndarray) -> str:
    return "dx_m,dy_m\n" + "".join(f"{dx!r},{dy!r}\n" for dx, dy in steps_m.tolist())


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture
def site_id(client) -> int:
    r = client.post("/v1/sites", json={"name": "test building"})
    assert r.status_code == 201, r.text
    return r.json()["id"]
