"""Ids are never reused, on SQLite as on PostgreSQL: a deleted walk's id is not given to the next upload,
so a finished job's ``walk_id`` keeps naming the walk it read (or nothing), never an unrelated walk."""

from __future__ import annotations

from sqlalchemy import text

from app.db.migrate import upgrade
from app.db.session import make_engine
from tests.helpers import random_walk_steps, steps_csv


def _upload(client, site_id, rng, name):
    csv = steps_csv(random_walk_steps(rng, 30))
    r = client.post(
        "/v1/walks", data={"site_id": site_id, "name": name}, files={"file": (f"{name}.csv", csv)}
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_deleted_ids_are_not_reused_and_provenance_holds(client, worker, site_id, rng):
    first = _upload(client, site_id, rng, "first")
    old = _upload(client, site_id, rng, "old")
    job = client.post(
        "/v1/jobs", json={"kind": "footslam", "walk_id": old, "params": {"n_particles": 50}}
    ).json()
    worker.run_once()
    assert client.get(f"/v1/jobs/{job['id']}").json()["status"] == "succeeded"
    assert client.delete(f"/v1/walks/{old}").status_code == 204
    new = _upload(client, site_id, rng, "new")
    assert new > old > first
    # the old job's walk_id names no walk now (404), not the new upload
    assert client.get(f"/v1/jobs/{job['id']}").json()["inputs"]["walk_id"] == old
    assert client.get(f"/v1/walks/{old}").status_code == 404
    assert client.get(f"/v1/walks/{new}").json()["name"] == "new"


def test_sqlite_migration_0004_keeps_rows_and_makes_ids_autoincrement(tmp_path):
    url = f"sqlite:///{tmp_path / 'old.db'}"
    upgrade(url, "0003")
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.execute(
            text("INSERT INTO sites (id, name, description, created_at) VALUES (1, 's', '', '2026-01-01')")
        )
        conn.execute(
            text(
                "INSERT INTO jobs (id, kind, status, site_id, inputs, params, progress, message, attempts,"
                " max_attempts, cancel_requested, created_at)"
                " VALUES (7, 'footslam', 'succeeded', 1, '{}', '{}', 1, '', 1, 3, 0, '2026-01-01')"
            )
        )
        conn.execute(text("INSERT INTO job_artifacts (id, job_id, name, data) VALUES (3, 7, 'path', '[]')"))
    engine.dispose()
    upgrade(url)  # rebuilds the tables: a cascade from the dropped parents must not empty the children
    engine = make_engine(url)
    with engine.begin() as conn:
        assert conn.execute(text("SELECT count(*) FROM job_artifacts WHERE job_id = 7")).scalar() == 1
        for table in ("sites", "walks", "jobs", "maps", "job_artifacts"):
            sql = conn.execute(text(f"SELECT sql FROM sqlite_master WHERE name = '{table}'")).scalar()
            assert "AUTOINCREMENT" in sql, table
        conn.execute(text("DELETE FROM jobs WHERE id = 7"))
        conn.execute(
            text(
                "INSERT INTO jobs (kind, status, inputs, params, progress, message, attempts, max_attempts,"
                " cancel_requested, created_at) VALUES ('footslam', 'queued', '{}', '{}', 0, '', 0, 3, 0,"
                " '2026-01-02')"
            )
        )
        assert conn.execute(text("SELECT max(id) FROM jobs")).scalar() == 8
    engine.dispose()
