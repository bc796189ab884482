"""Maps over HTTP: upload forms, file round trip, entropy figures checked against scipy, comparisons."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.special as sp
import scipy.stats

from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap
from tests.helpers import random_walk_steps

LN2 = math.log(2.0)


def _walk_map(rng, n_steps=300, radius=0.5, offset_m=(0.0, 0.0)) -> TransitionMap:
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, n_steps), axis=0)]) + offset_m
    return TransitionMap.from_path(xy, hex_radius_m=radius)


def _upload(client, tmap: TransitionMap, site_id=None) -> dict:
    params = {"site_id": site_id} if site_id else {}
    r = client.post(
        "/v1/maps", content=tm.dumps(tmap), params=params, headers={"content-type": "application/json"}
    )
    assert r.status_code == 201, r.text
    return r.json()


def _scipy_map_entropy_nats(u: np.ndarray) -> float:
    """Eq. 26 the independent way: mean of scipy's Dirichlet entropies."""
    return float(np.mean([scipy.stats.dirichlet(row).entropy() for row in u]))


def _scipy_step_rate_nats(u: np.ndarray) -> float:
    """Eq. 32: stationary weights u_i / sum u times each row's edge-choice entropy."""
    w = u.sum(axis=1)
    return float(np.sum(w / w.sum() * scipy.stats.entropy(u, axis=1)))


def _kl_dirichlet_nats(u: np.ndarray, v: np.ndarray) -> float:
    """Erratum 2 of the reference README, written out with scipy.special."""
    u0, v0 = u.sum(1), v.sum(1)
    kl = (
        sp.gammaln(u0)
        - sp.gammaln(v0)
        - (sp.gammaln(u) - sp.gammaln(v)).sum(1)
        + ((u - v) * (sp.digamma(u) - sp.digamma(u0)[:, None])).sum(1)
    )
    return float(kl.sum())


def test_upload_json_and_multipart_metadata_and_file(client, site_id, rng):
    tmap = _walk_map(rng)
    meta = _upload(client, tmap, site_id)
    assert meta["hexes"] == tmap.n_hexes and meta["origin"] == "uploaded" and meta["job_id"] is None
    assert meta["hex_radius_m"] == 0.5 and meta["alpha"] == 0.8 and meta["site_id"] == site_id
    r = client.post(
        "/v1/maps",
        data={"site_id": str(site_id), "name": "second floor"},
        files={"file": ("m.json", tm.dumps(tmap), "application/json")},
    )
    assert r.status_code == 201, r.text
    assert r.json()["name"] == "second floor" and r.json()["hexes"] == tmap.n_hexes
    back = tm.loads(client.get(f"/v1/maps/{meta['id']}/file").content)
    assert back.equals(tmap)
    assert client.get(f"/v1/maps/{meta['id']}").json() == meta
    page = client.get("/v1/maps", params={"site_id": site_id}).json()
    assert page["total"] == 2


def test_entropy_matches_scipy_in_bits_and_nats(client, rng):
    tmap = _walk_map(rng).strengthened(1.7)  # fractional counts (eq. 9)
    mid = _upload(client, tmap)["id"]
    nats = client.get(f"/v1/maps/{mid}/entropy", params={"units": "nats"}).json()
    bits = client.get(f"/v1/maps/{mid}/entropy").json()
    assert bits["units"] == "bits" and nats["units"] == "nats" and bits["hexes"] == tmap.n_hexes
    u = tmap.u()
    assert nats["map_entropy"] == pytest.approx(_scipy_map_entropy_nats(u), rel=1e-10)
    assert nats["step_entropy_rate"] == pytest.approx(_scipy_step_rate_nats(u), rel=1e-10)
    assert bits["map_entropy"] == pytest.approx(nats["map_entropy"] / LN2, rel=1e-12)
    assert bits["step_entropy_rate"] == pytest.approx(nats["step_entropy_rate"] / LN2, rel=1e-12)
    assert client.get(f"/v1/maps/{mid}/entropy").json() == bits  # served from the cache: same figures


def test_hex_entropies_match_scipy(client, rng):
    tmap = _walk_map(rng, 60)
    mid = _upload(client, tmap)["id"]
    body = client.get(f"/v1/maps/{mid}/hex-entropies", params={"units": "nats"}).json()
    assert len(body["hexes"]) == tmap.n_hexes
    for row, h, u in zip(tmap.qr, body["hexes"], tmap.u(), strict=True):
        assert (h["q"], h["r"]) == tuple(row)
        assert h["map_entropy"] == pytest.approx(scipy.stats.dirichlet(u).entropy(), rel=1e-10)
        p = u / u.sum()
        assert h["step_entropy"] == pytest.approx(-(p * np.log(p)).sum(), rel=1e-10)
    bits = client.get(f"/v1/maps/{mid}/hex-entropies").json()["hexes"][0]
    assert bits["step_entropy"] == pytest.approx(body["hexes"][0]["step_entropy"] / LN2, rel=1e-12)


def test_common_hexagon_entropies(client, rng):
    a, b = _walk_map(rng, 150), _walk_map(rng, 150, offset_m=(4.0, 1.0))
    ids = [_upload(client, a)["id"], _upload(client, b)["id"]]
    body = client.post("/v1/maps/entropy", json={"map_ids": ids, "units": "nats"}).json()
    union = np.union1d(a.keys, b.keys)
    assert body["hexes"] == len(union) > max(a.n_hexes, b.n_hexes)
    for item, tmap, mid in zip(body["maps"], (a, b), ids, strict=True):
        counts = np.zeros((len(union), 6))
        counts[np.searchsorted(union, tmap.keys)] = tmap.counts  # padded at zero counts (5.1.2)
        assert item["map_id"] == mid
        assert item["map_entropy"] == pytest.approx(_scipy_map_entropy_nats(counts + tmap.alpha), rel=1e-10)
        assert item["step_entropy_rate"] == pytest.approx(
            _scipy_step_rate_nats(counts + tmap.alpha), rel=1e-10
        )
    r = client.post("/v1/maps/entropy", json={"map_ids": [ids[0], 4242]})
    assert r.status_code == 404 and r.json()["errors"][0]["field"] == "map_ids"


def test_compare_maps_against_direct_formulas(client, rng):
    a = _walk_map(rng, 200)
    b = TransitionMap(a.qr, a.counts * 0.5 + rng.uniform(0, 1, a.counts.shape) * (a.counts > 0), 0.5, 0.8)
    b = TransitionMap.from_crossings(*_symmetric_edges(b), hex_radius_m=0.5)
    ia, ib = _upload(client, a)["id"], _upload(client, b)["id"]
    body = client.get(f"/v1/maps/{ia}/compare/{ib}", params={"units": "nats"}).json()
    union = np.union1d(a.keys, b.keys)
    ua, ub = (np.zeros((len(union), 6)) for _ in range(2))
    ua[np.searchsorted(union, a.keys)] = a.counts
    ub[np.searchsorted(union, b.keys)] = b.counts
    u, v = ua + a.alpha, ub + b.alpha
    assert body["hexes"] == len(union)
    assert body["relative_map_entropy"] == pytest.approx(_kl_dirichlet_nats(u, v), rel=1e-9)
    p, q = u / u.sum(1, keepdims=True), v / v.sum(1, keepdims=True)
    pi = u.sum(1) / u.sum()
    assert body["relative_step_entropy_rate"] == pytest.approx(
        float(np.sum(pi * (p * np.log(p / q)).sum(1))), rel=1e-9
    )
    same = client.get(f"/v1/maps/{ia}/compare/{ia}").json()
    assert same["relative_map_entropy"] == 0.0 and same["relative_step_entropy_rate"] == 0.0


def _symmetric_edges(tmap: TransitionMap):
    """Edge crossings (q, r, k, w) of the undirected edges k = 0..2 of a map, for rebuilding it symmetric."""
    rows, ks = np.nonzero(tmap.counts[:, :3] > 0)
    return tmap.qr[rows, 0], tmap.qr[rows, 1], ks, tmap.counts[rows, ks]


def test_map_errors_are_problems(client, rng):
    doc = json.loads(tm.dumps(_walk_map(rng, 30)))
    doc["hexes"][3]["counts"][0] = -1
    r = client.post("/v1/maps", content=json.dumps(doc), headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json")
    assert "hexes[3]" in r.json()["detail"] and r.json()["errors"][0]["field"] == "file"
    r = client.post("/v1/maps", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and "not valid JSON" in r.json()["detail"]
    r = client.post("/v1/maps", content=b"x", headers={"content-type": "text/plain"})
    assert r.status_code == 415
    r = client.post("/v1/maps", data={"name": "x"}, files={"other": ("m.json", b"{}")})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "file"
    fine = _upload(client, _walk_map(rng, 30))
    coarse = _upload(client, _walk_map(rng, 30, radius=1.0))
    r = client.get(f"/v1/maps/{fine['id']}/compare/{coarse['id']}")
    assert r.status_code == 422 and "radii" in r.json()["detail"]
    assert client.get("/v1/maps/9999/entropy").status_code == 404
    assert client.get(f"/v1/maps/{fine['id']}/entropy", params={"units": "dits"}).status_code == 422
    assert client.get("/v1/maps").json()["total"] == 2


def test_empty_map_has_no_entropy(client):
    mid = _upload(client, TransitionMap.empty())["id"]
    r = client.get(f"/v1/maps/{mid}/entropy")
    assert r.status_code == 422 and "no hexagons" in r.json()["detail"]


def test_map_over_the_limit_is_413_and_not_stored(client, settings, rng):
    tmap = _walk_map(rng, 30)
    doc = json.loads(tm.dumps(tmap))
    text = json.dumps(doc, indent=1) + " " * settings.max_upload_bytes
    r = client.post("/v1/maps", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert client.get("/v1/maps").json()["total"] == 0


def test_map_fields_out_of_physical_bounds_are_rejected(client):
    for field, value, says in (
        ("alpha", 1e308, "'alpha' must be a number from 1e-06 to 1e+06"),
        ("alpha", 1e-300, "'alpha' must be a number from 1e-06 to 1e+06"),
        ("hex_radius_m", 1e-300, "'hex_radius_m' must be a number from 0.01 to 100"),
        ("hex_radius_m", 1e300, "'hex_radius_m' must be a number from 0.01 to 100"),
        ("counts", 1e300, "counts[0] must be a number from 0 to 1e12"),
    ):
        doc = {"format": "feetslam-hexmap", "version": 1, "hex_radius_m": 1.0, "alpha": 0.8}
        doc["hexes"] = [{"q": 0, "r": 0, "counts": [0, 0, 0, 0, 0, 0]}]
        if field == "counts":
            doc["hexes"][0]["counts"][0] = value
        else:
            doc[field] = value
        r = client.post("/v1/maps", content=json.dumps(doc), headers={"content-type": "application/json"})
        assert r.status_code == 422 and says in r.json()["detail"], (field, r.json()["detail"])
    assert client.get("/v1/maps").json()["total"] == 0
