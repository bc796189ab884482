"""DELETE of maps, jobs and sites, on SQLite and PostgreSQL: an admin key of the row's site (or a global
admin) deletes, a reader or contributor gets 403, another site's admin 404 exactly as for a missing
id; what depends on the row is refused (409, nothing changed) or removed with it, nothing half-deleted
remains, and finished jobs keep naming what they read."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import func, select

from app.db.models import ApiKey, Job, JobArtifact, Map, Site, Walk
from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap
from tests.helpers import make_key, random_walk_steps, steps_csv

SMALL = {"n_particles": 30, "entropy_stride_steps": 10}
TABLES = (Site, Walk, Map, Job, JobArtifact, ApiKey)


def _auth(key: str) -> dict:
    return {"Authorization": f"Bearer {key}"}


def _counts(session_factory) -> dict[str, int]:
    with session_factory() as s:
        return {m.__tablename__: int(s.scalar(select(func.count()).select_from(m))) for m in TABLES}


def _site(client, name: str) -> int:
    r = client.post("/v1/sites", json={"name": name})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _walk(client, site_id: int, rng, n_steps: int = 60) -> int:
    csv = steps_csv(random_walk_steps(rng, n_steps))
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _map(client, site_id: int, rng, n_steps: int = 80) -> int:
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, n_steps), axis=0)])
    r = client.post(
        "/v1/maps",
        params={"site_id": site_id},
        content=tm.dumps(TransitionMap.from_path(xy)),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _job(client, body: dict) -> int:
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    return r.json()["id"]


@pytest.fixture
def keys(session_factory, client):
    """Keys of every role of site A, and an admin key of site B."""
    a, b = _site(client, "site A"), _site(client, "site B")
    out = {role: make_key(session_factory, a, role) for role in ("reader", "contributor", "admin")}
    return a, b, out, make_key(session_factory, b, "admin")


def _roles_refused(anonymous, path: str, keys, absent: str) -> None:
    """Reader and contributor of the row's site: 403; another site's admin: 404, the same answer as
    for the missing ``absent`` path asked by the row's own admin."""
    _, _, own, other_admin = keys
    for role in ("reader", "contributor"):
        r = anonymous.delete(path, headers=_auth(own[role]))
        assert r.status_code == 403 and r.json()["title"] == "Forbidden", (role, r.text)
    r = anonymous.delete(path, headers=_auth(other_admin))
    missing = anonymous.delete(absent, headers=_auth(own["admin"]))
    assert r.status_code == missing.status_code == 404
    words, missing_words = r.json()["detail"].split(), missing.json()["detail"].split()
    assert words[0] == missing_words[0] and words[2:] == missing_words[2:] == ["does", "not", "exist"]
    assert r.headers["content-type"].startswith("application/problem+json")


# -- maps -------------------------------------------------------------------------------------------------
def test_delete_map_by_role_and_its_cached_figures_go_too(client, anonymous, session_factory, keys, rng):
    a, _, own, _ = keys
    map_id = _map(client, a, rng)
    assert client.get(f"/v1/maps/{map_id}/entropy").status_code == 200  # cached by this process now
    assert client.get(f"/v1/maps/{map_id}/render.svg").status_code == 200
    before = _counts(session_factory)
    _roles_refused(anonymous, f"/v1/maps/{map_id}", keys, "/v1/maps/999999")
    assert _counts(session_factory) == before
    r = anonymous.delete(f"/v1/maps/{map_id}", headers=_auth(own["admin"]))
    assert r.status_code == 204 and r.content == b""
    for path in ("", "/file", "/entropy", "/render.svg", "/hex-entropies"):
        assert client.get(f"/v1/maps/{map_id}{path}").status_code == 404, path
    assert client.delete(f"/v1/maps/{map_id}").status_code == 404
    assert _counts(session_factory) == {**before, "maps": before["maps"] - 1}


def test_a_map_a_queued_job_reads_is_409_and_finished_jobs_keep_naming_it(
    client, worker, session_factory, keys, rng
):
    a, *_ = keys
    p, q = _map(client, a, rng), _map(client, a, rng)
    align = _job(
        client,
        {"kind": "align", "map_id": p, "reference_map_id": q, "params": {"rotation_step_deg": 30.0}},
    )
    before = _counts(session_factory)
    for victim in (p, q):
        r = client.delete(f"/v1/maps/{victim}")
        assert r.status_code == 409 and f"[{align}]" in r.json()["detail"]
    assert _counts(session_factory) == before
    worker.run_once()
    done = client.get(f"/v1/jobs/{align}").json()
    assert done["status"] == "succeeded"
    aligned = done["result"]["maps"]["aligned"]
    assert client.delete(f"/v1/maps/{q}").status_code == 204
    assert client.delete(f"/v1/maps/{aligned}").status_code == 204  # a job's output, deleted by itself
    after = client.get(f"/v1/jobs/{align}").json()
    assert after["inputs"]["reference_map_id"] == q and after["result"]["maps"]["aligned"] == aligned
    assert client.get(f"/v1/maps/{q}").status_code == 404
    page = client.get(f"/jobs/{align}")
    # the inputs as they were posted: the deleted map named, not linked; the other one linked
    assert page.status_code == 200 and f"reference_map_id {q} (deleted)" in page.text
    assert f'href="/maps/{q}"' not in page.text and f'href="/maps/{p}"' in page.text


# -- jobs -------------------------------------------------------------------------------------------------
def test_delete_job_removes_its_outputs_unless_another_job_reads_them(
    client, anonymous, worker, session_factory, keys, rng
):
    a, _, own, _ = keys
    walk = _walk(client, a, rng)
    fs = _job(client, {"kind": "footslam", "walk_id": walk, "params": SMALL, "seed": 3})
    worker.run_once()
    made = client.get(f"/v1/jobs/{fs}").json()["result"]["maps"]
    moved = _job(client, {"kind": "transform_map", "map_id": made["best"], "params": {"tx_m": 1.0}})
    r = client.delete(f"/v1/jobs/{moved}")
    assert r.status_code == 409 and "cancel it first" in r.json()["detail"]
    worker.run_once()
    moved_map = client.get(f"/v1/jobs/{moved}").json()["result"]["maps"]["transformed"]
    before = _counts(session_factory)
    with session_factory() as s:
        artifacts = s.scalar(select(func.count()).select_from(JobArtifact).where(JobArtifact.job_id == fs))
    assert artifacts == 3  # path, entropy series, ESS
    _roles_refused(anonymous, f"/v1/jobs/{fs}", keys, "/v1/jobs/999999")
    assert _counts(session_factory) == before

    assert anonymous.delete(f"/v1/jobs/{fs}", headers=_auth(own["admin"])).status_code == 204
    assert client.get(f"/v1/jobs/{fs}").status_code == 404
    assert client.get(f"/v1/jobs/{fs}/path").status_code == 404
    assert client.get(f"/v1/maps/{made['accumulated']}").status_code == 404  # read by nothing else
    kept = client.get(f"/v1/maps/{made['best']}").json()  # read by the transform_map job: kept
    assert kept["job_id"] is None and kept["origin"] == "job"
    with session_factory() as s:
        assert s.scalar(select(func.count()).select_from(JobArtifact).where(JobArtifact.job_id == fs)) == 0
    assert _counts(session_factory) == {
        **before,
        "jobs": before["jobs"] - 1,
        "maps": before["maps"] - 1,
        "job_artifacts": before["job_artifacts"] - artifacts,
    }
    assert client.get(f"/v1/jobs/{moved}").json()["inputs"]["map_id"] == made["best"]
    assert client.get(f"/v1/maps/{moved_map}").status_code == 200  # another job's output
    assert client.get(f"/v1/walks/{walk}").status_code == 200


def test_delete_a_turbo_job_removes_its_child_jobs_and_round_maps(client, worker, session_factory, keys):
    from app.engine.sim import simulate_office
    from app.engine.walk_files import walk_to_csv

    a, *_ = keys
    walk_ids = []
    for w in simulate_office(60, seed=4, n_walkers=2).walkers:
        r = client.post("/v1/walks", data={"site_id": a}, files={"file": ("w.csv", walk_to_csv(w.walk))})
        walk_ids.append(r.json()["id"])
    params = {
        "rounds": 1,
        "final_runs_per_walk": 1,
        "rotation_step_deg": 30.0,
        "footslam": {"n_particles": 20},
    }
    before = _counts(session_factory)
    parent = _job(client, {"kind": "turbo_feetslam", "walk_ids": walk_ids, "params": params})
    worker.run_once()
    job = client.get(f"/v1/jobs/{parent}").json()
    assert job["status"] == "succeeded", job
    children = client.get("/v1/jobs", params={"parent_id": parent}).json()["items"]
    assert len(children) >= 4
    r = client.delete(f"/v1/jobs/{children[0]['id']}")
    assert r.status_code == 409 and f"step of job {parent}" in r.json()["detail"]
    assert client.delete(f"/v1/jobs/{parent}").status_code == 204
    assert _counts(session_factory) == before  # every job, artifact and map of it is gone
    for c in children:
        assert client.get(f"/v1/jobs/{c['id']}").status_code == 404


def test_a_running_job_or_one_with_a_stopping_child_is_409(client, session_factory, keys, rng):
    from app.services import queue

    a, *_ = keys
    walk = _walk(client, a, rng)
    job = _job(client, {"kind": "footslam", "walk_id": walk, "params": SMALL})
    with session_factory() as s:
        claim = queue.claim_next(s, "w", lease_s=30)
    r = client.delete(f"/v1/jobs/{job}")
    assert r.status_code == 409 and "running" in r.json()["detail"]
    client.post(f"/v1/jobs/{job}/cancel")
    r = client.delete(f"/v1/jobs/{job}")
    assert r.status_code == 409 and "retry once it has stopped" in r.json()["detail"]
    with session_factory() as s:
        assert queue.finish_cancelled(s, *claim)
    assert client.delete(f"/v1/jobs/{job}").status_code == 204


# -- sites ------------------------------------------------------------------------------------------------
def test_delete_site_removes_everything_of_it_and_its_keys(
    client, anonymous, worker, session_factory, keys, rng
):
    a, b, own, other_admin = keys
    walk = _walk(client, a, rng)
    map_a = _map(client, a, rng)
    fs = _job(client, {"kind": "footslam", "walk_id": walk, "params": SMALL})
    worker.run_once()
    # site B: a walk, a map and a job that read site A's map (posted by a global key)
    walk_b, map_b = _walk(client, b, rng), _map(client, b, rng)
    reader_of_a = _job(
        client,
        {"kind": "align", "map_id": map_b, "reference_map_id": map_a, "params": {"rotation_step_deg": 45.0}},
    )
    before = _counts(session_factory)
    r = client.delete(f"/v1/sites/{a}")
    assert r.status_code == 409 and f"[{reader_of_a}]" in r.json()["detail"]  # B's queued job reads A's map
    assert _counts(session_factory) == before
    worker.run_once()
    assert client.get(f"/v1/jobs/{reader_of_a}").json()["status"] == "succeeded"
    queued = _job(client, {"kind": "footslam", "walk_id": walk, "params": SMALL})
    r = client.delete(f"/v1/sites/{a}")
    assert r.status_code == 409 and f"[{queued}]" in r.json()["detail"]  # A's own queued job
    client.post(f"/v1/jobs/{queued}/cancel")
    _roles_refused(anonymous, f"/v1/sites/{a}", keys, "/v1/sites/999999")

    assert anonymous.delete(f"/v1/sites/{a}", headers=_auth(own["admin"])).status_code == 204
    with session_factory() as s:
        for model in (Walk, Map, Job):
            assert s.scalar(select(func.count()).select_from(model).where(model.site_id == a)) == 0
        assert s.scalar(select(func.count()).select_from(ApiKey).where(ApiKey.site_id == a)) == 0
        assert s.scalar(select(func.count()).select_from(JobArtifact).where(JobArtifact.job_id == fs)) == 0
        assert s.get(Site, a) is None
    for key in own.values():  # its keys are gone with it
        assert anonymous.get("/v1/sites", headers=_auth(key)).status_code == 401
    assert client.get(f"/v1/maps/{map_a}").status_code == 404
    # site B is untouched; its finished job still names the map of A it read
    assert client.get(f"/v1/walks/{walk_b}").status_code == 200
    assert client.get(f"/v1/maps/{map_b}").status_code == 200
    assert client.get(f"/v1/jobs/{reader_of_a}").json()["inputs"]["reference_map_id"] == map_a
    aligned = client.get(f"/v1/jobs/{reader_of_a}").json()["result"]["maps"]["aligned"]
    assert client.get(f"/v1/maps/{aligned}").status_code == 200
    # a global admin deletes any site; B's admin key goes with B
    assert client.delete(f"/v1/sites/{b}").status_code == 204
    assert anonymous.get("/v1/sites", headers=_auth(other_admin)).status_code == 401
    empty = {"sites": 0, "walks": 0, "maps": 0, "jobs": 0, "job_artifacts": 0, "api_keys": 1}
    assert _counts(session_factory) == empty  # the global admin key remains


def test_a_round_map_of_a_waiting_turbo_job_is_409_until_the_job_has_ended(
    client, session_factory, settings, keys
):
    """A Turbo FeetSLAM job waiting for round 1 has stored round 0's merged map (its result names it):
    deleting that map is refused while the job is active, allowed once it is cancelled; the cancelled
    job's result still names it."""
    from app.engine.sim import simulate_office
    from app.engine.walk_files import walk_to_csv
    from app.worker import Worker

    a, *_ = keys
    walk_ids = []
    for w in simulate_office(60, seed=4, n_walkers=2).walkers:
        r = client.post("/v1/walks", data={"site_id": a}, files={"file": ("w.csv", walk_to_csv(w.walk))})
        walk_ids.append(r.json()["id"])
    params = {"rounds": 1, "rotation_step_deg": 30.0, "footslam": {"n_particles": 20}}
    parent = _job(client, {"kind": "turbo_feetslam", "walk_ids": walk_ids, "params": params})
    one = Worker(session_factory, settings, "one")
    assert [one.run_once() for _ in range(4)] == [parent, parent + 1, parent + 2, parent]
    job = client.get(f"/v1/jobs/{parent}").json()
    assert job["status"] == "waiting"
    round0 = job["result"]["rounds"][0]["map_id"]
    before = _counts(session_factory)
    r = client.delete(f"/v1/maps/{round0}")
    assert r.status_code == 409 and f"made by job {parent}, which is waiting" in r.json()["detail"]
    assert _counts(session_factory) == before
    assert client.post(f"/v1/jobs/{parent}/cancel").json()["status"] == "cancelled"
    assert client.delete(f"/v1/maps/{round0}").status_code == 204
    assert client.get(f"/v1/jobs/{parent}").json()["result"]["rounds"][0]["map_id"] == round0
    assert client.get(f"/v1/maps/{round0}").status_code == 404
