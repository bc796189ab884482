"""The hexagon map as a PNG, rasterised with numpy alone (no imaging library needed).

Each pixel centre is mapped back to metres and to the hexagon containing it (the engine's cube
rounding, ``hexgrid.point_to_hex``), so the image agrees with the map's own geometry; pixels within
``outline_px`` of a hexagon's side are drawn as the white outline, the start hexagon red, paths by
stamping discs along each segment. :func:`framed` puts the map area in its frame (app/web/scale.py):
the scale bar, a run of exactly round(length x px_per_m) pixels, and the metre axes. Encoded as 8-bit
RGB with zlib (PNG, RFC 2083).
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence

import numpy as np

from app.engine import hexgrid, transition_map
from app.web import colours, font
from app.web.scale import TEXT_PX, TICK_PX, Frame, length_label, text_width_px
from app.web.svg_map import HexLayer, MapPath, view_box_m

BACKGROUND = (255, 255, 255)
OUTLINE = (255, 255, 255)
#: the frame's ink: axes, ticks, labels and the scale bar
INK = (34, 34, 34)
#: largest image side accepted, pixels
MAX_SIDE_PX = 4096
DEFAULT_MAX_SIDE_PX = 2048
DEFAULT_PX_PER_M = 40.0


def default_px_per_m(layer: HexLayer, paths: Sequence[MapPath] = ()) -> float:
    """40 px per metre, or less so that the longer side stays within 2048 px."""
    _, _, w, h = view_box_m(layer, paths)
    return min(DEFAULT_PX_PER_M, DEFAULT_MAX_SIDE_PX / max(w, h))


def image_size_px(layer: HexLayer, paths: Sequence[MapPath], px_per_m: float) -> tuple[int, int]:
    _, _, w, h = view_box_m(layer, paths)
    return max(1, int(math.ceil(w * px_per_m))), max(1, int(math.ceil(h * px_per_m)))


def rasterise(
    layer: HexLayer,
    paths: Sequence[MapPath] = (),
    *,
    shade: str = "visits",
    px_per_m: float | None = None,
    start_qr: tuple[int, int] | None = (0, 0),
    outline_px: float = 0.6,
    path_width_px: float = 2.5,
    block_rows: int = 256,
) -> np.ndarray:
    """(height, width, 3) uint8 image of the map, same colours as the SVG's ``shade`` mode.

    Rows are done ``block_rows`` at a time so that memory stays a few arrays of that many rows.
    """
    if px_per_m is None:
        px_per_m = default_px_per_m(layer, paths)
    x0, y0, _, _ = view_box_m(layer, paths)
    width, height = image_size_px(layer, paths, px_per_m)
    radius = layer.hex_radius_m
    tmap = transition_map.TransitionMap(layer.qr, layer.counts, radius)
    palette = colours.PALETTES[shade][layer.shading()[shade].bins]
    red = colours._rgb(colours.START_RED)
    apothem = 0.5 * hexgrid.SQRT3 * radius
    x = x0 + (np.arange(width) + 0.5) / px_per_m
    img = np.empty((height, width, 3), np.uint8)
    img[...] = BACKGROUND
    for top in range(0, height, block_rows):
        y = -(y0 + (np.arange(top, min(top + block_rows, height)) + 0.5) / px_per_m)
        xm, ym = np.broadcast_arrays(x[None, :], y[:, None])
        q, r = hexgrid.point_to_hex(xm, ym, radius)
        row = tmap.lookup(np.stack([q.ravel(), r.ravel()], axis=1)).reshape(q.shape)
        block = img[top : top + len(y)]
        inside = row >= 0
        block[inside] = palette[row[inside]]
        if start_qr is not None:
            block[inside & (q == start_qr[0]) & (r == start_qr[1])] = red
        # Outline: the distance to the nearest side is apothem - max_k |n_k . (p - c)| over k = 0, 1, 2.
        cx, cy = hexgrid.hex_to_point(q, r, radius)
        dx, dy = xm - cx, ym - cy
        proj = np.abs(dx)
        for nx, ny in hexgrid.EDGE_NORMALS[1:3]:
            np.maximum(proj, np.abs(nx * dx + ny * dy), out=proj)
        block[inside & ((apothem - proj) * px_per_m < outline_px)] = OUTLINE
    for p in paths:
        _stamp_path(img, p, x0, y0, px_per_m, path_width_px)
    return img


def _stamp_path(img: np.ndarray, path: MapPath, x0: float, y0: float, px_per_m: float, width_px: float):
    """Draw a polyline by discs of diameter ``width_px`` every half pixel along each segment."""
    xy = np.asarray(path.xy_m, np.float64)
    if len(xy) < 2:
        return
    col = (xy[:, 0] - x0) * px_per_m - 0.5
    row = (-xy[:, 1] - y0) * px_per_m - 0.5
    seg = np.hypot(np.diff(col), np.diff(row))
    n = np.maximum(1, np.ceil(seg * 2).astype(np.int64))
    idx = np.repeat(np.arange(len(seg)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    sc = np.append(col[idx] + t * np.diff(col)[idx], col[-1])
    sr = np.append(row[idx] + t * np.diff(row)[idx], row[-1])
    rad = width_px / 2
    k = int(math.ceil(rad))
    oy, ox = np.mgrid[-k : k + 1, -k : k + 1]
    disc = ox**2 + oy**2 <= rad**2 + 0.25
    ox, oy = ox[disc], oy[disc]
    pc = np.rint(sc)[:, None].astype(np.int64) + ox
    pr = np.rint(sr)[:, None].astype(np.int64) + oy
    ok = (pc >= 0) & (pc < img.shape[1]) & (pr >= 0) & (pr < img.shape[0])
    img[pr[ok], pc[ok]] = colours._rgb(path.colour)


def framed(
    layer: HexLayer,
    paths: Sequence[MapPath],
    frame: Frame,
    *,
    shade: str = "visits",
    start_qr: tuple[int, int] | None = (0, 0),
) -> np.ndarray:
    """(frame.height_px, frame.width_px, 3) uint8: the map rasterised into the frame's map area, then
    the axes (left and bottom edges, ticks, labels, titles) and the scale bar below it."""
    img = np.empty((frame.height_px, frame.width_px, 3), np.uint8)
    img[...] = BACKGROUND
    area = rasterise(layer, paths, shade=shade, px_per_m=frame.px_per_m, start_qr=start_qr)
    top, left = frame.top_px, frame.left_px
    img[top : top + area.shape[0], left : left + area.shape[1]] = area
    bottom, right = frame.map_bottom_px, left + frame.map_px[0]
    if frame.axes:
        img[top:bottom, left - 1] = INK  # the y axis along the map area's left edge
        img[bottom, left - 1 : right] = INK  # the x axis along its bottom edge
        for t in frame.x_ticks_m:
            col = int(math.floor(frame.col_px(t)))
            img[bottom : bottom + TICK_PX, col] = INK
            label = frame.tick_label(t)
            font.draw_text(img, label, frame.x_label_top_px(), col - text_width_px(label) // 2, INK)
        for t in frame.y_ticks_m:
            row = int(math.floor(frame.row_px(t)))
            img[row, left - TICK_PX : left] = INK
            label = frame.tick_label(t)
            font.draw_text(img, label, row - TEXT_PX // 2, left - TICK_PX - 4 - text_width_px(label), INK)
        title = "x (m)"
        font.draw_text(
            img, title, frame.x_title_top_px(), left + (frame.map_px[0] - text_width_px(title)) // 2, INK
        )
        font.draw_text(
            img, "y (m)", top + (frame.map_px[1] - text_width_px("y (m)")) // 2, 2, INK, rotate=True
        )
    if frame.bar_m is not None:
        c0, r0, n, thick = frame.bar_box_px()
        img[r0 : r0 + thick, c0 : c0 + n] = INK
        cap = frame.bar_text_top_px()  # end marks as high as the label
        img[cap + 2 : cap + TEXT_PX - 2, c0] = INK
        img[cap + 2 : cap + TEXT_PX - 2, c0 + n - 1] = INK
        font.draw_text(img, length_label(frame.bar_m), cap, c0 + n + 6, INK)
    return img


def _chunk(kind: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(kind + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)


def encode_png(img: np.ndarray, level: int = 6) -> bytes:
    """An (h, w, 3) uint8 array as PNG bytes (8-bit RGB, no interlace, filter 0 on every row)."""
    img = np.ascontiguousarray(img, np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError("encode_png needs an (height, width, 3) array")
    h, w, _ = img.shape
    raw = np.zeros((h, 1 + 3 * w), np.uint8)
    raw[:, 1:] = img.reshape(h, 3 * w)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", zlib.compress(raw.tobytes(), level))
        + _chunk(b"IEND", b"")
    )
