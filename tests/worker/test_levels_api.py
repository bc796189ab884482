"""Walks and maps with levels over the same endpoints (issue 22, item 5): a FootSLAM job on a walk
through floors stores multi-level maps (format 2) with the building's and each level's figures, its
path with heights and levels; a multi-level map file uploads, reads back and is measured per level;
the 2-D operations (comparisons, hexagon entropies, the site map) see it folded onto one plane. Every
figure is checked against the engine computed here from the file the API returns."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.stats

from app.engine import entropy
from app.engine import level_map as lm
from app.engine import transition_map as tm
from app.engine.walk import Walk
from app.engine.walk_files import walk_to_csv
from tests.engine.test_levels import _lift_walk


def _run_all(worker) -> None:
    while worker.run_once() is not None:
        pass


def _scipy_entropy_bits(counts8: np.ndarray, alpha: float) -> float:
    """Eq. 26 over eight-face prisms by scipy's Dirichlet entropy, independently of app.engine."""
    return float(np.mean([scipy.stats.dirichlet(c + alpha).entropy() for c in counts8]) / math.log(2))


@pytest.fixture
def floors_walk(client, site_id) -> int:
    steps, dz = _lift_walk()
    csv = walk_to_csv(Walk(steps[:, 0], steps[:, 1], dz_m=dz))
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("floors.csv", csv)})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_footslam_on_a_walk_through_floors_stores_multi_level_maps(client, worker, site_id, floors_walk):
    r = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": floors_walk, "seed": 3,
                                      "params": {"n_particles": 60}})  # fmt: skip
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    _run_all(worker)
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "succeeded", job
    acc_id = job["result"]["maps"]["accumulated"]
    text = client.get(f"/v1/maps/{acc_id}/file").text
    lmap = lm.loads(text)
    assert sorted(lmap.levels) == [0, 1] and lmap.up[0][1].sum() > 0  # the lift and the stairs
    fig = client.get(f"/v1/maps/{acc_id}/entropy").json()
    assert fig["hexes"] == lmap.n_prisms()
    qr, c0 = lmap.prisms(0)
    _, c1 = lmap.prisms(1)
    assert fig["map_entropy"] == pytest.approx(_scipy_entropy_bits(np.vstack([c0, c1]), lmap.alpha), rel=1e-9)
    assert [lv["level"] for lv in fig["levels"]] == [0, 1]
    assert fig["levels"][1]["map_entropy"] == pytest.approx(_scipy_entropy_bits(c1, lmap.alpha), rel=1e-9)
    assert fig["levels"][0]["cells"] == len(qr) and fig["levels"][1]["height_m"] == pytest.approx(3.5)
    nats = client.get(f"/v1/maps/{acc_id}/entropy", params={"units": "nats"}).json()
    assert nats["levels"][0]["step_entropy_rate"] == pytest.approx(
        fig["levels"][0]["step_entropy_rate"] * math.log(2), rel=1e-12
    )
    path = client.get(f"/v1/jobs/{job_id}/path").json()
    steps, _ = _lift_walk()
    assert len(path["z_m"]) == len(path["level"]) == len(steps) + 1
    assert path["level"][-1] == 1 and path["z_m"][-1] == pytest.approx(3.5)
    # the 2-D operations read the map folded onto one plane: hexagon entropies are eq. 28 of the fold
    folded = lmap.folded()
    page = client.get(f"/v1/maps/{acc_id}/hex-entropies", params={"limit": 5000}).json()
    assert page["total"] == folded.n_hexes
    np.testing.assert_allclose(
        [h["map_entropy"] for h in page["hexes"]], entropy.hex_entropies(folded), rtol=1e-12
    )
    # the walk joined the site map (folded): its first version is that map's fold
    site_map = client.get(f"/v1/sites/{site_id}/map").json()
    assert site_map["version"] == 1 and site_map["map_id"] == acc_id


def test_a_flat_walk_still_makes_version_1_maps(client, worker, site_id):
    csv = "dx_m,dy_m,dz_m\n" + "0.7,0,0\n" * 30 + "0,0.7,0.01\n" * 30
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("f.csv", csv)})
    assert r.status_code == 201, r.text
    job = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": r.json()["id"],
                                        "params": {"n_particles": 30}}).json()  # fmt: skip
    _run_all(worker)
    done = client.get(f"/v1/jobs/{job['id']}").json()
    acc_id = done["result"]["maps"]["accumulated"]
    doc = client.get(f"/v1/maps/{acc_id}/file").json()
    assert doc["version"] == 1
    assert "levels" not in client.get(f"/v1/maps/{acc_id}/entropy").json()
    path = client.get(f"/v1/jobs/{job['id']}/path").json()
    assert path["z_m"] is None and path["level"] is None


def test_a_multi_level_map_file_uploads_and_reads_back(client, site_id):
    rng = np.random.default_rng(4)
    ground = tm.TransitionMap.from_path(np.cumsum(rng.normal(0, 0.6, (80, 2)), axis=0))
    upper = tm.TransitionMap.from_path(np.cumsum(rng.normal(0, 0.6, (60, 2)), axis=0))
    stairs = (upper.qr[:3], np.array([2.0, 1.0, 1.0]))
    lmap = lm.LevelMap({0: ground, 1: upper}, {0: stairs}, {0: 0.0, 1: 3.2})
    r = client.post("/v1/maps", params={"site_id": site_id}, content=lm.dumps(lmap),
                    headers={"content-type": "application/json"})  # fmt: skip
    assert r.status_code == 201, r.text
    map_id = r.json()["id"]
    back = lm.loads(client.get(f"/v1/maps/{map_id}/file").text)
    assert back.levels[0].equals(ground) and back.levels[1].equals(upper)
    np.testing.assert_array_equal(back.up[0][1], [2.0, 1.0, 1.0])
    fig = client.get(f"/v1/maps/{map_id}/entropy").json()
    assert fig["map_entropy"] == pytest.approx(float(lmap.map_entropy()), rel=1e-12)
    assert fig["levels"][1]["height_m"] == pytest.approx(3.2)
    # compared with its own ground floor, as 2-D maps: the fold against level 0
    other = client.post("/v1/maps", content=tm.dumps(ground), headers={"content-type": "application/json"})
    cmp = client.get(f"/v1/maps/{map_id}/compare/{other.json()['id']}").json()
    assert cmp["relative_map_entropy"] == pytest.approx(
        float(entropy.relative_map_entropy(lmap.folded(), ground)), rel=1e-12
    )
    bad = lm.to_json_dict(lmap)
    bad["levels"][1]["level"] = 0
    r = client.post("/v1/maps", content=json.dumps(bad), headers={"content-type": "application/json"})
    assert r.status_code == 422 and "level 0 is listed twice" in r.json()["detail"]


def test_map_page_selects_a_level_and_shows_each_levels_figures(client, worker, site_id, floors_walk):
    """The map page of a multi-level map: a selector (all levels folded, or one level), a table of each
    level's figures as the API gives them, one level drawn with its own hexagons and figures, and the
    best path drawn only where it is on that level."""
    from tests.web.test_web_pages import entropy_span, svg_elements

    client.post("/v1/jobs", json={"kind": "footslam", "walk_id": floors_walk, "seed": 3,
                                  "params": {"n_particles": 60}})  # fmt: skip
    _run_all(worker)
    (job,) = client.get("/v1/jobs", params={"kind": "footslam"}).json()["items"]
    acc_id = client.get(f"/v1/jobs/{job['id']}").json()["result"]["maps"]["accumulated"]
    lmap = lm.loads(client.get(f"/v1/maps/{acc_id}/file").text)
    fig = client.get(f"/v1/maps/{acc_id}/entropy").json()
    page = client.get(f"/maps/{acc_id}").text
    assert (
        'data-level=""' in page and f'href="/maps/{acc_id}?units=bits&amp;shade=visits&amp;level=1"' in page
    )
    for lv in fig["levels"]:
        value, _, _ = entropy_span(page, f"level-map-entropy-{lv['level']}")
        assert value == pytest.approx(lv["map_entropy"], rel=1e-12)
    (svg,) = svg_elements(page, "hexmap")
    n_drawn = sum(1 for e in svg.iter("{http://www.w3.org/2000/svg}path") if "data-q" in e.attrib)
    assert n_drawn == lmap.folded().n_hexes
    one = client.get(f"/maps/{acc_id}", params={"level": 1}).text
    assert 'data-level="1"' in one
    (svg,) = svg_elements(one, "hexmap")
    drawn = {(int(e.attrib["data-q"]), int(e.attrib["data-r"])) for e in svg.iter("{http://www.w3.org/2000/svg}path")
             if "data-q" in e.attrib}  # fmt: skip
    assert drawn == {tuple(x) for x in lmap.levels[1].qr.tolist()}
    value, _, _ = entropy_span(one, f"map-entropy-{acc_id}")
    assert value == pytest.approx(fig["levels"][1]["map_entropy"], rel=1e-12)
    # the path on level 1: the walk's poses there (two runs: after the lift, after the second lift)
    path = client.get(f"/v1/jobs/{job['id']}/path").json()
    lines = [e for e in svg.iter("{http://www.w3.org/2000/svg}polyline")]
    on = sum(1 for k in path["level"] if k == 1)
    assert sum(len(e.attrib["points"].split()) for e in lines) == on
    bad = client.get(f"/maps/{acc_id}", params={"level": 7})
    assert bad.status_code == 422 and "has no level 7; its levels: 0, 1" in bad.text
