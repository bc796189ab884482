"""Families of simulated buildings, each drawn from a seeded Generator, so that FootSLAM is measured (and
later tuned) on many buildings rather than taught the one office of :mod:`.floorplan`.

Families (:data:`FAMILIES`), all axis-aligned rectangles in the building frame (metres):

- ``"loop"``: a rectangular ring corridor 20-80 m a side and 1.5-3 m wide, optionally cut by a cross
  corridor or joined by a connector to a second ring, with rows of rooms outside and inside the ring;
- ``"hall"``: an open hall whose furniture islands (rectangles 2-6 m a side) leave lanes 2-3 m wide,
  walked along the lanes and diagonally across the empty cells, with some rooms off its long walls;
- ``"wings"``: a spine corridor with wings leaving it at right angles that end blind, rooms along both;
- ``"rooms"``: two parallel corridors joined at their ends, with rooms of varied size and 1-3 doors
  between and outside them (rooms between them may open onto both, so walkers can pass through).

Each building is a :class:`Building`: a :class:`~.floorplan.FloorPlan` (its walls come from
:func:`~.floorplan._walls_of`, so the walls-hit test :meth:`FloorPlan.crosses_wall` applies) plus every
door (rooms may have several; ``FloorPlan.doors`` keeps each room's first) and the waypoint graph that
walkers follow (:mod:`.building_walks`): corridor and lane centrelines split at junctions and at the
point in front of each door. The geometry keeps strides up to :data:`STRIDE_LIMIT_M` off the walls:
door centres at least 1 m from a room's corners and 1.5 m beyond a corridor's junctions, rooms at
least 3.5 m each way, lanes and corridors at least 1.5 m wide.

Tuning and validation (:data:`TUNING_SEEDS`, :data:`VALIDATION_SEEDS`, :data:`SPLIT_RANGES`): disjoint
seeds, and each family's layout parameters are drawn from the split's ranges; the validation ranges
hold out what tuning never sees: the second ring, bigger buildings, more wings and three-door rooms.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.engine.sim.floorplan import FloorPlan, _walls_of

FAMILIES = ("loop", "hall", "wings", "rooms")
#: strides this long (or shorter) never cut through a wall in these buildings (tested)
STRIDE_LIMIT_M = 1.2
#: seeds a later self-calibration may tune on; the bench reports on the validation seeds
TUNING_SEEDS = tuple(range(1000, 1100))
VALIDATION_SEEDS = tuple(range(2000, 2100))
_ROOM_MIN_M = 3.5
_DOOR_JUNCTION_CLEAR_M = 1.5  # door centres this far beyond the edge of a crossing corridor
_DOOR_SPACING_M = 2.5  # between the centres of a room's doors

#: per split, the ranges each family's layout is drawn from (uniform; tuples of options drawn evenly)
SPLIT_RANGES: dict[str, dict[str, dict]] = {
    "tuning": {
        "loop": {"side_m": (20.0, 60.0), "width_m": (1.5, 3.0), "variant": ("single", "cross")},
        "hall": {"length_m": (25.0, 45.0), "depth_m": (20.0, 35.0), "lane_m": (2.0, 3.0)},
        "wings": {"spine_m": (40.0, 70.0), "width_m": (1.8, 3.0), "wings": (2, 3)},
        "rooms": {"length_m": (30.0, 50.0), "width_m": (1.5, 2.5), "max_doors_per_wall": 2},
    },
    "validation": {
        "loop": {"side_m": (20.0, 80.0), "width_m": (1.5, 3.0), "variant": ("single", "cross", "double")},
        "hall": {"length_m": (25.0, 60.0), "depth_m": (20.0, 45.0), "lane_m": (2.0, 3.0)},
        "wings": {"spine_m": (40.0, 90.0), "width_m": (1.8, 3.0), "wings": (2, 5)},
        "rooms": {"length_m": (30.0, 60.0), "width_m": (1.5, 2.5), "max_doors_per_wall": 3},
    },
}


def split_of(seed: int) -> str:
    """The split whose ranges a seed's building is drawn from: "tuning" for :data:`TUNING_SEEDS`,
    otherwise "validation" (the wider ranges: any seed outside both sets draws from them too)."""
    return "tuning" if seed in TUNING_SEEDS else "validation"


@dataclass(frozen=True, eq=False)
class Building:
    """One generated building: its ``kind``, the drawn layout ``params``, the :class:`FloorPlan`, all
    doors and the waypoint graph.

    ``doors_m`` (k, 2, 2) are door segments in room walls, ``door_room`` (k,) their rooms,
    ``door_inward`` (k, 2) unit vectors into the room, ``door_front_node`` (k,) the graph node on the
    corridor centreline in front of each door. The graph: ``nodes_m`` (p, 2), ``edges`` (e, 2),
    ``edge_kinds`` ("corridor", "hall" lanes, "diagonal" across an empty hall cell) and
    ``edge_half_width_m`` (e,), half the width of the corridor or lane the edge runs along. The plan's
    ``layout`` is the office default and says nothing about this building (its ``params`` do), and
    its ``loop_corners_m`` is empty.
    """

    kind: str
    params: dict
    plan: FloorPlan
    doors_m: np.ndarray
    door_room: np.ndarray
    door_inward: np.ndarray
    door_front_node: np.ndarray
    nodes_m: np.ndarray
    edges: np.ndarray
    edge_kinds: tuple[str, ...]
    edge_half_width_m: np.ndarray

    def room_doors(self, room: int) -> np.ndarray:
        """Indices of the doors of room ``room``."""
        return np.flatnonzero(self.door_room == room)


@dataclass
class _Builder:
    """Collects corridors, rooms with their doors and centreline segments, then makes the Building."""

    rng: np.random.Generator
    corridors: list = field(default_factory=list)
    corridor_kinds: list = field(default_factory=list)
    segments: list = field(default_factory=list)  # (a, b, half width, kind)
    rooms: list = field(default_factory=list)
    doors: list = field(default_factory=list)  # (segment, room, inward, front point)

    def corridor(self, rect, a, b, kind: str = "corridor", half_width_m: float | None = None):
        """A walkable rectangle and its centreline a -> b (None: no centreline of its own)."""
        x0, y0, x1, y1 = rect
        self.corridors.append((float(x0), float(y0), float(x1), float(y1)))
        self.corridor_kinds.append(kind)
        if a is not None:
            hw = 0.5 * min(x1 - x0, y1 - y0) if half_width_m is None else half_width_m
            self.segment(a, b, hw, kind)

    def segment(self, a, b, half_width_m: float, kind: str):
        self.segments.append(((float(a[0]), float(a[1])), (float(b[0]), float(b[1])), half_width_m, kind))

    def room_row(self, horizontal: bool, wall_c: float, side: float, lo: float, hi: float,
                 front_c: float, door_spans, depth_m: tuple[float, float], max_doors: int,
                 width_m: tuple[float, float] = (_ROOM_MIN_M, 9.0), far=None):  # fmt: skip
        """Rooms along a corridor wall: on the line ``wall_c`` (y if ``horizontal`` else x) from ``lo`` to
        ``hi`` along it, extending to ``side`` (+1 / -1) by a depth drawn in ``depth_m``; each with 1 to
        ``max_doors`` doors whose centres lie in ``door_spans`` (intervals along the wall) and whose
        fronts are on the centreline ``front_c``. A room whose door cannot fit is left out. ``far``
        = (front_c, door_spans, max_doors): the rooms are exactly depth_m[0] deep and may also open
        onto the corridor behind them (0 to max_doors doors)."""
        rng = self.rng
        edges = [lo]
        while hi - edges[-1] > 2 * width_m[0]:
            edges.append(
                edges[-1] + float(rng.uniform(width_m[0], min(width_m[1], hi - edges[-1] - width_m[0])))
            )
        edges.append(hi)
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            depth = depth_m[0] if far is not None else float(rng.uniform(*depth_m))
            centres = self._door_centres(a, b, door_spans, int(rng.integers(1, max_doors + 1)))
            if not centres:
                continue
            room = len(self.rooms)
            c0, c1 = sorted((wall_c, wall_c + side * depth))
            self.rooms.append((a, c0, b, c1) if horizontal else (c0, a, c1, b))
            self._add_doors(horizontal, wall_c, side, front_c, centres, room)
            if far is not None:
                far_front, far_spans, far_max = far
                k = int(rng.integers(0, far_max + 1))
                far_centres = self._door_centres(a, b, far_spans, k) if k else []
                self._add_doors(horizontal, wall_c + side * depth, -side, far_front, far_centres, room)

    def _door_centres(self, a: float, b: float, spans, k: int) -> list[float]:
        """k door centres at least 1 m from the room's corners, inside one of ``spans``, 2.5 m apart."""
        options = [(max(a + 1.0, s0), min(b - 1.0, s1)) for s0, s1 in spans]
        options = [(s0, s1) for s0, s1 in options if s1 >= s0]
        if not options:
            return []
        s0, s1 = max(options, key=lambda s: s[1] - s[0])
        k = max(1, min(k, 1 + int((s1 - s0) // _DOOR_SPACING_M)))
        slack = s1 - s0 - _DOOR_SPACING_M * (k - 1)
        u = np.sort(self.rng.uniform(0.0, slack, k))
        return [float(s0 + u[i] + _DOOR_SPACING_M * i) for i in range(k)]

    def _add_doors(self, horizontal, wall_c, side, front_c, centres, room):
        for c in centres:
            half = 0.5 * float(self.rng.uniform(0.9, 1.2))
            if horizontal:
                seg = ((c - half, wall_c), (c + half, wall_c))
                inward, front = (0.0, side), (c, front_c)
            else:
                seg = ((wall_c, c - half), (wall_c, c + half))
                inward, front = (side, 0.0), (front_c, c)
            self.doors.append((seg, room, inward, front))

    def build(self, kind: str, params: dict) -> Building:
        corridors = np.array(self.corridors, np.float64)
        rooms = np.array(self.rooms, np.float64).reshape(-1, 4)
        doors = np.array([d[0] for d in self.doors], np.float64).reshape(-1, 2, 2)
        door_room = np.array([d[1] for d in self.doors], np.int64)
        inward = np.array([d[2] for d in self.doors], np.float64).reshape(-1, 2)
        nodes, edges, kinds, half = _graph(self.segments, [d[3] for d in self.doors])
        front = np.array([_node_of(nodes, d[3]) for d in self.doors], np.int64)
        first = np.array([np.flatnonzero(door_room == r)[0] for r in range(len(rooms))], np.int64)
        plan = FloorPlan(
            walls=_walls_of(corridors, rooms, doors),
            corridors=corridors,
            rooms=rooms,
            doors=doors[first].reshape(-1, 2, 2),
            door_inward=inward[first].reshape(-1, 2),
            loop_corners_m=np.zeros((0, 2)),
            graph_nodes_m=nodes,
            graph_edges=edges,
            graph_edge_kinds=kinds,
            corridor_kinds=tuple(self.corridor_kinds),
        )
        return Building(kind, params, plan, doors, door_room, inward, front, nodes, edges, kinds, half)


def _node_of(nodes: np.ndarray, p) -> int:
    d = np.hypot(nodes[:, 0] - p[0], nodes[:, 1] - p[1])
    i = int(np.argmin(d))
    if d[i] > 1e-6:
        raise ValueError(f"no graph node at {p}")
    return i


def _graph(segments, extra_points):
    """Nodes at segment ends, crossings of axis-aligned segments and the extra points (door fronts);
    each segment split at the nodes on it. Returns nodes, edges, edge kinds, edge half widths."""
    pts = [a for a, _, _, _ in segments] + [b for _, b, _, _ in segments] + list(extra_points)
    axis = [s for s in segments if s[0][0] == s[1][0] or s[0][1] == s[1][1]]
    for i, (a, b, _, _) in enumerate(axis):
        for c, d, _, _ in axis[i + 1 :]:
            if (a[1] == b[1]) == (c[1] == d[1]):
                continue
            h, v = ((a, b), (c, d)) if a[1] == b[1] else ((c, d), (a, b))
            x, y = v[0][0], h[0][1]
            if min(h[0][0], h[1][0]) <= x <= max(h[0][0], h[1][0]) and min(v[0][1], v[1][1]) <= y <= max(
                v[0][1], v[1][1]
            ):
                pts.append((x, y))
    nodes: list[tuple[float, float]] = []
    for p in pts:
        if not any(abs(p[0] - q[0]) < 1e-6 and abs(p[1] - q[1]) < 1e-6 for q in nodes):
            nodes.append((float(p[0]), float(p[1])))
    arr = np.array(nodes, np.float64)
    edges, kinds, half = [], [], []
    for a, b, hw, kind in segments:
        pa, pb = np.array(a), np.array(b)
        u = pb - pa
        length = float(np.hypot(*u))
        t = (arr - pa) @ u / length**2
        foot = pa + np.clip(t, 0.0, 1.0)[:, None] * u
        on = np.flatnonzero((np.hypot(*(arr - foot).T) < 1e-6) & (t > -1e-9) & (t < 1 + 1e-9))
        on = on[np.argsort(t[on])]
        for i, j in zip(on[:-1], on[1:], strict=True):
            edges.append((int(i), int(j)))
            kinds.append(kind)
            half.append(hw)
    return arr, np.array(edges, np.int64), tuple(kinds), np.array(half, np.float64)


# -- the families ------------------------------------------------------------------------------------


def _pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def _loop(rng: np.random.Generator, r: dict) -> Building:
    """Ring corridor(s) with room rows; see the module docstring."""
    lx, ly = (float(rng.uniform(*r["side_m"])) for _ in range(2))
    w = float(rng.uniform(*r["width_m"]))
    variant = _pick(rng, r["variant"])
    b = _Builder(rng)
    params = {"length_m": lx, "depth_m": ly, "width_m": w, "variant": variant}
    _ring(b, 0.0, 0.0, lx, ly, w)
    h = 0.5 * w
    clear = w + _DOOR_JUNCTION_CLEAR_M
    spans_x, inner_cut = [(clear, lx - clear)], None
    if variant == "cross":
        wc = float(rng.uniform(1.5, w))
        xc = float(rng.uniform(0.35, 0.65)) * lx
        b.corridor((xc - 0.5 * wc, w, xc + 0.5 * wc, ly - w), (xc, h), (xc, ly - h))
        spans_x = [
            (clear, xc - 0.5 * wc - _DOOR_JUNCTION_CLEAR_M),
            (xc + 0.5 * wc + _DOOR_JUNCTION_CLEAR_M, lx - clear),
        ]
        inner_cut = (xc - 0.5 * wc, xc + 0.5 * wc)
        params.update(cross_x_m=xc, cross_width_m=wc)
    east_rooms = True
    if variant == "double":
        gap = float(rng.uniform(5.0, 10.0))
        lx2, ly2 = float(rng.uniform(20.0, 35.0)), float(rng.uniform(20.0, 40.0))
        y2 = float(rng.uniform(-0.5 * ly2, ly - 0.5 * ly2))
        lo, hi = max(w, y2 + w) + 2.0, min(ly - w, y2 + ly2 - w) - 2.0
        if hi < lo:  # the rings overlap too little: centre the second one on the first
            y2 = 0.5 * (ly - ly2)
            lo, hi = max(w, y2 + w) + 2.0, min(ly - w, y2 + ly2 - w) - 2.0
        yc = float(rng.uniform(lo, hi))
        x2 = lx + gap
        b.corridor((lx, yc - h, x2, yc + h), (lx - h, yc), (x2 + h, yc))
        _ring(b, x2, y2, lx2, ly2, w)
        b.room_row(True, y2 + w, 1.0, x2 + w, x2 + lx2 - w, y2 + h, [(x2 + clear, x2 + lx2 - clear)],
                   (_ROOM_MIN_M, min(7.0, 0.5 * (ly2 - 2 * w))), 2)  # fmt: skip
        east_rooms = False
        params.update(second_ring_m=(x2, y2, lx2, ly2), connector_y_m=yc)
    depth_in = (_ROOM_MIN_M, min(7.0, 0.5 * (ly - 2 * w)))
    depth_out = (_ROOM_MIN_M, 7.0)
    row = r.get("room_row_p", 0.75)
    inner = [(w, lx - w)] if inner_cut is None else [(w, inner_cut[0]), (inner_cut[1], lx - w)]
    for lo, hi in inner:
        if rng.random() < row:
            b.room_row(True, w, 1.0, lo, hi, h, spans_x, depth_in, 2)
        if rng.random() < row:
            b.room_row(True, ly - w, -1.0, lo, hi, ly - h, spans_x, depth_in, 2)
    if rng.random() < row:
        b.room_row(True, 0.0, -1.0, 0.0, lx, h, [(clear, lx - clear)], depth_out, 2)
    if rng.random() < row:
        b.room_row(True, ly, 1.0, 0.0, lx, ly - h, [(clear, lx - clear)], depth_out, 2)
    if rng.random() < row:
        b.room_row(False, 0.0, -1.0, 0.0, ly, h, [(clear, ly - clear)], depth_out, 2)
    if east_rooms and rng.random() < row:
        b.room_row(False, lx, 1.0, 0.0, ly, lx - h, [(clear, ly - clear)], depth_out, 2)
    return b.build("loop", params)


def _ring(b: _Builder, x0: float, y0: float, lx: float, ly: float, w: float):
    """The four corridors of a ring with its south-west outer corner at (x0, y0)."""
    h = 0.5 * w
    x1, y1 = x0 + lx, y0 + ly
    b.corridor((x0, y0, x1, y0 + w), (x0 + h, y0 + h), (x1 - h, y0 + h))
    b.corridor((x0, y1 - w, x1, y1), (x0 + h, y1 - h), (x1 - h, y1 - h))
    b.corridor((x0, y0, x0 + w, y1), (x0 + h, y0 + h), (x0 + h, y1 - h))
    b.corridor((x1 - w, y0, x1, y1), (x1 - h, y0 + h), (x1 - h, y1 - h))


def _lanes(
    rng: np.random.Generator, total_m: float, lane_m: tuple[float, float]
) -> list[tuple[float, float]]:
    """Lanes (lo, hi) across total_m: lane, island cell (2-6 m), lane, ..., lane, scaled to fit."""
    parts = [float(rng.uniform(*lane_m))]
    while True:
        cell, lane = float(rng.uniform(2.0, 6.0)), float(rng.uniform(*lane_m))
        if sum(parts) + cell + lane > total_m:
            break
        parts += [cell, lane]
    scale = total_m / sum(parts)
    edges = np.concatenate([[0.0], np.cumsum(parts)]) * scale
    return [(float(edges[i]), float(edges[i + 1])) for i in range(0, len(parts), 2)]


def _hall(rng: np.random.Generator, r: dict) -> Building:
    """An open hall with furniture islands; see the module docstring."""
    lx, ly = float(rng.uniform(*r["length_m"])), float(rng.uniform(*r["depth_m"]))
    xl, yl = _lanes(rng, lx, r["lane_m"]), _lanes(rng, ly, r["lane_m"])
    b = _Builder(rng)
    xs = [0.5 * (a + c) for a, c in xl]
    ys = [0.5 * (a + c) for a, c in yl]
    for a, c in xl:
        b.corridor((a, 0.0, c, ly), (0.5 * (a + c), ys[0]), (0.5 * (a + c), ys[-1]), "hall")
    for a, c in yl:
        b.corridor((0.0, a, lx, c), (xs[0], 0.5 * (a + c)), (xs[-1], 0.5 * (a + c)), "hall")
    n_islands = 0
    for i in range(len(xl) - 1):
        for j in range(len(yl) - 1):
            if rng.random() < 0.7:
                n_islands += 1
                continue
            b.corridor((xl[i][1], yl[j][1], xl[i + 1][0], yl[j + 1][0]), None, None, "hall")
            if rng.random() < 0.5:
                b.segment((xs[i], ys[j]), (xs[i + 1], ys[j + 1]), 0.0, "diagonal")
            else:
                b.segment((xs[i + 1], ys[j]), (xs[i], ys[j + 1]), 0.0, "diagonal")
    spans = [(xs[i] + 0.5 * (xl[i][1] - xl[i][0]) + _DOOR_JUNCTION_CLEAR_M,
              xs[i + 1] - 0.5 * (xl[i + 1][1] - xl[i + 1][0]) - _DOOR_JUNCTION_CLEAR_M)
             for i in range(len(xs) - 1)]  # fmt: skip
    if rng.random() < 0.6:
        b.room_row(True, 0.0, -1.0, 0.0, lx, ys[0], spans, (_ROOM_MIN_M, 6.0), 2)
    if rng.random() < 0.6:
        b.room_row(True, ly, 1.0, 0.0, lx, ys[-1], spans, (_ROOM_MIN_M, 6.0), 2)
    params = {"length_m": lx, "depth_m": ly, "lanes_x": len(xl), "lanes_y": len(yl), "islands": n_islands}
    return b.build("hall", params)


def _wings(rng: np.random.Generator, r: dict) -> Building:
    """A spine corridor with blind wings; see the module docstring."""
    ls, w = float(rng.uniform(*r["spine_m"])), float(rng.uniform(*r["width_m"]))
    n_wings = int(rng.integers(r["wings"][0], r["wings"][1] + 1))
    h = 0.5 * w
    b = _Builder(rng)
    b.corridor((0.0, 0.0, ls, w), (h, h), (ls - h, h))
    spacing = 14.0
    n_wings = max(1, min(n_wings, 1 + int((ls - 12.0) // spacing)))
    free = ls - 12.0 - spacing * (n_wings - 1)
    xw = 6.0 + np.sort(rng.uniform(0.0, max(free, 0.0), n_wings)) + spacing * np.arange(n_wings)
    sides = rng.choice([-1.0, 1.0], n_wings)
    wings = []
    for x, side in zip(xw.tolist(), sides.tolist(), strict=True):
        lw, ww = float(rng.uniform(8.0, 25.0)), float(rng.uniform(1.5, min(2.5, w)))
        hw = 0.5 * ww
        base = w if side > 0 else 0.0
        tip = base + side * lw
        y0, y1 = sorted((base, tip))
        b.corridor((x - hw, y0, x + hw, y1), (x, h), (x, tip - side * hw))
        wings.append((x, side, lw, ww))
        # wing rooms on both sides, along the whole wing; depth short of the next wing's rooms
        depth = (_ROOM_MIN_M, min(6.0, 0.5 * (spacing - 2.5) - 0.5))
        door_span = sorted((base + side * _DOOR_JUNCTION_CLEAR_M, tip - side * (hw + 1.5)))
        for s in (-1.0, 1.0):
            if rng.random() < 0.8:
                wall = x + s * hw
                b.room_row(False, wall, s, y0, y1, x, [tuple(door_span)], depth, 2)
    for side in (-1.0, 1.0):
        same = sorted(x for x, s, _, ww in wings if s == side)
        bounds = [0.0] + [v for x in same for v in (x - 7.5, x + 7.5)] + [ls]
        wall = w if side > 0 else 0.0
        junctions = [x for x, _, _, _ in wings]
        for lo, hi in zip(bounds[0::2], bounds[1::2], strict=True):
            if hi - lo < _ROOM_MIN_M or rng.random() > 0.8:
                continue
            spans = _spans_between(lo, hi, [h] + junctions + [ls - h], 0.5 * w + _DOOR_JUNCTION_CLEAR_M + 0.5)
            b.room_row(True, wall, side, lo, hi, h, spans, (_ROOM_MIN_M, 6.0), 2)
    params = {
        "spine_m": ls,
        "width_m": w,
        "wings": [{"x_m": x, "side": s, "length_m": lw, "width_m": ww} for x, s, lw, ww in wings],
    }
    return b.build("wings", params)


def _spans_between(lo: float, hi: float, junctions, clear: float) -> list[tuple[float, float]]:
    """Intervals of [lo, hi] at least ``clear`` from every junction coordinate."""
    cuts = sorted(junctions)
    out, cur = [], lo
    for j in cuts:
        if j - clear > cur:
            out.append((cur, min(j - clear, hi)))
        cur = max(cur, j + clear)
    if hi > cur:
        out.append((cur, hi))
    return [(a, c) for a, c in out if c > a]


def _rooms(rng: np.random.Generator, r: dict) -> Building:
    """Two parallel corridors with rooms of varied size and door count; see the module docstring."""
    lc, w = float(rng.uniform(*r["length_m"])), float(rng.uniform(*r["width_m"]))
    gap = float(rng.uniform(5.0, 9.0))
    h = 0.5 * w
    yn = w + gap  # south edge of the north corridor
    b = _Builder(rng)
    b.corridor((0.0, 0.0, lc, w), (h, h), (lc - h, h))
    b.corridor((0.0, yn, lc, yn + w), (h, yn + h), (lc - h, yn + h))
    b.corridor((0.0, w, w, yn), (h, h), (h, yn + h))
    b.corridor((lc - w, w, lc, yn), (lc - h, h), (lc - h, yn + h))
    spans = [(w + _DOOR_JUNCTION_CLEAR_M, lc - w - _DOOR_JUNCTION_CLEAR_M)]
    k = r["max_doors_per_wall"]
    b.room_row(True, w, 1.0, w, lc - w, h, spans, (gap, gap), k, (_ROOM_MIN_M, 10.0),
               far=(yn + h, spans, min(k, 2)))  # fmt: skip
    b.room_row(True, 0.0, -1.0, 0.0, lc, h, spans, (_ROOM_MIN_M, 8.0), k, (_ROOM_MIN_M, 10.0))
    b.room_row(True, yn + w, 1.0, 0.0, lc, yn + h, spans, (_ROOM_MIN_M, 8.0), k, (_ROOM_MIN_M, 10.0))
    return b.build("rooms", {"length_m": lc, "width_m": w, "gap_m": gap})


_MAKERS = {"loop": _loop, "hall": _hall, "wings": _wings, "rooms": _rooms}


def make_building(kind: str, rng: np.random.Generator, split: str = "validation") -> Building:
    """A building of family ``kind`` with its layout drawn from ``rng`` within ``split``'s ranges."""
    if kind not in _MAKERS:
        raise ValueError(f"unknown building kind {kind!r}; one of {', '.join(FAMILIES)}")
    if split not in SPLIT_RANGES:
        raise ValueError(f"unknown split {split!r}; one of {', '.join(SPLIT_RANGES)}")
    return _MAKERS[kind](rng, SPLIT_RANGES[split][kind])


def family_of(seed: int) -> str:
    """The family a bench seed walks in: the families in turn, so any 4 consecutive seeds cover all."""
    return FAMILIES[seed % len(FAMILIES)]


__all__ = [
    "FAMILIES",
    "SPLIT_RANGES",
    "STRIDE_LIMIT_M",
    "TUNING_SEEDS",
    "VALIDATION_SEEDS",
    "Building",
    "family_of",
    "make_building",
    "split_of",
]
