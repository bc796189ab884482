"""A 5 x 7 dot font for the few labels the PNG map carries (scale bar, axis ticks and titles), so that
the PNG needs no imaging library. Each glyph is drawn at 2 px a dot (app/web/scale.py's TEXT_PX)."""

from __future__ import annotations

import numpy as np

_GLYPHS = {
    "0": (".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."),
    "1": ("..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###."),
    "2": (".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####"),
    "3": ("#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###."),
    "4": ("...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#."),
    "5": ("#####", "#....", "####.", "....#", "....#", "#...#", ".###."),
    "6": ("..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###."),
    "7": ("#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#..."),
    "8": (".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###."),
    "9": (".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##.."),
    ".": (".....", ".....", ".....", ".....", ".....", ".##..", ".##.."),
    "-": (".....", ".....", ".....", ".###.", ".....", ".....", "....."),
    "m": (".....", ".....", "##.#.", "#.#.#", "#.#.#", "#...#", "#...#"),
    "x": (".....", ".....", "#...#", ".#.#.", "..#..", ".#.#.", "#...#"),
    "y": (".....", ".....", "#...#", "#...#", ".####", "....#", ".###."),
    "(": ("...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#."),
    ")": (".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#..."),
    " ": (".....",) * 7,
}
GLYPHS = {c: np.array([[d == "#" for d in row] for row in rows]) for c, rows in _GLYPHS.items()}
DOT_PX = 2


def text_mask(text: str, dot_px: int = DOT_PX) -> np.ndarray:
    """(7 dot_px, 6 dot_px len - dot_px) booleans: the pixels of ``text`` (characters without a glyph
    are drawn as a space)."""
    if not text:
        return np.zeros((7 * dot_px, 0), bool)
    blank = GLYPHS[" "]
    gap = np.zeros((7, 1), bool)
    cols = [part for c in text for part in (GLYPHS.get(c, blank), gap)][:-1]
    dots = np.hstack(cols)
    return np.repeat(np.repeat(dots, dot_px, axis=0), dot_px, axis=1)


def draw_text(img: np.ndarray, text: str, top: int, left: int, colour, rotate: bool = False) -> None:
    """Draw ``text`` with its top-left corner at (top, left), clipped to the image; ``rotate`` turns it
    90 degrees counter-clockwise (read from bottom to top)."""
    mask = text_mask(text)
    if rotate:
        mask = np.rot90(mask)
    h, w = mask.shape
    r0, c0 = max(top, 0), max(left, 0)
    r1, c1 = min(top + h, img.shape[0]), min(left + w, img.shape[1])
    if r1 <= r0 or c1 <= c0:
        return
    sub = mask[r0 - top : r1 - top, c0 - left : c1 - left]
    img[r0:r1, c0:c1][sub] = colour
