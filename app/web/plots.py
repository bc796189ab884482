"""Server-rendered line plots as SVG (no JavaScript chart library): axes with "nice" ticks, labels and
one polyline per series. Used for the entropy series (Figures 9-10), the effective sample size, the
alignment profiles (Figures 12-14) and the Turbo FeetSLAM rounds.

Each series is a ``<polyline class="series" data-series="name">`` (broken at NaNs into several), so a
test can map its points back to data through the plot's ``data-x0/x1/y0/y1`` (the axis ranges) and
``data-left/right/top/bottom`` (the plot area in pixels).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: polylines longer than this are reduced by :func:`minmax_decimate`
MAX_POINTS = 2000


@dataclass(frozen=True, eq=False)
class Series:
    name: str
    x: np.ndarray
    y: np.ndarray
    colour: str = "#1f78b4"
    markers: bool = False


@dataclass(frozen=True)
class VLine:
    """A vertical marker (e.g. the optimum of an alignment profile)."""

    x: float
    label: str
    colour: str = "#d7191c"


@dataclass(frozen=True)
class PlotSize:
    width_px: int = 560
    height_px: int = 260
    left_px: int = 64
    right_px: int = 16
    top_px: int = 30
    bottom_px: int = 44


@dataclass(frozen=True)
class Axis:
    lo: float
    hi: float
    ticks: tuple[float, ...] = field(default=())


def nice_step(span: float, max_ticks: int = 6) -> float:
    """The 1, 2 or 5 x 10^k tick step that gives at most ``max_ticks`` intervals over ``span``."""
    if not span > 0 or not math.isfinite(span):
        return 1.0
    raw = span / max_ticks
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * mag >= raw * (1 - 1e-12):
            return m * mag
    return 10.0 * mag


def nice_axis(lo: float, hi: float, max_ticks: int = 6, min_step: float = 0.0) -> Axis:
    """An axis range widened to whole tick steps around [lo, hi], and its ticks (steps of at least
    ``min_step``: 1 for a count such as the round number)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = 0.0, 1.0
    if hi < lo:
        lo, hi = hi, lo
    if hi == lo:
        half = abs(lo) * 0.05 or 0.5
        lo, hi = lo - half, hi + half
    step = max(nice_step(hi - lo, max_ticks), min_step)
    a0 = math.floor(lo / step + 1e-9) * step
    a1 = math.ceil(hi / step - 1e-9) * step
    n = int(round((a1 - a0) / step))
    ticks = tuple(_clean(a0 + i * step, step) for i in range(n + 1))
    return Axis(ticks[0], ticks[-1], ticks)


def _clean(v: float, step: float) -> float:
    """Round away binary noise (0.30000000000000004) at the tick step's precision."""
    digits = max(0, -int(math.floor(math.log10(step))) + 1)
    return round(v, digits) + 0.0


def fmt_tick(v: float, step: float) -> str:
    if step >= 1 and abs(v) < 1e6:
        return f"{v:.0f}"
    digits = max(0, -int(math.floor(math.log10(step))))
    if abs(v) >= 1e6 or (v != 0 and abs(v) < 1e-4):
        return f"{v:.2g}"
    return f"{v:.{digits}f}"


def minmax_decimate(x: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS):
    """At most ``max_points`` points keeping each bucket's minimum and maximum (the curve's envelope)."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    n = len(x)
    if n <= max_points:
        return x, y
    buckets = max(1, max_points // 2)
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    keep = [0, n - 1]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b > a:
            seg = y[a:b]
            finite = np.isfinite(seg)
            if finite.any():
                idx = np.flatnonzero(finite)
                keep += [a + idx[np.argmin(seg[idx])], a + idx[np.argmax(seg[idx])]]
    keep = np.unique(np.array(keep, np.int64))
    return x[keep], y[keep]


def _runs(x: np.ndarray, y: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Consecutive finite stretches of (x, y)."""
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return []
    idx = np.flatnonzero(ok)
    breaks = np.flatnonzero(np.diff(idx) > 1) + 1
    return [(x[g], y[g]) for g in np.split(idx, breaks)]


def _esc(text: str) -> str:
    return str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def line_plot(
    series: Sequence[Series],
    *,
    title: str,
    x_label: str,
    y_label: str,
    vlines: Sequence[VLine] = (),
    size: PlotSize = PlotSize(),  # noqa: B008 (a frozen value)
    plot_id: str = "",
    x_axis: Axis | None = None,
    integer_x: bool = False,
) -> str:
    """A line plot of ``series`` as an inline ``<svg>`` with axes, ticks, labels and a legend."""
    xs = [np.asarray(s.x, np.float64) for s in series]
    ys = [np.asarray(s.y, np.float64) for s in series]
    finite_x = np.concatenate([x[np.isfinite(x)] for x in xs] + [np.array([v.x for v in vlines])])
    finite_y = np.concatenate([y[np.isfinite(y)] for y in ys]) if ys else np.array([])
    if x_axis is None:
        lo_hi = (finite_x.min(), finite_x.max()) if finite_x.size else (0.0, 1.0)
        x_axis = nice_axis(*lo_hi, min_step=1.0 if integer_x else 0.0)
    y_axis = nice_axis(*(finite_y.min(), finite_y.max()) if finite_y.size else (0.0, 1.0), max_ticks=5)
    left, right = size.left_px, size.width_px - size.right_px
    top, bottom = size.top_px, size.height_px - size.bottom_px

    def px(v):
        return left + (np.asarray(v) - x_axis.lo) / (x_axis.hi - x_axis.lo) * (right - left)

    def py(v):
        return bottom - (np.asarray(v) - y_axis.lo) / (y_axis.hi - y_axis.lo) * (bottom - top)

    ident = f' id="{_esc(plot_id)}"' if plot_id else ""
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="plot"{ident} viewBox="0 0 {size.width_px} '
        f'{size.height_px}" role="img" aria-label="{_esc(title)}" data-x0="{x_axis.lo!r}" '
        f'data-x1="{x_axis.hi!r}" data-y0="{y_axis.lo!r}" data-y1="{y_axis.hi!r}" data-left="{left}" '
        f'data-right="{right}" data-top="{top}" data-bottom="{bottom}">',
        f'<text class="plot-title" x="{left}" y="{top - 12}">{_esc(title)}</text>',
        f'<rect class="plot-area" x="{left}" y="{top}" width="{right - left}" height="{bottom - top}"/>',
    ]
    xstep = x_axis.ticks[1] - x_axis.ticks[0] if len(x_axis.ticks) > 1 else 1.0
    ystep = y_axis.ticks[1] - y_axis.ticks[0] if len(y_axis.ticks) > 1 else 1.0
    for t in x_axis.ticks:
        x = float(px(t))
        out.append(
            f'<line class="grid" x1="{x:.1f}" y1="{top}" x2="{x:.1f}" y2="{bottom}"/>'
            f'<text class="tick x" x="{x:.1f}" y="{bottom + 16}">{fmt_tick(t, xstep)}</text>'
        )
    for t in y_axis.ticks:
        y = float(py(t))
        out.append(
            f'<line class="grid" x1="{left}" y1="{y:.1f}" x2="{right}" y2="{y:.1f}"/>'
            f'<text class="tick y" x="{left - 6}" y="{y + 4:.1f}">{fmt_tick(t, ystep)}</text>'
        )
    out.append(
        f'<text class="axis-label x" x="{(left + right) / 2:.0f}" y="{size.height_px - 6}">'
        f"{_esc(x_label)}</text>"
        f'<text class="axis-label y" transform="translate(14 {(top + bottom) / 2:.0f}) rotate(-90)">'
        f"{_esc(y_label)}</text>"
    )
    for v in vlines:
        x = float(px(v.x))
        out.append(
            f'<line class="vline" x1="{x:.1f}" y1="{top}" x2="{x:.1f}" y2="{bottom}" stroke="{v.colour}" '
            f'data-x="{v.x!r}"><title>{_esc(v.label)}</title></line>'
        )
    for s, x, y in zip(series, xs, ys, strict=True):
        dx, dy = minmax_decimate(x, y)
        for rx, ry in _runs(dx, dy):
            pts = " ".join(f"{a:.2f},{b:.2f}" for a, b in zip(px(rx).tolist(), py(ry).tolist(), strict=True))
            out.append(
                f'<polyline class="series" data-series="{_esc(s.name)}" stroke="{s.colour}" points="{pts}"/>'
            )
            if s.markers:
                out += [
                    f'<circle class="marker" cx="{a:.2f}" cy="{b:.2f}" r="3" fill="{s.colour}"/>'
                    for a, b in zip(px(rx).tolist(), py(ry).tolist(), strict=True)
                ]
    if len(series) > 1:
        for i, s in enumerate(series):
            y = top + 14 + 16 * i
            out.append(
                f'<line x1="{right - 150}" y1="{y - 4}" x2="{right - 130}" y2="{y - 4}" stroke="{s.colour}" '
                f'stroke-width="2.5"/><text class="legend-text" x="{right - 125}" y="{y}">'
                f"{_esc(s.name)}</text>"
            )
    out.append("</svg>")
    return "".join(out)


def index_plot(
    x: np.ndarray,
    y: np.ndarray,
    name: str,
    colour: str,
    *,
    title: str,
    x_label: str,
    y_label: str,
    plot_id: str,
) -> str:
    """One series against a whole-number index (round, version), each point marked."""
    return line_plot(
        [Series(name, x, y, colour, markers=True)],
        title=title,
        x_label=x_label,
        integer_x=True,
        y_label=y_label,
        plot_id=plot_id,
    )
