"""The hexagon map as SVG (paper Figures 8 and 11): one ``<path>`` per hexagon, shaded by visits or
entropy, the start hexagon in red, walked paths over it.

Geometry (see app/engine/hexgrid.py): pointy-top hexagons of radius R, centre of (q, r) at
x = sqrt(3) R (q + r/2), y = 1.5 R r. The SVG's user unit is the metre with y pointing down
(SVG y = -y_m). Hexagons are drawn in a group scaled by (sqrt(3)/2 R, R/2) so that every vertex is
an integer: centre (X, Y) = (2q + r, -3r), vertices (X, Y-2), (X+1, Y-1), (X+1, Y+1), (X, Y+2),
(X-1, Y+1), (X-1, Y-1). A hexagon is then the short string ``M X Y-2 l1 1 v2 l-1 1 -1-1 v-2 z``,
which keeps a 20,000-hexagon map small. Each hexagon carries ``data-q``/``data-r``, its six counts
``data-c`` (edge k = 0..5 at 60k degrees) and its entropies ``data-h`` (eq. 28) and ``data-s``
(eq. 31) for the hover box; its classes name its colour bin in each shading mode, so switching the
mode is one class on the root (no per-hexagon work in the browser).

For use outside the pages (``render.svg``, the alignment overlay) the map sits in a frame
(app/web/scale.py): a white background, the scale bar (a ``<rect>`` exactly ``data-length-m`` metres
long, since the user unit is the metre) and optional metre axes, in strips beside the map.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.web import colours
from app.web.colours import N_BINS, SHADE_PREFIX, SHADES
from app.web.scale import TEXT_PX, TICK_PX, Frame, length_label

SQRT3 = math.sqrt(3.0)


def fmt_entropy(value: float) -> str:
    """The one display rule for entropies on the pages: 4 decimals (the raw value goes in data-value)."""
    return f"{value:.4f}"


@dataclass(frozen=True, eq=False)
class Shading:
    """Colour bin per hexagon for one mode, and the value range the bins span."""

    bins: np.ndarray
    lo: float
    hi: float


@dataclass(frozen=True, eq=False)
class HexLayer:
    """What the map views draw: hexagons (n, 2), counts (n, 6), per-hexagon entropies in ``units``."""

    qr: np.ndarray
    counts: np.ndarray
    map_entropy: np.ndarray
    step_entropy: np.ndarray
    units: str
    hex_radius_m: float

    @property
    def n_hexes(self) -> int:
        return len(self.qr)

    def crossings(self) -> np.ndarray:
        """C_i = sum_j C_ij of every hexagon (the denominator of eq. 18 without the prior)."""
        return self.counts.sum(axis=1)

    def shading(self) -> dict[str, Shading]:
        """Bins of the three modes (see app/web/colours.py)."""
        vb, vlo, vhi = colours.visit_bins(self.crossings())
        hlo = float(self.map_entropy.min()) if self.n_hexes else 0.0
        hhi = float(self.map_entropy.max()) if self.n_hexes else 0.0
        smax = colours.step_entropy_max(self.units)
        return {
            "visits": Shading(vb, vlo, vhi),
            "map_entropy": Shading(colours.linear_bins(self.map_entropy, hlo, hhi), hlo, hhi),
            "step_entropy": Shading(colours.linear_bins(self.step_entropy, 0.0, smax), 0.0, smax),
        }

    def centres_m(self) -> np.ndarray:
        """(n, 2) hexagon centres in metres."""
        return centres_of(self.qr, self.hex_radius_m)


def centres_of(qr: np.ndarray, hex_radius_m: float) -> np.ndarray:
    """(n, 2) centres in metres of hexagons (n, 2) (q, r): x = sqrt(3) R (q + r/2), y = 1.5 R r."""
    q = np.asarray(qr)[:, 0].astype(np.float64)
    r = np.asarray(qr)[:, 1].astype(np.float64)
    return np.stack([SQRT3 * hex_radius_m * (q + r / 2.0), 1.5 * hex_radius_m * r], axis=1)


@dataclass(frozen=True, eq=False)
class MarkedArea:
    """Hexagons outlined over the map (a suggested area to walk): (n, 2) axial (q, r), rank and kind."""

    qr: np.ndarray
    rank: int
    kind: str
    gain_bits: float


@dataclass(frozen=True, eq=False)
class MapPath:
    """A walked path drawn over the map: positions (n, 2) in metres, its colour and legend label."""

    label: str
    xy_m: np.ndarray
    colour: str


def hex_units(qr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integer centre (X, Y) = (2q + r, -3r) of each hexagon in the scaled hexagon group."""
    q = np.asarray(qr)[:, 0].astype(np.int64)
    r = np.asarray(qr)[:, 1].astype(np.int64)
    return 2 * q + r, -3 * r


def hex_path_d(x_unit: int, y_unit: int) -> str:
    """The outline of the hexagon centred at integer (X, Y) of the scaled group."""
    return f"M{x_unit} {y_unit - 2}l1 1v2l-1 1-1-1v-2z"


def view_box_m(layer: HexLayer, paths: Sequence[MapPath] = (), pad_frac: float = 0.03) -> tuple[float, ...]:
    """(x, y, width, height) in SVG metres covering every hexagon (vertex to vertex) and path."""
    return view_box_of(layer.centres_m(), layer.hex_radius_m, paths, pad_frac)


def view_box_of(
    centres_m: np.ndarray, radius: float, paths: Sequence[MapPath] = (), pad_frac: float = 0.03
) -> tuple[float, ...]:
    """:func:`view_box_m` of hexagons of radius ``radius`` centred at ``centres_m`` (n, 2)."""
    xs, ys = [], []
    if len(centres_m):
        c = centres_m
        xs += [c[:, 0].min() - SQRT3 / 2 * radius, c[:, 0].max() + SQRT3 / 2 * radius]
        ys += [-c[:, 1].max() - radius, -c[:, 1].min() + radius]
    for p in paths:
        if len(p.xy_m):
            xs += [float(np.min(p.xy_m[:, 0])), float(np.max(p.xy_m[:, 0]))]
            ys += [-float(np.max(p.xy_m[:, 1])), -float(np.min(p.xy_m[:, 1]))]
    if not xs:
        return (-1.0, -1.0, 2.0, 2.0)
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    pad = pad_frac * max(x1 - x0, y1 - y0) + 0.5 * radius
    return (x0 - pad, y0 - pad, x1 - x0 + 2 * pad, y1 - y0 + 2 * pad)


def map_css() -> str:
    """The map's style sheet: bin colours per mode, outlines, start hexagon, paths."""
    rules = [
        # outline width in hexagon units (about R/12): a non-scaling stroke costs twice the drawing time
        f".hexmap .hexes path{{fill:{colours.NEVER_CROSSED};stroke:#fff;stroke-width:.16}}",
        f".hexmap .hexes path.start{{fill:{colours.START_RED};stroke:#67000d;pointer-events:none}}",
        ".hexmap .walk-path{fill:none;stroke-width:1.8px;vector-effect:non-scaling-stroke;"
        "stroke-linejoin:round;stroke-linecap:round;pointer-events:none;opacity:.85}",
        f".hexmap .start-ring{{fill:none;stroke:{colours.START_RED};stroke-width:2px;"
        "vector-effect:non-scaling-stroke;pointer-events:none}",
        f".hexmap .here{{fill:{colours.START_RED};stroke:#fff;stroke-width:1.5px;"
        "vector-effect:non-scaling-stroke;pointer-events:none}",
        f".hexmap .mark path{{fill:none;stroke:{colours.MARK_FRONTIER};stroke-width:2.5px;"
        "vector-effect:non-scaling-stroke;pointer-events:none}",
        f".hexmap .mark-thin path{{stroke:{colours.MARK_THIN}}}",
    ]
    for mode in SHADES:
        prefix = SHADE_PREFIX[mode]
        for b, rgb in enumerate(colours.PALETTES[mode]):
            rules.append(f".hexmap.shade-{mode} .{prefix}{b}{{fill:{colours.css_colour(rgb)}}}")
    return "".join(rules)


def _fmt_counts(counts: np.ndarray) -> list[str]:
    fmt = " ".join(["{:.6g}"] * 6).format
    return [fmt(*row) for row in counts.tolist()]


def _points(xy_m: np.ndarray) -> str:
    """SVG polyline points in metres (y flipped), centimetre precision."""
    return " ".join(f"{x:.2f},{-y:.2f}" for x, y in np.asarray(xy_m, np.float64).tolist())


def hex_map_svg(
    layer: HexLayer,
    paths: Sequence[MapPath] = (),
    *,
    start_qr: tuple[int, int] | None = (0, 0),
    here_m: tuple[float, float] | None = None,
    shade: str = "visits",
    detail: bool = True,
    frame: Frame | None = None,
    label: str = "hexagon transition map",
    marks: Sequence[MarkedArea] = (),
) -> str:
    """The map as one ``<svg>`` element (also a standalone SVG document: namespace and style inline).

    ``start_qr`` is drawn red where the map holds it; ``here_m`` (a current position, Fig. 11) as a red
    dot; ``detail`` adds the counts and entropies to every hexagon (hover box); ``marks`` outlines
    areas (``<g class="mark" data-rank data-kind>``, one path per hexagon); ``frame`` (for use
    outside the page; the pages size the map by CSS and draw their own scale bar) sets width and height
    and adds the scale bar and axes.
    """
    if shade not in SHADES:
        raise ValueError(f"shade must be one of {', '.join(SHADES)}, got {shade!r}")
    shading = layer.shading()
    vb = view_box_m(layer, paths) if frame is None else frame.svg_view_box()
    sx, sy = SQRT3 / 2 * layer.hex_radius_m, layer.hex_radius_m / 2
    size = f' width="{frame.width_px}" height="{frame.height_px}"' if frame else ""
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="hexmap shade-{shade}" '
        f'viewBox="{_view_box(vb, frame is not None)}"{size} '
        f'preserveAspectRatio="xMidYMid meet" role="img" aria-label="{label}" '
        f'data-hexes="{layer.n_hexes}" data-units="{layer.units}" '
        f'data-hex-radius-m="{layer.hex_radius_m!r}">',
        f"<style>{map_css()}</style>",
        frame_background(frame) if frame else "",
        f'<g class="hexes" transform="scale({sx:.7f} {sy:.7f})">',
    ]
    xu, yu = hex_units(layer.qr)
    cls = [shading[m].bins for m in SHADES]
    q, r = layer.qr[:, 0].tolist(), layer.qr[:, 1].tolist()
    if detail:
        counts = _fmt_counts(layer.counts)
        hs = [fmt_entropy(v) for v in layer.map_entropy.tolist()]
        ss = [fmt_entropy(v) for v in layer.step_entropy.tolist()]
        out += [
            f'<path class="v{a} h{b} s{c}" d="M{x} {y - 2}l1 1v2l-1 1-1-1v-2z" data-q="{qq}" data-r="{rr}" '
            f'data-c="{cc}" data-h="{h}" data-s="{s}"/>'
            for a, b, c, x, y, qq, rr, cc, h, s in zip(
                *(c.tolist() for c in cls), xu.tolist(), yu.tolist(), q, r, counts, hs, ss, strict=True
            )
        ]
    else:
        out += [
            f'<path class="v{a} h{b} s{c}" d="M{x} {y - 2}l1 1v2l-1 1-1-1v-2z" data-q="{qq}" data-r="{rr}"/>'
            for a, b, c, x, y, qq, rr in zip(
                *(c.tolist() for c in cls), xu.tolist(), yu.tolist(), q, r, strict=True
            )
        ]
    start_m = None
    if start_qr is not None and layer.n_hexes:
        (sxu,), (syu,) = hex_units(np.array([start_qr]))
        out.append(f'<path class="start" d="{hex_path_d(int(sxu), int(syu))}"/>')
        start_m = (float(sxu) * sx, float(syu) * sy)
    out.append("</g>")
    if start_m is not None:  # a ring that keeps the start visible when the whole map is in view
        out.append(
            f'<circle class="start-ring" cx="{start_m[0]:.3f}" cy="{start_m[1]:.3f}" '
            f'r="{2.2 * layer.hex_radius_m:.3f}"/>'
        )
    if marks:
        out.append(f'<g class="marks" transform="scale({sx:.7f} {sy:.7f})">')
        for m in marks:
            out.append(
                f'<g class="mark mark-{_attr(m.kind)}" data-rank="{m.rank}" data-kind="{_attr(m.kind)}" '
                f'data-gain-bits="{m.gain_bits!r}"><title>area {m.rank} ({_attr(m.kind)}): '
                f"{fmt_entropy(m.gain_bits)} bits expected gain</title>"
            )
            out += _hex_paths(m.qr)
            out.append("</g>")
        out.append("</g>")
    if paths or here_m is not None:
        out.append('<g class="paths">')
        for p in paths:
            if len(p.xy_m) >= 2:
                out.append(
                    f'<polyline class="walk-path" stroke="{p.colour}" data-label="{_attr(p.label)}" '
                    f'points="{_points(p.xy_m)}"/>'
                )
        if here_m is not None:
            out.append(
                f'<circle class="here" cx="{here_m[0]:.2f}" cy="{-here_m[1]:.2f}" '
                f'r="{0.45 * layer.hex_radius_m:.3f}"/>'
            )
        out.append("</g>")
    if frame is not None:
        out.append(frame_svg(frame))
    out.append("</svg>")
    return "".join(out)


@dataclass(frozen=True, eq=False)
class OverlayMap:
    """One map of an overlay: its hexagons (n, 2) as axial (q, r), fill colour, legend label and role."""

    qr: np.ndarray
    colour: str
    label: str
    role: str


#: fill opacity of each overlaid map: where two maps share a hexagon both colours show
OVERLAY_OPACITY = 0.55


def overlay_svg(
    maps: Sequence[OverlayMap], hex_radius_m: float, frame: Frame, label: str = "maps overlaid"
) -> str:
    """Maps drawn over each other in their colours at :data:`OVERLAY_OPACITY`, the first at the bottom,
    in a frame (scale bar, axes). Each map is a ``<g class="overlay-map" data-role>`` of hexagon paths
    with data-q/data-r, in the same scaled group as :func:`hex_map_svg`."""
    vb = frame.svg_view_box()
    sx, sy = SQRT3 / 2 * hex_radius_m, hex_radius_m / 2
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="overlay-svg" '
        f'viewBox="{_view_box(vb, True)}" width="{frame.width_px}" '
        f'height="{frame.height_px}" role="img" aria-label="{_attr(label)}" '
        f'data-hex-radius-m="{hex_radius_m!r}">',
        frame_background(frame),
    ]
    for m in maps:
        out.append(
            f'<g class="overlay-map" data-role="{_attr(m.role)}" data-label="{_attr(m.label)}" '
            f'data-hexes="{len(m.qr)}" fill="{m.colour}" fill-opacity="{OVERLAY_OPACITY}" '
            f'transform="scale({sx:.7f} {sy:.7f})">'
        )
        out += _hex_paths(m.qr)
        out.append("</g>")
    out += [frame_svg(frame), "</svg>"]
    return "".join(out)


def _hex_paths(qr: np.ndarray) -> list[str]:
    """One outline ``<path>`` per hexagon (n, 2) (q, r) with its data-q/data-r, in the scaled group."""
    xu, yu = hex_units(qr)
    return [
        f'<path d="{hex_path_d(x, y)}" data-q="{q}" data-r="{r}"/>'
        for x, y, (q, r) in zip(xu.tolist(), yu.tolist(), np.asarray(qr).tolist(), strict=True)
    ]


def _view_box(vb, exact: bool) -> str:
    """The viewBox attribute: millimetres for the pages' map, micrometres in a frame (whose pixels are
    1 / px_per_m exactly)."""
    return " ".join(f"{v:.6f}" if exact else f"{v:.3f}" for v in vb)


def _n(value: float) -> str:
    """A coordinate in metres, to 0.1 mm, without trailing zeros."""
    text = f"{value:.4f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def frame_background(frame: Frame) -> str:
    x, y, w, h = frame.svg_view_box()
    return f'<rect class="frame-bg" x="{_n(x)}" y="{_n(y)}" width="{_n(w)}" height="{_n(h)}" fill="#fff"/>'


def frame_svg(frame: Frame) -> str:
    """The frame's axes and scale bar (app/web/scale.py) in SVG metres: one pixel is 1 / px_per_m."""
    ppm = frame.px_per_m
    px = 1.0 / ppm
    sx, sy = frame.svg_x, frame.svg_y
    ink = "#222"
    out = [f'<g class="frame" fill="{ink}" font-family="sans-serif" font-size="{_n(13 * px)}">']
    bottom, left = frame.map_bottom_px, frame.left_px
    if frame.axes:
        right = left + frame.map_px[0]
        out.append(
            f'<path class="axes" fill="none" stroke="{ink}" stroke-width="{_n(px)}" '
            f'd="M{_n(sx(left - 0.5))} {_n(sy(frame.top_px))}V{_n(sy(bottom + 0.5))}H{_n(sx(right))}"/>'
        )
        baseline = sy(frame.x_label_top_px() + TEXT_PX - 2)
        for t in frame.x_ticks_m:
            out.append(
                f'<line class="tick-x" data-x-m="{t!r}" x1="{_n(t)}" x2="{_n(t)}" y1="{_n(sy(bottom))}" '
                f'y2="{_n(sy(bottom + TICK_PX))}" stroke="{ink}" stroke-width="{_n(px)}"/>'
                f'<text class="tick-label-x" x="{_n(t)}" y="{_n(baseline)}" text-anchor="middle">'
                f"{frame.tick_label(t)}</text>"
            )
        for t in frame.y_ticks_m:
            out.append(
                f'<line class="tick-y" data-y-m="{t!r}" x1="{_n(sx(left - TICK_PX))}" x2="{_n(sx(left))}" '
                f'y1="{_n(-t)}" y2="{_n(-t)}" stroke="{ink}" stroke-width="{_n(px)}"/>'
                f'<text class="tick-label-y" x="{_n(sx(left - TICK_PX - 4))}" y="{_n(-t + 5 * px)}" '
                f'text-anchor="end">{frame.tick_label(t)}</text>'
            )
        mid_x = sx(left + frame.map_px[0] / 2)
        mid_y = sy(frame.top_px + frame.map_px[1] / 2)
        out.append(
            f'<text class="axis-title" x="{_n(mid_x)}" y="{_n(sy(frame.x_title_top_px() + TEXT_PX - 2))}" '
            'text-anchor="middle">x (m)</text>'
            f'<text class="axis-title" transform="translate({_n(sx(2 + TEXT_PX - 2))} {_n(mid_y)}) '
            'rotate(-90)" text-anchor="middle">y (m)</text>'
        )
    if frame.bar_m is not None:
        c0, r0, _, thick = frame.bar_box_px()
        x0, length = sx(c0), frame.bar_m
        cap = frame.bar_text_top_px()
        caps = "".join(
            f'<line x1="{_n(x)}" x2="{_n(x)}" y1="{_n(sy(cap + 2))}" y2="{_n(sy(cap + TEXT_PX - 2))}" '
            f'stroke="{ink}" stroke-width="{_n(px)}"/>'
            for x in (x0 + 0.5 * px, x0 + length - 0.5 * px)
        )
        out.append(
            f'<g class="scale-bar" data-length-m="{length!r}">'
            f'<rect class="scale-bar-line" x="{_n(x0)}" y="{_n(sy(r0))}" width="{length!r}" '
            f'height="{_n(thick * px)}"/>{caps}'
            f'<text class="scale-bar-label" x="{_n(x0 + length + 6 * px)}" y="{_n(sy(cap + TEXT_PX - 2))}">'
            f"{length_label(length)}</text></g>"
        )
    out.append("</g>")
    return "".join(out)


def _attr(text: str) -> str:
    return str(text).replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")


def legend_html(layer: HexLayer) -> str:
    """One colour bar per mode (the page shows the active one), with the range each spans."""
    shading = layer.shading()
    unit = layer.units
    out = []
    for mode in SHADES:
        sh = shading[mode]
        swatches = "".join(
            f'<span style="background:{colours.css_colour(rgb)}"></span>' for rgb in colours.PALETTES[mode]
        )
        if mode == "visits":
            lo, hi = "0 (never crossed)", f"{sh.hi:.4g} crossings (log scale)"
        else:
            lo, hi = f"{fmt_entropy(sh.lo)} {unit}", f"{fmt_entropy(sh.hi)} {unit}"
        out.append(
            f'<div class="legend" data-shade="{mode}"><div class="legend-title">'
            f'{colours.SHADE_LABELS[mode]}</div><div class="ramp">{swatches}</div>'
            f'<div class="ramp-labels"><span>{lo}</span><span>{hi}</span></div></div>'
        )
    return "".join(out)


__all__ = [
    "N_BINS",
    "HexLayer",
    "MapPath",
    "OverlayMap",
    "Shading",
    "fmt_entropy",
    "hex_map_svg",
    "legend_html",
    "overlay_svg",
]
