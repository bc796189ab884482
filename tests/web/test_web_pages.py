"""The browser pages and the render endpoints through the real app and database: every number a page
shows is compared with what the JSON API returns for the same map or job, plot points are mapped back
to the series, and alignment / Turbo FeetSLAM results come from real engine runs."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from app.engine import alignment, hexgrid
from app.engine import transition_map as tm
from app.engine.footslam import FootSlam, FootSlamParams
from app.engine.transition_map import TransitionMap
from app.engine.walk_files import parse_walk
from app.jobs import REGISTRY
from app.services import maps as map_service
from app.services import queue, scope
from app.web import colours, data, png, scale
from app.web.svg_map import fmt_entropy, view_box_m
from tests.helpers import make_key, random_walk_steps, steps_csv, upload_walks
from tests.web.test_web_svg import (
    SVG_NS,
    _hex_user_units_per_m,
    _plot_points,
    decode_png,
    hex_paths,
    layer_of,
)

SMALL = {"n_particles": 40, "entropy_stride_steps": 5}


# -- helpers ------------------------------------------------------------------------------------------
def svg_elements(page: str, cls: str) -> list[ET.Element]:
    """Every inline ``<svg class="cls ...">`` of an HTML page, parsed as XML."""
    return [ET.fromstring(m) for m in re.findall(rf'<svg[^>]*class="{cls}[ "][^>]*>.*?</svg>', page, re.S)]


def entropy_span(page: str, ident: str) -> tuple[float, str, str]:
    """(data-value, units, shown text) of the entropy element with this id."""
    m = re.search(
        rf'<span class="entropy" id="{ident}" data-value="([^"]+)" data-units="(\w+)">([^<]+)</span>', page
    )
    assert m, ident
    return float(m.group(1)), m.group(2), m.group(3)


def upload_map(client, tmap: TransitionMap, site_id: int | None = None) -> int:
    q = f"?site_id={site_id}" if site_id else ""
    r = client.post(f"/v1/maps{q}", content=tm.dumps(tmap), headers={"content-type": "application/json"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def walked_map(rng, n_steps: int = 120) -> tuple[TransitionMap, np.ndarray]:
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, n_steps), axis=0)])
    return TransitionMap.from_path(xy), xy


def post_walk(client, site_id: int, rng, n_steps: int = 80) -> tuple[int, str]:
    csv = steps_csv(random_walk_steps(rng, n_steps))
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)})
    assert r.status_code == 201, r.text
    return r.json()["id"], csv


def polyline_points(line: ET.Element) -> np.ndarray:
    return np.array([tuple(map(float, p.split(","))) for p in line.attrib["points"].split()])


# -- the map page -------------------------------------------------------------------------------------
@pytest.mark.parametrize("units", ["bits", "nats"])
def test_map_page_shows_the_api_figures_and_every_hexagon(client, site_id, rng, units):
    tmap, _ = walked_map(rng)
    map_id = upload_map(client, tmap, site_id)
    r = client.get(f"/maps/{map_id}?units={units}")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "script-src 'self'" in r.headers["content-security-policy"]
    page = r.text
    api = client.get(f"/v1/maps/{map_id}/entropy?units={units}").json()
    for ident, key in (
        (f"map-entropy-{map_id}", "map_entropy"),
        (f"step-entropy-rate-{map_id}", "step_entropy_rate"),
    ):
        value, shown_units, text = entropy_span(page, ident)
        assert value == api[key] and shown_units == units  # exact: the raw value round-trips
        assert text == f"{api[key]:.4f} {units}"
    (svg,) = svg_elements(page, "hexmap")
    paths = hex_paths(svg)
    assert len(paths) == api["hexes"] == tmap.n_hexes
    per_hex = {
        (h["q"], h["r"]): h
        for h in client.get(f"/v1/maps/{map_id}/hex-entropies?units={units}").json()["hexes"]
    }
    file_counts = {
        (h["q"], h["r"]): h["counts"] for h in client.get(f"/v1/maps/{map_id}/file").json()["hexes"]
    }
    for p in paths:
        qr = (int(p.attrib["data-q"]), int(p.attrib["data-r"]))
        assert p.attrib["data-h"] == fmt_entropy(per_hex[qr]["map_entropy"])
        assert p.attrib["data-s"] == fmt_entropy(per_hex[qr]["step_entropy"])
        np.testing.assert_allclose(np.array(p.attrib["data-c"].split(), float), file_counts[qr], rtol=5e-6)
    # the legend's map-entropy range is the map's own
    lo = min(h["map_entropy"] for h in per_hex.values())
    hi = max(h["map_entropy"] for h in per_hex.values())
    assert f"<span>{fmt_entropy(lo)} {units}</span><span>{fmt_entropy(hi)} {units}</span>" in page
    assert svg.find(f".//{SVG_NS}path[@class='start']") is not None
    other = "nats" if units == "bits" else "bits"
    assert f'href="/maps/{map_id}?units={other}&amp;shade=visits"' in page


def test_map_page_of_an_empty_map_says_the_entropy_is_undefined(client):
    map_id = upload_map(client, TransitionMap.empty())
    page = client.get(f"/maps/{map_id}").text
    assert "entropy is undefined (eq. 26)" in page
    (svg,) = svg_elements(page, "hexmap")
    assert hex_paths(svg) == []
    img = decode_png(client.get(f"/v1/maps/{map_id}/render.png").content)
    assert img.shape[0] > 80 and np.all(img[:80, :80] == png.BACKGROUND)  # the 2 m x 2 m default view, blank
    assert np.any(np.all(img[80:] == png.INK, axis=2))  # and its scale bar below it


def test_map_page_shade_parameter_selects_the_mode(client, rng):
    map_id = upload_map(client, walked_map(rng)[0])
    page = client.get(f"/maps/{map_id}?shade=map_entropy").text
    (svg,) = svg_elements(page, "hexmap")
    assert svg.attrib["class"] == "hexmap shade-map_entropy"
    assert '<option value="map_entropy" selected>' in page
    assert client.get(f"/maps/{map_id}?shade=purple").status_code == 422


# -- render endpoints ---------------------------------------------------------------------------------
def test_render_svg_is_a_standalone_document(client, rng):
    tmap, _ = walked_map(rng)
    map_id = upload_map(client, tmap)
    r = client.get(f"/v1/maps/{map_id}/render.svg?shade=step_entropy", headers={"accept-encoding": "gzip"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/svg+xml"
    assert r.headers["content-encoding"] == "gzip"  # decoded by the client
    assert r.text.startswith('<?xml version="1.0" encoding="UTF-8"?>')
    assert r.headers["content-security-policy"] == "default-src 'none'; style-src 'unsafe-inline'"
    root = ET.fromstring(r.text.split("\n", 1)[1])
    assert root.tag == f"{SVG_NS}svg" and root.attrib["class"] == "hexmap shade-step_entropy"
    assert len(hex_paths(root)) == tmap.n_hexes
    layer = layer_of(tmap)
    frame = scale.make_frame(view_box_m(layer), png.default_px_per_m(layer))
    assert (int(root.attrib["width"]), int(root.attrib["height"])) == (frame.width_px, frame.height_px)
    assert frame.map_px == png.image_size_px(layer, (), png.default_px_per_m(layer))
    lean = ET.fromstring(client.get(f"/v1/maps/{map_id}/render.svg?detail=false").text.split("\n", 1)[1])
    assert len(hex_paths(lean)) == tmap.n_hexes and all("data-c" not in p.attrib for p in hex_paths(lean))


def test_render_endpoints_answer_problems_for_bad_requests(client, rng):
    map_id = upload_map(client, walked_map(rng)[0])
    for path in ("/v1/maps/9999/render.svg", "/v1/maps/9999/render.png"):
        r = client.get(path)
        assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
        assert r.json()["detail"] == "map 9999 does not exist"
    assert client.get(f"/v1/maps/{map_id}/render.svg?shade=nope").status_code == 422
    assert client.get(f"/v1/maps/{map_id}/render.svg?units=dB").status_code == 422
    r = client.get(f"/v1/maps/{map_id}/render.png?px_per_m=1000")
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "px_per_m"
    assert "at most 4096 px a side" in r.json()["detail"]
    assert client.get(f"/v1/maps/{map_id}/render.png?px_per_m=0").status_code == 422


def test_render_png_draws_the_map_with_the_start_hexagon_red(client, rng):
    tmap, _ = walked_map(rng)
    map_id = upload_map(client, tmap)
    r = client.get(f"/v1/maps/{map_id}/render.png?px_per_m=30")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = decode_png(r.content)
    layer = layer_of(tmap)
    x0, y0, w, h = view_box_m(layer)
    frame = scale.make_frame((x0, y0, w, h), 30.0)
    assert img.shape == (frame.height_px, frame.width_px, 3)
    assert frame.map_px == (math.ceil(w * 30), math.ceil(h * 30))
    col, row = int((0.0 - x0) * 30), int((0.0 - y0) * 30)  # pixel of the start hexagon's centre
    assert tuple(img[row, col]) == colours._rgb(colours.START_RED)
    # a hexagon centre far from the start: its visits colour
    i = int(np.argmax(np.hypot(*hexgrid.hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1]))))
    cx, cy = hexgrid.hex_to_point(*tmap.qr[i])
    b = layer.shading()["visits"].bins[i]
    assert tuple(img[int((-cy - y0) * 30), int((cx - x0) * 30)]) == tuple(colours.PALETTES["visits"][b])


def _ink_runs(row: np.ndarray) -> list[int]:
    """Lengths of the runs of the frame's ink in one image row."""
    ink = np.concatenate([[False], np.all(row == png.INK, axis=1), [False]])
    edges = np.flatnonzero(np.diff(ink.astype(np.int8)))
    return (edges[1::2] - edges[::2]).tolist()


def test_render_endpoints_draw_a_scale_bar_of_round_metres_and_axes_on_request(client, rng):
    """The SVG's bar is ``data-length-m`` metres long in its user units (metres, checked against the
    hexagons), the PNG's a run of round(length x px_per_m) pixels; axes=true adds metre ticks."""
    tmap, _ = walked_map(rng, 200)
    map_id = upload_map(client, tmap)
    ppm = 30.0
    for axes in (False, True):
        q = f"px_per_m={ppm:g}&axes={str(axes).lower()}"
        root = ET.fromstring(client.get(f"/v1/maps/{map_id}/render.svg?{q}").text.split("\n", 1)[1])
        img = decode_png(client.get(f"/v1/maps/{map_id}/render.png?{q}").content)
        assert img.shape[:2] == (int(root.attrib["height"]), int(root.attrib["width"]))  # one layout
        vb = [float(v) for v in root.attrib["viewBox"].split()]
        assert int(root.attrib["width"]) / vb[2] == pytest.approx(ppm, rel=1e-6)  # px per user unit
        bar = root.find(f".//{SVG_NS}g[@class='scale-bar']")
        length_m = float(bar.attrib["data-length-m"])
        assert length_m in (1.0, 2.0, 5.0, 10.0, 20.0)
        width_u = float(bar.find(f"{SVG_NS}rect").attrib["width"])
        # length_m metres of the map, measured by its neighbouring hexagons' centres
        assert width_u / _hex_user_units_per_m(root, tmap.hex_radius_m) == pytest.approx(length_m, rel=1e-6)
        # PNG: the longest ink run below the map (and its x axis) is the bar, length x px_per_m pixels
        x0, y0, w_m, h_m = view_box_m(layer_of(tmap))
        bottom = int(round((y0 - vb[1]) * ppm)) + math.ceil(h_m * ppm)
        assert max(max(_ink_runs(r), default=0) for r in img[bottom + 1 :]) == round(length_m * ppm)
        ticks = [e for e in root.iter(f"{SVG_NS}line") if e.attrib.get("class") == "tick-x"]
        assert bool(ticks) == axes
        # the start hexagon's centre pixel, wherever the axes put the map area
        col, row = int((0.0 - vb[0]) * ppm), int((0.0 - vb[1]) * ppm)
        assert tuple(img[row, col]) == colours._rgb(colours.START_RED)
        if axes:
            zero = next(e for e in ticks if float(e.attrib["data-x-m"]) == 0.0)
            assert int((float(zero.attrib["x1"]) - vb[0]) * ppm) == col
    root = ET.fromstring(client.get(f"/v1/maps/{map_id}/render.svg?scale_bar=false").text.split("\n", 1)[1])
    assert root.find(f".//{SVG_NS}g[@class='scale-bar']") is None
    img = decode_png(client.get(f"/v1/maps/{map_id}/render.png?scale_bar=false&px_per_m=30").content)
    _, _, w_m, h_m = view_box_m(layer_of(tmap))
    assert img.shape == (math.ceil(h_m * 30), math.ceil(w_m * 30), 3)


def test_render_endpoints_are_in_the_openapi_document(client):
    """Both render operations with their query parameters, image media types and problem responses,
    in the live document and in the committed openapi/openapi.json."""
    import json

    from app.cli.openapi import DEFAULT_PATH

    for doc in (client.app.openapi(), json.loads(DEFAULT_PATH.read_text())):
        for path, op_id, media, params in (
            ("/v1/maps/{map_id}/render.svg", "renderMapSvg", "image/svg+xml",
             {"map_id", "units", "shade", "paths", "detail", "px_per_m", "scale_bar", "axes"}),
            ("/v1/maps/{map_id}/render.png", "renderMapPng", "image/png",
             {"map_id", "shade", "paths", "px_per_m", "scale_bar", "axes"}),
        ):  # fmt: skip
            op = doc["paths"][path]["get"]
            assert op["operationId"] == op_id and op["security"] == [{"accessKey": []}]
            assert {p["name"] for p in op["parameters"]} == params
            by_name = {p["name"]: p["schema"] for p in op["parameters"]}
            assert by_name["axes"]["default"] is False and by_name["scale_bar"]["default"] is True
            assert by_name["shade"]["enum"] == ["visits", "map_entropy", "step_entropy"]
            assert list(op["responses"]["200"]["content"]) == [media]
            for code in ("401", "404", "422"):
                assert list(op["responses"][code]["content"]) == ["application/problem+json"]


# -- FootSLAM job pages ---------------------------------------------------------------------------------
def test_footslam_job_page_before_and_after_the_run(client, worker, site_id, rng):
    walk_id, csv = post_walk(client, site_id, rng)
    job = client.post(
        "/v1/jobs", json={"kind": "footslam", "walk_id": walk_id, "params": SMALL, "seed": 3}
    ).json()
    page = client.get(f"/jobs/{job['id']}").text
    assert 'aria-valuenow="0"' in page and 'data-status="queued"' in page
    assert f'data-action="cancel-job" data-job-id="{job["id"]}"' in page
    assert (
        "The results appear here when the job has finished." in client.get(f"/jobs/{job['id']}/results").text
    )

    assert worker.run_once() == job["id"]
    done = client.get(f"/v1/jobs/{job['id']}").json()
    page = client.get(f"/jobs/{job['id']}").text
    assert 'aria-valuenow="100"' in page and 'data-status="succeeded"' in page and "cancel-job" not in page
    fragment = client.get(f"/jobs/{job['id']}/results").text
    assert fragment in page  # what the progress bar's page fetches when the job ends

    acc_id, best_id = done["result"]["maps"]["accumulated"], done["result"]["maps"]["best"]
    api = client.get(f"/v1/maps/{acc_id}/entropy").json()
    assert entropy_span(page, f"map-entropy-{acc_id}")[0] == api["map_entropy"]
    assert entropy_span(page, f"step-entropy-rate-{acc_id}")[0] == api["step_entropy_rate"]
    (svg,) = svg_elements(page, "hexmap")
    assert len(hex_paths(svg)) == api["hexes"]
    path = client.get(f"/v1/jobs/{job['id']}/path").json()
    paths = client.get(f"/v1/jobs/{job['id']}/paths").json()["paths"]  # the same, by walk id
    assert list(paths) == [str(walk_id)] and paths[str(walk_id)]["x_m"] == path["x_m"]
    (line,) = svg.iter(f"{SVG_NS}polyline")
    np.testing.assert_allclose(
        polyline_points(line), np.column_stack([path["x_m"], -np.array(path["y_m"])]), atol=0.005 + 1e-12
    )
    assert line.attrib["stroke"] == colours.BEST_PATH

    # Figures 9-10 from the stored entropy series
    series = client.get(f"/v1/jobs/{job['id']}/entropy-series").json()
    plots = {p.attrib["id"]: p for p in svg_elements(page, "plot")}
    for plot_id, key in (
        ("plot-map-entropy", "map_entropy"),
        ("plot-step-entropy-rate", "step_entropy_rate"),
        ("plot-hexes", "hexes"),
    ):
        (pts,) = next(iter(_plot_points(ET.tostring(plots[plot_id], encoding="unicode")).values()))
        np.testing.assert_allclose(pts[:, 0], series["step"], atol=0.01)
        span = float(plots[plot_id].attrib["data-y1"]) - float(plots[plot_id].attrib["data-y0"])
        np.testing.assert_allclose(pts[:, 1], series[key], atol=span * 1e-4)
    assert f'<span id="final-ess">{done["result"]["final_ess"]:,.1f} of 40 particles</span>' in page
    assert f'data-src="/v1/maps/{best_id}/render.svg?detail=0&amp;units=bits' in page
    assert "No snapshots were recorded" in page

    nats = client.get(f"/jobs/{job['id']}?units=nats").text
    plot = next(p for p in svg_elements(nats, "plot") if p.attrib["id"] == "plot-map-entropy")
    (pts,) = next(iter(_plot_points(ET.tostring(plot, encoding="unicode")).values()))
    span = float(plot.attrib["data-y1"]) - float(plot.attrib["data-y0"])
    np.testing.assert_allclose(pts[:, 1], np.array(series["map_entropy"]) * math.log(2), atol=span * 1e-4)
    assert (
        entropy_span(nats, f"map-entropy-{acc_id}")[0]
        == client.get(f"/v1/maps/{acc_id}/entropy?units=nats").json()["map_entropy"]
    )


def test_footslam_job_warns_of_a_map_fork_and_shows_the_learnt_odometry(client, worker, site_id):
    """A walk whose second half is turned by 35 deg (a heading error the filter cannot undo with 40
    particles) makes a map holding a turned copy of its corridors: the job result says so (fork_check,
    warnings) and so does its page; with self_calibrate the page shows the learnt odometry errors."""
    from tests.engine.test_forks import _paths

    _, forked = _paths(0)
    d = np.diff(forked, axis=0)
    csv = "dx_m,dy_m\n" + "\n".join(f"{a!r},{b!r}" for a, b in d.tolist()) + "\n"
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("forked.csv", csv)})
    assert r.status_code == 201, r.text
    params = {**SMALL, "heading_rw_sigma_rad": 0.001, "self_calibrate": True}
    job = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": r.json()["id"], "params": params})
    assert worker.run_once() == job.json()["id"]
    res = client.get(f"/v1/jobs/{job.json()['id']}").json()["result"]
    assert res["fork_check"]["forked"] and res["fork_check"]["overlap_frac"] > 0.25
    assert len(res["warnings"]) == 1 and "duplicated corridor" in res["warnings"][0]
    assert set(res["calibration"]) == {
        "heading_rw_sigma_rad",
        "heading_drift_rad_per_step",
        "scale_error_frac",
    }
    page = client.get(f"/jobs/{job.json()['id']}").text
    assert '<p class="warning" role="alert">warning: the map may hold a duplicated corridor' in page
    assert '<p class="calibration">learnt odometry errors: heading noise' in page


def test_hexagon_plot_counts_the_accumulated_maps_hexagons_and_says_so(client, worker, site_id, rng):
    """The FootSLAM page's hexagon series is the number of hexagons of the accumulated map (eq. 9) at
    each step: at a snapshot step it is that snapshot map's count, at the end the accumulated map's."""
    walk_id, _ = post_walk(client, site_id, rng, 60)
    params = {**SMALL, "snapshot_steps": [20, 40]}
    job = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk_id, "params": params, "seed": 4})
    assert job.status_code == 202, job.text
    job_id = job.json()["id"]
    worker.run_once()
    done = client.get(f"/v1/jobs/{job_id}").json()
    maps = {m["role"]: m for m in client.get(f"/v1/maps?job_id={job_id}").json()["items"]}
    page = client.get(f"/jobs/{job_id}").text
    plot = next(p for p in svg_elements(page, "plot") if p.attrib["id"] == "plot-hexes")
    title = plot.find(f"{SVG_NS}text[@class='plot-title']").text
    assert title == "Distinct hexagons in the accumulated map (eq. 9)"
    assert plot.find(f"{SVG_NS}text[@class='axis-label y']").text == "hexagons in accumulated map"
    ((pts,),) = _plot_points(ET.tostring(plot, encoding="unicode")).values()
    span = float(plot.attrib["data-y1"]) - float(plot.attrib["data-y0"])
    plotted = dict(zip(np.round(pts[:, 0]).astype(int).tolist(), pts[:, 1].tolist(), strict=True))
    for step in (20, 40):
        assert plotted[step] == pytest.approx(maps[f"snapshot-{step}"]["hexes"], abs=span * 1e-4)
    last = max(plotted)
    assert last == done["result"]["steps_done"]
    assert plotted[last] == pytest.approx(maps["accumulated"]["hexes"], abs=span * 1e-4)
    note = re.search(r'<p class="note" id="hexes-note">(.*?)</p>', page).group(1)
    assert "accumulated posterior map (eq. 9)" in note and "not a count of visits" in note
    assert f"The best particle's own map has {maps['best']['hexes']:,} hexagons." in note
    with client.app.state.session_factory() as s:
        resamples = data.job_artifacts(s, job_id)["ess"]["resample_steps"]
    marks = [float(v.attrib["data-x"]) for v in plot.iter(f"{SVG_NS}line[@class='vline']")]
    assert marks == ([float(k) for k in resamples] if len(resamples) <= 60 else [])


def test_snapshot_maps_show_the_best_path_up_to_their_step(client, worker, site_id, rng, session_factory):
    """Fig. 11: maps with role snapshot-<k> of a FootSLAM job, drawn with the best path cut at step k."""
    walk_id, csv = post_walk(client, site_id, rng, 60)
    job = client.post(
        "/v1/jobs", json={"kind": "footslam", "walk_id": walk_id, "params": SMALL, "seed": 5}
    ).json()
    worker.run_once()
    direct = FootSlam(parse_walk(csv), FootSlamParams.from_dict({**SMALL, "snapshot_steps": [20, 40]}), 5)
    for _ in direct:
        pass
    snaps = direct.result().snapshots
    assert sorted(snaps) == [20, 40]
    with session_factory() as s:
        ids = {
            k: map_service.add_map(
                s, m, site_id=site_id, origin="job", job_id=job["id"], role=f"snapshot-{k}", name=f"step {k}"
            ).id
            for k, m in snaps.items()
        }
        s.commit()
    page = client.get(f"/jobs/{job['id']}").text
    assert "No snapshots were recorded" not in page
    figures = {k: client.get(f"/v1/maps/{i}/entropy").json() for k, i in ids.items()}
    for k, map_id in ids.items():
        caption = re.search(
            rf'<img data-src="/v1/maps/{map_id}/render.svg[^"]*" alt="map {map_id}"></a>'
            r"<figcaption>(.*?)</figcaption>",
            page,
        )
        assert caption and caption.group(1).startswith(f"step k = {k}: {snaps[k].n_hexes:,} hexagons")
        assert f'data-value="{figures[k]["map_entropy"]!r}"' in caption.group(1)
    path = client.get(f"/v1/jobs/{job['id']}/path").json()
    root = ET.fromstring(client.get(f"/v1/maps/{ids[20]}/render.svg").text.split("\n", 1)[1])
    (line,) = root.iter(f"{SVG_NS}polyline")
    pts = polyline_points(line)
    assert len(pts) == 21
    np.testing.assert_allclose(
        pts, np.column_stack([path["x_m"][:21], -np.array(path["y_m"][:21])]), atol=0.005 + 1e-12
    )
    here = root.find(f".//{SVG_NS}circle[@class='here']")
    assert float(here.attrib["cx"]) == round(path["x_m"][20], 2) and float(here.attrib["cy"]) == round(
        -path["y_m"][20], 2
    )


def test_failed_and_cancelled_jobs_show_why(client, session_factory, site_id, rng):
    walk_id, _ = post_walk(client, site_id, rng, 20)
    with session_factory() as s:
        job = queue.enqueue(
            s, "footslam", site_id=site_id, inputs={"walk_id": walk_id}, params={}, max_attempts=1
        )
        s.commit()
        job_id = job.id
        _, token = queue.claim_next(s, "web-test", 30.0)
        assert queue.finish_failed(s, job_id, token, "ValueError: <bad> step", retry=False) == "failed"
    page = client.get(f"/jobs/{job_id}").text
    assert 'data-status="failed"' in page and "ValueError: &lt;bad&gt; step" in page and "<bad>" not in page
    assert f'href="/sites/{site_id}#walk-{walk_id}"' in page
    queued = client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk_id}).json()
    client.post(f"/v1/jobs/{queued['id']}/cancel")
    assert "The job was cancelled" in client.get(f"/jobs/{queued['id']}").text


# -- alignment and Turbo FeetSLAM pages -------------------------------------------------------------------
def test_alignment_job_page_plots_the_three_profiles(client, worker, site_id, rng):
    """Figs. 12-14 of an ``align`` job run by the worker: each profile's polyline maps back to the
    scores of the same search run directly."""
    q, _ = walked_map(rng, 160)
    p = q.transformed(0.35, 1.2, -0.8)
    pid, qid = upload_map(client, p, site_id), upload_map(client, q, site_id)
    params = {"rotation_step_deg": 5.0, "max_shift_m": 4.0}
    job = client.post(
        "/v1/jobs", json={"kind": "align", "map_id": pid, "reference_map_id": qid, "params": params}
    )
    assert job.status_code == 202, job.text
    job_id = job.json()["id"]
    worker.run_once()
    res = alignment.align_maps(p, q, rotation_step_deg=5.0, max_shift_m=4.0)
    doc = res.to_json_dict()
    page = client.get(f"/jobs/{job_id}").text
    plots = {e.attrib["id"]: e for e in svg_elements(page, "plot")}
    assert set(plots) == {"align-x", "align-y", "align-rotation"}
    for key, plot_id, axis in (
        ("profile_x", "align-x", np.array(doc["profile_x"]["tx_m"])),
        ("profile_y", "align-y", np.array(doc["profile_y"]["ty_m"])),
        ("profile_rotation", "align-rotation", np.degrees(doc["profile_rotation"]["rotation_rad"])),
    ):
        score = np.array(doc[key]["score"], float)
        ok = np.isfinite(score)
        got = np.vstack(next(iter(_plot_points(ET.tostring(plots[plot_id], encoding="unicode")).values())))
        span = float(plots[plot_id].attrib["data-y1"]) - float(plots[plot_id].attrib["data-y0"])
        np.testing.assert_allclose(got[:, 0], axis[ok], atol=1e-4 * max(1.0, np.ptp(axis[ok])))
        np.testing.assert_allclose(got[:, 1], score[ok], atol=span * 1e-4)
        vline = plots[plot_id].find(f"{SVG_NS}line[@class='vline']")
        best = {"align-x": res.tx_m, "align-y": res.ty_m, "align-rotation": math.degrees(res.rotation_rad)}[
            plot_id
        ]
        assert float(vline.attrib["data-x"]) == pytest.approx(best, abs=1e-12)
    assert f"rotate by {math.degrees(res.rotation_rad):.1f} deg" in page
    assert f'data-value="{res.score!r}"' in page
    aligned_id = client.get(f"/v1/jobs/{job_id}").json()["result"]["maps"]["aligned"]
    for map_id in (qid, pid, aligned_id):
        assert f'<img data-src="/v1/maps/{map_id}/render.svg' in page

    # the result: the aligned map the job stored drawn over Q, two colours, a legend
    (overlay,) = svg_elements(page, "overlay-svg")
    groups = {g.attrib["data-role"]: g for g in overlay.iter(f"{SVG_NS}g") if "data-role" in g.attrib}
    assert list(groups) == ["reference", "aligned"]
    assert groups["reference"].attrib["fill"] != groups["aligned"].attrib["fill"]

    def drawn(g):
        return {(int(e.attrib["data-q"]), int(e.attrib["data-r"])) for e in g.iter(f"{SVG_NS}path")}

    def stored(map_id):
        return {(h["q"], h["r"]) for h in client.get(f"/v1/maps/{map_id}/file").json()["hexes"]}

    assert drawn(groups["aligned"]) == stored(aligned_id) != stored(pid)  # P as moved, not as uploaded
    assert drawn(groups["reference"]) == stored(qid)
    # the aligned map is P moved by the transform found
    moved = alignment.apply_alignment(p, res)
    assert drawn(groups["aligned"]) == set(map(tuple, moved.qr.tolist()))
    both = len(stored(aligned_id) & stored(qid))
    legend = re.search(r'<ul class="overlay-keys">(.*?)</ul>', page).group(1)
    assert f'reference map Q: <a href="/maps/{qid}">map {qid}</a>' in legend
    assert f'map P moved by the best transform: <a href="/maps/{aligned_id}">map {aligned_id}</a>' in legend
    assert f"{len(stored(qid)):,} hexagons" in legend and f"in both: {both:,} hexagons" in legend
    for colour in (groups["reference"].attrib["fill"], groups["aligned"].attrib["fill"]):
        assert f"background:{colour}" in legend
    assert overlay.find(f".//{SVG_NS}g[@class='scale-bar']") is not None


@pytest.mark.slow  # a whole Turbo FeetSLAM run (15-35 s): scripts/test.sh runs it, plain pytest not
def test_turbo_feetslam_job_page_draws_each_walk_in_its_colour_and_the_rounds(client, worker, site_id):
    if "turbo_feetslam" not in REGISTRY:
        pytest.skip("the turbo_feetslam job kind is not available (its engine is missing)")
    from app.engine.sim import simulate_office

    sim = simulate_office(70, 11, n_walkers=2)
    ids = upload_walks(client, site_id, [w.walk for w in sim.walkers])
    params = {
        "rounds": 1,
        "processes": 1,
        "rotation_step_deg": 15.0,
        "max_shift_m": 10.0,
        "footslam": {"n_particles": 20},
    }
    r = client.post("/v1/jobs", json={"kind": "turbo_feetslam", "walk_ids": ids, "params": params, "seed": 2})
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    worker.run_once()
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "succeeded", job
    res = job["result"]
    merged_id = res["maps"]["merged"]
    page = client.get(f"/jobs/{job_id}").text
    (svg,) = svg_elements(page, "hexmap")
    assert len(hex_paths(svg)) == client.get(f"/v1/maps/{merged_id}").json()["hexes"]
    lines = list(svg.iter(f"{SVG_NS}polyline"))
    assert [ln.attrib["data-label"] for ln in lines] == [f"walk {i}" for i in ids]
    assert [ln.attrib["stroke"] for ln in lines] == [colours.path_colour(0), colours.path_colour(1)]
    with client.app.state.session_factory() as s:
        stored = data.job_artifacts(s, job_id)["paths"]
    for ln, wid in zip(lines, ids, strict=True):
        xy = np.column_stack([stored[str(wid)]["x_m"], -np.array(stored[str(wid)]["y_m"])])
        np.testing.assert_allclose(polyline_points(ln), xy, atol=0.005 + 1e-12)
    for f in res["rounds"]:
        assert (
            f'data-value="{f["map_entropy"]!r}"' in page
            and f'data-value="{f["step_entropy_rate"]!r}"' in page
        )
        if f["relative_map_entropy"] is not None:
            assert f'data-value="{f["relative_map_entropy"]!r}"' in page
    plot = next(p for p in svg_elements(page, "plot") if p.attrib["id"] == "plot-round-map-entropy")
    (pts,) = next(iter(_plot_points(ET.tostring(plot, encoding="unicode")).values()))
    span = float(plot.attrib["data-y1"]) - float(plot.attrib["data-y0"])
    np.testing.assert_allclose(pts[:, 1], [f["map_entropy"] for f in res["rounds"]], atol=span * 1e-4)
    for wid in ids:
        t = res["transforms"][str(wid)]
        row = (
            f"<td>{math.degrees(t['rotation_rad']):.1f}</td><td>{t['tx_m']:.3f}</td><td>{t['ty_m']:.3f}</td>"
        )
        assert row + f'<td><a href="/maps/{res["maps"]["walks"][str(wid)]}">' in page
    ref = res["reference_walk_id"]
    assert f"walk {ref} (common frame)" in page
    assert (
        entropy_span(page, f"map-entropy-{merged_id}")[0]
        == client.get(f"/v1/maps/{merged_id}/entropy").json()["map_entropy"]
    )
    # a walk's own map in the common frame carries only that walk's path, in its colour
    walk_map = ET.fromstring(
        client.get(f"/v1/maps/{res['maps']['walks'][str(ids[1])]}/render.svg").text.split("\n", 1)[1]
    )
    (line,) = walk_map.iter(f"{SVG_NS}polyline")
    assert line.attrib["data-label"] == f"walk {ids[1]}" and line.attrib["stroke"] == colours.path_colour(1)


def test_stored_maps_are_read_back_exactly(client, rng, session_factory):
    tmap = TransitionMap.from_crossings(*np.array([[0, 0, 0], [3, -2, 4], [-1, 5, 2]]).T, [0.25, 1.5, 7.0])
    for m in (tmap, walked_map(rng)[0], TransitionMap.empty(0.7, 1.1)):
        map_id = upload_map(client, m)
        with scope.internal(), session_factory() as s:
            got = data.stored_map(s, map_id)
        assert got.equals(tm.loads(client.get(f"/v1/maps/{map_id}/file").content)) and got.equals(m)


def test_index_and_site_pages_list_sites_walks_maps_and_jobs(client, rng):
    site = client.post("/v1/sites", json={"name": '<b>"Lab" & co</b>', "description": "2nd floor"}).json()
    walk_id, _ = post_walk(client, site["id"], rng, 30)
    map_id = upload_map(client, walked_map(rng)[0], site["id"])
    loose_id = upload_map(client, walked_map(rng)[0])
    job = client.post("/v1/jobs", json={"kind": "transform_map", "map_id": map_id}).json()
    index = client.get("/").text
    assert "&lt;b&gt;&quot;Lab&quot; &amp; co&lt;/b&gt;" in index and '<b>"Lab"' not in index
    assert (
        f'<a href="/sites/{site["id"]}"' in index
        and f'<a href="/jobs/{job["id"]}">job {job["id"]}</a>' in index
    )
    assert f'<a href="/maps/{loose_id}?units=bits">map {loose_id}</a>' in index  # maps without a site
    assert 'data-action="create-site"' in index and 'data-action="upload-map"' in index
    row = re.search(rf'<a href="/sites/{site["id"]}".*?</tr>', index).group(0)
    assert re.findall(r"<td>(\d+)</td>", row) == ["1", "1", "1"]  # walks, maps, jobs

    page = client.get(f"/sites/{site['id']}?units=nats").text
    assert f'data-action="upload-walk" data-site-id="{site["id"]}"' in page
    assert f'data-action="run-footslam" data-walk-id="{walk_id}"' in page
    if "turbo_feetslam" in REGISTRY:
        assert f'<input type="checkbox" name="walk_ids" value="{walk_id}" checked>' in page
    if "align" in REGISTRY:
        assert f'<select name="map_id"><option value="{map_id}">map {map_id} </option>' in page
    fig = client.get(f"/v1/maps/{map_id}/entropy?units=nats").json()
    assert f'data-value="{fig["map_entropy"]!r}" data-units="nats">{fig["map_entropy"]:.4f} nats' in page
    assert f'<a href="/maps/{loose_id}' not in page


def test_long_names_are_cut_on_the_pages_with_the_full_name_in_title(client, rng):
    """Every place a user-given name shows (sites, walks, maps, breadcrumbs, form choices) cuts it with
    an ellipsis and carries the whole name in ``title`` (the browser test checks the page width)."""
    long = {k: (k[0].upper() + "x" * 199) for k in ("site", "walk", "map")}
    site = client.post("/v1/sites", json={"name": long["site"], "description": "d" * 300}).json()
    csv = steps_csv(random_walk_steps(rng, 30))
    r = client.post(
        "/v1/walks", data={"site_id": site["id"], "name": long["walk"]}, files={"file": ("w.csv", csv)}
    )
    assert r.status_code == 201, r.text
    body = tm.dumps(walked_map(rng)[0])
    r = client.post(
        f"/v1/maps?site_id={site['id']}&name={long['map']}",
        content=body,
        headers={"content-type": "application/json"},
    )
    map_id = r.json()["id"]
    upload_map(client, walked_map(rng)[0], site["id"])  # a second map: the align form is offered
    index = client.get("/").text
    assert f'<a href="/sites/{site["id"]}" class="name" title="{long["site"]}">{long["site"]}</a>' in index
    assert f'<option value="{site["id"]}" title="{long["site"]}">{long["site"][:47]}\u2026</option>' in index
    assert f'<span class="name text" title="{"d" * 300}">' in index  # the description in the list
    page = client.get(f"/sites/{site['id']}").text
    cut = '<span class="name" title="{0}">{0}</span>'
    assert cut.format(long["walk"]) in page  # the walks table and the Turbo FeetSLAM form
    assert page.count(cut.format(long["walk"])) == (2 if "turbo_feetslam" in REGISTRY else 1)
    assert cut.format(long["map"]) in page  # the maps table
    assert f'<p class="lead">{"d" * 300}</p>' in page  # the description, wrapped (CSS below)
    assert f'<a href="/sites/{site["id"]}" class="name" title="{long["site"]}">' in page  # breadcrumbs
    if "align" in REGISTRY:
        cut_map = long["map"][:47] + "\u2026"
        assert f'<option value="{map_id}" title="{long["map"]}">map {map_id} {cut_map}</option>' in page
    css = client.get("/static/web.css").text
    rule = re.search(r"\.name \{([^}]*)\}", css).group(1)
    for decl in ("max-width: 24em", "overflow: hidden", "text-overflow: ellipsis", "white-space: nowrap"):
        assert decl in rule
    map_page = client.get(f"/maps/{map_id}").text
    assert f"<h1>Map {map_id}: {long['map']}</h1>" in map_page
    assert re.search(r"h1, [^{]*\{ overflow-wrap: anywhere; \}", css)


def test_unknown_ids_give_html_error_pages_and_static_files_are_served(client):
    r = client.get("/maps/4242")
    assert r.status_code == 404 and r.headers["content-type"].startswith("text/html")
    assert "map 4242 does not exist" in r.text
    assert client.get("/sites/77").status_code == 404 and client.get("/jobs/5").status_code == 404
    assert client.get("/jobs/5/results").status_code == 404
    assert client.get("/maps/abc").status_code == 422
    js = client.get("/static/web.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    # every request of the page script goes through its one helper (an API key is one change later)
    assert len(re.findall(r"\bfetch\(", js.text)) == 1 and "async function request(" in js.text
    assert client.get("/static/web.css").headers["content-type"].startswith("text/css")
    assert (
        client.get("/static/../main.py").status_code == 404
        and client.get("/static/nope.js").status_code == 404
    )
    version = re.search(r'/static/web.js\?v=(\w+)"', client.get("/").text).group(1)
    assert len(version) == 10


def test_large_pages_are_compressed(client):
    tmap = TransitionMap.from_path(np.cumsum(random_walk_steps(np.random.default_rng(1), 400), axis=0))
    map_id = upload_map(client, tmap)
    plain = client.get(f"/maps/{map_id}", headers={"accept-encoding": "identity"})
    zipped = client.get(f"/maps/{map_id}", headers={"accept-encoding": "gzip"})
    assert "content-encoding" not in plain.headers and zipped.headers["content-encoding"] == "gzip"
    assert zipped.text == plain.text and int(zipped.headers["content-length"]) < len(plain.content) / 3


# -- access keys: the login page, redirects, what a site key's pages list ---------------------------------
def test_login_page_is_public_and_pages_without_a_valid_key_go_to_it(anonymous, client, site_id):
    r = anonymous.get("/login")
    assert r.status_code == 200 and "script-src 'self'" in r.headers["content-security-policy"]
    assert '<form class="card login" data-action="login"' in r.text
    assert re.findall(r"<input[^>]*>", r.text) == [
        '<input type="password" name="key" required autocomplete="current-password" spellcheck="false">'
    ]
    assert 'data-action="logout"' not in r.text and "<script>" not in r.text
    assert anonymous.get("/static/web.js").status_code == 200
    browser = {"accept": "text/html,application/xhtml+xml"}
    for path, target in (
        ("/", "/login?next=/"),
        (f"/sites/{site_id}?units=nats", f"/login?next=/sites/{site_id}%3Funits%3Dnats"),
        ("/maps/3", "/login?next=/maps/3"),
    ):
        r = anonymous.get(path, headers=browser, follow_redirects=False)
        assert (r.status_code, r.headers["location"]) == (303, target)
    anonymous.cookies.set("feetslam_key", "fs_000000000000_" + "A" * 43)
    r = anonymous.get("/", headers=browser, follow_redirects=False)
    assert (r.status_code, r.headers["location"]) == (303, "/login?next=/")
    assert anonymous.get("/v1/sites").status_code == 401  # the API itself answers 401, not a redirect
    page = client.get(f"/sites/{site_id}")
    assert page.status_code == 200
    assert '<button type="button" class="logout" data-action="logout">log out</button>' in page.text


def test_the_login_cookie_opens_the_pages_and_logging_out_closes_them(app, admin_key):
    from fastapi.testclient import TestClient

    browser = {"accept": "text/html"}
    with TestClient(app) as c:
        assert c.post("/v1/session", json={"key": admin_key + "x"}).status_code == 401
        assert c.get("/", headers=browser, follow_redirects=False).status_code == 303
        r = c.post("/v1/session", json={"key": admin_key})
        assert r.status_code == 204 and "httponly" in r.headers["set-cookie"].lower()
        assert c.get("/", headers=browser).status_code == 200
        assert c.delete("/v1/session").status_code == 204
        assert c.get("/", headers=browser, follow_redirects=False).status_code == 303


def test_page_script_polls_every_unfinished_status_and_keeps_one_fetch(anonymous):
    from app.db.models import ACTIVE_STATUSES

    js = anonymous.get("/static/web.js").text
    active = re.search(r"const ACTIVE = \[([^\]]*)\];", js).group(1)
    assert re.findall(r'"(\w+)"', active) == list(ACTIVE_STATUSES)
    assert len(re.findall(r"\bfetch\(", js)) == 1
    assert 'request(SESSION, {\n        method: "POST",' in js


def test_job_lists_hide_turbo_child_jobs_and_a_site_key_sees_its_own_site_only(
    client, app, session_factory, site_id
):
    from fastapi.testclient import TestClient

    other = client.post("/v1/sites", json={"name": "other building"}).json()["id"]
    with session_factory() as s:
        parent = queue.enqueue(
            s, "turbo_feetslam", site_id=site_id, inputs={"walk_ids": [1, 2]}, params={}, max_attempts=1
        )
        s.flush()
        parent.status = "waiting"
        child = queue.enqueue(
            s, "turbo_footslam_run", site_id=site_id, inputs={}, params={}, max_attempts=1,
            parent_id=parent.id,
        )  # fmt: skip
        foreign = queue.enqueue(s, "transform_map", site_id=other, inputs={}, params={}, max_attempts=1)
        s.commit()
        ids = parent.id, child.id, foreign.id
    p_id, c_id, f_id = ids
    listed = client.get(f"/v1/jobs?parent_id={p_id}").json()["items"]
    assert [j["id"] for j in listed] == [c_id]  # the child exists, the pages just do not list it
    for path in ("/", f"/sites/{site_id}"):
        page = client.get(path).text
        assert f'<a href="/jobs/{p_id}">' in page and f'<a href="/jobs/{c_id}">' not in page
    row = re.search(rf'<a href="/sites/{site_id}".*?</tr>', client.get("/").text).group(0)
    assert re.findall(r"<td>(\d+)</td>", row) == ["0", "0", "1"]  # walks, maps, jobs (the parent only)
    head = client.get(f"/jobs/{p_id}").text
    assert 'data-status="waiting"' in head and 'data-action="cancel-job"' in head

    loose_id = upload_map(client, TransitionMap.empty())  # a map of no site: global keys' only
    reader = make_key(session_factory, site_id, "reader")
    with TestClient(app, headers={"Authorization": f"Bearer {reader}"}) as c:
        index = c.get("/").text
        assert f'<a href="/jobs/{p_id}">' in index and f'<a href="/jobs/{f_id}">' not in index
        assert f'<a href="/sites/{other}"' not in index and f"/maps/{loose_id}?units" not in index
        assert c.get(f"/sites/{other}").status_code == 404


def _form_fields(page: str, action: str) -> dict[str, dict]:
    """Name -> {"default": value or selected option, "options": [...]} of a form's inputs and selects."""
    form = re.search(rf'<form[^>]*data-action="{action}".*?</form>', page, re.S).group(0)
    fields = {}
    for m in re.finditer(r"<input ([^>]*)>", form):
        attrs = dict(re.findall(r'(\w+)="([^"]*)"', m.group(1)))
        if attrs.get("type") not in ("file", "hidden"):
            fields[attrs["name"]] = {"default": attrs.get("value"), "options": None}
    for m in re.finditer(r'<select name="(\w+)">(.*?)</select>', form, re.S):
        options = re.findall(r'<option value="([^"]*)"', m.group(2))
        selected = re.search(r'<option value="([^"]*)" selected>', m.group(2)).group(1)
        fields[m.group(1)] = {"default": selected, "options": options}
    return fields


def test_upload_walk_form_offers_the_apis_imu_fields_and_its_defaults_work(client, worker, site_id):
    """The page's form fields are the uploadWalk operation's, with its defaults and choices, and a raw IMU
    recording sent with those defaults becomes a ready walk."""
    from app.engine.sim import imu_signal

    fields = _form_fields(client.get(f"/sites/{site_id}").text, "upload-walk")
    op = client.app.openapi()["paths"]["/v1/walks"]["post"]
    ref = op["requestBody"]["content"]["multipart/form-data"]["schema"]["$ref"].rsplit("/", 1)[1]
    props = client.app.openapi()["components"]["schemas"][ref]["properties"]
    imu = {"time_col", "accel_cols", "accel_units", "gyro_cols", "gyro_units", "rate_hz"}
    zupt = {k for k in fields if k.startswith("zupt.")}
    fields = {k: f for k, f in fields.items() if k not in zupt}
    assert set(fields) == {"name", "format", "columns"} | imu
    # every ZUPT parameter is offered (a number input whose placeholder is its default, or a choice)
    page = client.get(f"/sites/{site_id}").text
    zschema = client.app.openapi()["components"]["schemas"]["ZuptParams"]["properties"]
    offered = {}
    for tag in re.findall(r"<input ([^>]*)>", page):
        attrs = dict(re.findall(r'(\w+)="([^"]*)"', tag))
        if attrs.get("name", "").startswith("zupt."):
            offered[attrs["name"][5:]] = attrs["placeholder"]
    offered.update((k, "") for k in re.findall(r'<select name="zupt\.(\w+)">', page))
    assert set(offered) == set(zschema) and len(offered) >= 30
    for key, placeholder in offered.items():
        default = zschema[key].get("default")
        if placeholder:
            assert placeholder == ("estimated" if default is None else f"{default:g}"), key
        else:
            assert zschema[key].get("enum") or "enum" in str(zschema[key]), key
    for name, f in fields.items():
        assert name in props
        if name not in ("name", "columns", "rate_hz"):  # no default: the file's name, its header row, rate
            assert f["default"] == props[name]["default"], name
        if f["options"] is not None:
            assert f["options"] == props[name]["enum"], name

    sim = imu_signal.simulate_walk_imu(np.random.default_rng(4), 5)
    cols = np.column_stack((sim.t_s, sim.accel_mps2, sim.gyro_radps))
    header = ",".join(fields[c]["default"] for c in ("time_col", "accel_cols", "gyro_cols"))
    csv = header + "\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in cols) + "\n"
    form = {k: f["default"] for k, f in fields.items() if f["default"] is not None}
    form.update(site_id=site_id, format="imu")
    r = client.post("/v1/walks", data=form, files={"file": ("rec.csv", csv)})
    assert r.status_code == 201, r.text
    walk = r.json()
    assert walk["status"] == "pending"
    assert worker.run_once() == walk["job_id"]
    done = client.get(f"/v1/walks/{walk['id']}").json()
    assert done["status"] == "ready" and done["n_steps"] == 5
