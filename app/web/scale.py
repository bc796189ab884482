"""The scale of a drawn map: a scale bar of a round number of metres and optional metre axes, laid out
in pixels around the map area, the same for the SVG (app/web/svg_map.py) and the PNG (app/web/png.py).

The map area is the map's view box (SVG metres, y down) at ``px_per_m``; strips beside it hold the
axes' ticks and labels (left and below) and the scale bar (below), so neither ever hides a hexagon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.web.plots import fmt_tick, nice_step

#: height of the frame's text, px (the PNG font's 5 x 7 dots at 2 px)
TEXT_PX = 14
#: width of one character of the PNG font, px (5 dots and a 1-dot gap, at 2 px)
CHAR_PX = 12
BAR_THICK_PX = 4
BAR_MAX_PX = 200
BAR_MIN_PX = 20
TICK_PX = 6
GAP_PX = 8
#: at most one axis tick per this many pixels
TICK_SPACING_PX = 90


def round_length_m(max_m: float) -> float:
    """The longest 1, 2 or 5 x 10^k metres that is not longer than ``max_m`` (the scale bar's length)."""
    if not (max_m > 0 and math.isfinite(max_m)):
        raise ValueError(f"max_m must be a positive number, got {max_m!r}")
    k = math.floor(math.log10(max_m))
    for mantissa in (5, 2, 1):
        length = float(f"{mantissa}e{k}")
        if length <= max_m * (1 + 1e-12):
            return length
    return float(f"5e{k - 1}")  # max_m just below 10^k by rounding of log10


def length_label(length_m: float) -> str:
    """``5 m``, ``0.5 m``, ``2000 m``: the bar's length as written under it."""
    return f"{length_m:g} m" if length_m < 1e6 else f"{length_m:.0f} m"


def text_width_px(text: str) -> int:
    """Width of ``text`` in the PNG font (the SVG's font is about as wide)."""
    return max(0, CHAR_PX * len(text) - 2)


@dataclass(frozen=True)
class Frame:
    """The drawing's layout: the map area of ``map_px`` pixels showing ``view_m`` (SVG metres, x0, y0,
    width, height) at ``px_per_m``, and strips of ``left/top/right/bottom_px`` around it. ``bar_m`` is
    the scale bar's length (None: no bar); ``x_ticks_m`` / ``y_ticks_m`` the axes' ticks in map metres
    (y up; empty: no axes)."""

    view_m: tuple[float, float, float, float]
    px_per_m: float
    map_px: tuple[int, int]
    left_px: int = 0
    top_px: int = 0
    right_px: int = 0
    bottom_px: int = 0
    bar_m: float | None = None
    x_ticks_m: tuple[float, ...] = ()
    y_ticks_m: tuple[float, ...] = ()
    tick_step_m: float = 1.0

    @property
    def axes(self) -> bool:
        return bool(self.x_ticks_m or self.y_ticks_m)

    @property
    def width_px(self) -> int:
        return self.left_px + self.map_px[0] + self.right_px

    @property
    def height_px(self) -> int:
        return self.top_px + self.map_px[1] + self.bottom_px

    def svg_view_box(self) -> tuple[float, float, float, float]:
        """The whole image in SVG metres: one pixel is exactly 1 / px_per_m in both directions."""
        ppm = self.px_per_m
        return (
            self.view_m[0] - self.left_px / ppm,
            self.view_m[1] - self.top_px / ppm,
            self.width_px / ppm,
            self.height_px / ppm,
        )

    def col_px(self, x_m: float) -> float:
        """Distance in pixels of map x (metres) from the image's left edge."""
        return self.left_px + (x_m - self.view_m[0]) * self.px_per_m

    def row_px(self, y_m: float) -> float:
        """Distance in pixels of map y (metres, up) from the image's top edge."""
        return self.top_px + (-y_m - self.view_m[1]) * self.px_per_m

    def svg_x(self, col_px: float) -> float:
        """SVG x (metres) of a pixel distance from the image's left edge."""
        return self.svg_view_box()[0] + col_px / self.px_per_m

    def svg_y(self, row_px: float) -> float:
        return self.svg_view_box()[1] + row_px / self.px_per_m

    # -- where things go, in pixels from the image's top-left corner -------------------------------------
    @property
    def map_bottom_px(self) -> int:
        return self.top_px + self.map_px[1]

    def x_label_top_px(self) -> int:
        return self.map_bottom_px + TICK_PX + 4

    def x_title_top_px(self) -> int:
        return self.x_label_top_px() + TEXT_PX + 6

    def bar_text_top_px(self) -> int:
        """Top of the scale bar's row (its label's top; the bar is centred on the label)."""
        if self.axes:
            return self.x_title_top_px() + TEXT_PX + GAP_PX
        return self.map_bottom_px + GAP_PX

    def bar_box_px(self) -> tuple[int, int, int, int]:
        """(left col, top row, length, thickness) of the bar in the PNG: round(bar_m x px_per_m) pixels."""
        assert self.bar_m is not None
        top = self.bar_text_top_px() + (TEXT_PX - BAR_THICK_PX) // 2
        return self.left_px + GAP_PX, top, int(round(self.bar_m * self.px_per_m)), BAR_THICK_PX

    def tick_label(self, value_m: float) -> str:
        return fmt_tick(value_m, self.tick_step_m)


def _ticks(lo: float, hi: float, step: float) -> tuple[float, ...]:
    """The multiples of ``step`` in [lo, hi], cleaned of binary noise."""
    first, last = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
    digits = max(0, -math.floor(math.log10(step)) + 1)
    return tuple(round(i * step, digits) + 0.0 for i in range(first, last + 1))


def make_frame(
    view_m: tuple[float, ...], px_per_m: float, *, scale_bar: bool = True, axes: bool = False
) -> Frame:
    """The layout of a map of view box ``view_m`` drawn at ``px_per_m``, with a scale bar of the longest
    round length up to 40 % of the map's width (at most 200 px) and, if ``axes``, metre ticks on the
    left and bottom edges, one per 90 px at most, the same step on both."""
    x0, y0, w_m, h_m = (float(v) for v in view_m)
    ppm = float(px_per_m)
    map_w, map_h = max(1, math.ceil(w_m * ppm)), max(1, math.ceil(h_m * ppm))
    left = top = right = bottom = 0
    x_ticks: tuple[float, ...] = ()
    y_ticks: tuple[float, ...] = ()
    step = 1.0
    if axes:
        n_ticks = max(2, max(map_w, map_h) // TICK_SPACING_PX)
        step = nice_step(max(w_m, h_m), n_ticks)
        x_ticks = _ticks(x0, x0 + w_m, step)
        y_ticks = _ticks(-(y0 + h_m), -y0, step)
        labels = [fmt_tick(t, step) for t in y_ticks]
        label_w = max((text_width_px(s) for s in labels), default=0)
        left = 2 + TEXT_PX + 6 + label_w + 4 + TICK_PX
        bottom = TICK_PX + 4 + TEXT_PX + 6 + TEXT_PX
        if y_ticks:  # room for half a label above the top tick
            top = max(0, math.ceil(TEXT_PX / 2 - (-y_ticks[-1] - y0) * ppm))
        if x_ticks:  # and half of the last x label beyond the right edge
            half = text_width_px(fmt_tick(x_ticks[-1], step)) / 2
            right = max(0, math.ceil(half - (x0 + w_m - x_ticks[-1]) * ppm))
    bar_m = None
    if scale_bar:
        max_px = max(BAR_MIN_PX, min(BAR_MAX_PX, 0.4 * map_w))
        bar_m = round_length_m(max_px / ppm)
        bottom += GAP_PX + TEXT_PX + GAP_PX
        need = GAP_PX + round(bar_m * ppm) + 6 + text_width_px(length_label(bar_m)) + GAP_PX
        right = max(right, need - map_w)
    elif axes:
        bottom += GAP_PX
    return Frame(
        (x0, y0, w_m, h_m), ppm, (map_w, map_h), left, top, right, bottom, bar_m, x_ticks, y_ticks, step
    )
