"""The drawing code of the browser view, checked against independent computations: hexagon vertices
from trigonometry, colour bins from thresholds in count space, plot points mapped back to data, PNG
pixels against brute-force point-in-hexagon tests and a hand-written PNG decoder."""

from __future__ import annotations

import math
import re
import struct
import xml.etree.ElementTree as ET
import zlib

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine import entropy, hexgrid
from app.engine.transition_map import TransitionMap
from app.web import colours, plots, png, scale
from app.web.samples import disc_map
from app.web.svg_map import HexLayer, MapPath, OverlayMap, fmt_entropy, hex_map_svg, overlay_svg, view_box_m
from tests.helpers import random_walk_steps

SVG_NS = "{http://www.w3.org/2000/svg}"


def layer_of(tmap: TransitionMap, units: str = "bits") -> HexLayer:
    """The layer with per-hexagon entropies from scipy (eq. 28 = scipy's Dirichlet entropy, eq. 31)."""
    base = 2.0 if units == "bits" else math.e
    h = np.array([scipy.stats.dirichlet(u).entropy() for u in tmap.u()]) / math.log(base)
    s = scipy.stats.entropy(tmap.u(), axis=1, base=base)
    return HexLayer(tmap.qr, tmap.counts, h, np.atleast_1d(s), units, tmap.hex_radius_m)


@pytest.fixture
def walked(rng) -> tuple[TransitionMap, np.ndarray]:
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, 150), axis=0)])
    return TransitionMap.from_path(xy), xy


def parse(svg: str) -> ET.Element:
    return ET.fromstring(svg)


def hex_paths(root: ET.Element) -> list[ET.Element]:
    return [p for p in root.iter(f"{SVG_NS}path") if "data-q" in p.attrib]


def _scale(root: ET.Element) -> tuple[float, float]:
    group = root.find(f"{SVG_NS}g[@class='hexes']")
    sx, sy = map(float, re.fullmatch(r"scale\(([-\d.]+) ([-\d.]+)\)", group.attrib["transform"]).groups())
    return sx, sy


def vertices_m(d: str, sx: float, sy: float) -> np.ndarray:
    """Absolute vertices (6, 2) in metres (y up) of a hexagon path ``M x y l.. v.. z``."""
    tokens = re.findall(r"[MlvZz]|-?\d+", d)
    x = y = 0
    pts, i, cmd = [], 0, None
    while i < len(tokens):
        t = tokens[i]
        if t in "MlvZz":
            cmd, i = t, i + 1
            continue
        if cmd == "M":
            x, y = int(tokens[i]), int(tokens[i + 1])
            i += 2
        elif cmd == "l":
            x, y = x + int(tokens[i]), y + int(tokens[i + 1])
            i += 2
        elif cmd == "v":
            y += int(tokens[i])
            i += 1
        pts.append((x, y))
    return np.array([(px * sx, -py * sy) for px, py in pts])


# -- hexagon geometry and attributes --------------------------------------------------------------------
def test_every_hexagon_is_drawn_at_its_centre_with_the_six_vertices_of_the_grid(walked):
    tmap, _ = walked
    root = parse(hex_map_svg(layer_of(tmap)))
    paths = hex_paths(root)
    assert len(paths) == tmap.n_hexes == int(root.attrib["data-hexes"])
    sx, sy = _scale(root)
    radius = tmap.hex_radius_m
    angles = np.radians(30 + 60 * np.arange(6))
    corner = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for p in paths:
        q, r = int(p.attrib["data-q"]), int(p.attrib["data-r"])
        cx, cy = hexgrid.hex_to_point(q, r, radius)
        got = vertices_m(p.attrib["d"], sx, sy)
        expect = np.array([cx, cy]) + corner
        # same six points, any order (rounded away the 7-digit scale)
        got_sorted = got[np.lexsort((np.round(got[:, 1], 5), np.round(got[:, 0], 5)))]
        exp_sorted = expect[np.lexsort((np.round(expect[:, 1], 5), np.round(expect[:, 0], 5)))]
        np.testing.assert_allclose(got_sorted, exp_sorted, atol=1e-6)


def test_hexagon_attributes_carry_counts_and_entropies(walked):
    tmap, _ = walked
    layer = layer_of(tmap, "nats")
    root = parse(hex_map_svg(layer))
    by_qr = {(int(p.attrib["data-q"]), int(p.attrib["data-r"])): p for p in hex_paths(root)}
    assert set(by_qr) == set(map(tuple, tmap.qr.tolist()))
    for i, (q, r) in enumerate(tmap.qr.tolist()):
        p = by_qr[(q, r)]
        counts = np.array(p.attrib["data-c"].split(), float)
        np.testing.assert_allclose(counts, tmap.counts[i], rtol=5e-6)
        h = scipy.stats.dirichlet(tmap.u()[i]).entropy()  # nats
        assert p.attrib["data-h"] == fmt_entropy(h)
        assert p.attrib["data-s"] == fmt_entropy(scipy.stats.entropy(tmap.u()[i]))
    assert root.attrib["data-units"] == "nats"


def test_fractional_counts_are_shown_to_six_significant_digits():
    tmap = TransitionMap.from_crossings([0], [0], [0], [0.123456789])
    root = parse(hex_map_svg(layer_of(tmap)))
    assert [p.attrib["data-c"] for p in hex_paths(root)] == ["0.123457 0 0 0 0 0", "0 0 0 0.123457 0 0"]


def test_start_hexagon_is_red_and_paths_are_drawn_in_metres(walked):
    tmap, xy = walked
    path = MapPath("best", xy, "#123456")
    root = parse(hex_map_svg(layer_of(tmap), [path], here_m=(1.25, -2.5)))
    start = root.find(f".//{SVG_NS}path[@class='start']")
    sx, sy = _scale(root)
    np.testing.assert_allclose(vertices_m(start.attrib["d"], sx, sy).mean(axis=0), [0.0, 0.0], atol=1e-9)
    css = root.find(f"{SVG_NS}style").text
    assert f".hexmap .hexes path.start{{fill:{colours.START_RED}" in css
    line = root.find(f".//{SVG_NS}polyline")
    assert line.attrib["stroke"] == "#123456" and line.attrib["data-label"] == "best"
    pts = np.array([tuple(map(float, p.split(","))) for p in line.attrib["points"].split()])
    np.testing.assert_allclose(pts, np.column_stack([xy[:, 0], -xy[:, 1]]), atol=0.005 + 1e-12)
    here = root.find(f".//{SVG_NS}circle[@class='here']")
    assert (float(here.attrib["cx"]), float(here.attrib["cy"])) == (1.25, 2.5)


def test_no_start_hexagon_on_an_empty_map_and_an_unknown_shade_is_refused():
    empty = TransitionMap.empty()
    root = parse(hex_map_svg(HexLayer(empty.qr, empty.counts, np.zeros(0), np.zeros(0), "bits", 0.5)))
    assert hex_paths(root) == [] and root.find(f".//{SVG_NS}path[@class='start']") is None
    with pytest.raises(ValueError, match="shade must be one of"):
        hex_map_svg(layer_of(TransitionMap.from_crossings([0], [0], [1])), shade="blue")


def test_view_box_holds_every_vertex_and_path_point(walked):
    tmap, xy = walked
    far = np.array([[30.0, -40.0], [31.0, -41.0]])
    layer = layer_of(tmap)
    x0, y0, w, h = view_box_m(layer, [MapPath("a", xy, "#000"), MapPath("b", far, "#000")])
    c = layer.centres_m()
    verts_x = np.concatenate([c[:, 0] - math.sqrt(3) / 2 * 0.5, c[:, 0] + math.sqrt(3) / 2 * 0.5, far[:, 0]])
    verts_y = -np.concatenate([c[:, 1] - 0.5, c[:, 1] + 0.5, far[:, 1]])
    assert x0 < verts_x.min() and x0 + w > verts_x.max()
    assert y0 < verts_y.min() and y0 + h > verts_y.max()


# -- colours ------------------------------------------------------------------------------------------
def _luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(float) @ np.array([0.2126, 0.7152, 0.0722])


def test_visit_bins_follow_log_thresholds_in_count_space(rng):
    c = np.where(rng.random(500) < 0.2, 0.0, rng.exponential(5.0, 500))
    bins, lo, hi = colours.visit_bins(c)
    assert (lo, hi) == (0.0, c.max())
    thresholds = np.expm1(np.arange(1, colours.N_BINS - 1) / (colours.N_BINS - 1) * np.log1p(c.max()))
    expect = np.where(c > 0, 1 + np.searchsorted(thresholds, c, side="right"), 0)
    np.testing.assert_array_equal(bins, expect)
    assert bins.max() == colours.N_BINS - 1 and bins[c == c.max()].item() == colours.N_BINS - 1


def test_linear_bins_are_equal_width_and_clipped(rng):
    v = rng.uniform(-8.0, -4.0, 400)
    bins = colours.linear_bins(v, -7.0, -5.0)
    edges = np.linspace(-7.0, -5.0, colours.N_BINS + 1)[1:-1]
    np.testing.assert_array_equal(bins, np.digitize(v, edges))
    assert np.all(colours.linear_bins(v, 1.0, 1.0) == colours.N_BINS // 2)


def test_dark_means_known_in_every_palette_and_css_uses_the_palettes():
    visits = colours.PALETTES["visits"]
    assert np.all(np.diff(_luminance(visits[1:])) < 0)  # more crossings: darker
    for mode in ("map_entropy", "step_entropy"):
        assert np.all(np.diff(_luminance(colours.PALETTES[mode])) > 0)  # higher entropy: lighter
    svg = hex_map_svg(layer_of(TransitionMap.from_crossings([0], [0], [0])))
    css = parse(svg).find(f"{SVG_NS}style").text
    for mode, prefix in colours.SHADE_PREFIX.items():
        for b, rgb in enumerate(colours.PALETTES[mode]):
            assert f".hexmap.shade-{mode} .{prefix}{b}{{fill:{colours.css_colour(rgb)}}}" in css


def test_each_hexagon_is_classed_with_its_bin_in_every_mode(walked):
    tmap, _ = walked
    layer = layer_of(tmap)
    root = parse(hex_map_svg(layer, shade="step_entropy"))
    assert root.attrib["class"] == "hexmap shade-step_entropy"
    sh = layer.shading()
    got = np.array([[int(c[1:]) for c in p.attrib["class"].split()] for p in hex_paths(root)])
    np.testing.assert_array_equal(got, np.stack([sh[m].bins for m in colours.SHADES], axis=1))
    # step entropy spans its full range 0 .. log2 6 bits
    assert (sh["step_entropy"].lo, sh["step_entropy"].hi) == (0.0, math.log2(6))
    np.testing.assert_array_equal(
        sh["step_entropy"].bins,
        np.clip(np.floor(layer.step_entropy / math.log2(6) * colours.N_BINS), 0, colours.N_BINS - 1),
    )


# -- plots --------------------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(
    lo=st.floats(-1e6, 1e6, allow_nan=False),
    span=st.floats(1e-6, 1e6, allow_nan=False),
    max_ticks=st.integers(2, 10),
)
def test_nice_axis_covers_the_data_with_round_steps(lo, span, max_ticks):
    hi = lo + span
    ax = plots.nice_axis(lo, hi, max_ticks)
    ticks = np.array(ax.ticks)
    step = plots.nice_step(hi - lo, max_ticks)
    resolution = 8 * np.spacing(max(abs(lo), abs(hi)))  # what float64 can tell apart at this magnitude
    slack = max(resolution, 1e-9 * step)  # nice_axis ignores data beyond a tick by < 1e-9 step (float noise)
    assert ax.lo <= lo + slack and ax.hi >= hi - slack
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 5, 10)) < 1e-9
    assert step * max_ticks >= (hi - lo) * (1 - 1e-12)  # at most max_ticks intervals span the data
    np.testing.assert_allclose(np.diff(ticks), step, rtol=1e-9, atol=resolution)
    assert len(ticks) - 1 <= max_ticks + 2  # widening to whole steps adds at most one per side


def test_counts_get_whole_number_ticks():
    assert plots.nice_axis(0, 2, min_step=1.0).ticks == (0.0, 1.0, 2.0)
    assert plots.nice_axis(0, 2).ticks == (0.0, 0.5, 1.0, 1.5, 2.0)
    svg = plots.line_plot([plots.Series("r", np.arange(3.0), np.arange(3.0))], title="", x_label="round",
                          y_label="y", integer_x=True)  # fmt: skip
    assert [t.text for t in parse(svg).iter(f"{SVG_NS}text") if t.attrib.get("class") == "tick x"] == [
        "0",
        "1",
        "2",
    ]


def _plot_points(svg: str) -> dict[str, list[np.ndarray]]:
    """Data coordinates of every polyline, mapped back through the plot's axis ranges."""
    root = parse(svg)
    a = {k: float(v) for k, v in root.attrib.items() if k.startswith("data-")}
    out: dict[str, list[np.ndarray]] = {}
    for line in root.iter(f"{SVG_NS}polyline"):
        px = np.array([tuple(map(float, p.split(","))) for p in line.attrib["points"].split()])
        x = a["data-x0"] + (px[:, 0] - a["data-left"]) / (a["data-right"] - a["data-left"]) * (
            a["data-x1"] - a["data-x0"]
        )
        y = a["data-y0"] + (a["data-bottom"] - px[:, 1]) / (a["data-bottom"] - a["data-top"]) * (
            a["data-y1"] - a["data-y0"]
        )
        out.setdefault(line.attrib["data-series"], []).append(np.column_stack([x, y]))
    return out


def test_line_plot_points_map_back_to_the_data_and_nans_break_the_line(rng):
    x = np.arange(0, 150, 10.0)
    y = -7.04 + np.cumsum(rng.normal(0, 0.05, len(x)))
    y2 = y.copy()
    y2[5:7] = np.nan
    svg = plots.line_plot(
        [plots.Series("a", x, y), plots.Series("b", x, y2, "#f00")],
        title="t <&>",
        x_label="step k",
        y_label="map entropy (bits)",
        vlines=[plots.VLine(42.0, "here")],
    )
    got = _plot_points(svg)
    root = parse(svg)
    a = root.attrib
    tol_x = 0.006 * (float(a["data-x1"]) - float(a["data-x0"])) / (int(a["data-right"]) - int(a["data-left"]))
    tol_y = 0.006 * (float(a["data-y1"]) - float(a["data-y0"])) / (int(a["data-bottom"]) - int(a["data-top"]))
    (pa,) = got["a"]
    np.testing.assert_allclose(pa[:, 0], x, atol=tol_x)
    np.testing.assert_allclose(pa[:, 1], y, atol=tol_y)
    first, second = got["b"]
    np.testing.assert_allclose(first[:, 1], y[:5], atol=tol_y)
    np.testing.assert_allclose(second[:, 1], y[7:], atol=tol_y)
    assert root.find(f"{SVG_NS}text[@class='plot-title']").text == "t <&>"
    ticks = [float(t.text) for t in root.iter(f"{SVG_NS}text") if t.attrib.get("class") == "tick x"]
    assert ticks[0] <= x.min() and ticks[-1] >= x.max()
    vline = root.find(f"{SVG_NS}line[@class='vline']")
    assert float(vline.attrib["data-x"]) == 42.0


def test_minmax_decimation_keeps_the_envelope(rng):
    y = np.cumsum(rng.normal(size=20_000))
    y[1234] = 1e3
    x = np.arange(len(y), dtype=float)
    dx, dy = plots.minmax_decimate(x, y, 500)
    assert len(dx) <= 502 and dx[0] == 0 and dx[-1] == len(y) - 1
    assert dy.max() == 1e3 and dy.min() == y.min()
    np.testing.assert_array_equal(dy, y[dx.astype(int)])  # only original points, in order
    assert np.all(np.diff(dx) > 0)
    edges = np.linspace(0, len(y), 251).astype(int)
    for a, b in zip(edges[:-1], edges[1:], strict=True):  # every bucket's extremes are kept
        kept = dy[(dx >= a) & (dx < b)]
        assert kept.max() == y[a:b].max() and kept.min() == y[a:b].min()


# -- PNG ----------------------------------------------------------------------------------------------
def decode_png(data: bytes) -> np.ndarray:
    """A minimal PNG reader for 8-bit RGB, filter 0 (what encode_png writes), checking every CRC."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, size = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, kind
        if kind == b"IHDR":
            w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
            assert (depth, ctype, interlace) == (8, 2, 0)
            size = (h, w)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    h, w = size
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    assert np.all(rows[:, 0] == 0)
    return rows[:, 1:].reshape(h, w, 3)


def test_png_round_trips_through_an_independent_decoder(rng):
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    np.testing.assert_array_equal(decode_png(png.encode_png(img)), img)
    with pytest.raises(ValueError):
        png.encode_png(np.zeros((4, 4), np.uint8))


def test_rasterised_pixels_take_the_colour_of_the_hexagon_that_contains_them(rng):
    tmap = disc_map(60, rng)
    layer = layer_of(tmap)
    ppm = 24.0
    img = png.rasterise(layer, shade="map_entropy", px_per_m=ppm)
    x0, y0, w, h = view_box_m(layer)
    assert img.shape == (math.ceil(h * ppm), math.ceil(w * ppm), 3)
    rows = rng.integers(0, img.shape[0], 1500)
    cols = rng.integers(0, img.shape[1], 1500)
    px = x0 + (cols + 0.5) / ppm
    py = -(y0 + (rows + 0.5) / ppm)
    c = layer.centres_m()
    # brute force: |n_k . (p - c)| <= apothem for the three side normals <=> p inside hexagon c
    d = np.stack([px[:, None] - c[None, :, 0], py[:, None] - c[None, :, 1]], axis=-1)
    proj = np.abs(d @ hexgrid.EDGE_NORMALS[:3].T).max(axis=-1)
    apothem = math.sqrt(3) / 2 * 0.5
    inside = proj <= apothem
    margin = (apothem - proj.min(axis=1)) * ppm  # distance to the nearest side, pixels (if inside)
    bins = layer.shading()["map_entropy"].bins
    checked = {"outside": 0, "inside": 0, "start": 0}
    for i in range(len(rows)):
        hit = np.flatnonzero(inside[i])
        colour = img[rows[i], cols[i]]
        if len(hit) == 0:
            if np.all(proj[i] > apothem + 1.0 / ppm):
                assert tuple(colour) == png.BACKGROUND
                checked["outside"] += 1
            continue
        if margin[i] < 1.0:  # on an outline
            continue
        (j,) = hit
        if tuple(tmap.qr[j]) == (0, 0):
            assert tuple(colour) == colours._rgb(colours.START_RED)
            checked["start"] += 1
        else:
            assert tuple(colour) == tuple(colours.PALETTES["map_entropy"][bins[j]])
            checked["inside"] += 1
    assert checked["outside"] > 100 and checked["inside"] > 500 and checked["start"] > 5, checked


def test_rasterised_path_is_drawn_in_its_colour(walked):
    tmap, xy = walked
    layer = layer_of(tmap)
    path = MapPath("p", xy, "#00ff00")
    ppm = 20.0
    img = png.rasterise(layer, [path], px_per_m=ppm)
    x0, y0, _, _ = view_box_m(layer, [path])
    mid = 0.5 * (xy[:-1] + xy[1:])  # segment midpoints lie on the drawn line
    col = np.floor((mid[:, 0] - x0) * ppm).astype(int)
    row = np.floor((-mid[:, 1] - y0) * ppm).astype(int)
    assert np.all(np.all(img[row, col] == (0, 255, 0), axis=1))
    assert png.image_size_px(layer, [path], ppm) == (img.shape[1], img.shape[0])


def test_default_scale_caps_the_image_side():
    layer = layer_of(disc_map(3000, np.random.default_rng(3)))
    ppm = png.default_px_per_m(layer)
    w, h = png.image_size_px(layer, (), ppm)
    assert max(w, h) <= png.DEFAULT_MAX_SIDE_PX + 1 and ppm <= png.DEFAULT_PX_PER_M


def test_layer_entropies_are_eq_28_and_31():
    """HexLayer from scipy (this file's oracle) and the engine agree, so the pages show eq. 28/31."""
    tmap = disc_map(200, np.random.default_rng(5))
    ref = layer_of(tmap)
    np.testing.assert_allclose(entropy.hex_entropies(tmap, "bits"), ref.map_entropy, rtol=1e-10)


# -- scale bar and metre axes ----------------------------------------------------------------------------
INK = png.INK


@settings(max_examples=300, deadline=None)
@given(st.floats(1e-4, 1e7, allow_nan=False))
def test_scale_bar_length_is_the_longest_1_2_5_length_not_over_the_limit(max_m):
    got = scale.round_length_m(max_m)
    candidates = [m * 10.0**k for k in range(-6, 9) for m in (1, 2, 5)]
    expect = max(c for c in candidates if c <= max_m * (1 + 1e-12))
    assert got == pytest.approx(expect, rel=1e-12)
    mantissa = got / 10 ** math.floor(math.log10(got) + 1e-12)
    assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9


def test_scale_bar_lengths_of_familiar_limits():
    assert [scale.round_length_m(v) for v in (0.7, 1.0, 1.9, 4.99, 5.0, 6.67, 19.9, 20.0, 99.0, 250.0)] == [
        0.5, 1.0, 1.0, 2.0, 5.0, 5.0, 10.0, 20.0, 50.0, 200.0
    ]  # fmt: skip
    with pytest.raises(ValueError):
        scale.round_length_m(0.0)


def _centre_user_units(path: ET.Element, sx: float, sy: float) -> np.ndarray:
    """A hexagon path's centre in SVG user units (y down): the mean of its vertices."""
    v = vertices_m(path.attrib["d"], sx, sy)
    return np.array([v[:, 0].mean(), -v[:, 1].mean()])


def _hex_user_units_per_m(root: ET.Element, radius: float) -> float:
    """User units per metre measured from the hexagons: neighbours (q, r), (q + 1, r) are sqrt(3) R m
    apart."""
    sx, sy = _scale(root)
    by_qr = {(int(p.attrib["data-q"]), int(p.attrib["data-r"])): p for p in hex_paths(root)}
    (q, r) = next(k for k in by_qr if (k[0] + 1, k[1]) in by_qr)
    a, b = _centre_user_units(by_qr[(q, r)], sx, sy), _centre_user_units(by_qr[(q + 1, r)], sx, sy)
    return float(np.hypot(*(b - a))) / (math.sqrt(3) * radius)


@pytest.mark.parametrize("ppm", [30.0, 23.7])
def test_svg_scale_bar_is_its_length_in_the_drawings_metres(walked, ppm):
    tmap, _ = walked
    layer = layer_of(tmap)
    frame = scale.make_frame(view_box_m(layer), ppm)
    root = parse(hex_map_svg(layer, frame=frame))
    (bar,) = [g for g in root.iter(f"{SVG_NS}g") if g.attrib.get("class") == "scale-bar"]
    length_m = float(bar.attrib["data-length-m"])
    mantissa = length_m / 10 ** math.floor(math.log10(length_m))
    assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9  # a round number of metres
    rect = bar.find(f"{SVG_NS}rect")
    width_u = float(rect.attrib["width"])
    # against the hexagons: the bar spans length_m metres of the map
    assert width_u / _hex_user_units_per_m(root, tmap.hex_radius_m) == pytest.approx(length_m, rel=1e-6)
    # against the viewBox: width_u user units are length_m x ppm pixels of the drawn image
    vb = [float(v) for v in root.attrib["viewBox"].split()]
    px_per_user = int(root.attrib["width"]) / vb[2]
    assert px_per_user == pytest.approx(int(root.attrib["height"]) / vb[3], rel=1e-3)  # square pixels
    assert width_u * px_per_user == pytest.approx(length_m * ppm, rel=2e-3)
    assert bar.find(f"{SVG_NS}text").text == f"{length_m:g} m"
    # the bar lies in the strip below the map: under every hexagon, inside the image
    sx, sy = _scale(root)
    lowest = max(-vertices_m(p.attrib["d"], sx, sy)[:, 1].max() for p in hex_paths(root))
    top = float(rect.attrib["y"])
    assert lowest < top and top + float(rect.attrib["height"]) < vb[1] + vb[3]
    assert vb[0] < float(rect.attrib["x"]) and float(rect.attrib["x"]) + width_u < vb[0] + vb[2]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of the runs of True in a 1-d boolean array."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@pytest.mark.parametrize("ppm", [30.0, 23.7])
def test_png_scale_bar_is_a_run_of_its_length_in_pixels(walked, ppm):
    tmap, _ = walked
    layer = layer_of(tmap)
    frame = scale.make_frame(view_box_m(layer), ppm)
    img = decode_png(png.encode_png(png.framed(layer, (), frame)))
    x0, y0, w_m, h_m = view_box_m(layer)
    map_h = math.ceil(h_m * ppm)
    assert img.shape == (frame.height_px, frame.width_px, 3) and frame.height_px > map_h
    # the map area is the plain rasterised map, the strip below it holds the bar
    np.testing.assert_array_equal(img[:map_h, : math.ceil(w_m * ppm)], png.rasterise(layer, px_per_m=ppm))
    strip = np.all(img[map_h:] == INK, axis=2)
    rows = np.flatnonzero(strip.any(axis=1))
    assert len(rows)
    # the bar's rows are the rows whose longest ink run is the longest of the strip
    longest = {r: max(n for _, n in _runs(strip[r])) for r in rows}
    bar_px = max(longest.values())
    bar_rows = [r for r, n in longest.items() if n == bar_px]
    assert len(bar_rows) == scale.BAR_THICK_PX and np.ptp(bar_rows) == scale.BAR_THICK_PX - 1
    assert bar_px == round(frame.bar_m * ppm) and abs(bar_px - frame.bar_m * ppm) <= 0.5
    # the scale in pixels per metre measured from the red start hexagon: sqrt(3) R m wide at its centre
    row = int((0.0 - y0) * ppm)
    red = np.all(img[row] == colours._rgb(colours.START_RED), axis=1)
    (start, run), *_ = [rn for rn in _runs(red) if rn[0] <= (0.0 - x0) * ppm <= rn[0] + rn[1]]
    measured_ppm = (run + 2 * 0.6) / (math.sqrt(3) * tmap.hex_radius_m)  # plus the two outlines
    assert bar_px / measured_ppm == pytest.approx(frame.bar_m, rel=0.06)


def test_svg_axes_ticks_sit_at_their_metres(walked):
    tmap, _ = walked
    layer = layer_of(tmap)
    ppm = 30.0
    frame = scale.make_frame(view_box_m(layer), ppm, axes=True)
    root = parse(hex_map_svg(layer, frame=frame))
    ticks_x = [e for e in root.iter(f"{SVG_NS}line") if e.attrib.get("class") == "tick-x"]
    ticks_y = [e for e in root.iter(f"{SVG_NS}line") if e.attrib.get("class") == "tick-y"]
    xs = np.array([float(e.attrib["data-x-m"]) for e in ticks_x])
    ys = np.array([float(e.attrib["data-y-m"]) for e in ticks_y])
    step = xs[1] - xs[0]
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9
    np.testing.assert_allclose(np.diff(xs), step)
    np.testing.assert_allclose(np.diff(ys), step)
    assert np.all(np.round(xs / step, 9) % 1 == 0) and np.all(np.round(ys / step, 9) % 1 == 0)
    x0, y0, w_m, h_m = view_box_m(layer)
    assert x0 <= xs[0] < x0 + step and x0 + w_m - step < xs[-1] <= x0 + w_m  # every tick in the map
    assert -(y0 + h_m) <= ys[0] < -(y0 + h_m) + step and -y0 - step < ys[-1] <= -y0
    # user x = x_m, user y = -y_m; the ticks at 0 go through the start hexagon's centre
    np.testing.assert_allclose([float(e.attrib["x1"]) for e in ticks_x], xs, atol=1e-4)
    np.testing.assert_allclose([-float(e.attrib["y1"]) for e in ticks_y], ys, atol=1e-4)
    sx, sy = _scale(root)
    centre = _centre_user_units(root.find(f".//{SVG_NS}path[@class='start']"), sx, sy)
    zero_x = next(e for e, v in zip(ticks_x, xs, strict=True) if v == 0.0)
    zero_y = next(e for e, v in zip(ticks_y, ys, strict=True) if v == 0.0)
    assert float(zero_x.attrib["x1"]) == pytest.approx(centre[0], abs=1e-4)
    assert float(zero_y.attrib["y1"]) == pytest.approx(centre[1], abs=1e-4)
    labels = [e.text for e in root.iter(f"{SVG_NS}text") if e.attrib.get("class") == "tick-label-x"]
    assert labels == [plots.fmt_tick(v, step) for v in xs]
    titles = [e.text for e in root.iter(f"{SVG_NS}text") if e.attrib.get("class") == "axis-title"]
    assert titles == ["x (m)", "y (m)"]
    # the axes' strips are left of and below the map: no hexagon moved, none covered
    vb = [float(v) for v in root.attrib["viewBox"].split()]
    assert vb[0] < x0 and vb[1] <= y0 and vb[0] + vb[2] >= x0 + w_m and vb[1] + vb[3] > y0 + h_m
    assert int(root.attrib["width"]) == frame.width_px and frame.left_px > 0


def test_png_axes_ticks_are_at_their_metres_columns_and_rows(walked):
    tmap, _ = walked
    layer = layer_of(tmap)
    ppm = 30.0
    frame = scale.make_frame(view_box_m(layer), ppm, axes=True)
    img = png.framed(layer, (), frame)
    x0, y0, w_m, h_m = view_box_m(layer)
    left, top = frame.left_px, frame.top_px
    map_w, map_h = math.ceil(w_m * ppm), math.ceil(h_m * ppm)
    area = img[top : top + map_h, left : left + map_w]
    np.testing.assert_array_equal(area, png.rasterise(layer, px_per_m=ppm))
    ink = np.all(img == INK, axis=2)
    # one row into the x ticks (below the axis line): ink exactly at the tick columns
    cols = np.flatnonzero(ink[top + map_h + 2, left:]) + left
    expect = np.floor(left + (np.array(frame.x_ticks_m) - x0) * ppm).astype(int)
    np.testing.assert_array_equal(cols, expect)
    # one column into the y ticks (left of the axis line): ink exactly at the tick rows
    rows = np.flatnonzero(ink[top : top + map_h, left - 3]) + top
    expect = np.floor(top + (-np.array(frame.y_ticks_m) - y0) * ppm).astype(int)
    np.testing.assert_array_equal(np.sort(rows), np.sort(expect))
    # the ticks at x = 0 and y = 0 point at the red start hexagon (centred on the origin)
    c0, r0 = int(np.floor(left + (0.0 - x0) * ppm)), int(np.floor(top + (0.0 - y0) * ppm))
    assert c0 in cols and r0 in rows and tuple(img[r0, c0]) == colours._rgb(colours.START_RED)


def test_overlay_draws_each_maps_hexagons_in_its_colour():
    a = TransitionMap.from_crossings([0, 1], [0, 0], [0, 1])
    b = a.transformed(0.0, 3 * math.sqrt(3) * 0.5, 0.0)
    maps = [OverlayMap(a.qr, "#1f78b4", "Q", "reference"), OverlayMap(b.qr, "#e66101", "P", "aligned")]
    view = view_box_m(layer_of(TransitionMap.from_arrays(np.vstack([a.qr, b.qr]), np.zeros((6, 6)))))
    root = parse(overlay_svg(maps, 0.5, scale.make_frame(view, 40.0, axes=True)))
    groups = [g for g in root.iter(f"{SVG_NS}g") if g.attrib.get("class") == "overlay-map"]
    assert [g.attrib["data-role"] for g in groups] == ["reference", "aligned"]
    assert [g.attrib["fill"] for g in groups] == ["#1f78b4", "#e66101"]
    sx, sy = _scale_of(groups[0])
    for g, m in zip(groups, (a, b), strict=True):
        got = {(int(p.attrib["data-q"]), int(p.attrib["data-r"])) for p in g.iter(f"{SVG_NS}path")}
        assert got == set(map(tuple, m.qr.tolist()))
        for p in g.iter(f"{SVG_NS}path"):
            q, r = int(p.attrib["data-q"]), int(p.attrib["data-r"])
            centre = vertices_m(p.attrib["d"], sx, sy).mean(axis=0)
            np.testing.assert_allclose(centre, hexgrid.hex_to_point(q, r, 0.5), atol=1e-6)
    assert root.find(f".//{SVG_NS}g[@class='scale-bar']") is not None


def _scale_of(group: ET.Element) -> tuple[float, float]:
    sx, sy = map(float, re.fullmatch(r"scale\(([-\d.]+) ([-\d.]+)\)", group.attrib["transform"]).groups())
    return sx, sy
