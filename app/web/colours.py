"""Colour scales of the map views (SVG and PNG): 16 bins per shading mode, and the per-walk path colours.

Shading modes: ``visits`` (the hexagon's edge crossings C_i = sum_j C_ij, log scale, grey when never
crossed), ``map_entropy`` (eq. 28 per hexagon, linear over the map's own range) and ``step_entropy``
(eq. 31 with its sum, erratum 4, linear over its full range 0 .. log 6). Dark always means better
known: many crossings, low entropy.
"""

from __future__ import annotations

import math

import numpy as np

N_BINS = 16
SHADES = ("visits", "map_entropy", "step_entropy")
SHADE_LABELS = {
    "visits": "edge crossings C_i",
    "map_entropy": "hexagon map entropy (eq. 28)",
    "step_entropy": "hexagon step entropy (eq. 31)",
}
#: class prefix of each mode's bin on a hexagon element (``v3``, ``h12``, ``s0``)
SHADE_PREFIX = {"visits": "v", "map_entropy": "h", "step_entropy": "s"}
NEVER_CROSSED = "#e4e4e4"
START_RED = "#d7191c"
#: best path of a FootSLAM job; the walks of a Turbo FeetSLAM job take PATH_COLOURS in order
BEST_PATH = "#e66101"
#: outlines of the areas suggested to walk next (site map page): frontier and thinly walked ones
MARK_FRONTIER = "#ff00ff"
MARK_THIN = "#00c8ff"
PATH_COLOURS = ("#e66101", "#1b9e77", "#7570b3", "#e7298a", "#66a61e", "#a6761d", "#1f78b4", "#666666")

# Anchors from light (high / few) to dark (low / many); bins are interpolated between them in sRGB.
_VISITS = ("#ffffcc", "#a1dab4", "#41b6c4", "#2c7fb8", "#253494", "#081d58")
_MAGMA = ("#fcfdbf", "#fc8961", "#b73779", "#51127c", "#1d1147", "#000004")
_VIRIDIS = ("#fde725", "#5ec962", "#21918c", "#3b528b", "#440154")


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    h = hex_colour.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


def _ramp(anchors: tuple[str, ...], n: int) -> np.ndarray:
    """(n, 3) uint8 colours evenly spaced along the piecewise-linear path through ``anchors``."""
    pts = np.array([_rgb(a) for a in anchors], np.float64)
    t = np.linspace(0.0, len(anchors) - 1, n)
    lo = np.minimum(np.floor(t).astype(int), len(anchors) - 2)
    frac = (t - lo)[:, None]
    return np.rint(pts[lo] * (1 - frac) + pts[lo + 1] * frac).astype(np.uint8)


def _visits_palette() -> np.ndarray:
    return np.vstack([np.array([_rgb(NEVER_CROSSED)], np.uint8), _ramp(_VISITS, N_BINS - 1)])


#: bin colours of each mode, (N_BINS, 3) uint8, bin 0 first. Entropy bins go from low (dark) to high.
PALETTES = {
    "visits": _visits_palette(),
    "map_entropy": _ramp(_MAGMA, N_BINS)[::-1].copy(),
    "step_entropy": _ramp(_VIRIDIS, N_BINS)[::-1].copy(),
}


def css_colour(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


def visit_bins(crossings: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Bins of C_i: 0 when never crossed, else 1..15 by log(1 + C_i) / log(1 + max C); (bins, 0, max)."""
    c = np.asarray(crossings, np.float64)
    top = float(c.max()) if c.size else 0.0
    bins = np.zeros(c.shape, np.int64)
    if top > 0:
        frac = np.log1p(np.maximum(c, 0.0)) / math.log1p(top)
        bins = np.where(c > 0, 1 + np.minimum((frac * (N_BINS - 1)).astype(np.int64), N_BINS - 2), 0)
    return bins, 0.0, top


def linear_bins(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Bins 0..15 of ``values`` on [lo, hi] (equal widths, ends clipped); the middle bin if lo == hi."""
    v = np.asarray(values, np.float64)
    if not hi > lo:
        return np.full(v.shape, N_BINS // 2, np.int64)
    return np.clip(((v - lo) / (hi - lo) * N_BINS).astype(np.int64), 0, N_BINS - 1)


def step_entropy_max(units: str) -> float:
    """log 6 in ``units``: the step entropy of a hexagon with equal edge probabilities (eq. 31)."""
    return math.log2(6.0) if units == "bits" else math.log(6.0)


def path_colour(i: int) -> str:
    return PATH_COLOURS[i % len(PATH_COLOURS)]
