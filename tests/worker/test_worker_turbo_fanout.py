"""Turbo FeetSLAM rounds fanned out as child jobs: the parent waits without a worker and is claimed again
only once every child has finished; a failed child fails the parent; cancelling the parent cancels its
children; several workers at once give the result of run_turbo for the same seed, each child's result
written once."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from sqlalchemy import func, select

from app.db.models import Job, JobArtifact
from app.engine import entropy, turbo
from app.engine import transition_map as tm
from app.engine.sim import simulate_office
from app.engine.turbo import rounds
from app.engine.walk_files import parse_walk, walk_to_csv
from app.jobs import REGISTRY
from app.jobs.base import JobKind
from app.jobs.turbo_feetslam import state_doc, state_of
from app.services import queue
from app.worker import Worker
from tests.helpers import make_key

PARAMS = {
    "rounds": 1,
    "final_runs_per_walk": 2,
    "rotation_step_deg": 15.0,
    "max_shift_m": 20.0,
    "footslam": {"n_particles": 30},
}


def _walks(n: int, n_steps: int = 100, seed: int = 4):
    return [w.walk for w in simulate_office(n_steps, seed=seed, n_walkers=n).walkers]


@pytest.mark.parametrize(
    ("n_rounds", "tolerance_bits", "n_walks"),
    [(0, 1e-3, 3), pytest.param(2, 1e-3, 3, marks=pytest.mark.slow), (3, 10.0, 2), (1, 1e-3, 1)],
)
def test_run_turbo_runs_every_round_unless_the_entropy_settles(n_rounds, tolerance_bits, n_walks):
    """Every round runs, except after a round whose merged map's entropy changed by less than the
    tolerance (10 bits, the bound: it stops after round 1); one walk: no alignment, no prior."""
    walks = _walks(n_walks)
    params = turbo.TurboParams.from_dict(
        {**PARAMS, "rounds": n_rounds, "tolerance_bits": tolerance_bits, "processes": 1}
    )
    res = turbo.run_turbo(walks, params, 9)
    assert len(res.rounds) == (2 if tolerance_bits > 1 else n_rounds + 1)


def test_run_seeds_are_run_turbos():
    # walk i's round r: SeedSequence(seed).spawn(i + 1)[i].spawn(r + 1)[r], whatever the number of walks
    # and rounds (a walk left out of the merge does not change the others' runs)
    seeds = [np.random.SeedSequence(5).spawn(i + 1)[i].spawn(r + 1)[r] for r in range(3) for i in range(4)]
    got = [rounds.run_seed(5, 4, 2, r, i) for r in range(3) for i in range(4)]
    assert got == [int(s.generate_state(1)[0]) for s in seeds]
    assert rounds.run_seed(5, 4, 2, 1, 2) == rounds.run_seed(5, 9, 5, 1, 2) != rounds.run_seed(5, 4, 2, 2, 1)


def test_the_parents_record_round_trips_through_json():
    import json

    walks = _walks(3)
    params = turbo.TurboParams.from_dict({**PARAMS, "processes": 1})
    runs = rounds.round_runs(3, params, 2, None)
    results = [rounds.run(walks[x.index], x, params) for x in runs]
    state, _ = rounds.merge(params, None, results)
    back = state_of(json.loads(json.dumps(state_doc(state))))
    assert back.merged.equals(state.merged) and back.transforms == state.transforms
    # the best round's outcomes (the result if later rounds end less certain) and who was left out
    assert back.best_round == state.best_round == 0 and back.not_merged == state.not_merged
    assert back.alternative_heading_sigma_deg == state.alternative_heading_sigma_deg
    assert len(back.best_outcomes) == 3 and back.best_frame == state.best_frame
    for a, b in zip(state.best_outcomes, back.best_outcomes, strict=True):
        assert a.map.equals(b.map) and np.array_equal(a.best_path, b.best_path)
        assert (a.transform, a.native, a.log_evidence_nats) == (b.transform, b.native, b.log_evidence_nats)
    assert back.frame == state.frame and back.alternatives == state.alternatives
    assert (back.round, back.reference, back.finished) == (state.round, state.reference, state.finished)
    assert [(f.map_entropy_bits, f.merge_order, f.transforms) for f in back.figures] == [
        (f.map_entropy_bits, f.merge_order, f.transforms) for f in state.figures
    ]
    assert [(f.working_map_entropy_bits, f.working_step_entropy_rate_bits) for f in back.figures] == [
        (f.working_map_entropy_bits, f.working_step_entropy_rate_bits) for f in state.figures
    ]
    assert back.walk_map_entropy_bits == state.walk_map_entropy_bits and len(back.walk_map_entropy_bits) == 3
    assert back.walk_map_entropy_bits[0] == float(entropy.map_entropy(results[0].map))


def _post_turbo(client, site_id, n_walks=3, params=None, seed=9) -> tuple[int, list[int], list[str]]:
    csvs = [walk_to_csv(w) for w in _walks(n_walks)]
    ids = []
    for i, csv in enumerate(csvs):
        r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": (f"w{i}.csv", csv)})
        ids.append(r.json()["id"])
    body = {"kind": "turbo_feetslam", "walk_ids": ids, "params": params or PARAMS, "seed": seed}
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    return r.json()["id"], ids, csvs


def _claim(session_factory, name="probe"):
    with session_factory() as s:
        return queue.claim_next(s, name, lease_s=30)


def test_a_waiting_parent_is_claimed_only_when_every_child_has_finished(
    client, session_factory, settings, site_id
):
    parent, walk_ids, _ = _post_turbo(client, site_id)
    one = Worker(session_factory, settings, "one")
    assert one.run_once() == parent
    children = client.get("/v1/jobs", params={"parent_id": parent}).json()["items"]
    assert [c["status"] for c in children] == ["queued"] * 3
    assert client.delete(f"/v1/walks/{walk_ids[0]}").status_code == 409  # the waiting job reads it
    first = _claim(session_factory)  # a child, never the parent while its children are open
    assert first[0] == children[0]["id"]
    assert one.run_once() == children[1]["id"] and one.run_once() == children[2]["id"]
    assert one.run_once() is None  # the first child still runs (claimed above): the parent waits
    waiting = client.get(f"/v1/jobs/{parent}").json()
    assert waiting["status"] == "waiting" and 0 < waiting["progress"] < 1
    with session_factory() as s:  # the claimed child's worker gives it back, as on shutdown
        queue.release(s, *first)
    assert one.run_once() == children[0]["id"]
    progress = client.get(f"/v1/jobs/{parent}").json()["progress"]
    assert progress == pytest.approx(3 / 7)  # 3 of the 2 * 3 runs (+1 for storing) done
    assert one.run_once() == parent  # all three finished: the merge step, round 1 fanned out
    assert client.get(f"/v1/jobs/{parent}").json()["status"] == "waiting"
    kids = client.get("/v1/jobs", params={"parent_id": parent, "limit": 100}).json()
    r1 = [k["inputs"] for k in kids["items"] if k["inputs"]["round"] == 1]
    # round 1, the last: final_runs_per_walk runs per walk (own seeds), the same per round-0 alternative
    own = [x for x in r1 if x["candidate"] == 0]
    assert sorted((x["walk_index"], x["repeat"]) for x in own) == [(i, k) for i in range(3) for k in range(2)]
    assert len({x["seed"] for x in own}) == 6
    assert kids["total"] == 3 + len(r1) and all(x["spread_start"] for x in r1)


def test_a_child_that_keeps_failing_fails_the_parent(client, session_factory, settings, site_id):
    parent, _, _ = _post_turbo(client, site_id)
    base = REGISTRY["turbo_footslam_run"]

    def exploding(session_factory, job, report_progress, is_cancelled):
        if job.inputs["walk_index"] == 1:
            raise RuntimeError("out of particles")
        return base.handler(session_factory, job, report_progress, is_cancelled)

    registry = dict(REGISTRY, turbo_footslam_run=JobKind(base.name, None, None, exploding))
    worker = Worker(session_factory, settings, "faulty", registry=registry)
    while worker.run_once() is not None:
        pass
    final = client.get(f"/v1/jobs/{parent}").json()
    assert final["status"] == "failed" and "out of particles" in final["error"]
    assert "round 0" in final["error"] and final["result"] is None
    children = client.get("/v1/jobs", params={"parent_id": parent}).json()["items"]
    assert [c["status"] for c in children] == ["succeeded", "failed", "succeeded"]
    assert children[1]["attempts"] == settings.max_attempts


def test_cancelling_a_waiting_parent_cancels_its_children(client, session_factory, settings, site_id):
    parent, _, _ = _post_turbo(client, site_id)
    worker = Worker(session_factory, settings, "w")
    worker.run_once()
    running = _claim(session_factory)
    r = client.post(f"/v1/jobs/{parent}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    children = client.get("/v1/jobs", params={"parent_id": parent}).json()["items"]
    assert [c["status"] for c in children] == ["running", "cancelled", "cancelled"]
    assert children[0]["cancel_requested"] is True
    with session_factory() as s:
        assert queue.heartbeat(s, *running, 30, 0.5, "x") is True  # its worker is told to stop
        assert queue.finish_cancelled(s, *running)
    assert worker.run_once() is None
    assert client.post(f"/v1/jobs/{parent}/cancel").status_code == 409


@pytest.mark.slow  # a whole Turbo FeetSLAM run (15-35 s): scripts/test.sh runs it, plain pytest not
def test_three_workers_at_once_give_run_turbos_result_with_each_result_written_once(
    client, session_factory, settings, site_id, anonymous
):
    parent, walk_ids, csvs = _post_turbo(client, site_id, params={**PARAMS, "rounds": 2}, seed=3)
    workers = [Worker(session_factory, settings, f"pool-{k}") for k in range(3)]
    threads = [threading.Thread(target=w.run_forever, daemon=True) for w in workers]
    for t in threads:
        t.start()
    try:
        for _ in range(2400):  # at most 240 s
            if client.get(f"/v1/jobs/{parent}").json()["status"] not in ("queued", "running", "waiting"):
                break
            threading.Event().wait(0.1)
    finally:
        for w in workers:
            w.stop.set()
        for t in threads:
            t.join(60)
    job = client.get(f"/v1/jobs/{parent}").json()
    assert job["status"] == "succeeded", job
    children = client.get("/v1/jobs", params={"parent_id": parent, "limit": 100}).json()["items"]
    alternative_runs = [c for c in children if c["inputs"]["candidate"] > 0]  # round-0 alternatives
    assert {c["inputs"]["round"] for c in alternative_runs} <= {1}
    # 3 walks: one run each in rounds 0 and 1, final_runs_per_walk (2) each in round 2, the last
    assert len(children) == 3 + 3 + 3 * 2 + len(alternative_runs)
    assert {c["status"] for c in children} == {"succeeded"}
    assert {c["site_id"] for c in children} == {site_id}
    with session_factory() as s:
        counts = dict(
            s.execute(
                select(JobArtifact.job_id, func.count())
                .where(JobArtifact.name == "run")
                .group_by(JobArtifact.job_id)
            ).all()
        )
        assert s.scalar(select(func.count()).select_from(JobArtifact).where(JobArtifact.name == "prior")) == 0
        assert {j.worker_id for j in s.scalars(select(Job).where(Job.parent_id == parent))} <= {
            f"pool-{k}" for k in range(3)
        }
    assert counts == {c["id"]: 1 for c in children}
    direct = turbo.run_turbo(
        [parse_walk(c) for c in csvs], turbo.TurboParams.from_dict({**PARAMS, "rounds": 2, "processes": 1}), 3
    )
    merged = tm.loads(client.get(f"/v1/maps/{job['result']['maps']['merged']}/file").content)
    assert merged.equals(direct.merged_map)
    assert [r["map_entropy"] for r in job["result"]["rounds"]] == [f.map_entropy_bits for f in direct.rounds]
    assert job["result"]["transforms"] == {
        str(w): o.transform.as_dict() for w, o in zip(walk_ids, direct.walks, strict=True)
    }
    # the job and its children stay with their site
    other = client.post("/v1/sites", json={"name": "elsewhere"}).json()["id"]
    outsider = {"Authorization": f"Bearer {make_key(session_factory, other, 'admin')}"}
    assert anonymous.get(f"/v1/jobs/{parent}", headers=outsider).status_code == 404
    assert anonymous.get(f"/v1/jobs/{children[0]['id']}", headers=outsider).status_code == 404
    assert anonymous.get("/v1/jobs", params={"parent_id": parent}, headers=outsider).json()["total"] == 0


def _run_steps(worker, n: int) -> list[int | None]:
    return [worker.run_once() for _ in range(n)]


@pytest.mark.slow  # a whole Turbo FeetSLAM run: scripts/test.sh runs it, plain pytest not
def test_a_turbo_job_cancelled_in_round_1_keeps_round_0(client, session_factory, settings, site_id):
    """Cancelled while round 1's runs wait (the page's "child jobs .., 0/6 done"): the job keeps round
    0 as it was merged: its map (the one run_turbo gives with no further round: the runs' seeds do not
    depend on the number of rounds), its figures and transforms in ``result``, its paths; the job page
    shows the round and links every child job."""
    parent, walk_ids, csvs = _post_turbo(client, site_id)
    worker = Worker(session_factory, settings, "w")
    assert _run_steps(worker, 5) == [parent, parent + 1, parent + 2, parent + 3, parent]  # round 0, merged
    waiting = client.get(f"/v1/jobs/{parent}").json()
    assert waiting["status"] == "waiting" and [r["round"] for r in waiting["result"]["rounds"]] == [0]
    r = client.post(f"/v1/jobs/{parent}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert worker.run_once() is None  # round 1's runs were cancelled with it

    job = client.get(f"/v1/jobs/{parent}").json()
    assert job["status"] == "cancelled"
    res = job["result"]
    direct = turbo.run_turbo(
        [parse_walk(c) for c in csvs], turbo.TurboParams.from_dict({**PARAMS, "rounds": 0, "processes": 1}), 9
    )
    (round0,) = res["rounds"]
    assert round0["round"] == 0 and round0["map_id"] == res["maps"]["merged"]
    assert round0["map_entropy"] == direct.rounds[0].map_entropy_bits
    assert round0["step_entropy_rate"] == direct.rounds[0].step_entropy_rate_bits
    assert round0["merge_order_walk_ids"] == [walk_ids[i] for i in direct.rounds[0].merge_order]
    assert res["transforms"] == {
        str(w): o.transform.as_dict() for w, o in zip(walk_ids, direct.walks, strict=True)
    }
    merged = tm.loads(client.get(f"/v1/maps/{round0['map_id']}/file").content)
    assert merged.equals(direct.merged_map)
    meta = client.get(f"/v1/maps/{round0['map_id']}").json()
    assert (meta["job_id"], meta["role"], meta["origin"]) == (parent, "round-0", "job")
    with session_factory() as s:
        paths = s.scalar(
            select(JobArtifact.data).where(JobArtifact.job_id == parent, JobArtifact.name == "paths")
        )
    for wid, o in zip(walk_ids, direct.walks, strict=True):
        np.testing.assert_array_equal(paths[str(wid)]["x_m"], o.path_common()[:, 0])
    # the same paths over the API (GET /v1/jobs/{id}/paths), every pose of every walk
    got = client.get(f"/v1/jobs/{parent}/paths").json()
    assert got["job_id"] == parent and set(got["paths"]) == {str(w) for w in walk_ids}
    for wid, o in zip(walk_ids, direct.walks, strict=True):
        p = got["paths"][str(wid)]
        np.testing.assert_array_equal(
            np.column_stack((p["x_m"], p["y_m"], p["heading_rad"])), o.path_common()
        )
    assert client.get("/v1/jobs/999999/paths").status_code == 404

    children = client.get("/v1/jobs", params={"parent_id": parent, "limit": 100}).json()["items"]
    assert [c["status"] for c in children[:3]] == ["succeeded"] * 3
    assert {c["status"] for c in children[3:]} == {"cancelled"} and len(children) > 3
    page = client.get(f"/jobs/{parent}").text
    assert "cancelled after round 0" in page and f'href="/maps/{round0["map_id"]}' in page
    assert all(f'href="/jobs/{c["id"]}"' in page for c in children)
    results = client.get(f"/jobs/{parent}/results").text
    assert "Rounds" in results and "walk " in results


def test_a_turbo_jobs_started_at_is_its_first_claim(client, session_factory, settings, site_id):
    """Claimed again after each round's runs, the parent keeps the time it first started."""
    parent, _, _ = _post_turbo(client, site_id, n_walks=1, params={**PARAMS, "final_runs_per_walk": 1})
    worker = Worker(session_factory, settings, "w")
    assert worker.run_once() == parent
    started = client.get(f"/v1/jobs/{parent}").json()["started_at"]
    assert started is not None
    assert _run_steps(worker, 4) == [parent + 1, parent, parent + 2, parent]
    job = client.get(f"/v1/jobs/{parent}").json()
    assert job["status"] == "succeeded" and job["started_at"] == started
    assert job["finished_at"] > started
    rounds_ = job["result"]["rounds"]  # each round names its merged map; the last one is the result's
    assert [r["round"] for r in rounds_] == [0, 1] and rounds_[-1]["map_id"] == job["result"]["maps"][
        "merged"
    ]
    assert client.get(f"/v1/maps/{rounds_[0]['map_id']}").json()["role"] == "round-0"


def test_a_turbo_jobs_figures_are_its_stored_maps_and_each_walks_own(
    client, session_factory, settings, site_id
):
    """Issue 20 items 2-3. Each round's map entropy and step entropy rate in the result are those of the
    map stored for that round (the last one's: the merged map, as the job page's map box shows them);
    per walk the result has its round-0 map's entropy (its child run's map), the last round's log
    evidence (its kept child run's), its transform and merged; the job page shows them per walk."""
    import html
    import re

    from app.services.artifacts import artifact_data

    params = {**PARAMS, "final_runs_per_walk": 1, "realign_rotation_deg": 0.0, "realign_shift_m": 0.0}
    parent, walk_ids, _ = _post_turbo(client, site_id, n_walks=2, params=params, seed=3)
    worker = Worker(session_factory, settings, "w")
    while worker.run_once() is not None:
        pass
    job = client.get(f"/v1/jobs/{parent}").json()
    assert job["status"] == "succeeded", job
    res = job["result"]
    assert [r["round"] for r in res["rounds"]] == [0, 1]
    # the result is the round of lowest merged map entropy, stored as the merged map; every round's
    # own map is stored under its round
    rr = res["result_round"]
    assert res["rounds"][rr]["map_entropy"] == min(r["map_entropy"] for r in res["rounds"])
    assert res["result_reason"].startswith(f"round {rr}")
    merged_h = client.get(f"/v1/maps/{res['maps']['merged']}/entropy").json()["map_entropy"]
    assert res["rounds"][rr]["map_entropy"] == pytest.approx(merged_h, abs=1e-9)
    assert client.get(f"/v1/maps/{res['rounds'][-1]['map_id']}").json()["role"] == (
        "merged" if rr == 1 else "round-1"
    )
    for row in res["rounds"]:
        stored = client.get(f"/v1/maps/{row['map_id']}/entropy").json()
        assert row["map_entropy"] == pytest.approx(stored["map_entropy"], abs=1e-9)
        assert row["step_entropy_rate"] == pytest.approx(stored["step_entropy_rate"], abs=1e-9)
        tmap = tm.loads(client.get(f"/v1/maps/{row['map_id']}/file").content)
        assert row["map_entropy"] == pytest.approx(float(entropy.map_entropy(tmap)), abs=1e-9)
    last = res["rounds"][-1]
    assert abs(last["working_map_entropy_bits"] - last["map_entropy"]) > 1e-3  # another map, named apart

    children = client.get("/v1/jobs", params={"parent_id": parent, "limit": 100}).json()["items"]
    with session_factory() as s:
        run = {c["id"]: artifact_data(s, c["id"], "run") for c in children}
    assert [w["walk_id"] for w in res["walks"]] == walk_ids
    page = client.get(f"/jobs/{parent}").text
    for w in res["walks"]:
        mine = [c for c in children if c["inputs"]["walk_id"] == w["walk_id"]]
        (own,) = [run[c["id"]] for c in mine if c["inputs"]["round"] == 0]
        h0 = float(entropy.map_entropy(tm.from_json_dict(own["map"])))
        assert w["round0_map_entropy_bits"] == pytest.approx(h0, abs=1e-12)
        # one repeat per candidate: the likeliest candidate's run is the likeliest run
        kept = max(run[c["id"]]["log_evidence_nats"] for c in mine if c["inputs"]["round"] == rr)
        assert w["last_round_log_evidence_nats"] == pytest.approx(kept, abs=1e-9)
        t = res["transforms"][str(w["walk_id"])]
        assert (w["rotation_rad"], w["tx_m"], w["ty_m"]) == (t["rotation_rad"], t["tx_m"], t["ty_m"])
        assert w["merged"] is True and w["not_merged_reason"] is None
        assert f'data-value="{w["round0_map_entropy_bits"]!r}"' in page
        assert f"<td>{w['last_round_log_evidence_nats']:.3f}</td><td>yes</td>" in page
    merged_id = res["maps"]["merged"]
    box = re.search(rf'<span class="entropy" id="map-entropy-{merged_id}" data-value="([^"]+)"', page)
    assert box and float(box.group(1)) == pytest.approx(res["rounds"][rr]["map_entropy"], abs=1e-9)
    assert f'data-value="{last["map_entropy"]!r}"' in page  # the Rounds table's last row
    note = "of the round's merged map as stored"
    assert note in page
    assert f'id="result-round" data-round="{rr}"><b>Result:</b> {html.escape(res["result_reason"])}' in page
    # a result stored before the working-frame figures: its rows are the working frame's, no such note
    from app.web import views

    old = [{k: v for k, v in r.items() if not k.startswith("working_")} for r in res["rounds"]]
    assert note not in views.rounds_section(old, "bits")
