"""Typed job parameters: the engine's parameter classes document every job kind's parameters in the
OpenAPI document (defaults, bounds, units), bad or unknown ones answer 422 naming ``params.<field>``,
physical bounds refuse the jobs that once ran out of memory, and a job whose estimated memory or time
is over the service's limits is refused with the estimate (issue 15 item 3, issue 16 item 2)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from annotated_types import Ge, Gt, Le, Lt

from app.cli.openapi import DEFAULT_PATH
from app.engine import transition_map as tm
from app.engine.alignment_params import AlignParams, MapTransformParams
from app.engine.footslam import FootSlam, FootSlamParams
from app.engine.footslam import params as fs_params
from app.engine.imu.params import ZuptParams
from app.engine.localize import LocalizeParams
from app.engine.params import ParamsError, field_infos
from app.engine.sim import simulate_office
from app.engine.transition_map import TransitionMap
from app.engine.turbo import TurboParams
from app.jobs import REGISTRY
from tests.helpers import random_walk_steps, steps_csv

#: Each job kind's parameter class (imu_to_walk is internal: the upload sets no ZUPT parameters).
KIND_PARAMS = {
    "footslam": FootSlamParams,
    "turbo_feetslam": TurboParams,
    "align": AlignParams,
    "transform_map": MapTransformParams,
    "localize": LocalizeParams,
}
_BOUND_KEYS = {
    Ge: ("minimum", "ge"),
    Gt: ("exclusiveMinimum", "gt"),
    Le: ("maximum", "le"),
    Lt: ("exclusiveMaximum", "lt"),
}


def _jsonable(v):
    return [_jsonable(x) for x in v] if isinstance(v, tuple) else v


def _bounds(metadata) -> dict:
    out = {}
    for m in metadata:
        for kind, (key, attr) in _BOUND_KEYS.items():
            if isinstance(m, kind):
                out[key] = getattr(m, attr)
    return out


def _check_class(schemas: dict, cls: type) -> int:
    """Every field of ``cls`` in its component schema with its default and bounds; returns the
    number of bounds seen (nested classes included)."""
    schema = schemas[cls.__name__]
    assert schema["additionalProperties"] is False, cls
    props = schema["properties"]
    assert set(props) == {f.name for f in dataclasses.fields(cls)}, cls
    seen = 0
    for name, info in field_infos(cls).items():
        prop = props[name]
        if dataclasses.is_dataclass(info.annotation):
            assert prop["$ref"] == f"#/components/schemas/{info.annotation.__name__}"
            seen += _check_class(schemas, info.annotation)
            continue
        if info.default is None:  # FastAPI leaves null defaults out of the document: optional, and said so
            assert {"type": "null"} in prop["anyOf"] and "null" in prop["description"], (cls, name)
        else:
            assert prop["default"] == _jsonable(info.default), (cls, name)
        assert info.description and prop["description"] == info.description, (cls, name)
        where = prop["anyOf"][0] if "anyOf" in prop else prop
        for key, value in _bounds(info.metadata).items():
            assert where[key] == value, (cls, name, key)
            seen += 1
    return seen


def test_every_job_parameter_is_documented_with_default_bounds_and_unit():
    doc = json.loads(DEFAULT_PATH.read_text())
    schemas = doc["components"]["schemas"]
    for kind, cls in KIND_PARAMS.items():
        request = REGISTRY[kind].request_model.__name__
        assert schemas[request]["properties"]["params"]["$ref"] == f"#/components/schemas/{cls.__name__}"
        assert _check_class(schemas, cls) >= 2, kind
    fs = schemas["FootSlamParams"]["properties"]
    assert fs["hex_radius_m"]["minimum"] == 0.05 and fs["hex_radius_m"]["maximum"] == 10.0
    assert fs["crossing_reference_prob"]["exclusiveMinimum"] == 0.0
    assert fs["n_particles"]["maximum"] == fs_params.MAX_PARTICLES
    assert schemas["AlignParams"]["properties"]["rotation_step_deg"]["minimum"] == 0.1
    # the job bounds lie inside the map file's (a job's map can always be stored and read back)
    assert tm.HEX_RADIUS_RANGE_M[0] <= fs["hex_radius_m"]["minimum"] <= fs["hex_radius_m"]["maximum"]
    assert fs["hex_radius_m"]["maximum"] <= tm.HEX_RADIUS_RANGE_M[1]
    assert (fs["alpha"]["minimum"], fs["alpha"]["maximum"]) == tm.ALPHA_RANGE


def test_parameter_classes_keep_python_construction_and_numeric_types():
    p = FootSlamParams(n_particles=100, alpha=1, snapshot_steps=[9, 3, 9])
    assert p.n_particles == 100 and type(p.alpha) is float and p.snapshot_steps == (3, 9)
    assert FootSlamParams.from_dict(p.to_dict()) == p and p.to_dict()["snapshot_steps"] == [3, 9]
    assert dataclasses.replace(p, n_particles=5).n_particles == 5
    t = TurboParams(footslam={"n_particles": 30})
    assert t.footslam == FootSlamParams(n_particles=30) and type(t.tolerance_bits) is float
    assert TurboParams.from_dict(t.to_dict()) == t
    for bad in ({"n_particles": True}, {"n_particles": "100"}, {"n_particles": 2.0}, {"alpha": math.inf}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            FootSlamParams(**bad)
    with pytest.raises(ValueError):
        ZuptParams(window_s=0)
    with pytest.raises(ParamsError) as info:
        TurboParams.from_dict({"footslam": {"k0": 1}})
    assert info.value.field == "footslam.k0" and "unknown FootSLAM parameter 'k0'" in info.value.message


def _walk(client, site_id, rng, n_steps=60) -> int:
    csv = steps_csv(random_walk_steps(rng, n_steps))
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _map(client, site_id, rng, n_steps=60) -> int:
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, n_steps), axis=0)])
    r = client.post(
        "/v1/maps",
        params={"site_id": site_id},
        content=tm.dumps(TransitionMap.from_path(xy)),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _refused(client, body: dict, field: str) -> dict:
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    problem = r.json()
    assert problem["errors"][0]["field"] == field, problem
    assert client.get("/v1/jobs").json()["total"] == 0
    return problem


def test_the_found_cases_and_unknown_params_answer_422_naming_the_field(client, site_id, rng):
    walk, m = _walk(client, site_id, rng), _map(client, site_id, rng)
    # issue 16: 3.6 million rotations (the worker grew to 2.8 GB) and 28 TiB of crossing buffers
    align = {"kind": "align", "map_id": m, "reference_map_id": m}
    p = _refused(client, {**align, "params": {"rotation_step_deg": 1e-4}}, "params.rotation_step_deg")
    assert "greater than or equal to 0.1" in p["detail"] and "deg" in p["detail"]
    p = _refused(
        client, {"kind": "footslam", "walk_id": walk, "params": {"hex_radius_m": 1e-9}}, "params.hex_radius_m"
    )
    assert "greater than or equal to 0.05" in p["detail"] and "hexagon radius" in p["detail"]
    # an unknown parameter is named itself, with the known ones
    p = _refused(client, {"kind": "footslam", "walk_id": walk, "params": {"k0": 1}}, "params.k0")
    assert "unknown FootSLAM parameter 'k0'" in p["errors"][0]["message"] and "n_particles" in p["detail"]
    turbo = {"kind": "turbo_feetslam", "walk_ids": [walk]}
    p = _refused(client, {**turbo, "params": {"footslam": {"particles": 10}}}, "params.footslam.particles")
    assert "'particles'" in p["detail"]
    _refused(client, {**turbo, "params": {"footslam": {"n_particles": 0}}}, "params.footslam.n_particles")
    _refused(client, {**turbo, "params": {"rotation_step_deg": 0.01}}, "params.rotation_step_deg")
    _refused(client, {**align, "params": {"pivot_m": [0, 1e9]}}, "params.pivot_m.1")
    _refused(client, {"kind": "transform_map", "map_id": m, "params": {"rotation": 1}}, "params.rotation")
    r = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk, "params": [1]})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.footslam.params"


def test_stored_params_are_the_full_dict_of_the_class(client, site_id, rng):
    walk = _walk(client, site_id, rng)
    r = client.post(
        "/v1/jobs",
        json={
            "kind": "footslam",
            "walk_id": walk,
            "params": {"n_particles": 20, "alpha": 2, "snapshot_steps": [5, 1]},
        },
    )
    assert r.status_code == 202, r.text
    stored = r.json()["params"]
    expect = FootSlamParams(n_particles=20, alpha=2.0, snapshot_steps=(1, 5)).to_dict()
    assert stored == expect and stored["snapshot_steps"] == [1, 5] and isinstance(stored["alpha"], float)
    assert FootSlamParams.from_dict(stored).alpha == 2.0


@pytest.fixture
def limited_client(settings, session_factory, admin_key):
    """The API with small job limits: 64 MiB and 10 s."""
    from fastapi.testclient import TestClient

    from app.main import create_app

    small = settings.model_copy(update={"max_job_memory_bytes": 64 * 2**20, "max_job_seconds": 10.0})
    with TestClient(
        create_app(small, session_factory), headers={"Authorization": f"Bearer {admin_key}"}
    ) as c:
        yield c


def test_a_job_over_the_configured_limits_answers_422_with_the_estimate(limited_client, rng):
    client = limited_client
    site = client.post("/v1/sites", json={"name": "limits"}).json()["id"]
    walk = _walk(client, site, rng, n_steps=1000)
    ok = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk, "params": {"n_particles": 100}})
    assert ok.status_code == 202, ok.text
    big = FootSlamParams(n_particles=20_000)
    est = fs_params.estimate(big, 1000)
    assert est.memory_bytes > 64 * 2**20  # the estimate itself: 20 000 x (18 000 + 8 x 1 000) bytes + fixed
    r = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk, "params": {"n_particles": 20_000}})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "params"
    detail = r.json()["detail"]
    assert f"{est.memory_bytes / 2**20:,.0f} MiB" in detail and "64 MiB" in detail
    assert "FEETSLAM_MAX_JOB_MEMORY_BYTES" in detail and "fewer particles (n_particles)" in detail
    # time: 1 500 particles x 1 000 steps and a series point every step: (1000 + 4 x 1002) x 1500 / 0.5 M/s
    slow = {"n_particles": 1500, "entropy_stride_steps": 1}
    est = fs_params.estimate(FootSlamParams(**slow), 1000)
    assert est.seconds == pytest.approx((1000 + 4 * 1002) * 1500 / 0.5e6 + 2e-4 * 1000)
    r = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk, "params": slow})
    assert r.status_code == 422 and f"about {est.seconds:,.0f} s" in r.json()["detail"]
    assert "10 s (FEETSLAM_MAX_JOB_SECONDS)" in r.json()["detail"]
    # an alignment at a fine rotation step and a Turbo job of many runs
    m = _map(client, site, rng, 200)
    r = client.post(
        "/v1/jobs",
        json={
            "kind": "align",
            "map_id": m,
            "reference_map_id": m,
            "params": {"rotation_step_deg": 0.1, "max_shift_m": 200},
        },
    )
    assert r.status_code == 422 and "coarser rotation_step_deg" in r.json()["detail"]
    r = client.post(
        "/v1/jobs",
        json={"kind": "turbo_feetslam", "walk_ids": [walk], "params": {"footslam": {"n_particles": 20_000}}},
    )
    assert r.status_code == 422 and "footslam.n_particles" in r.json()["detail"]
    assert client.get("/v1/jobs").json()["total"] == 1


def test_footslam_memory_estimate_bounds_the_pools_of_a_run():
    """The estimate against the pools a run allocated (FootSlam.pool_stats) on an office walk: at least
    them and at most twice them."""
    walk = simulate_office(300, 2).walkers[0].walk
    params = FootSlamParams(n_particles=1500)
    fs = FootSlam(walk, params, seed=2)
    for _ in fs:
        pass
    pools = fs.pool_stats()["pool_bytes"]
    est = fs_params.estimate(params, walk.n_steps)
    assert pools < est.memory_bytes < 2 * pools, (pools, est.memory_bytes)
