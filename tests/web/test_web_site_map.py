"""The site map page (issue 21, item 1): the current version with its figures, the version history
plotted and tabled exactly as GET /v1/sites/{id}/map/versions gives it, every contribution with its
status and reason, and the rebuild and join buttons; the site page links to it."""

from __future__ import annotations

import html
import math
import re

import numpy as np
import pytest

from app.engine.transition_map import TransitionMap
from tests.engine.test_alignment import _corridor, _corridor_walk
from tests.engine.test_merge import office_maps
from tests.web.test_web_pages import entropy_span, svg_elements, upload_map
from tests.web.test_web_svg import _plot_points


def _run_all(worker) -> None:
    while worker.run_once() is not None:
        pass


@pytest.fixture(scope="module")
def maps():
    return office_maps()


def _plot(page: str, plot_id: str) -> dict:
    (svg,) = [m for m in re.findall(r"<svg[^>]*>.*?</svg>", page, re.S) if f'id="{plot_id}"' in m]
    return _plot_points(svg)


def test_a_site_without_a_map_says_how_to_start_one_and_unknown_sites_are_404(client, site_id):
    page = client.get(f"/sites/{site_id}/map")
    assert page.status_code == 200
    assert 'data-version="0"' in page.text and "No map yet" in page.text
    assert "rebuild-site-map" not in page.text  # nothing to rebuild
    assert client.get("/sites/999/map").status_code == 404
    site_page = client.get(f"/sites/{site_id}").text
    assert f'href="/sites/{site_id}/map?units=bits"' in site_page and "No map yet" in site_page


@pytest.mark.parametrize("units", ["bits", "nats"])
def test_site_map_page_plots_every_version_and_lists_every_contribution(client, worker, site_id, maps, units):
    """Three office maps join (versions 1-3), then a corridor of another building is not merged: the
    page's summary, plots and tables hold the API's numbers (nats = bits * ln 2)."""
    for tmap in maps[:3]:
        upload_map(client, tmap, site_id)
        _run_all(worker)
    foreign = TransitionMap.from_path(_corridor_walk(_corridor(3), np.random.default_rng(5)))
    upload_map(client, foreign, site_id)
    _run_all(worker)
    api_map = client.get(f"/v1/sites/{site_id}/map").json()
    versions = client.get(f"/v1/sites/{site_id}/map/versions").json()["items"]
    contribs = client.get(f"/v1/sites/{site_id}/map/contributions").json()["items"]
    assert [v["version"] for v in versions] == [1, 2, 3] and len(contribs) == 4
    scale = math.log(2.0) if units == "nats" else 1.0

    page = client.get(f"/sites/{site_id}/map", params={"units": units}).text
    assert f'data-version="3" data-map-id="{api_map["map_id"]}"' in page
    value, shown_units, _ = entropy_span(page, "site-map-entropy")
    assert shown_units == units and value == pytest.approx(api_map["map_entropy_bits"] * scale, rel=1e-12)
    value, _, _ = entropy_span(page, "site-map-rate")
    assert value == pytest.approx(api_map["step_entropy_rate_bits"] * scale, rel=1e-12)
    # the current map is drawn with one path per hexagon and its own entropy box
    (hexmap,) = svg_elements(page, "hexmap")
    assert sum(1 for _ in hexmap.iter("{http://www.w3.org/2000/svg}path")) >= api_map["hexes"]

    h = _plot(page, "plot-version-map-entropy")["map entropy"][0]
    np.testing.assert_allclose(h[:, 0], [1, 2, 3], atol=0.01)
    want = np.array([v["map_entropy_bits"] for v in versions]) * scale
    np.testing.assert_allclose(h[:, 1], want, atol=0.01 * np.ptp(want) + 1e-9)
    rate = _plot(page, "plot-version-step-entropy-rate")["step entropy rate"][0]
    want = np.array([v["step_entropy_rate_bits"] for v in versions]) * scale
    np.testing.assert_allclose(rate[:, 1], want, atol=0.01 * np.ptp(want) + 1e-9)
    rel = _plot(page, "plot-version-relative")["relative map entropy"]
    # version 1 has no previous version: the line starts at version 2
    np.testing.assert_allclose(rel[0][:, 0], [2, 3], atol=0.01)

    table = page.split('class="site-map-versions"')[1].split("</table>")[0]
    assert len(re.findall(r"<tr>", table)) == 1 + 3  # header + one row per version
    contrib_table = page.split('class="site-map-contributions"')[1].split("</table>")[0]
    for c in contribs:
        assert f'id="contribution-{c["id"]}"' in contrib_table
    (not_merged,) = [c for c in contribs if c["status"] == "not_merged"]
    assert not_merged["reason"] and html.escape(not_merged["reason"], quote=True) in contrib_table
    assert f'data-action="rebuild-site-map" data-site-id="{site_id}"' in page

    # where to walk next: the API's ranked areas, outlined on the map and listed with their gains
    areas = client.get(f"/v1/sites/{site_id}/map/suggestions").json()["areas"]
    assert areas
    marks = [
        g for g in hexmap.iter("{http://www.w3.org/2000/svg}g") if "mark" in g.attrib.get("class", "").split()
    ]
    assert [int(g.attrib["data-rank"]) for g in marks] == [a["rank"] for a in areas]
    for g, a in zip(marks, areas, strict=True):
        assert g.attrib["data-kind"] == a["kind"]
        drawn = {
            (int(p.attrib["data-q"]), int(p.attrib["data-r"]))
            for p in g.iter("{http://www.w3.org/2000/svg}path")
        }
        assert drawn == {(h["q"], h["r"]) for h in a["hexes"]}
        value, _, _ = entropy_span(page, f"suggestion-gain-{a['rank']}")
        assert value == pytest.approx(a["expected_gain_bits"], rel=1e-12)


def test_manual_joining_offers_the_join_button_with_the_held_count(client, worker, site_id, maps):
    r = client.patch(f"/v1/sites/{site_id}", json={"map_joining": "manual"})
    assert r.status_code == 200, r.text
    for tmap in maps[:2]:
        upload_map(client, tmap, site_id)
    page = client.get(f"/sites/{site_id}/map").text
    assert "join the 2 held or failed contributions" in page and "No map yet" in page
    assert client.post(f"/v1/sites/{site_id}/map/join").status_code == 200
    _run_all(worker)
    page = client.get(f"/sites/{site_id}/map").text
    assert 'data-version="2"' in page and "join the" not in page


def test_the_join_button_counts_held_contributions_beyond_the_listed_page(client, site_id, maps, monkeypatch):
    from app.web import pages

    monkeypatch.setattr(pages, "LIST_LIMIT", 1)  # the page lists the newest contribution only
    assert client.patch(f"/v1/sites/{site_id}", json={"map_joining": "manual"}).status_code == 200
    for tmap in maps[:3]:
        upload_map(client, tmap, site_id)
    page = client.get(f"/sites/{site_id}/map").text
    assert "join the 3 held or failed contributions" in page
    assert page.count('id="contribution-') == 1
