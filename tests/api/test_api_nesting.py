"""Any nesting depth of JSON, in a body or an uploaded file, answers 422 problem+json (json.loads alone
raises RecursionError near 1,000 levels: a 500 and a reset connection), and nothing is stored."""

from __future__ import annotations

import json

import pytest

from app.engine import jsondoc

DEPTHS = [33, 990, 5_000, 200_000]


def _deep(depth: int) -> str:
    return "[" * depth + "]" * depth


def _problem(r, field_hint: str = "") -> dict:
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert "levels" in body["detail"] and field_hint in body["detail"]
    return body


def test_json_depth_counts_brackets_outside_strings_only():
    assert jsondoc.json_depth('{"a": [1, [2, "[[[\\"[" ]], {"b": {}}]}') == 3
    assert jsondoc.json_depth(b"[]") == 1 and jsondoc.json_depth("17") == 0
    for depth in (1, 32, 300):
        text = _deep(depth)
        assert jsondoc.json_depth(text) == depth == _recursive_depth(json.loads(text))
    with pytest.raises(jsondoc.JsonTooDeepError):
        jsondoc.loads(_deep(33))
    assert jsondoc.loads(_deep(32)) is not None


def _recursive_depth(value) -> int:
    if isinstance(value, list):
        return 1 + max((_recursive_depth(v) for v in value), default=0)
    if isinstance(value, dict):
        return 1 + max((_recursive_depth(v) for v in value.values()), default=0)
    return 0


@pytest.mark.parametrize("depth", DEPTHS)
def test_deep_map_body_file_walk_and_job_params_answer_422(client, site_id, depth):
    deep = _deep(depth)
    hexes = '{"format":"feetslam-hexmap","version":1,"hex_radius_m":0.5,"alpha":0.8,"hexes":' + deep + "}"
    r = client.post(
        f"/v1/maps?site_id={site_id}", content=hexes, headers={"content-type": "application/json"}
    )
    _problem(r)
    _problem(client.post("/v1/maps", data={"site_id": site_id}, files={"file": ("m.json", hexes)}))
    _problem(
        client.post(
            "/v1/walks", data={"site_id": site_id}, files={"file": ("w.json", '{"steps":' + deep + "}")}
        )
    )
    job = '{"kind":"footslam","walk_id":1,"params":{"alpha":' + deep + "}}"
    _problem(client.post("/v1/jobs", content=job, headers={"content-type": "application/json"}))
    _problem(
        client.post(
            "/v1/sites", content='{"name":' + deep + "}", headers={"content-type": "application/json"}
        )
    )
    assert client.get("/v1/maps").json()["total"] == 0
    assert client.get("/v1/walks").json()["total"] == 0
    assert client.get("/v1/jobs").json()["total"] == 0
    assert client.get("/healthz").status_code == 200  # the connection and the server are fine
