"""The align and turbo_feetslam job kinds through the API and a real worker, checked against the
engine functions called directly with the same inputs."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from app.engine import alignment, entropy, turbo
from app.engine import transition_map as tm
from app.engine.sim import simulate_office
from app.engine.transition_map import TransitionMap
from app.engine.walk_files import parse_walk, walk_to_csv
from app.worker import Worker
from tests import speed
from tests.helpers import random_walk_steps, upload_walks


def _upload_map(client, tmap, site_id) -> int:
    r = client.post(
        "/v1/maps",
        params={"site_id": site_id},
        content=tm.dumps(tmap),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


@pytest.mark.parametrize("sub_cells", [1, 2])
def test_align_job_finds_the_engines_transform_and_stores_the_aligned_map(
    client, worker, site_id, rng, sub_cells
):
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, 300), axis=0)])
    q = TransitionMap.from_path(xy)
    p = q.transformed(-0.5, -1.3, 0.9)  # Q seen from another frame
    pid, qid = _upload_map(client, p, site_id), _upload_map(client, q, site_id)
    params = {"rotation_step_deg": 5.0, "max_shift_m": 4.0, "sub_cells": sub_cells}
    r = client.post(
        "/v1/jobs", json={"kind": "align", "map_id": pid, "reference_map_id": qid, "params": params}
    )
    assert r.status_code == 202, r.text
    worker.run_once()
    job = client.get(f"/v1/jobs/{r.json()['id']}").json()
    assert job["status"] == "succeeded", job
    direct = alignment.align_maps(p, q, rotation_step_deg=5.0, max_shift_m=4.0, sub_cells=sub_cells)
    res = job["result"]
    assert res["transform"]["rotation_rad"] == direct.rotation_rad
    assert (res["transform"]["tx_m"], res["transform"]["ty_m"]) == (direct.tx_m, direct.ty_m)
    assert res["score"] == direct.score and res["metric"] == "relative_map_entropy"
    aligned = tm.loads(client.get(f"/v1/maps/{res['maps']['aligned']}/file").content)
    assert aligned.equals(alignment.apply_alignment(p, direct))
    # the found transform fits Q better than leaving P where it is (eq. 35/37)
    assert res["score"] < float(entropy.relative_map_entropy(p, q))


@pytest.mark.exclusive  # a 2 s budget: alone on the machine under pytest-xdist
def test_cancelling_a_long_align_job_ends_it_within_2_s(client, worker, site_id, rng):
    """3,600 rotations (0.1 deg) of a 600-step map: a search of a minute or more, cancelled while it
    runs, ends cancelled within 2 s of the request (heartbeat 0.1 s here), storing nothing."""
    budget_s = 2.0 * speed.slowdown()  # the quiet machine's 2 s (tests/speed.py), measured before the job
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, 600), axis=0)])
    q = TransitionMap.from_path(xy)
    pid, qid = _upload_map(client, q.transformed(-0.5, -1.3, 0.9), site_id), _upload_map(client, q, site_id)
    body = {"kind": "align", "map_id": pid, "reference_map_id": qid}
    r = client.post("/v1/jobs", json={**body, "params": {"rotation_step_deg": 0.1, "max_shift_m": 10.0}})
    job_id = r.json()["id"]
    t = threading.Thread(target=worker.run_once, daemon=True)
    t.start()
    for _ in range(3000):
        if client.get(f"/v1/jobs/{job_id}").json()["message"].startswith("searching rotations"):
            break
        time.sleep(0.01)
    time.sleep(1.0)  # well inside the search
    t0 = time.monotonic()
    assert client.post(f"/v1/jobs/{job_id}/cancel").json()["cancel_requested"] is True
    while client.get(f"/v1/jobs/{job_id}").json()["status"] == "running" and time.monotonic() - t0 < 60:
        time.sleep(0.02)
    elapsed_s = time.monotonic() - t0
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "cancelled" and job["result"] is None
    assert elapsed_s < budget_s, (elapsed_s, budget_s)
    t.join(10)
    assert client.get("/v1/maps", params={"job_id": job_id}).json()["total"] == 0


def test_align_rejects_bad_params_and_other_radii(client, site_id, rng):
    xy = np.cumsum(random_walk_steps(rng, 40), axis=0)
    a = _upload_map(client, TransitionMap.from_path(xy), site_id)
    b = _upload_map(client, TransitionMap.from_path(xy, hex_radius_m=1.0), site_id)
    r = client.post("/v1/jobs", json={"kind": "align", "map_id": a, "reference_map_id": b})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "reference_map_id"
    r = client.post(
        "/v1/jobs", json={"kind": "align", "map_id": a, "reference_map_id": a, "params": {"metric": "vibes"}}
    )
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "params.metric"


@pytest.mark.slow  # a whole Turbo FeetSLAM run: scripts/test.sh runs it, plain pytest not
def test_turbo_feetslam_job_matches_run_turbo(client, session_factory, settings, site_id):
    sim = simulate_office(120, seed=4, n_walkers=2)
    ids = upload_walks(client, site_id, [w.walk for w in sim.walkers])
    params = {
        "rounds": 1,
        "final_runs_per_walk": 1,  # one child per walk and round (repeats: test_worker_turbo_fanout.py)
        "max_alternatives": 0,  # ... and no round-1 alternatives (with the walk-and-round run seeds, seed 9
        # gives one)
        "processes": 1,
        "rotation_step_deg": 15.0,
        "max_shift_m": 20.0,
        "footslam": {"n_particles": 30},
    }
    r = client.post("/v1/jobs", json={"kind": "turbo_feetslam", "walk_ids": ids, "params": params, "seed": 9})
    assert r.status_code == 202, r.text
    parent = r.json()["id"]
    worker = Worker(session_factory, settings, "one-step-at-a-time")
    assert worker.run_once() == parent  # round 0 fanned out: the parent waits, holding no worker
    waiting = client.get(f"/v1/jobs/{parent}").json()
    assert waiting["status"] == "waiting" and waiting["attempts"] == 0 and waiting["result"] is None
    children = client.get("/v1/jobs", params={"parent_id": parent}).json()["items"]
    assert [c["kind"] for c in children] == ["turbo_footslam_run"] * 2
    assert [c["inputs"]["walk_id"] for c in children] == ids and {c["status"] for c in children} == {"queued"}
    ran = [worker.run_once() for _ in range(6)]
    # round 0 (2 runs), the merge step, round 1 (2 runs), the final step, then nothing
    assert ran == [children[0]["id"], children[1]["id"], parent, parent + 3, parent + 4, parent]
    assert worker.run_once() is None
    job = client.get(f"/v1/jobs/{parent}").json()
    assert job["status"] == "succeeded", job
    walks = [parse_walk(walk_to_csv(w.walk)) for w in sim.walkers]
    direct = turbo.run_turbo(walks, turbo.TurboParams.from_dict(params), 9)
    res = job["result"]
    merged = tm.loads(client.get(f"/v1/maps/{res['maps']['merged']}/file").content)
    assert merged.equals(direct.merged_map)
    assert [f["map_entropy"] for f in res["rounds"]] == [f.map_entropy_bits for f in direct.rounds]
    assert res["transforms"][str(ids[1])] == direct.walks[1].transform.as_dict()
    assert set(res["maps"]["walks"]) == {str(i) for i in ids}


def test_turbo_walks_must_exist_and_share_a_site(client, site_id, rng):
    other = client.post("/v1/sites", json={"name": "other"}).json()["id"]
    ids = []
    for s in (site_id, other):
        csv = "dx_m,dy_m\n0.5,0.1\n0.5,0.2\n"
        ids.append(client.post("/v1/walks", data={"site_id": s}, files={"file": ("w.csv", csv)}).json()["id"])
    r = client.post("/v1/jobs", json={"kind": "turbo_feetslam", "walk_ids": ids})
    assert r.status_code == 422 and "different sites" in r.json()["detail"]
    r = client.post("/v1/jobs", json={"kind": "turbo_feetslam", "walk_ids": [ids[0], 999]})
    assert r.status_code == 404 and r.json()["errors"][0]["field"] == "walk_ids"
    r = client.post(
        "/v1/jobs", json={"kind": "turbo_feetslam", "walk_ids": [ids[0]], "params": {"rounds": -1}}
    )
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "params.rounds"
