"""GET /v1/sites/{id}/map/suggestions (issue 21 item 3) through the API and a real worker on SQLite and
PostgreSQL: 404 (problem JSON) for an unknown site and a site with no map, the layer and the ranked
areas equal to the engine's on the stored site map (itself checked against scipy, brute force and
Monte Carlo in tests/engine/test_suggestions.py), bounded parameters answered 422."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from app.engine import suggestions as sg
from app.engine import transition_map as tm
from tests.engine.test_suggestions import _corridor_map
from tests.worker.test_site_map import _map, _run_all, _upload


def test_suggestions_404_then_the_layer_and_ranked_areas(client, worker, site_id):
    r = client.get("/v1/sites/999/map/suggestions")
    assert r.status_code == 404 and r.json()["detail"] == "site 999 does not exist"
    assert r.headers["content-type"].startswith("application/problem+json")
    r = client.get(f"/v1/sites/{site_id}/map/suggestions")
    assert r.status_code == 404 and f"site {site_id} has no map yet" in r.json()["detail"]

    _upload(client, _corridor_map(10), site_id)
    _run_all(worker)
    current = client.get(f"/v1/sites/{site_id}/map").json()
    stored = _map(client, current["map_id"])
    r = client.get(f"/v1/sites/{site_id}/map/suggestions", params={"limit": 3, "crossings": 4})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["version"] == current["version"] and body["map_id"] == current["map_id"]
    assert body["units"] == "bits" and body["crossings"] == 4
    assert body["map_entropy_bits"] == pytest.approx(current["map_entropy_bits"], rel=1e-12)
    # the layer: eq. 28 per hexagon as scipy computes it, the total counts of the stored map
    assert [[h["q"], h["r"]] for h in body["hexes"]] == stored.qr.tolist()
    want = [stats.dirichlet(u).entropy() / np.log(2.0) for u in stored.u()]
    assert [h["entropy_bits"] for h in body["hexes"]] == pytest.approx(want, rel=1e-12)
    assert [h["total_count"] for h in body["hexes"]] == stored.counts.sum(axis=1).tolist()
    # the walked-once east half of the corridor is frontier (module docstring of the engine)
    assert [h["kind"] for h in body["hexes"]] == [None] * 5 + ["frontier"] * 5
    # the areas: the engine's on the stored map, the first three of them, ranked
    engine = sg.suggest(stored, crossings=4)
    assert body["total_areas"] == len(engine.areas) and len(body["areas"]) == min(3, len(engine.areas))
    for rank, (got, a) in enumerate(zip(body["areas"], engine.areas, strict=False), 1):
        assert got["rank"] == rank and got["kind"] == a.kind
        assert got["expected_gain_bits"] == pytest.approx(a.expected_gain_bits, rel=1e-12)
        assert (got["x_m"], got["y_m"]) == pytest.approx((a.x_m, a.y_m))
        assert [(h["q"], h["r"]) for h in got["hexes"]] == [tuple(x) for x in a.qr]
    gains = [a["expected_gain_bits"] for a in body["areas"]]
    assert gains == sorted(gains, reverse=True) and gains[0] > 0
    # the far end of the corridor (q = 9, walked once) is in the best area
    assert {"q": 9, "r": 0} in body["areas"][0]["hexes"]
    # more crossings: more gain
    more = client.get(f"/v1/sites/{site_id}/map/suggestions", params={"crossings": 20}).json()
    assert more["areas"][0]["expected_gain_bits"] > body["areas"][0]["expected_gain_bits"]
    for params in ({"limit": 0}, {"limit": 101}, {"crossings": 0}, {"frontier_min_exit_prob": 1.5},
                   {"area_radius_hexes": 9}, {"thin_max_count": -1}):  # fmt: skip
        r = client.get(f"/v1/sites/{site_id}/map/suggestions", params=params)
        assert r.status_code == 422, (params, r.text)
        assert next(iter(params)) in r.text


def test_suggestions_of_a_site_whose_map_is_one_hexagon(client, worker, site_id):
    """A map of one unwalked hexagon (a walk's start only): it is frontier, one area, its gain the
    drop of Dir(0.8, ..) for k crossings (N_h = 1)."""
    one = tm.TransitionMap.from_arrays([[0, 0]], np.zeros((1, 6)))
    _upload(client, one, site_id)
    _run_all(worker)
    body = client.get(f"/v1/sites/{site_id}/map/suggestions", params={"crossings": 2}).json()
    (area,) = body["areas"]
    assert area["kind"] == "frontier" and area["hexes"] == [{"q": 0, "r": 0}]
    assert area["expected_gain_bits"] == pytest.approx(float(sg.entropy_drop_bits(np.full(6, 0.8), 2)))
