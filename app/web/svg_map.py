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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.web import colours
from app.web.colours import N_BINS, SHADE_PREFIX, SHADES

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
        q = self.qr[:, 0].astype(np.float64)
        r = self.qr[:, 1].astype(np.float64)
        return np.stack([SQRT3 * self.hex_radius_m * (q + r / 2.0), 1.5 * self.hex_radius_m * r], axis=1)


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
    radius = layer.hex_radius_m
    xs, ys = [], []
    if layer.n_hexes:
        c = layer.centres_m()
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
    size_px: tuple[int, int] | None = None,
    label: str = "hexagon transition map",
) -> str:
    """The map as one ``<svg>`` element (also a standalone SVG document: namespace and style inline).

    ``start_qr`` is drawn red where the map holds it; ``here_m`` (a current position, Fig. 11) as a red
    dot; ``detail`` adds the counts and entropies to every hexagon (hover box); ``size_px`` sets
    width/height for use outside the page (the pages size it by CSS).
    """
    if shade not in SHADES:
        raise ValueError(f"shade must be one of {', '.join(SHADES)}, got {shade!r}")
    shading = layer.shading()
    vb = view_box_m(layer, paths)
    sx, sy = SQRT3 / 2 * layer.hex_radius_m, layer.hex_radius_m / 2
    size = f' width="{size_px[0]}" height="{size_px[1]}"' if size_px else ""
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="hexmap shade-{shade}" '
        f'viewBox="{vb[0]:.3f} {vb[1]:.3f} {vb[2]:.3f} {vb[3]:.3f}"{size} '
        f'preserveAspectRatio="xMidYMid meet" role="img" aria-label="{label}" '
        f'data-hexes="{layer.n_hexes}" data-units="{layer.units}" '
        f'data-hex-radius-m="{layer.hex_radius_m!r}">',
        f"<style>{map_css()}</style>",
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
    out.append("</svg>")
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


__all__ = ["N_BINS", "HexLayer", "MapPath", "Shading", "fmt_entropy", "hex_map_svg", "legend_html"]
