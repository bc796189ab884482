"""Job kind ``localize`` (issue 21 item 4) through the API and a real worker, on SQLite and PostgreSQL:
a walk of a simulated building (app/engine/sim, family "rooms") localised on a site map made of three
other walkers' true paths, uploaded in a site frame turned and shifted from the building's (the truth
is moved into it by the same transform). The localised path is compared with that truth; the site
map does not change (its versions, its current map, its contributions); the artifacts are served; bad
requests are 4xx.

Measured with the engine alone (n_particles 300, 300 steps, aligned start), mean / max error of the
localised path, evidence gain per step, end spread, mapped fraction:
site frame (0.6 rad, -20 m, 35 m), seed 0: 0.64 / 1.70 m, 0.21 nats, 0.38 m, 0.70 (this test);
seed 1: 0.29 / 0.98 m, 0.30, 0.12 m, 0.87; frame (2.0 rad, 5 m, -3 m), seeds 0, 1: 0.22 / 0.55 m and
0.27 / 0.71 m; the building's own frame, seeds 0, 1: 0.27 / 0.78 m and 0.20 / 0.53 m (gain 0.56).
The own FootSLAM path moved by the found transform: 1.2-2.2 m mean error."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine import hexgrid
from app.engine import transition_map as tm
from app.engine.sim.building_walks import simulate_building_walkers
from app.engine.transition_map import TransitionMap
from app.engine.turbo.model import Transform
from tests.helpers import steps_csv
from tests.worker.test_site_map import _map, _run_all, _upload

N_STEPS = 300
PARAMS = {"footslam": {"n_particles": 300}}


#: the site frame in the building's: the site map is uploaded in it, so the truth is moved by it too
SITE_FRAME = Transform(0.6, -20.0, 35.0)


@pytest.fixture(scope="module")
def building():
    """Walker 0 (localised, 300 steps), its true positions in the site frame, and the site map of
    walkers 1-3's true paths (600 steps each) in the site frame."""
    sims = simulate_building_walkers("rooms", 1, 600, 4)
    site = tm.sum_maps(
        [TransitionMap.from_path(SITE_FRAME.apply_points(s.truth.positions_m())) for s in sims[1:]]
    )
    return sims[0], SITE_FRAME.apply_points(sims[0].truth.positions_m()[: N_STEPS + 1]), site


def _post(client, body) -> dict:
    r = client.post("/v1/jobs", json={"kind": "localize", **body})
    assert r.status_code == 202, r.text
    return r.json()


def _site_state(client, site_id) -> tuple:
    versions = client.get(f"/v1/sites/{site_id}/map/versions").json()
    current = client.get(f"/v1/sites/{site_id}/map").json()
    contributions = client.get(f"/v1/sites/{site_id}/map/contributions").json()
    n_maps = client.get("/v1/maps", params={"site_id": site_id}).json()["total"]
    return versions["total"], current["version"], current["map_id"], contributions["total"], n_maps


def test_localize_a_walk_on_the_site_map_without_changing_it(client, worker, site_id, building):
    walker, truth, site = building
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", steps_csv(
        np.stack([walker.walk.dx_m[:N_STEPS], walker.walk.dy_m[:N_STEPS]], 1)))})  # fmt: skip
    assert r.status_code == 201, r.text
    walk_id = r.json()["id"]
    # no site map yet: 404 saying so (problem JSON)
    r = client.post("/v1/jobs", json={"kind": "localize", "walk_id": walk_id})
    assert r.status_code == 404 and "has no map yet" in r.json()["detail"], r.text
    _upload(client, site, site_id)
    _run_all(worker)
    before = _site_state(client, site_id)
    assert before[:2] == (1, 1)
    stored = _map(client, before[2])
    assert stored.equals(site)  # the first contribution's frame: the site frame

    # the start lies 66 m from the site frame's origin: a search within 90 m (the default, both maps'
    # extents, is 130 m and takes twice as long), from the alignment's best 3 candidates
    aligned = {**PARAMS, "max_shift_m": 90.0, "start_candidates": 3}
    job = _post(client, {"walk_id": walk_id, "params": aligned, "seed": 0})
    _run_all(worker)
    done = client.get(f"/v1/jobs/{job['id']}").json()
    assert done["status"] == "succeeded", done
    res = done["result"]
    # the site map is unchanged: no version, no contribution, no map made; the same current map
    assert _site_state(client, site_id) == before
    assert _map(client, before[2]).equals(site)
    assert client.get("/v1/maps", params={"job_id": job["id"]}).json()["total"] == 0

    loc = client.get(f"/v1/jobs/{job['id']}/localization").json()
    path = client.get(f"/v1/jobs/{job['id']}/path").json()
    assert loc["x_m"] == path["x_m"] and loc["y_m"] == path["y_m"] and len(loc["x_m"]) == N_STEPS + 1
    assert loc["site_map_version"] == res["site_map_version"] == 1 and loc["map_id"] == before[2]
    xy = np.stack([loc["x_m"], loc["y_m"]], 1)
    err = np.hypot(*(xy - truth).T)
    # the own FootSLAM path moved by the alignment's transform: what the start alignment alone gives
    own = Transform(**res["transform"]).apply_points(walker.walk.positions_m()[: N_STEPS + 1])
    assert res["transform"]["tx_m"] != pytest.approx(0.0)
    own_err = np.hypot(*(own - truth).T)
    print(f"localised mean {err.mean():.3f} max {err.max():.3f} m; aligned own path {own_err.mean():.3f}")
    assert res["start_from"] == "aligned" and res["frame"] == "site"
    assert err.mean() < 1.0 and err.max() < 2.5  # measured 0.64 and 1.70
    assert err.mean() < 0.8 * own_err.mean()  # measured 0.64 against 1.18
    # which poses lie in mapped hexagons, recomputed from the stored map
    q, r = hexgrid.point_to_hex(xy[:, 0], xy[:, 1], stored.hex_radius_m)
    mapped = stored.lookup(np.stack([q, r], 1)) >= 0
    assert loc["in_mapped_hex"] == mapped.tolist()
    assert res["mapped_step_frac"] == pytest.approx(float(mapped[1:].mean()))
    # confidence: the site map predicts the steps better than the walk's own map (measured 0.21
    # nats per step), the particles end within a hexagon (0.38 m), most poses are mapped (0.70)
    assert res["evidence_gain_per_step_nats"] == pytest.approx(
        res["log_evidence_per_step_nats"] - res["own_log_evidence_per_step_nats"]
    )
    assert res["evidence_gain_per_step_nats"] > 0.1
    assert res["end_spread_m"] < 0.8 and res["mapped_step_frac"] > 0.6
    chosen = res["start_candidates"][res["chosen_candidate"]]
    assert chosen["log_evidence_nats"] == max(c["log_evidence_nats"] for c in res["start_candidates"])


def test_localize_from_a_given_start_and_bad_requests(client, worker, site_id, building):
    walker, truth, site = building
    steps = np.stack([walker.walk.dx_m[:N_STEPS], walker.walk.dy_m[:N_STEPS]], 1)
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", steps_csv(steps))})
    walk_id = r.json()["id"]
    _upload(client, site, site_id)
    _run_all(worker)
    before = _site_state(client, site_id)
    (pose,) = SITE_FRAME.apply_poses(np.array([walker.start_pose]))
    start = {"x_m": pose[0], "y_m": pose[1], "heading_rad": pose[2]}
    params = {**PARAMS, "start_position_sigma_m": 0.5}
    job = _post(client, {"walk_id": walk_id, "params": params, "seed": 0, "start": start})
    _run_all(worker)
    done = client.get(f"/v1/jobs/{job['id']}").json()
    assert done["status"] == "succeeded", done
    res = done["result"]
    assert res["start_from"] == "given" and res["transform"] is None and len(res["start_candidates"]) == 1
    assert res["start"] == pytest.approx(start)
    loc = client.get(f"/v1/jobs/{job['id']}/localization").json()
    err = np.hypot(*(np.stack([loc["x_m"], loc["y_m"]], 1) - truth).T)
    print(f"given start: localised mean {err.mean():.3f} max {err.max():.3f} m")
    assert err.mean() < 1.0 and err.max() < 2.5  # measured 0.58 and 1.52 (start sigma 0.5 m)
    assert _site_state(client, site_id) == before
    page = client.get(f"/jobs/{job['id']}")  # the job page shows its result (generic view)
    assert page.status_code == 200 and "evidence_gain_per_step_nats" in page.text
    # bad requests: 4xx naming the problem, never 500
    for body, code, words in (
        ({"walk_id": 999}, 404, "walk 999 does not exist"),
        ({"walk_id": walk_id, "params": {"footslam": {"n_particles": 0}}}, 422, "footslam.n_particles"),
        ({"walk_id": walk_id, "params": {"start_candidates": 9}}, 422, "params.start_candidates"),
        ({"walk_id": walk_id, "params": {"footslam": {"hex_radius_m": 1.0}}}, 422, "hexagon radius"),
        ({"walk_id": walk_id, "start": {"x_m": 0, "y_m": 0}}, 422, "heading_rad"),
        ({"walk_id": walk_id, "params": {"footslam": {"n_particles": 200_000}}}, 422, "limit"),
    ):
        r = client.post("/v1/jobs", json={"kind": "localize", **body})
        assert r.status_code == code and words in r.text, (body, r.text)
    r = client.get(f"/v1/jobs/{job['id'] + 100}/localization")
    assert r.status_code == 404
