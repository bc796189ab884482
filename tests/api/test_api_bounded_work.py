"""Bounded work per request: a map may have at most FEETSLAM_MAX_MAP_HEXES hexagons, and a map's
hex-entropies come a page at a time (each page computed alone, equal to the whole map's values)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.engine import entropy, transition_map
from app.main import create_app
from app.web.samples import disc_map


def _upload(client, tmap, site_id):
    text = transition_map.dumps(tmap)
    return client.post(
        f"/v1/maps?site_id={site_id}", content=text, headers={"content-type": "application/json"}
    )


def test_maps_over_the_hexagon_limit_are_refused(settings, session_factory, admin_key, site_id, client):
    small = disc_map(30, np.random.default_rng(1))
    limited = settings.model_copy(update={"max_map_hexes": small.n_hexes})
    app = create_app(limited, session_factory)
    with TestClient(app, headers={"Authorization": f"Bearer {admin_key}"}) as c:
        assert _upload(c, small, site_id).status_code == 201
        big = disc_map(31, np.random.default_rng(1))
        r = _upload(c, big, site_id)
        assert r.status_code == 422
        assert f"lists {big.n_hexes} hexagons" in r.json()["detail"]
        assert (
            f"at most {small.n_hexes}" in r.json()["detail"]
            and "FEETSLAM_MAX_MAP_HEXES" in r.json()["detail"]
        )
        assert c.get("/v1/maps").json()["total"] == 1


@pytest.mark.parametrize("units", ["bits", "nats"])
def test_hex_entropies_come_in_pages_equal_to_the_whole(client, site_id, units):
    tmap = disc_map(60, np.random.default_rng(2))
    map_id = _upload(client, tmap, site_id).json()["id"]
    whole = entropy.hex_entropies(tmap, units)
    got, offset = [], 0
    while True:
        page = client.get(
            f"/v1/maps/{map_id}/hex-entropies", params={"units": units, "limit": 17, "offset": offset}
        )
        body = page.json()
        assert body["total"] == tmap.n_hexes and body["limit"] == 17 and body["offset"] == offset
        got += body["hexes"]
        if len(body["hexes"]) < 17:
            break
        offset += 17
    assert [[h["q"], h["r"]] for h in got] == tmap.qr.tolist()
    np.testing.assert_allclose([h["map_entropy"] for h in got], whole, rtol=1e-12)
    r = client.get(f"/v1/maps/{map_id}/hex-entropies", params={"limit": 10**6})
    assert r.status_code == 422 and json.loads(r.text)["errors"][0]["field"] == "query.limit"
