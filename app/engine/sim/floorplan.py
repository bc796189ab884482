"""The synthetic office floor of the simulator, like the buildings of the paper's Figure 5 data sets:
its layout, the floor plan (walls, corridors, rooms and doors) and the corridor centreline graph.

The floor (:func:`office_floor`) is a corridor loop around a central block, with rooms on both sides
of the corridors (outside the loop and inside the block), each with one door. It is deliberately not
symmetric: Turbo FeetSLAM aligns walkers' maps, each in its own unknown frame, by minimising their
relative map entropy (paper 5.2.2, eqs. 35/37), and a building that maps onto itself under a 180 deg
rotation or a reflection makes the rotated placement fit about as well as the true one (Figure 14
shows the pi minimum as a *secondary* one). So, by default: the north corridor steps 4 m south half
way along (the loop is a stepped ring, not a rectangle), a cross corridor cuts the block at a third
of its length, a 15 m dead-end wing with rooms leaves the east corridor off-centre, and room widths and
block depths vary. Walkers use all of these regularly, so they show in every walker's map. The step
matters most: maps of truth paths shifted by a fraction of a hexagon already differ by about as much
as a wrong placement costs, so the asymmetric part must carry much of the walking (bench/RESULTS.md,
"Measured outside the bench scripts").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PLAN_FORMAT_NAME = "feetslam-floor-plan"
PLAN_FORMAT_VERSION = 1
_EPS_M = 1e-9


# -- floor plan -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OfficeLayout:
    """Sizes of the synthetic office (metres); room widths and block depths are drawn from
    ``room_seed``, door positions from ``door_seed``.

    The main building is ``length_m`` x ``width_m`` (60 m x 25 m) with a ``corridor_width_m`` (2 m)
    corridor loop, outer rooms ``outer_room_depth_m`` (5 m) deep and ``room_width_m`` (4 m) wide on
    average (each within +/- ``room_width_jitter``, at least door + 2 m), and a central block of two
    rows of rooms back to back whose depth split varies by +/- ``block_split_jitter`` between block
    segments of at most 20 m. Symmetry breakers (each can be switched off): east of
    ``north_step_frac`` of the length the north corridor runs ``north_step_m`` further south (0:
    straight; the outer rooms there are deeper, the block shallower); a cross corridor through the
    block at ``cross_corridor_frac`` of the length (None: none); a dead-end wing ``wing_length_m``
    long (0: none) leaving the east corridor at ``wing_position_frac`` of its length from its south
    end, with rooms on both sides.
    """

    length_m: float = 60.0
    width_m: float = 25.0
    corridor_width_m: float = 2.0
    room_width_m: float = 4.0
    outer_room_depth_m: float = 5.0
    door_width_m: float = 1.0
    door_seed: int = 0
    cross_corridor_frac: float | None = 1.0 / 3.0
    wing_length_m: float = 15.0
    wing_position_frac: float = 0.3
    north_step_m: float = 4.0
    north_step_frac: float = 0.5
    room_width_jitter: float = 0.35
    block_split_jitter: float = 0.15
    room_seed: int = 0

    def __post_init__(self):
        cw = self.corridor_width_m
        block_depth_m = self.width_m - 2 * (self.outer_room_depth_m + cw)
        if min(self.length_m, self.width_m, cw, self.room_width_m) <= 0:
            raise ValueError("office sizes must be positive")
        if self.outer_room_depth_m < 3.0 or block_depth_m < 6.0:
            raise ValueError(
                "rooms must be at least 3 m deep (width_m too small for the corridors and rooms)"
            )
        if cw < 1.5:
            raise ValueError("corridor_width_m must be at least 1.5 m")
        if not 0.6 <= self.door_width_m <= min(self.room_width_m - 2.0, 2 * cw):
            raise ValueError("door_width_m must be between 0.6 m and room_width_m - 2 m")
        if self.length_m - 2 * cw < 2 * self.room_width_m:
            raise ValueError("length_m too small for the corridor loop and rooms")
        if not (0.0 <= self.room_width_jitter < 0.5 and 0.0 <= self.block_split_jitter <= 0.5):
            raise ValueError("room_width_jitter must be in [0, 0.5) and block_split_jitter in [0, 0.5]")
        if not 0.0 <= self.north_step_m <= block_depth_m - 6.0:
            raise ValueError("north_step_m must be >= 0 and leave the block at least 6 m deep (two rooms)")
        side_m = self._min_room_width_m + 1.5 * cw  # a junction's distance from the loop's ends
        x_step = self.north_step_frac * self.length_m
        if self.north_step_m > 0 and not side_m <= x_step <= self.length_m - side_m:
            raise ValueError("north_step_frac puts the step too close to the end of the building")
        if self.cross_corridor_frac is not None:
            x_cross = self.cross_corridor_frac * self.length_m
            if not side_m <= x_cross <= self.length_m - side_m or (
                self.north_step_m > 0 and abs(x_cross - x_step) < self._min_room_width_m + cw
            ):
                raise ValueError("cross_corridor_frac leaves no room for the central block's rooms")
        if self.wing_length_m != 0.0 and self.wing_length_m < self._min_room_width_m:
            raise ValueError("wing_length_m must be 0 (no wing) or at least one room wide")
        span_m = block_depth_m + cw - self.north_step_m  # the east corridor's centreline
        if not cw <= self.wing_position_frac * span_m <= span_m - cw:
            raise ValueError("wing_position_frac puts the wing into a corner of the corridor loop")

    @property
    def _min_room_width_m(self) -> float:
        return self.door_width_m + 2.0


#: The plain rectangular office (no step, cross corridor or wing; regular rooms): nearly symmetric under
#: a 180 deg rotation and under reflections, kept to show why the default layout breaks the symmetry.
SYMMETRIC_LAYOUT = OfficeLayout(
    cross_corridor_frac=None,
    wing_length_m=0.0,
    north_step_m=0.0,
    room_width_jitter=0.0,
    block_split_jitter=0.0,
)


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """Walls as segments ``walls`` (n, 2, 2) and the walkable rectangles, all in the building frame.

    ``corridors`` (k, 4) and ``rooms`` (m, 4) are rectangles ``x0_m, y0_m, x1_m, y1_m``: the loop's
    south, north (west of the step), west and east corridors first, then the north corridor east of
    the step and the step's connector, the cross corridor and the wing where present, named by
    ``corridor_kinds`` ("loop", "cross", "wing"). Room i has the door segment ``doors[i]`` (2, 2) in
    its corridor-side wall, and ``door_inward[i]`` is the unit vector from the door into the room.
    ``loop_corners_m`` (k, 2) are the corners of the loop's centreline, counter-clockwise from its
    south-west corner (4 without the step, 6 with it). The corridor centrelines form the graph that
    routes follow: ``graph_nodes_m`` (p, 2), ``graph_edges`` (e, 2) node indices, ``graph_edge_kinds``.
    """

    walls: np.ndarray
    corridors: np.ndarray
    rooms: np.ndarray
    doors: np.ndarray
    door_inward: np.ndarray
    loop_corners_m: np.ndarray
    layout: OfficeLayout = field(default_factory=OfficeLayout)
    graph_nodes_m: np.ndarray | None = None
    graph_edges: np.ndarray | None = None
    graph_edge_kinds: tuple[str, ...] = ()
    corridor_kinds: tuple[str, ...] = ()

    @property
    def regions(self) -> np.ndarray:
        """All walkable rectangles (corridors then rooms), (k, 4)."""
        return np.concatenate([self.corridors, self.rooms])

    def contains(self, x_m, y_m) -> np.ndarray | np.bool_:
        """Whether each point lies in a corridor or room (closed rectangles); vectorised."""
        return self._inside(x_m, y_m).any(axis=-1)

    def region_index(self, x_m, y_m) -> np.ndarray:
        """Index into :attr:`regions` of the first rectangle holding each point, -1 outside."""
        inside = self._inside(x_m, y_m)
        return np.where(inside.any(axis=-1), inside.argmax(axis=-1), -1)

    def _inside(self, x_m, y_m) -> np.ndarray:
        x = np.asarray(x_m, np.float64)[..., None]
        y = np.asarray(y_m, np.float64)[..., None]
        g = self.regions
        return (
            (x >= g[:, 0] - _EPS_M)
            & (x <= g[:, 2] + _EPS_M)
            & (y >= g[:, 1] - _EPS_M)
            & (y <= g[:, 3] + _EPS_M)
        )

    def crosses_wall(self, p0_m, p1_m) -> np.ndarray:
        """Whether each segment p0 -> p1 ((m, 2) each) intersects or touches any wall; vectorised."""
        return _segments_hit(np.asarray(p0_m, np.float64), np.asarray(p1_m, np.float64), self.walls)

    def to_json_dict(self) -> dict:
        """The plan as JSON: walls, corridors, rooms with their doors (building frame, metres)."""
        return {
            "format": PLAN_FORMAT_NAME,
            "version": PLAN_FORMAT_VERSION,
            "frame": "building",
            "walls_m": self.walls.tolist(),
            "corridors_m": self.corridors.tolist(),
            "corridor_kinds": list(self.corridor_kinds),
            "rooms": [
                {"rect_m": r.tolist(), "door_m": d.tolist()}
                for r, d in zip(self.rooms, self.doors, strict=True)
            ],
        }


def _cross(o, u, v):
    """z of (u - o) x (v - o), broadcast over leading axes."""
    return (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (
        v[..., 0] - o[..., 0]
    )


def _on_segment(o, u, p):
    """Whether p, known to be collinear with o-u, lies within the segment's bounding box."""
    return np.all((p >= np.minimum(o, u) - 1e-12) & (p <= np.maximum(o, u) + 1e-12), axis=-1)


def _segments_hit(p0: np.ndarray, p1: np.ndarray, walls: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Closed segment-segment intersection of each row of (p0, p1) with every wall, by orientations
    (proper crossings, plus touching / collinear overlap); in chunks of rows to bound memory."""
    p0, p1 = p0.reshape(-1, 2), p1.reshape(-1, 2)
    out = np.zeros(len(p0), bool)
    a, b = walls[None, :, 0, :], walls[None, :, 1, :]
    for start in range(0, len(p0), chunk):
        q0, q1 = p0[start : start + chunk, None, :], p1[start : start + chunk, None, :]
        d1, d2 = _cross(a, b, q0), _cross(a, b, q1)
        d3, d4 = _cross(q0, q1, a), _cross(q0, q1, b)
        hit = (d1 * d2 < 0) & (d3 * d4 < 0)
        tol = 1e-12
        maybe = (np.abs(d1) <= tol) | (np.abs(d2) <= tol) | (np.abs(d3) <= tol) | (np.abs(d4) <= tol)
        i, j = np.nonzero(maybe)  # rare: an endpoint on the other segment's line
        if i.size:
            s0, s1 = q0[i, 0], q1[i, 0]
            w0, w1 = walls[j, 0], walls[j, 1]
            touch = (
                ((np.abs(d1[i, j]) <= tol) & _on_segment(w0, w1, s0))
                | ((np.abs(d2[i, j]) <= tol) & _on_segment(w0, w1, s1))
                | ((np.abs(d3[i, j]) <= tol) & _on_segment(s0, s1, w0))
                | ((np.abs(d4[i, j]) <= tol) & _on_segment(s0, s1, w1))
            )
            hit[i[touch], j[touch]] = True
        out[start : start + chunk] = hit.any(axis=1)
    return out


def _subtract_intervals(lo: float, hi: float, holes) -> list[tuple[float, float]]:
    """[lo, hi] minus the union of the intervals ``holes``, as disjoint pieces longer than 1 nm."""
    pieces, cur = [], lo
    for h0, h1 in sorted(holes):
        if h0 > cur + _EPS_M:
            pieces.append((cur, min(h0, hi)))
        cur = max(cur, h1)
        if cur >= hi:
            break
    if hi > cur + _EPS_M:
        pieces.append((cur, hi))
    return [(a, b) for a, b in pieces if b - a > _EPS_M]


def _merge_intervals(pieces) -> list[tuple[float, float]]:
    """Union of closed intervals as sorted disjoint intervals (touching ones joined)."""
    out: list[list[float]] = []
    for a, b in sorted(pieces):
        if out and a <= out[-1][1] + _EPS_M:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _rect_edges(rect):
    """The four edges of x0, y0, x1, y1 as (axis, line coordinate, lo, hi, outward side): axis "h" is a
    horizontal edge on y = line, "v" a vertical one on x = line; side is -1 / +1 (outside below / above)."""
    x0, y0, x1, y1 = (float(v) for v in rect)
    return [("h", y0, x0, x1, -1), ("h", y1, x0, x1, 1), ("v", x0, y0, y1, -1), ("v", x1, y0, y1, 1)]


def _walls_of(corridors: np.ndarray, rooms: np.ndarray, doors: np.ndarray) -> np.ndarray:
    """Wall segments (n, 2, 2) around the walkable rectangles: every rectangle edge, except where a
    corridor edge opens into another corridor and except the door gaps; collinear pieces merged."""
    lines: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for is_corridor, rects in ((True, corridors), (False, rooms)):
        for idx, rect in enumerate(rects):
            for axis, c, lo, hi, side in _rect_edges(rect):
                holes = []
                for jdx, g in enumerate(corridors if is_corridor else ()):
                    across, along = ((1, 3), (0, 2)) if axis == "h" else ((0, 2), (1, 3))
                    g_lo, g_hi = g[across[0]], g[across[1]]
                    a_lo, a_hi = max(lo, g[along[0]]), min(hi, g[along[1]])
                    if side > 0:
                        beyond = g_lo - _EPS_M <= c < g_hi - _EPS_M
                    else:
                        beyond = g_lo + _EPS_M < c <= g_hi + _EPS_M
                    if jdx != idx and beyond and a_hi > a_lo + _EPS_M:
                        holes.append((a_lo, a_hi))
                lines.setdefault((axis, round(c, 9)), []).extend(_subtract_intervals(lo, hi, holes))
    for d in doors:
        horizontal = abs(d[0, 1] - d[1, 1]) < _EPS_M
        key = ("h", round(float(d[0, 1]), 9)) if horizontal else ("v", round(float(d[0, 0]), 9))
        a, b = sorted((d[0, 0], d[1, 0]) if horizontal else (d[0, 1], d[1, 1]))
        merged = _merge_intervals(lines.get(key, []))
        lines[key] = [p for lo, hi in merged for p in _subtract_intervals(lo, hi, [(a, b)])]
    walls = []
    for (axis, c), pieces in sorted(lines.items()):
        for lo, hi in _merge_intervals(pieces):
            walls.append(((lo, c), (hi, c)) if axis == "h" else ((c, lo), (c, hi)))
    return np.array(walls, np.float64)


def _split_widths(length_m: float, mean_m: float, jitter: float, min_m: float, rng) -> np.ndarray:
    """Room widths filling length_m: about mean_m each, drawn in mean * [1 - jitter, 1 + jitter] and
    scaled to fill the row, none narrower than min_m (shrinking the jitter until that holds)."""
    n = max(1, int(round(length_m / mean_m)))
    raw = rng.uniform(1.0 - jitter, 1.0 + jitter, n)
    for shrink in np.linspace(1.0, 0.0, 11):
        w = 1.0 + shrink * (raw - 1.0)
        w = w * (length_m / w.sum())
        if w.min() >= min_m - 1e-9:
            return w
    return np.full(n, length_m / n)


@dataclass
class _FloorBuilder:
    """Rooms with one door each, collected row by row (room sizes from ``room_rng``, doors from
    ``door_rng``); door centres stay 1 m from the room's side walls and inside [door_lo, door_hi]."""

    lay: OfficeLayout
    room_rng: np.random.Generator
    door_rng: np.random.Generator
    rooms: list = field(default_factory=list)
    doors: list = field(default_factory=list)
    inward: list = field(default_factory=list)

    def row(self, x0, x1, y0, y1, door_y, into, door_lo=-math.inf, door_hi=math.inf):
        lay = self.lay
        widths = _split_widths(x1 - x0, lay.room_width_m, lay.room_width_jitter, lay._min_room_width_m,
                               self.room_rng)  # fmt: skip
        xs = x0 + np.concatenate([[0.0], np.cumsum(widths)])
        xs[-1] = x1
        half = 0.5 * lay.door_width_m
        for a, b in zip(xs[:-1], xs[1:], strict=True):
            lo, hi = max(a + 1.0, door_lo), min(b - 1.0, door_hi)
            cx = float(self.door_rng.uniform(lo, hi)) if hi > lo else 0.5 * (a + b)
            self.rooms.append((a, y0, b, y1))
            self.doors.append(((cx - half, door_y), (cx + half, door_y)))
            self.inward.append((0.0, into))


def _insert_on_loop(loop: list, p) -> None:
    """Insert the point p into the closed axis-aligned polyline ``loop`` on the side that holds it."""
    for k in range(len(loop)):
        a, b = loop[k], loop[(k + 1) % len(loop)]
        if min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1]):
            loop.insert(k + 1, p)
            return
    raise ValueError(f"junction {p} is not on the corridor loop")


def office_floor(layout: OfficeLayout | None = None) -> FloorPlan:
    """Build the office of :class:`OfficeLayout` (deterministic given the layout and its seeds)."""
    lay = layout or OfficeLayout()
    fb = _FloorBuilder(lay, np.random.default_rng(lay.room_seed), np.random.default_rng(lay.door_seed))
    L, W, cw, d = lay.length_m, lay.width_m, lay.corridor_width_m, lay.outer_room_depth_m
    y_s_out, y_s_in, y_n_in, y_n_out = d, d + cw, W - d - cw, W - d
    half_door = 0.5 * lay.door_width_m
    x_end = L + lay.wing_length_m  # east end of the wing (L when there is none)
    step = lay.north_step_m
    x_step = lay.north_step_frac * L if step > 0 else L + cw  # where the north corridor steps south
    xs_lo, xs_hi = x_step - 0.5 * cw, x_step + 0.5 * cw
    x_cross = None if lay.cross_corridor_frac is None else lay.cross_corridor_frac * L

    # outer rows (the north one deeper east of the step), then the central block in segments: split by
    # the cross corridor and the step, then into pieces of at most ~20 m, each with its own depth split
    # between its south-facing and north-facing rooms
    fb.row(0.0, L, 0.0, y_s_out, y_s_out, -1.0, 0.5 * cw + half_door, L - 0.5 * cw - half_door)
    fb.row(0.0, min(L, xs_hi), y_n_out, W, y_n_out, 1.0, 0.5 * cw + half_door, L - 0.5 * cw - half_door)
    if step > 0:
        fb.row(xs_hi, L, y_n_out - step, W, y_n_out - step, 1.0, -math.inf, L - 0.5 * cw - half_door)
    cuts = [cw, L - cw]
    if x_cross is not None:
        cuts[1:1] = [x_cross - 0.5 * cw, x_cross + 0.5 * cw]
    parts = [(cuts[k], cuts[k + 1]) for k in range(0, len(cuts), 2)]
    if step > 0:
        k = next(k for k, (p0, p1) in enumerate(parts) if p0 < xs_lo < p1)
        parts[k : k + 1] = [(parts[k][0], xs_lo), (xs_lo, parts[k][1])]
    for p0, p1 in parts:
        top = y_n_in - step if p0 >= xs_lo - _EPS_M else y_n_in
        depth = top - y_s_in
        jitter = min(lay.block_split_jitter, 0.5 - 3.0 / depth)
        n_seg = max(1, int(math.ceil((p1 - p0) / 20.0 - 1e-9)))
        bounds = np.linspace(p0, p1, n_seg + 1)
        for s0, s1 in zip(bounds[:-1], bounds[1:], strict=True):
            y_split = y_s_in + (0.5 + jitter * fb.room_rng.uniform(-1.0, 1.0)) * depth
            fb.row(s0, s1, y_s_in, y_split, y_s_in, 1.0)
            fb.row(s0, s1, y_split, top, top, -1.0)
    ys, yn, xw, xe = y_s_out + 0.5 * cw, y_n_in + 0.5 * cw, 0.5 * cw, L - 0.5 * cw
    yn_east = yn - step
    y_wing = ys + lay.wing_position_frac * (yn_east - ys)  # the wing's centreline
    w_lo, w_hi = y_wing - 0.5 * cw, y_wing + 0.5 * cw
    if lay.wing_length_m > 0:
        fb.row(L, x_end, w_hi, w_hi + d, w_hi, 1.0)
        fb.row(L, x_end, w_lo - d, w_lo, w_lo, -1.0)

    corridors = [
        (0.0, y_s_out, L, y_s_in),
        (0.0, y_n_in, min(L, xs_hi), y_n_out),
        (0.0, y_s_out, cw, y_n_out),
        (L - cw, y_s_out, L, y_n_out - step),
    ]
    kinds_c = ["loop"] * 4
    loop = [(xw, ys), (xe, ys), (xe, yn_east), (xw, yn)]  # centreline corners, counter-clockwise
    if step > 0:
        corridors += [(xs_lo, y_n_in - step, L, y_n_out - step), (xs_lo, y_n_in - step, xs_hi, y_n_out)]
        kinds_c += ["loop", "loop"]
        loop[3:3] = [(x_step, yn_east), (x_step, yn)]
    corners = list(loop)
    if x_cross is not None:
        east = x_cross > x_step
        corridors.append((x_cross - 0.5 * cw, y_s_in, x_cross + 0.5 * cw, y_n_in - step * east))
        kinds_c.append("cross")
        cross_ends = [(x_cross, ys), (x_cross, yn_east if east else yn)]
        for p in cross_ends:
            _insert_on_loop(loop, p)
    if lay.wing_length_m > 0:
        corridors.append((L, w_lo, x_end, w_hi))
        kinds_c.append("wing")
        _insert_on_loop(loop, (xe, y_wing))
    nodes = list(loop)
    edges = [(k, (k + 1) % len(loop)) for k in range(len(loop))]
    kinds = ["loop"] * len(loop)
    if x_cross is not None:
        edges.append((nodes.index(cross_ends[0]), nodes.index(cross_ends[1])))
        kinds.append("cross")
    if lay.wing_length_m > 0:
        nodes.append((x_end - 0.5 * cw, y_wing))  # the wing's dead end
        edges.append((nodes.index((xe, y_wing)), len(nodes) - 1))
        kinds.append("wing")

    corridors_a = np.array(corridors, np.float64)
    rooms_a = np.array(fb.rooms, np.float64)
    doors_a = np.array(fb.doors, np.float64)
    return FloorPlan(
        walls=_walls_of(corridors_a, rooms_a, doors_a),
        corridors=corridors_a,
        rooms=rooms_a,
        doors=doors_a,
        door_inward=np.array(fb.inward, np.float64),
        loop_corners_m=np.array(corners, np.float64),
        layout=lay,
        graph_nodes_m=np.array(nodes, np.float64),
        graph_edges=np.array(edges, np.int64),
        graph_edge_kinds=tuple(kinds),
        corridor_kinds=tuple(kinds_c),
    )
