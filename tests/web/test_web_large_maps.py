"""A map too large for one SVG path per hexagon degrades to the server's PNG render on its page: the
page stays small, the figures are the API's, and the image it names is a real render of the map."""

from __future__ import annotations

import numpy as np

from app.engine import transition_map as tm
from app.web import views
from app.web.samples import disc_map


def test_a_map_over_the_svg_limit_is_shown_as_a_png(client, site_id, monkeypatch):
    monkeypatch.setattr(views, "PAGE_SVG_MAX_HEXES", 500)
    small, large = disc_map(400, np.random.default_rng(1)), disc_map(3000, np.random.default_rng(2))
    ids = []
    for tmap in (small, large):
        r = client.post(
            f"/v1/maps?site_id={site_id}",
            content=tm.dumps(tmap),
            headers={"content-type": "application/json"},
        )
        ids.append(r.json()["id"])
    small_page = client.get(f"/maps/{ids[0]}").text
    assert small_page.count("<path") >= small.n_hexes and "map-raster" not in small_page
    page = client.get(f"/maps/{ids[1]}").text
    assert "<path" not in page and "3,000 hexagons: drawn as an image" in page
    assert len(page) < len(small_page)  # 7.5x the hexagons, a smaller page
    src = f"/v1/maps/{ids[1]}/render.png?shade=visits&amp;paths=false"
    assert f'data-src="{src}"' in page
    png = client.get(src.replace("&amp;", "&"))
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n" and len(png.content) > 1000
    figures = client.get(f"/v1/maps/{ids[1]}/entropy").json()
    assert f'data-value="{figures["map_entropy"]!r}"' in page
