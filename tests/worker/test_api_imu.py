"""Raw IMU walk uploads (issue 6): POST /v1/walks with format=imu stores a pending walk, the imu_to_walk
job runs ZUPT and stores the steps; checked against the engine's process_recording run directly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.db.models import Job, Walk
from app.engine import walk_files
from app.engine.imu import imu_io, zupt
from app.engine.sim import imu_signal


def _imu_csv(rng, n_strides=6, accel_scale=1.0, gyro_scale=1.0) -> str:
    sim = imu_signal.simulate_walk_imu(rng, n_strides)
    cols = np.column_stack((sim.t_s, sim.accel_mps2 * accel_scale, sim.gyro_radps * gyro_scale))
    rows = "\n".join(",".join(repr(float(v)) for v in row) for row in cols)
    return "time,a1,a2,a3,w1,w2,w3\n" + rows + "\n"


FORM = {"format": "imu", "time_col": "time", "accel_cols": "a1,a2,a3", "gyro_cols": "w1,w2,w3"}


def _upload(client, site_id, csv, **form):
    data = {"site_id": site_id, **FORM, **form}
    return client.post("/v1/walks", data=data, files={"file": ("rec.csv", csv)})


def test_imu_upload_becomes_the_walk_process_recording_makes(client, worker, site_id, rng):
    csv = _imu_csv(rng, accel_scale=1 / imu_io.STANDARD_GRAVITY_MPS2, gyro_scale=180 / np.pi)
    r = _upload(client, site_id, csv, accel_units="g", gyro_units="deg/s")
    assert r.status_code == 201, r.text
    walk = r.json()
    assert walk["status"] == "pending" and walk["n_steps"] == 0 and walk["job_id"] is not None
    assert client.get(f"/v1/walks/{walk['id']}/steps").status_code == 409
    r = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk["id"]})
    assert r.status_code == 409 and "being converted" in r.json()["detail"]

    assert worker.run_once() == walk["job_id"]
    job = client.get(f"/v1/jobs/{walk['job_id']}").json()
    assert job["status"] == "succeeded" and job["kind"] == "imu_to_walk"

    recording = imu_io.parse_imu_csv(
        csv, time_col="time", accel_cols="a1,a2,a3", gyro_cols="w1,w2,w3", accel_units="g", gyro_units="deg/s"
    )
    steps, _ = zupt.process_recording(recording)
    expect = zupt.steps_to_walk(steps)
    got = client.get(f"/v1/walks/{walk['id']}").json()
    assert got["status"] == "ready" and got["n_steps"] == len(steps) == 6
    assert got["length_m"] == pytest.approx(
        float(np.hypot(steps.d_m[:, 0], steps.d_m[:, 1]).sum()), rel=1e-12
    )
    body = client.get(f"/v1/walks/{walk['id']}/steps").json()
    np.testing.assert_array_equal([s["dx_m"] for s in body["steps"]], steps.d_m[:, 0])
    np.testing.assert_array_equal([s["dy_m"] for s in body["steps"]], steps.d_m[:, 1])
    np.testing.assert_array_equal([s["t_s"] for s in body["steps"]], steps.t_s)
    assert walk_files.parse_walk(zupt.walk_csv(steps)).equals(expect)

    r = client.post(
        "/v1/jobs", json={"kind": "footslam", "walk_id": walk["id"], "params": {"n_particles": 20}}
    )
    assert r.status_code == 202, r.text


def test_walk_whose_conversion_failed_refuses_footslam(client, worker, site_id, rng):
    # a foot that never holds still: no static interval to initialise from
    t_s = np.arange(400) / 200.0
    acc = np.column_stack([np.sin(40 * t_s) * 3, np.cos(37 * t_s) * 3, 9.8 + np.sin(50 * t_s) * 4])
    gyr = np.column_stack([np.sin(30 * t_s) * 4, np.cos(20 * t_s) * 4, np.sin(10 * t_s)])
    rows = "\n".join(",".join(repr(float(v)) for v in row) for row in np.column_stack((t_s, acc, gyr)))
    r = _upload(client, site_id, "time,a1,a2,a3,w1,w2,w3\n" + rows + "\n")
    assert r.status_code == 201, r.text
    walk = r.json()
    assert worker.run_once() == walk["job_id"]
    job = client.get(f"/v1/jobs/{walk['job_id']}").json()
    assert job["status"] == "failed" and "no usable walk" in job["error"]
    assert client.get(f"/v1/walks/{walk['id']}").json()["status"] == "failed"
    r = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk["id"]})
    assert r.status_code == 409 and "failed" in r.json()["detail"]


def _nan_row(csv: str) -> str:
    lines = csv.split("\n")
    lines[5] = lines[5].split(",", 1)[0] + ",nan," + lines[5].split(",", 2)[2]
    return "\n".join(lines)


@pytest.mark.parametrize(
    "mutate, form, field, words",
    [
        (_nan_row, {}, "file", "line 6: column 'a1' is not finite"),
        (lambda c: c.replace("w3", "w4", 1), {}, "file", "line 1: missing column(s) w3"),
        (lambda c: "\n".join(c.split("\n")[:10]) + "\n", {}, "file", "too few samples"),
        (lambda c: c, {"accel_units": "furlongs"}, "accel_units", ""),
        (lambda c: c, {"accel_units": "g"}, "accel_units", "check the accelerometer unit"),
        (lambda c: c, {"gyro_cols": "w1,w2"}, "gyro_cols", ""),
    ],
)
def test_malformed_recordings_are_422_and_store_nothing(
    client, site_id, rng, session_factory, mutate, form, field, words
):
    r = _upload(client, site_id, mutate(_imu_csv(rng, n_strides=2)), **form)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    problem = r.json()
    assert problem["errors"][0]["field"].endswith(field), problem
    assert words in problem["detail"]
    if words.startswith("line "):
        assert problem["errors"][0]["line"] == int(words.split()[1].rstrip(":"))
    with session_factory() as s:
        assert s.query(Walk).count() == 0
    assert client.get("/v1/jobs").json()["total"] == 0


def test_a_cancelled_conversion_stops_in_the_parse_and_stores_no_steps(client, session_factory, site_id, rng):
    """The imu_to_walk handler asks ``is_cancelled`` while it parses: asked to stop, it stops there
    (the engine's Cancelled, which the worker counts as interrupted) without ZUPT and without a
    writer; the walk stays without steps."""
    from app.engine.cancel import Cancelled
    from app.jobs import imu_to_walk
    from app.jobs.base import JobSnapshot

    walk = _upload(client, site_id, _imu_csv(rng, n_strides=12)).json()
    with session_factory() as s:
        job = s.get(Job, walk["job_id"])
        snap = JobSnapshot(job.id, job.kind, job.site_id, job.inputs, job.params, 1)
    looks = []
    with pytest.raises(Cancelled):
        imu_to_walk.handler(session_factory, snap, lambda *_: None, lambda: looks.append(1) or True)
    assert len(looks) == 1  # the first look, in the parse, stopped it
    assert client.get(f"/v1/walks/{walk['id']}").json()["n_steps"] == 0
    assert client.get(f"/v1/walks/{walk['id']}/steps").status_code == 409


def test_imu_params_and_rate_reach_the_job_and_bad_ones_are_422(client, worker, site_id, rng):
    """Every ZUPT constant travels in imu_params (stored as the job's params and used by it); a file
    without a time column converts with rate_hz; a bad field is a 422 naming imu_params.<field>."""
    sim = imu_signal.simulate_walk_imu(rng, 6)
    cols = np.column_stack((sim.accel_mps2, sim.gyro_radps))
    no_time = "a1,a2,a3,w1,w2,w3\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in cols) + "\n"
    params = {"window_s": 0.03, "sigma_accel_mps2": 0.02, "threshold": 3e4, "zupt_sigma_mps": 0.02}
    r = _upload(client, site_id, no_time, time_col="t_s", rate_hz="200", imu_params=json.dumps(params))
    assert r.status_code == 201, r.text
    walk = r.json()
    assert worker.run_once() == walk["job_id"]
    job = client.get(f"/v1/jobs/{walk['job_id']}").json()
    assert job["status"] == "succeeded" and job["params"] == params
    assert job["result"]["flagged_strides"] == {"redetected": 0, "split": 0, "long": 0}
    rec = imu_io.recording_from_arrays(np.arange(len(cols)) / 200.0, cols[:, :3], cols[:, 3:])
    steps, _ = zupt.process_recording(rec, zupt.ZuptParams.from_dict(params))
    body = client.get(f"/v1/walks/{walk['id']}/steps").json()
    np.testing.assert_array_equal([s["dx_m"] for s in body["steps"]], steps.d_m[:, 0])
    np.testing.assert_array_equal([s["heading_sigma_rad"] for s in body["steps"]], steps.heading_sigma_rad)
    default_steps, _ = zupt.process_recording(rec)
    assert not np.array_equal(default_steps.d_m, steps.d_m)  # the parameters were used

    for bad, field in (
        ({"window_s": 0}, "imu_params.window_s"),
        ({"no_such": 1}, "imu_params.no_such"),
        ("[1, 2", "imu_params"),
    ):
        text = bad if isinstance(bad, str) else json.dumps(bad)
        r = _upload(client, site_id, no_time, rate_hz="200", imu_params=text)
        assert r.status_code == 422, r.text
        assert field in r.text
    r = _upload(client, site_id, no_time)  # no time column and no rate: says what to give
    assert r.status_code == 422 and "rate_hz" in r.json()["detail"]
    assert client.get("/v1/walks", params={"site_id": site_id}).json()["total"] == 1
