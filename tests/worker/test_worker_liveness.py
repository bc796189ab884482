"""Worker liveness: a running worker keeps a heartbeat row (idle or busy) and removes it when it stops;
/healthz counts only fresh heartbeats and answers 503 while jobs are queued and no worker is alive."""

from __future__ import annotations

import datetime as dt
import threading
import time

import pytest
from sqlalchemy import select, update

from app.db.models import WorkerRow
from app.services import workers
from app.worker import Worker
from tests.helpers import random_walk_steps, steps_csv


def _rows(session_factory) -> list[WorkerRow]:
    with session_factory() as session:
        return list(session.scalars(select(WorkerRow)))


def test_worker_registers_beats_and_deregisters(session_factory, settings):
    w = Worker(session_factory, settings, worker_id="w-liveness")
    t = threading.Thread(target=w.run_forever)
    t.start()
    try:
        deadline = time.monotonic() + 10
        while not _rows(session_factory):
            assert time.monotonic() < deadline
            time.sleep(0.02)
        first = _rows(session_factory)[0].heartbeat_at
        time.sleep(3 * settings.heartbeat_s)
        (row,) = _rows(session_factory)
        assert row.id == "w-liveness" and row.heartbeat_at > first
    finally:
        w.stop.set()
        t.join(10)
    assert _rows(session_factory) == []


def test_healthz_reports_the_queue_and_503_without_live_workers(
    client, session_factory, settings, site_id, rng
):
    csv = steps_csv(random_walk_steps(rng, 20))
    walk = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)}).json()["id"]
    assert client.get("/healthz").status_code == 200  # nothing queued: no worker needed
    client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk, "params": {"n_particles": 20}})
    r = client.get("/healthz")
    assert r.status_code == 503 and r.json()["status"] == "no-worker"
    assert r.json()["queue"]["queued"] == 1 and r.json()["queue"]["oldest_queued_age_s"] >= 0
    with session_factory() as session:
        workers.register(session, "w1", "host", 1)
    r = client.get("/healthz")
    assert r.status_code == 200 and r.json()["queue"]["live_workers"] == 1
    with session_factory() as session:  # its heartbeat goes stale: dead
        stale = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=settings.lease_s + 1)
        session.execute(update(WorkerRow).values(heartbeat_at=stale))
        session.commit()
    r = client.get("/healthz")
    assert r.status_code == 503 and r.json()["queue"]["live_workers"] == 0


@pytest.mark.exclusive  # a 2 s cache interval: alone on the machine under pytest-xdist
def test_healthz_probes_the_database_once_per_interval(app, client, settings, site_id, rng):
    """A flood of keyless health checks costs one probe per health_cache_s: within it, the answer is the
    last probe's (the job posted after it is not seen), after it a new probe sees the queue."""
    app.state.settings = settings.model_copy(update={"health_cache_s": 2.0})
    app.state.health_probe = None
    csv = steps_csv(random_walk_steps(rng, 20))
    walk = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)}).json()["id"]
    before = time.monotonic()
    assert client.get("/healthz").json()["queue"]["queued"] == 0
    t0 = time.monotonic()  # the probe was made between `before` and this
    client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk, "params": {"n_particles": 20}})
    cached = [client.get("/healthz") for _ in range(20)]
    if time.monotonic() - before < 2.0:  # all within the interval (a stalled machine may take longer)
        assert {r.status_code for r in cached} == {200}
        assert {r.json()["queue"]["queued"] for r in cached} == {0}
    time.sleep(max(0.0, 2.05 - (time.monotonic() - t0)))
    r = client.get("/healthz")
    assert r.status_code == 503 and r.json()["queue"]["queued"] == 1
