"""The job queue and worker on a real database: claims, leases, retries, cancellation, atomic results,
and the footslam / transform_map job kinds checked against the engine run directly."""

from __future__ import annotations

import datetime as dt
import threading
import time

import numpy as np
import pytest
from sqlalchemy import func, select

from app.db.models import Job, JobArtifact, Map
from app.engine import entropy
from app.engine import transition_map as tm
from app.engine.footslam import FootSlam, FootSlamParams
from app.engine.transition_map import TransitionMap
from app.engine.walk_files import parse_walk
from app.jobs import REGISTRY
from app.jobs.base import JobKind
from app.services import maps as map_service
from app.services import queue
from app.worker import Worker
from tests.helpers import random_walk_steps, steps_csv

SMALL = {"n_particles": 40, "entropy_stride_steps": 5}


def _walk(client, site_id, rng, n_steps=80) -> tuple[int, str]:
    csv = steps_csv(random_walk_steps(rng, n_steps))
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)})
    assert r.status_code == 201, r.text
    return r.json()["id"], csv


def _map(client, rng, n_steps=120) -> tuple[int, TransitionMap]:
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, n_steps), axis=0)])
    tmap = TransitionMap.from_path(xy)
    r = client.post("/v1/maps", content=tm.dumps(tmap), headers={"content-type": "application/json"})
    assert r.status_code == 201, r.text
    return r.json()["id"], tmap


def _post_job(client, body) -> dict:
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    assert r.headers["location"] == f"/v1/jobs/{r.json()['id']}"
    return r.json()


def _wait(predicate, timeout_s=30.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError("timed out")


def _count(session_factory, model, **where) -> int:
    with session_factory() as s:
        stmt = select(func.count()).select_from(model)
        for k, v in where.items():
            stmt = stmt.where(getattr(model, k) == v)
        return int(s.scalar(stmt))


def test_footslam_job_matches_the_engine_run_directly(client, worker, site_id, rng):
    walk_id, csv = _walk(client, site_id, rng)
    job = _post_job(client, {"kind": "footslam", "walk_id": walk_id, "params": SMALL, "seed": 7})
    assert job["status"] == "queued" and job["site_id"] == site_id and job["params"]["n_particles"] == 40
    assert client.get(f"/v1/jobs/{job['id']}/path").status_code == 409
    assert worker.run_once() == job["id"]
    done = client.get(f"/v1/jobs/{job['id']}").json()
    assert done["status"] == "succeeded" and done["progress"] == 1.0 and done["attempts"] == 1
    res = done["result"]
    assert res["steps_done"] == res["n_steps"] == 80

    direct = FootSlam(parse_walk(csv), FootSlamParams.from_dict(SMALL), 7)
    for _ in direct:
        pass
    expect = direct.result()
    acc = tm.loads(client.get(f"/v1/maps/{res['maps']['accumulated']}/file").content)
    best = tm.loads(client.get(f"/v1/maps/{res['maps']['best']}/file").content)
    np.testing.assert_allclose(acc.counts, expect.accumulated_map.counts, rtol=1e-12)
    assert np.array_equal(acc.qr, expect.accumulated_map.qr) and best.equals(expect.best_map)
    meta = client.get(f"/v1/maps/{res['maps']['best']}").json()
    assert meta["origin"] == "job" and meta["job_id"] == job["id"] and meta["role"] == "best"

    path = client.get(f"/v1/jobs/{job['id']}/path").json()
    np.testing.assert_array_equal(
        np.column_stack([path["x_m"], path["y_m"], path["heading_rad"]]), expect.best_path
    )
    series = client.get(f"/v1/jobs/{job['id']}/entropy-series").json()
    assert series["step"] == expect.entropy_series["step"].tolist() and series["units"] == "bits"
    assert series["step"][-1] == 80
    np.testing.assert_array_equal(series["map_entropy"], expect.entropy_series["map_entropy_bits"])
    np.testing.assert_array_equal(
        series["step_entropy_rate"], expect.entropy_series["step_entropy_rate_bits"]
    )
    fig = client.get(f"/v1/maps/{res['maps']['accumulated']}/entropy").json()
    assert fig["map_entropy"] == res["figures"]["accumulated"]["map_entropy"]
    assert fig["step_entropy_rate"] == float(entropy.step_entropy_rate(acc, "bits"))


def test_transform_map_job(client, worker, rng):
    map_id, tmap = _map(client, rng)
    params = {"rotation_rad": 0.7, "tx_m": 1.5, "ty_m": -2.0, "pivot_m": [0.5, 0.5]}
    job = _post_job(client, {"kind": "transform_map", "map_id": map_id, "params": params})
    worker.run_once()
    done = client.get(f"/v1/jobs/{job['id']}").json()
    assert done["status"] == "succeeded", done
    moved = tm.loads(client.get(f"/v1/maps/{done['result']['maps']['transformed']}/file").content)
    assert moved.equals(tmap.transformed(0.7, 1.5, -2.0, (0.5, 0.5)))


@pytest.mark.parametrize(
    ("body", "status", "field"),
    [
        ({"kind": "footslam", "walk_id": 999}, 404, "walk_id"),
        ({"kind": "footslam", "walk_id": "WALK", "params": {"n_particles": 0}}, 422, "params.n_particles"),
        ({"kind": "footslam", "walk_id": "WALK", "params": {"n_particle": 10}}, 422, "params.n_particle"),
        ({"kind": "footslam", "walk_id": "WALK", "params": {"alpha": -1}}, 422, "params.alpha"),
        (
            {"kind": "footslam", "walk_id": "WALK", "params": {"n_particles": 10**6}},
            422,
            "params.n_particles",
        ),
        ({"kind": "footslam", "walk_id": "WALK", "prior_map_id": 555}, 404, "prior_map_id"),
        ({"kind": "footslam"}, 422, "body.footslam.walk_id"),
        ({"kind": "teleport", "walk_id": 1}, 422, "body.kind"),
        ({"walk_id": 1}, 422, "body.kind"),
        ({"kind": "transform_map", "map_id": 1, "params": {"rotation_rad": "x"}}, 404, "map_id"),
    ],
)
def test_bad_job_requests_name_the_field(client, site_id, rng, body, status, field):
    walk_id, _ = _walk(client, site_id, rng, 10)
    body = {k: (walk_id if v == "WALK" else v) for k, v in body.items()}
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["errors"][0]["field"] == field
    assert client.get("/v1/jobs").json()["total"] == 0


def test_prior_map_must_belong_to_the_walks_site(client, site_id, rng):
    walk_id, _ = _walk(client, site_id, rng, 10)
    other = client.post("/v1/sites", json={"name": "elsewhere"}).json()["id"]
    xy = np.cumsum(random_walk_steps(rng, 20), axis=0)
    r = client.post(
        "/v1/maps",
        params={"site_id": other},
        content=tm.dumps(TransitionMap.from_path(xy)),
        headers={"content-type": "application/json"},
    )
    r = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk_id, "prior_map_id": r.json()["id"]})
    assert r.status_code == 422 and "site" in r.json()["detail"]


def test_cancel_queued_and_finished_jobs_and_list_by_status(client, worker, rng):
    map_id, _ = _map(client, rng, 20)
    a = _post_job(client, {"kind": "transform_map", "map_id": map_id})
    b = _post_job(client, {"kind": "transform_map", "map_id": map_id})
    r = client.post(f"/v1/jobs/{a['id']}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert worker.run_once() == b["id"] and worker.run_once() is None
    r = client.post(f"/v1/jobs/{b['id']}/cancel")
    assert r.status_code == 409 and "succeeded" in r.json()["detail"]
    assert [j["id"] for j in client.get("/v1/jobs", params={"status": "cancelled"}).json()["items"]] == [
        a["id"]
    ]
    assert client.get("/v1/jobs", params={"status": "succeeded"}).json()["total"] == 1
    assert client.post("/v1/jobs/12345/cancel").status_code == 404


def _run_in_thread(worker) -> threading.Thread:
    t = threading.Thread(target=worker.run_once, daemon=True)
    t.start()
    return t


def test_cancel_a_running_footslam_job_stores_nothing(client, worker, session_factory, site_id, rng):
    walk_id, _ = _walk(client, site_id, rng, 3000)
    job = _post_job(client, {"kind": "footslam", "walk_id": walk_id, "params": {"n_particles": 300}})
    t = _run_in_thread(worker)
    _wait(lambda: client.get(f"/v1/jobs/{job['id']}").json()["progress"] > 0.01)
    running = client.get(f"/v1/jobs/{job['id']}").json()
    assert running["status"] == "running" and running["message"].startswith("step ")
    assert client.post(f"/v1/jobs/{job['id']}/cancel").json()["cancel_requested"] is True
    t.join(30)
    final = client.get(f"/v1/jobs/{job['id']}").json()
    assert final["status"] == "cancelled" and final["result"] is None and final["progress"] < 1.0
    assert _count(session_factory, Map) == 0 and _count(session_factory, JobArtifact) == 0


def test_heartbeat_renews_lease_and_reports_progress(client, worker, session_factory, site_id, rng):
    walk_id, _ = _walk(client, site_id, rng, 3000)
    job = _post_job(client, {"kind": "footslam", "walk_id": walk_id, "params": {"n_particles": 300}})
    t = _run_in_thread(worker)
    seen = []
    for _ in range(4):
        time.sleep(0.5)  # several 0.1 s beats apart, even on a loaded machine
        with session_factory() as s:
            row = s.get(Job, job["id"])
            seen.append((row.heartbeat_at, row.lease_expires_at, row.progress))
    client.post(f"/v1/jobs/{job['id']}/cancel")
    t.join(30)
    beats = [b for b, _, _ in seen]
    assert all(b2 > b1 for b1, b2 in zip(beats, beats[1:], strict=False))  # beats every 0.1 s (settings)
    assert all((e - b).total_seconds() == pytest.approx(2.0, abs=1e-6) for b, e, _ in seen)  # lease_s
    progress = [p for _, _, p in seen]
    assert progress == sorted(progress) and progress[-1] > progress[0]


def test_expired_lease_is_claimed_again_and_the_old_holder_cannot_finish(
    client, session_factory, settings, rng
):
    map_id, tmap = _map(client, rng, 20)
    job = _post_job(client, {"kind": "transform_map", "map_id": map_id})
    with session_factory() as s:
        first = queue.claim_next(s, "worker-a", lease_s=0.2)
        assert first[0] == job["id"] and queue.claim_next(s, "worker-b", lease_s=0.2) is None
    time.sleep(0.3)  # worker-a "died": no heartbeat
    with session_factory() as s:
        second = queue.claim_next(s, "worker-b", lease_s=30)
        assert second[0] == job["id"] and second[1] != first[1]
        assert s.get(Job, job["id"]).attempts == 2

    def write(session):
        row = map_service.add_map(session, tmap, origin="job", job_id=job["id"], role="late")
        return {"maps": {"late": row.id}}

    with session_factory() as s:
        assert queue.finish_succeeded(s, job["id"], first[1], write) is None
        assert queue.heartbeat(s, job["id"], first[1], 30, 0.5, "zombie") is None
    assert _count(session_factory, Map, role="late") == 0
    with session_factory() as s:
        assert queue.finish_succeeded(s, job["id"], second[1], write) == "succeeded"
    final = client.get(f"/v1/jobs/{job['id']}").json()
    assert final["status"] == "succeeded" and _count(session_factory, Map, role="late") == 1


def test_lease_expiring_on_the_last_attempt_fails_the_job(client, session_factory, rng):
    map_id, _ = _map(client, rng, 20)
    job = _post_job(client, {"kind": "transform_map", "map_id": map_id})
    for attempt in range(3):
        with session_factory() as s:
            assert queue.claim_next(s, f"w{attempt}", lease_s=0.05)[0] == job["id"]
        time.sleep(0.1)
    with session_factory() as s:
        assert queue.claim_next(s, "w-last", lease_s=0.05) is None
    final = client.get(f"/v1/jobs/{job['id']}").json()
    assert final["status"] == "failed" and final["attempts"] == 3 and "lease expired" in final["error"]


def test_concurrent_workers_claim_each_job_once(client, session_factory, rng):
    map_id, _ = _map(client, rng, 10)
    ids = [_post_job(client, {"kind": "transform_map", "map_id": map_id})["id"] for _ in range(24)]
    claimed: list[int] = []
    lock = threading.Lock()

    def claimer(name):
        while True:
            with session_factory() as s:
                got = queue.claim_next(s, name, lease_s=60)
            if got is None:
                return
            with lock:
                claimed.append(got[0])

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert sorted(claimed) == ids


def _faulty_kinds(fail_in: str):
    base = REGISTRY["transform_map"]

    def handler(session_factory, job, report_progress, is_cancelled):
        write = base.handler(session_factory, job, report_progress, is_cancelled)
        if fail_in == "handler":
            raise RuntimeError("engine exploded")

        def failing_write(session):
            write(session)  # stages a real map row...
            raise OSError("disk full")  # ...then the transaction must roll it back

        return failing_write

    return {"transform_map": JobKind("transform_map", base.request_model, base.prepare, handler)}


@pytest.mark.parametrize("fail_in", ["handler", "writer"])
def test_failures_are_retried_then_fail_with_the_last_error_and_store_nothing(
    client, session_factory, settings, rng, fail_in
):
    map_id, _ = _map(client, rng, 20)
    job = _post_job(client, {"kind": "transform_map", "map_id": map_id})
    faulty = Worker(session_factory, settings, "faulty", registry=_faulty_kinds(fail_in))
    for _ in range(settings.max_attempts):
        assert faulty.run_once() == job["id"]
    assert faulty.run_once() is None
    final = client.get(f"/v1/jobs/{job['id']}").json()
    assert final["status"] == "failed" and final["attempts"] == 3
    assert ("engine exploded" if fail_in == "handler" else "disk full") in final["error"]
    assert _count(session_factory, Map) == 1  # only the uploaded source map


def test_stopping_worker_hands_the_job_back(client, worker, session_factory, site_id, rng):
    walk_id, _ = _walk(client, site_id, rng, 3000)
    job = _post_job(client, {"kind": "footslam", "walk_id": walk_id, "params": {"n_particles": 300}})
    t = _run_in_thread(worker)
    _wait(lambda: client.get(f"/v1/jobs/{job['id']}").json()["progress"] > 0.01)
    assert client.delete(f"/v1/walks/{walk_id}").status_code == 409  # in use
    worker.stop.set()
    t.join(30)
    back = client.get(f"/v1/jobs/{job['id']}").json()
    assert back["status"] == "queued" and back["attempts"] == 0 and back["result"] is None


def test_a_cancel_the_worker_has_not_seen_yet_still_wins(client, session_factory, settings, site_id, rng):
    """The cancel flag reaches a handler with the heartbeat; one that comes after the handler's last
    look (here: heartbeats 60 s apart, so it never looks) is honoured when the results are stored:
    the job ends cancelled, with no maps and no artifacts."""
    walk_id, _ = _walk(client, site_id, rng, 600)
    job = _post_job(client, {"kind": "footslam", "walk_id": walk_id, "params": {"n_particles": 100}})
    slow = settings.model_copy(update={"heartbeat_s": 60.0, "lease_s": 120.0})
    t = _run_in_thread(Worker(session_factory, slow, "deaf"))
    _wait(lambda: client.get(f"/v1/jobs/{job['id']}").json()["status"] == "running")
    r = client.post(f"/v1/jobs/{job['id']}/cancel")
    assert r.status_code == 200 and r.json()["cancel_requested"] is True
    t.join(120)
    assert not t.is_alive()
    final = client.get(f"/v1/jobs/{job['id']}").json()
    assert final["status"] == "cancelled" and final["result"] is None and final["finished_at"] is not None
    assert _count(session_factory, Map) == 0 and _count(session_factory, JobArtifact) == 0
    assert client.get(f"/v1/jobs/{job['id']}/path").status_code == 409


@pytest.mark.parametrize("ending", ["retry", "hand back"])
def test_a_requested_cancel_is_not_lost_by_a_retry_or_a_hand_back(client, session_factory, rng, ending):
    """A job flagged for cancel whose attempt then errors (retry) or whose worker stops (hand back)
    ends cancelled; queued again it could never be claimed (claims skip flagged jobs) nor cancelled."""
    map_id, _ = _map(client, rng, 20)
    job = _post_job(client, {"kind": "transform_map", "map_id": map_id})
    with session_factory() as s:
        claim = queue.claim_next(s, "w", lease_s=30)
    assert client.post(f"/v1/jobs/{job['id']}/cancel").json()["status"] == "running"
    with session_factory() as s:
        if ending == "retry":
            assert queue.finish_failed(s, *claim, "a transient error", retry=True) == "cancelled"
        else:
            assert queue.release(s, *claim) is True
    final = client.get(f"/v1/jobs/{job['id']}").json()
    assert final["status"] == "cancelled" and final["finished_at"] is not None
    with session_factory() as s:
        assert queue.claim_next(s, "w2", lease_s=30) is None


def test_started_at_is_the_first_claims_time(client, session_factory, rng):
    """A job claimed again after its lease expired keeps the time it first started."""
    map_id, _ = _map(client, rng, 20)
    job = _post_job(client, {"kind": "transform_map", "map_id": map_id})
    with session_factory() as s:
        queue.claim_next(s, "worker-a", lease_s=0.05)
        first = s.get(Job, job["id"]).started_at
    time.sleep(0.2)
    with session_factory() as s:
        assert queue.claim_next(s, "worker-b", lease_s=30)[0] == job["id"]
        row = s.get(Job, job["id"], populate_existing=True)
        assert row.attempts == 2 and row.worker_id == "worker-b" and row.heartbeat_at > first
    shown = dt.datetime.fromisoformat(client.get(f"/v1/jobs/{job['id']}").json()["started_at"])
    assert shown == first
