"""The footslam job's artefacts for the job page: the ESS series and one map per requested snapshot
(paper Fig. 11), checked against the engine run directly with the same seed."""

from __future__ import annotations

import numpy as np
from sqlalchemy import select

from app.db.models import Map
from app.engine import transition_map as tm
from app.engine.footslam import FootSlam, FootSlamParams
from app.engine.walk_files import parse_walk
from app.services.artifacts import artifact_data
from tests.helpers import random_walk_steps, steps_csv

PARAMS = {
    "n_particles": 40,
    "entropy_stride_steps": 5,
    "snapshot_steps": [0, 20, 45],
    "ess_threshold_frac": 0.98,
}


def _run_job(client, worker, site_id, rng, params, n_steps=60):
    csv = steps_csv(random_walk_steps(rng, n_steps))
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)})
    assert r.status_code == 201, r.text
    job = client.post(
        "/v1/jobs", json={"kind": "footslam", "walk_id": r.json()["id"], "params": params, "seed": 3}
    )
    assert job.status_code == 202, job.text
    assert worker.run_once() == job.json()["id"]
    done = client.get(f"/v1/jobs/{job.json()['id']}").json()
    assert done["status"] == "succeeded", done
    direct = FootSlam(parse_walk(csv), FootSlamParams.from_dict(params), 3)
    for _ in direct:
        pass
    return done, direct.result()


def test_ess_artifact_and_snapshot_maps_match_the_engine(client, worker, site_id, rng, session_factory):
    done, expect = _run_job(client, worker, site_id, rng, PARAMS)
    with session_factory() as s:
        ess = artifact_data(s, done["id"], "ess")
        rows = s.scalars(select(Map).where(Map.job_id == done["id"]).order_by(Map.id)).all()
        snap_rows = {r.role: (r.id, r.name) for r in rows if r.role.startswith("snapshot-")}

    assert ess["step"] == list(range(1, 61)) and ess["n_particles"] == 40
    np.testing.assert_array_equal(ess["ess"], expect.ess)
    assert ess["resample_steps"] == expect.resample_steps.tolist()
    assert ess["ess"][-1] == done["result"]["final_ess"]
    assert len(ess["resample_steps"]) == done["result"]["resamples"] > 0
    # independent check of the series: ESS lies in [1, N] and the filter resampled exactly after the
    # steps whose ESS fell below ess_threshold_frac * N
    values = np.asarray(ess["ess"])
    assert np.all((values >= 1.0 - 1e-9) & (values <= 40 + 1e-9))
    below = (np.flatnonzero(values < 0.98 * 40) + 1).tolist()
    assert ess["resample_steps"] == below

    assert sorted(snap_rows) == ["snapshot-0", "snapshot-20", "snapshot-45"]
    for k in (0, 20, 45):
        map_id, name = snap_rows[f"snapshot-{k}"]
        assert name.endswith(f"(snapshot at step {k})")
        got = tm.loads(client.get(f"/v1/maps/{map_id}/file").content)
        want = expect.snapshots[k]
        assert np.array_equal(got.qr, want.qr)
        np.testing.assert_allclose(got.counts, want.counts, rtol=1e-12)
    # the snapshot at step 0 holds no transitions; the last grows to the accumulated map's hexagons
    assert expect.snapshots[0].n_hexes <= expect.snapshots[20].n_hexes <= expect.snapshots[45].n_hexes

    page = client.get(f"/jobs/{done['id']}").text
    assert 'id="plot-ess"' in page and "No snapshots were recorded" not in page
    for k in (0, 20, 45):
        assert f"step k = {k}:" in page


def test_no_snapshot_maps_unless_requested(client, worker, site_id, rng, session_factory):
    params = {"n_particles": 20, "entropy_stride_steps": 10}
    done, expect = _run_job(client, worker, site_id, rng, params, n_steps=30)
    with session_factory() as s:
        roles = sorted(s.scalars(select(Map.role).where(Map.job_id == done["id"])).all())
        ess = artifact_data(s, done["id"], "ess")
    assert roles == ["accumulated", "best"]
    assert ess["step"] == list(range(1, 31)) and ess["n_particles"] == 20
    np.testing.assert_array_equal(ess["ess"], expect.ess)
