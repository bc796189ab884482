"""The exported OpenAPI document: it must be current, and fuzzing the API from it finds no 5xx."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error

from app.cli import main as cli_main
from app.cli.openapi import DEFAULT_PATH, render
from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap
from tests.helpers import random_walk_steps, steps_csv

#: Examples per operation and mode; FEETSLAM_FUZZ_EXAMPLES=200 FEETSLAM_FUZZ_RANDOM=1: deeper, random run.
EXAMPLES = int(os.environ.get("FEETSLAM_FUZZ_EXAMPLES", "15"))
DERANDOMIZE = not os.environ.get("FEETSLAM_FUZZ_RANDOM")


def test_openapi_json_is_current():
    assert DEFAULT_PATH.read_text(encoding="utf-8") == render(), (
        "openapi/openapi.json is stale: run `feetslam openapi`"
    )


def test_openapi_check_command_detects_a_stale_file(tmp_path: Path, capsys):
    target = tmp_path / "openapi.json"
    assert cli_main(["openapi", "--output", str(target)]) == 0
    assert cli_main(["openapi", "--output", str(target), "--check"]) == 0
    doc = json.loads(target.read_text())
    doc["paths"].pop("/healthz")
    target.write_text(json.dumps(doc))
    assert cli_main(["openapi", "--output", str(target), "--check"]) == 1
    assert "stale" in capsys.readouterr().out


def test_operation_ids_are_explicit_and_errors_are_problems():
    doc = json.loads(DEFAULT_PATH.read_text())
    ops = [op for item in doc["paths"].values() for op in item.values()]
    ids = [op["operationId"] for op in ops]
    assert len(ids) == len(set(ids)) and all("_" not in i for i in ids)  # camelCase, not generated
    for op in ops:
        for code, resp in op["responses"].items():
            if code[0] in "45":
                assert list(resp["content"]) == ["application/problem+json"], (op["operationId"], code)


@pytest.fixture
def seeded_app(app, client, rng):
    """The app with a site, a walk, two maps and a job, so that fuzzed ids sometimes exist."""
    site = client.post("/v1/sites", json={"name": "fuzz"}).json()["id"]
    client.post(
        "/v1/walks", data={"site_id": site}, files={"file": ("w.csv", steps_csv(random_walk_steps(rng, 20)))}
    )
    for n in (30, 40):
        xy = np.cumsum(random_walk_steps(rng, n), axis=0)
        client.post(
            "/v1/maps",
            content=tm.dumps(TransitionMap.from_path(xy)),
            headers={"content-type": "application/json"},
        )
    job = client.post("/v1/jobs", json={"kind": "transform_map", "map_id": 1})
    assert job.status_code == 202, job.text
    # cancelled: a queued job with no worker running makes /healthz answer 503 (test_worker_liveness)
    assert client.post(f"/v1/jobs/{job.json()['id']}/cancel").status_code == 200
    return app


@pytest.mark.slow  # fuzzing every operation (12 s a mode and database): scripts/test.sh runs it
@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
def test_fuzzing_from_the_exported_document_finds_no_server_error(seeded_app, admin_key, mode):
    """Every operation of openapi/openapi.json, with valid and invalid generated requests, answers < 500
    (as a global admin, so that the requests get past the key check)."""
    schema = schemathesis.openapi.from_path(str(DEFAULT_PATH))
    schema.app = seeded_app
    operations = [result.ok() for result in schema.get_all_operations()]
    auth = {"Authorization": f"Bearer {admin_key}"}
    assert len(operations) >= 18
    fuzzed = 0
    for operation in operations:

        @given(case=operation.as_strategy(generation_mode=mode))
        @settings(
            max_examples=EXAMPLES,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            database=None,
            derandomize=DERANDOMIZE,
        )
        def fuzz(case):
            case.call_and_validate(headers=auth, checks=[not_a_server_error])

        try:
            fuzz()
        except Unsatisfiable:  # nothing to make invalid (e.g. /healthz has no inputs)
            assert mode is GenerationMode.NEGATIVE, operation.label
            continue
        fuzzed += 1
    assert fuzzed >= (len(operations) if mode is GenerationMode.POSITIVE else 12)


def test_docs_pages_load_their_assets_from_this_server_without_a_key(anonymous):
    import re

    for page in ("/docs", "/redoc"):
        r = anonymous.get(page)
        assert r.status_code == 200
        urls = re.findall(r'(?:src|href)="([^"]+)"', r.text)
        assert urls and all(u.startswith("/docs-assets/") for u in urls), urls
        for url in urls:
            asset = anonymous.get(url)
            assert asset.status_code == 200 and len(asset.content) > 1000, url
