"""Fuzzing (hypothesis) of the walk, map and IMU parsers and of the upload endpoints.

Inputs are valid files mutated at the byte level (insertions, deletions, replacements, spliced
tokens such as ``nan``, ``1e999``, NUL or a lone UTF-8 continuation byte) and map documents with
arbitrary JSON put in their fields. A parser either returns a value that keeps the format's limits
or raises its documented error (WalkFormatError, MapFormatError, ImuFormatError), nothing else. An
upload answers only a status its OpenAPI operation documents, as problem+json when it is an error,
and a rejected upload stores nothing (row counts before and after), an accepted one exactly what
was sent. Deterministic by default; FEETSLAM_FUZZ_EXAMPLES=2000 FEETSLAM_FUZZ_RANDOM=1: a deeper run.
"""

from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from sqlalchemy import func, select

from app.cli.openapi import DEFAULT_PATH
from app.db.models import Map, Walk
from app.engine import transition_map as tm
from app.engine import walk as walk_io
from app.engine import walk_files
from app.engine.imu import imu_io
from app.engine.transition_map import MapFormatError, TransitionMap
from tests.helpers import random_walk_steps, steps_csv

EXAMPLES = int(os.environ.get("FEETSLAM_FUZZ_EXAMPLES", "150"))
DERANDOMIZE = not os.environ.get("FEETSLAM_FUZZ_RANDOM")
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    derandomize=DERANDOMIZE,
    suppress_health_check=list(HealthCheck),
)
ENDPOINT_FUZZ = settings(FUZZ, max_examples=max(10, EXAMPLES // 3))

_rng = np.random.default_rng(8)
_steps = random_walk_steps(_rng, 12)
WALK_CSV = steps_csv(_steps).encode()
WALK_JSON = json.dumps(
    {
        "format": "feetslam-walk",
        "version": 1,
        "start": {"x_m": 1.0, "y_m": -2.0, "heading_rad": 0.3},
        "steps": [{"length_m": 0.7, "heading_rad": 0.1, "t_s": 0.5 * (i + 1)} for i in range(6)],
    }
).encode()
MAP_JSON = tm.dumps(TransitionMap.from_path(np.cumsum(_steps, axis=0))).encode()
IMU_CSV = (
    "t_s,ax,ay,az,gx,gy,gz\n" + "".join(f"{0.01 * i:.2f},0.1,-0.2,9.81,0.01,0.0,-0.02\n" for i in range(30))
).encode()
TOKENS = [
    b"nan",
    b"-inf",
    b"1e999",
    b"-0",
    b"",
    b",",
    b"\n",
    b"\x00",
    b"\x80",
    b"\xef\xbb\xbf",
    b'"',
    b"{",
    b"]",
]
TOKENS += [b"9" * 400, b"1e-400", b"true", b"null", b"\r\n", b"\t", b"-", b"0x10", b"\xe2\x80\xae"]


_NUMBER = re.compile(rb"-?\d+(\.\d+)?(e-?\d+)?")
_PLAUSIBLE = st.floats(-1.0, 1.0) | st.floats(0.0, 2.0)
_ANY_NUMBER = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-(10**20), 10**20)


@st.composite
def mutated(draw, seed: bytes) -> bytes:
    """``seed`` after a few random edits: byte-level ones, and numbers swapped for other numbers (which
    keeps many mutants well-formed, so that acceptance is exercised as well as rejection)."""
    data = bytearray(seed)
    for _ in range(draw(st.integers(0, 3))):
        op = draw(
            st.sampled_from(["number", "number", "insert", "delete", "replace", "token", "duplicate", "cut"])
        )
        at = draw(st.integers(0, len(data)))
        if op == "number":
            spans = [m.span() for m in _NUMBER.finditer(bytes(data))]
            if spans:
                lo, hi = draw(st.sampled_from(spans))
                value = draw(draw(st.sampled_from([_PLAUSIBLE, _PLAUSIBLE, _ANY_NUMBER])))
                data[lo:hi] = repr(value).encode()
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del data[at : at + draw(st.integers(1, 16))]
        elif op == "replace" and at < len(data):
            data[at] = draw(st.integers(0, 255))
        elif op == "token":
            data[at : at + draw(st.integers(0, 4))] = draw(st.sampled_from(TOKENS))
        elif op == "duplicate":
            data[at:at] = data[max(0, at - 40) : at]
        elif op == "cut":
            del data[at:]
    return bytes(data)


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def map_documents(draw) -> bytes:
    """A valid map document with arbitrary JSON in one or two of its fields (or counts)."""
    doc = json.loads(MAP_JSON)
    for _ in range(draw(st.integers(1, 2))):
        where = draw(st.sampled_from(["format", "version", "hex_radius_m", "alpha", "hexes", "hex", "count"]))
        value = draw(_json | st.floats(allow_nan=True, allow_infinity=True))
        if where in ("hex", "count") and doc.get("hexes") and isinstance(doc["hexes"], list):
            i = draw(st.integers(0, len(doc["hexes"]) - 1))
            if where == "hex":
                doc["hexes"][i] = value
            elif isinstance(doc["hexes"][i], dict) and isinstance(doc["hexes"][i].get("counts"), list):
                doc["hexes"][i]["counts"][draw(st.integers(0, 5))] = value
        else:
            doc[where] = value
    return json.dumps(doc, allow_nan=True).encode()


def _check_walk(w: walk_io.Walk) -> None:
    assert 1 <= w.n_steps <= walk_io.MAX_STEPS
    assert np.all(np.isfinite(w.dx_m)) and np.all(np.isfinite(w.dy_m))
    assert np.all(np.hypot(w.dx_m, w.dy_m) <= walk_io.MAX_STEP_M + 1e-9)
    if w.t_s is not None:
        assert np.all(np.diff(w.t_s) >= 0)


@FUZZ
@given(data=st.one_of(mutated(WALK_CSV), mutated(WALK_JSON), st.binary(max_size=200)))
def test_walk_parser_returns_a_valid_walk_or_a_walk_format_error(data):
    try:
        w = walk_files.parse_walk(data)
    except walk_io.WalkFormatError as exc:
        event("rejected")
        assert str(exc)
        return
    event("accepted")
    _check_walk(w)


@FUZZ
@given(data=st.one_of(mutated(MAP_JSON), map_documents(), st.binary(max_size=200)))
def test_map_parser_returns_a_valid_map_or_a_map_format_error(data):
    try:
        tmap = tm.loads(data)
    except MapFormatError as exc:
        event("rejected")
        assert str(exc)
        return
    event("accepted")
    assert math.isfinite(tmap.hex_radius_m) and tmap.hex_radius_m > 0 and tmap.alpha > 0
    assert np.all(np.isfinite(tmap.counts)) and np.all(tmap.counts >= 0)
    assert tm.loads(tm.dumps(tmap)).equals(tmap)  # what was accepted survives a round trip


@FUZZ
@given(data=st.one_of(mutated(IMU_CSV), st.binary(max_size=200)))
def test_imu_parser_returns_a_valid_recording_or_an_imu_format_error(data):
    try:
        rec = imu_io.parse_imu_csv(data)
    except imu_io.ImuFormatError as exc:
        event("rejected")
        assert str(exc)
        return
    event("accepted")
    assert rec.n_samples >= imu_io.MIN_SAMPLES and np.all(np.diff(rec.t_s) > 0)
    assert np.all(np.isfinite(rec.accel_mps2)) and np.all(np.isfinite(rec.gyro_radps))


def _documented(path: str) -> set[int]:
    doc = json.loads(DEFAULT_PATH.read_text())
    return {int(code) for code in doc["paths"][path]["post"]["responses"]}


def _count(session_factory, model) -> int:
    with session_factory() as s:
        return int(s.scalar(select(func.count()).select_from(model)))


def _site_field():
    """The test site's id ("1" stands for it) half of the time, else absent or odd text."""
    odd = st.sampled_from(["0", "-1", "99999", "2147483648", "1e3", " 1", "１", "\x00", ""])
    return st.one_of(st.just("1"), st.one_of(st.just(None), st.text(max_size=30), odd))


def _name_field():
    return st.one_of(st.just(None), st.text(max_size=30), st.sampled_from(["\x00", "x" * 300, ""]))


@ENDPOINT_FUZZ
@given(
    body=st.one_of(mutated(WALK_CSV), mutated(WALK_JSON), st.binary(max_size=100)),
    filename=st.one_of(st.just("w.csv"), st.just("w.json"), st.text(max_size=20)),
    site=_site_field(),
    name=_name_field(),
)
def test_walk_upload_answers_only_documented_errors_and_stores_nothing_rejected(
    client, session_factory, site_id, body, filename, site, name
):
    documented = _documented("/v1/walks")
    form = {
        k: v for k, v in (("site_id", site if site != "1" else str(site_id)), ("name", name)) if v is not None
    }
    before = _count(session_factory, Walk)
    r = client.post("/v1/walks", data=form, files={"file": (filename or "f", body)})
    event(f"status {r.status_code}")
    assert r.status_code in documented and r.status_code != 500, r.text
    after = _count(session_factory, Walk)
    if r.status_code == 201:
        assert after == before + 1
        steps = client.get(f"/v1/walks/{r.json()['id']}/steps").json()
        suffix = (filename or "").lower().rsplit(".", 1)[-1]
        parsed = walk_files.parse_walk(body, fmt=suffix if suffix in ("csv", "json") else None)
        assert steps["total"] == parsed.n_steps
        np.testing.assert_array_equal([s["dx_m"] for s in steps["steps"]], parsed.dx_m)
    else:
        assert r.headers["content-type"].startswith("application/problem+json")
        assert after == before, f"a rejected upload ({r.status_code}) stored a walk"


@ENDPOINT_FUZZ
@given(
    body=st.one_of(mutated(MAP_JSON), map_documents(), st.binary(max_size=100)),
    form=st.sampled_from(["json", "multipart", "multipart-no-filename", "text", "none"]),
    site=_site_field(),
)
def test_map_upload_answers_only_documented_errors_and_stores_nothing_rejected(
    client, session_factory, site_id, body, form, site
):
    documented = _documented("/v1/maps")
    site_value = str(site_id) if site == "1" else site
    before = _count(session_factory, Map)
    if form == "json":
        params = {"site_id": site_value} if site_value is not None else {}
        r = client.post("/v1/maps", content=body, params=params, headers={"content-type": "application/json"})
    elif form.startswith("multipart"):
        data = {"site_id": site_value} if site_value is not None else {}
        part = (None, body) if form.endswith("no-filename") else ("m.json", body, "application/json")
        r = client.post("/v1/maps", data=data, files={"file": part})
    else:
        headers = {"content-type": "text/plain"} if form == "text" else {}
        r = client.post("/v1/maps", content=body, headers=headers)
    event(f"status {r.status_code}")
    assert r.status_code in documented and r.status_code != 500, r.text
    after = _count(session_factory, Map)
    if r.status_code == 201:
        assert after == before + 1
        stored = tm.loads(client.get(f"/v1/maps/{r.json()['id']}/file").content)
        assert stored.equals(tm.loads(body))
    else:
        assert r.headers["content-type"].startswith("application/problem+json")
        assert after == before, f"a rejected upload ({r.status_code}) stored a map"


@pytest.mark.parametrize("path", ["/v1/walks", "/v1/maps"])
def test_the_documented_statuses_are_the_upload_errors(path):
    """The oracle above: what the OpenAPI document promises for the two uploads."""
    expected = {201, 401, 403, 404, 413, 422} | ({415} if path == "/v1/maps" else set())
    assert _documented(path) == expected


def test_imu_parser_turns_a_bare_carriage_return_into_an_imu_format_error():
    """Found by the random fuzz run: a bare carriage return inside a row."""
    with pytest.raises(imu_io.ImuFormatError, match="line 2"):
        imu_io.parse_imu_csv(b"t_s,ax,ay,az,gx,gy,gz\n0,1,2,3\r4,5,6,7\n")
