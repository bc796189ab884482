"""Synthetic office floor and walkers, like the paper's Figure 5 data sets, with a foot-mounted INS model.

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
as a wrong placement costs, so the asymmetric part must carry much of the walking (with the cross
corridor and wing alone the +180 deg placement still came within 10 % of the truth for some walkers).

A walker follows a random route on the corridor centreline graph (:attr:`FloorPlan.graph_edges`):
at each junction it picks a next corridor (taking the cross corridor or the wing with a set
probability, and heading for any corridor it has not walked for a while by the shortest way), enters
rooms through their doors on the way, and sometimes turns round. The waypoints are centreline points
with small lateral offsets, door and room-interior points, so the path never crosses a wall; it is
walked in strides of 1.2-1.5 m.

Frames. The *building frame* is the floor plan's. Each walker's INS reports steps in its own *walk
frame*: origin at the start position, x axis along the INS's heading zero, which points at the
walker's start heading ``start_pose[2]`` (drawn uniformly: the INS heading reference is arbitrary).
So truth (building) = start pose applied to the noise-free walk, and FootSLAM sees neither the start
position nor the rotation. The reported walk adds the errors of :class:`InsErrorModel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.engine.walk import Walk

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

    def contains(self, x_m, y_m) -> np.ndarray:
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


# -- routes on the corridor graph -----------------------------------------------------------------------


class _Graph:
    """The corridor centreline graph: node positions, edges, per-node incident edges, all-pairs
    shortest distances (Floyd-Warshall), and the doors along each edge with their distance from the
    edge's first node."""

    def __init__(self, plan: FloorPlan):
        self.nodes = plan.graph_nodes_m
        self.edges = plan.graph_edges
        self.kinds = plan.graph_edge_kinds
        a, b = self.nodes[self.edges[:, 0]], self.nodes[self.edges[:, 1]]
        self.length = np.hypot(*(b - a).T)
        n = len(self.nodes)
        self.incident = [[e for e in range(len(self.edges)) if n_ in self.edges[e]] for n_ in range(n)]
        dist = np.full((n, n), np.inf)
        np.fill_diagonal(dist, 0.0)
        dist[self.edges[:, 0], self.edges[:, 1]] = dist[self.edges[:, 1], self.edges[:, 0]] = self.length
        for k in range(n):
            dist = np.minimum(dist, dist[:, k : k + 1] + dist[k : k + 1, :])
        self.dist = dist
        # each door on the edge whose centreline passes closest to it (within the edge's extent)
        centres = plan.doors.mean(axis=1)
        u = (b - a) / self.length[:, None]
        t = np.einsum("dek,ek->de", centres[:, None, :] - a[None], u)
        foot = a[None] + np.clip(t, 0.0, self.length)[..., None] * u[None]
        gap = np.hypot(*(centres[:, None, :] - foot).transpose(2, 0, 1))
        door_edge = np.argmin(gap, axis=1)
        self.doors_on = [[] for _ in self.edges]
        for door, e in enumerate(door_edge):
            self.doors_on[e].append((float(np.clip(t[door, e], 0.0, self.length[e])), door))

    def other(self, e: int, node: int) -> int:
        return int(self.edges[e, 1] if self.edges[e, 0] == node else self.edges[e, 0])

    def point(self, e: int, from_node: int, t_m: float, offset_m: float = 0.0) -> tuple[float, float]:
        """Point t_m along edge e from ``from_node``, shifted offset_m to the left of travel."""
        a, b = self.nodes[from_node], self.nodes[self.other(e, from_node)]
        u = (b - a) / self.length[e]
        return float(a[0] + u[0] * t_m - offset_m * u[1]), float(a[1] + u[1] * t_m + offset_m * u[0])

    def loop_cycle(self) -> list[tuple[int, int]]:
        """The main loop as (edge, from node) counter-clockwise from the south-west corner."""
        out, node, prev = [], 0, -1
        while True:
            ways = [e for e in self.incident[node] if self.kinds[e] == "loop" and e != prev]
            if prev < 0:  # leave the south-west corner eastwards
                ways = [e for e in ways if self.nodes[self.other(e, node), 1] == self.nodes[node, 1]]
            e = ways[0]
            out.append((e, node))
            node, prev = self.other(e, node), e
            if node == 0:
                return out


@dataclass
class _RouteBuilder:
    """Appends corridor travel and room visits to a waypoint polyline, drawing choices from ``rng``.

    The walker follows corridor centrelines (lateral offsets up to ``corridor_offset_max_m`` every
    3-6 m) from junction to junction. At a junction it picks the next corridor, never straight back
    unless at a dead end: the cross corridor or the wing with probability ``p_feature`` where offered,
    otherwise evenly. A corridor not walked for ``overdue_m`` (its kind's) of route is headed for by the
    shortest way, so every walker uses the cross corridor and the wing within every ~300 steps and keeps
    lapping the whole loop (revisits for FootSLAM). Along each corridor it enters each door's room with
    probability ``p_room`` (``p_room_wing`` in the wing) and, unless hurrying to an overdue corridor,
    turns round part way with probability ``p_turn``.
    """

    plan: FloorPlan
    rng: np.random.Generator
    node: int  # the node the current edge is walked towards
    edge: int
    t_m: float  # distance already walked along the current edge from its other node
    points: list = field(default_factory=list)
    last_room: int = -1
    length_m: float = 0.0
    graph: _Graph = field(default=None)
    last_walked_m: np.ndarray = field(default=None)
    _calm_next: bool = False  # the centreline stretch after a door goes on along the next edge
    _last_offset: tuple | None = None  # (waypoint index, its centreline point) of the last offset

    p_feature = {"cross": 0.45, "wing": 0.4}
    p_room = 0.015
    p_room_wing = 0.06
    p_turn = 0.15
    overdue_m = {"cross": 100.0, "wing": 100.0, "loop": 200.0}
    corridor_offset_max_m = 0.35
    node_spacing_m = (3.0, 6.0)
    clear_m = 1.5  # no lateral offsets this close to junctions, doors and turning points (>= a stride)
    room_margin_m = 0.6
    door_side_margin_m = 1.0  # room-interior points this far from the door's wall (strides of 1.5 m)

    def __post_init__(self):
        self.graph = self.graph or _Graph(self.plan)
        self.last_walked_m = np.zeros(len(self.graph.edges))
        self.points.append(self.graph.point(self.edge, self._from, self.t_m))

    @property
    def _from(self) -> int:
        return self.graph.other(self.edge, self.node)

    def _add(self, p):
        q = self.points[-1]
        self.length_m += math.hypot(p[0] - q[0], p[1] - q[1])
        self.points.append((float(p[0]), float(p[1])))

    def _along(self, t0: float, t1: float, calm_start: bool = False, calm_end: bool = False):
        """Walk the current edge from t0 to t1 (either way), with lateral offsets (at most
        ``corridor_offset_max_m`` and 17.5 % of the width) at least ``clear_m`` from either end. Next
        to a door (calm end) the walk keeps to the centreline for ``clear_m``, continuing onto the next
        edge if this one ends sooner: strides that cut the corner there then pass through the door
        (:func:`_door_corner_cut_m`)."""
        g, e, a = self.graph, self.edge, self._from
        sign = 1.0 if t1 >= t0 else -1.0
        span = abs(t1 - t0)
        limit = min(self.corridor_offset_max_m, 0.175 * self.plan.layout.corridor_width_m)
        calm_start = calm_start or self._calm_next
        t = self.clear_m
        if calm_start and t < span:
            self._add(g.point(e, a, t0 + sign * t))
            t += self.rng.uniform(*self.node_spacing_m)
        while t < span - self.clear_m:
            self._add(g.point(e, a, t0 + sign * t, self.rng.uniform(-limit, limit)))
            self._last_offset = (len(self.points) - 1, g.point(e, a, t0 + sign * t))
            t += self.rng.uniform(*self.node_spacing_m)
        if calm_end and span > self.clear_m:
            self._add(g.point(e, a, t1 - sign * self.clear_m))
        if t1 != t0:
            self._add(g.point(e, a, t1))
        self._calm_next = calm_start and span <= self.clear_m

    def _calm_before_door(self):
        """At a door: if the way out of the last offset waypoint came within ``clear_m`` of it (a door
        just past a junction), put that waypoint back on the centreline."""
        if self._last_offset is None:
            return
        idx, centre = self._last_offset
        tail = np.asarray(self.points[idx + 1 :])
        if len(tail) < 2 or np.hypot(*np.diff(tail, axis=0).T).sum() < self.clear_m:
            self.points[idx] = centre
        self._last_offset = None

    def _visit(self, room: int, back_to):
        """Enter the room straight through its door, wander 2-4 interior points, leave the same way."""
        self._calm_before_door()
        centre = self.plan.doors[room].mean(axis=0)
        into = self.plan.door_inward[room]
        x0, y0, x1, y1 = self.plan.rooms[room]
        inside = centre + into * min(1.5, 0.5 * min(x1 - x0, y1 - y0))
        self._add(centre)
        self._add(inside)
        # interior points keep door_side_margin_m from the door's wall: a stride from one of them can
        # then only leave the room through the door (strides cut the corners of the polyline)
        m, md = self.room_margin_m, self.door_side_margin_m
        lo = np.array([x0, y0]) + np.where(into > 0.5, md, m)
        hi = np.array([x1, y1]) - np.where(into < -0.5, md, m)
        for _ in range(int(self.rng.integers(2, 5))):
            self._add((self.rng.uniform(lo[0], hi[0]), self.rng.uniform(lo[1], hi[1])))
        self._add(inside)
        self._add(centre)
        self._add(back_to)
        self.last_room = room

    def _overdue(self) -> int | None:
        """The edge most overdue (unwalked for longest relative to its kind's ``overdue_m``), if any."""
        limit = np.array([self.overdue_m[k] for k in self.graph.kinds])
        late = (self.length_m - self.last_walked_m) / limit
        return int(np.argmax(late)) if late.max() > 1.0 else None

    def _walk_edge(self):
        """Finish the current edge towards self.node: room visits on the way, perhaps a turn round."""
        g, e = self.graph, self.edge
        end = float(g.length[e])
        hurry = self._overdue() is not None
        turn_at = None
        turnable = g.kinds[e] == "loop" and end - self.t_m > 4 * self.clear_m
        if not hurry and turnable and self.rng.random() < self.p_turn:
            turn_at = float(self.rng.uniform(self.t_m + 2 * self.clear_m, end - self.clear_m))
        stop = end if turn_at is None else turn_at
        p = self.p_room_wing if g.kinds[e] == "wing" else self.p_room
        visits = [(t, d) for t, d in self._doors_ahead() if self.t_m < t < stop and self.rng.random() < p]
        t, at_door = self.t_m, False
        for t_door, room in sorted(visits):
            if room == self.last_room:
                continue
            self._along(t, t_door, calm_start=at_door, calm_end=True)
            self._visit(room, g.point(e, self._from, t_door))
            t, at_door = t_door, True
        self._along(t, stop, calm_start=at_door)
        if turn_at is not None:  # back to where the edge was entered; the next edge is chosen there
            self._along(turn_at, 0.0)
            self.node = self._from
        self.last_walked_m[e] = self.length_m
        self.t_m = 0.0

    def _doors_ahead(self) -> list[tuple[float, int]]:
        """Doors on the current edge as (distance from its start in the walking direction, room)."""
        g, e = self.graph, self.edge
        if g.edges[e, 0] == self._from:
            return g.doors_on[e]
        return [(float(g.length[e]) - t, d) for t, d in g.doors_on[e]]

    def _next_edge(self) -> int:
        g, here = self.graph, self.node
        options = [e for e in g.incident[here] if e != self.edge] or [self.edge]
        late = self._overdue()
        if late is not None:  # the shortest way onto the overdue edge
            cost = [
                0.0 if e == late else g.length[e] + g.dist[g.other(e, here), g.edges[late]].min()
                for e in options
            ]
            return options[int(np.argmin(cost))]
        w = np.array([self.p_feature.get(g.kinds[e], 0.0) for e in options])
        plain = w == 0.0
        if plain.any():
            w[plain] = max(1.0 - w.sum(), 0.0) / plain.sum()
        return options[int(self.rng.choice(len(options), p=w / w.sum()))]

    def extend(self, min_length_m: float):
        """Walk edges until the route is at least min_length_m long."""
        while self.length_m < min_length_m:
            self._walk_edge()
            e = self._next_edge()
            self.node, self.edge = self.graph.other(e, self.node), e


def _start_route(
    plan: FloorPlan, graph: _Graph, rng, s_m: float, forward: bool, stride_max_m: float = 1.5
) -> _RouteBuilder:
    """A route starting s_m along the main loop (counter-clockwise from its south-west corner); its
    margins at doors and junctions grow with strides longer than 1.5 m."""
    cycle = graph.loop_cycle()
    for e, a in cycle:
        if s_m <= graph.length[e] or (e, a) == cycle[-1]:
            break
        s_m -= graph.length[e]
    t = float(min(s_m, graph.length[e]))
    b = graph.other(e, a)
    if forward:
        route = _RouteBuilder(plan, rng, node=b, edge=e, t_m=t, graph=graph)
    else:
        route = _RouteBuilder(plan, rng, node=a, edge=e, t_m=float(graph.length[e]) - t, graph=graph)
    route.clear_m = max(route.clear_m, stride_max_m)
    route.door_side_margin_m = max(route.door_side_margin_m, 0.7 * stride_max_m)
    return route


def _walk_polyline(points: np.ndarray, strides_m: np.ndarray) -> np.ndarray:
    """Positions (k+1, 2) of strides along a polyline: each next position is the first point further
    along the polyline at straight-line distance strides_m[i] from the current one (k <= len(strides))."""
    out = [points[0]]
    px, py = float(points[0, 0]), float(points[0, 1])
    seg, t, n_seg = 0, 0.0, len(points) - 1
    pts = points.tolist()
    for stride in strides_m.tolist():
        while seg < n_seg:
            ax, ay = pts[seg]
            bx, by = pts[seg + 1]
            dx, dy = bx - ax, by - ay
            a = dx * dx + dy * dy
            if a > 0.0:
                fx, fy = ax - px, ay - py
                b = 2.0 * (fx * dx + fy * dy)
                c = fx * fx + fy * fy - stride * stride
                disc = b * b - 4.0 * a * c
                if disc >= 0.0:
                    u = (-b + math.sqrt(disc)) / (2.0 * a)
                    if t <= u <= 1.0:
                        px, py, t = ax + u * dx, ay + u * dy, u
                        out.append((px, py))
                        break
            seg, t = seg + 1, 0.0
        else:
            break
    return np.array(out, np.float64)


# -- INS errors and results -----------------------------------------------------------------------------


@dataclass(frozen=True)
class InsErrorModel:
    """Errors of the step odometry that a ZUPT-aided foot-mounted INS reports.

    Measured step i = (1 + scale error) * R(heading error_i) @ true step i + white noise, with
    heading error_i = sum of i random-walk increments N(0, heading_rw_sigma_rad) + drift rate * t_i
    and the scale error N(0, scale_sigma) drawn once per walker. The defaults (0.3 deg per step,
    2 deg/min, 2 %, 2 cm) make 1,400 steps of dead reckoning drift by several metres on average
    (mean error 8.0 m over 600 walkers, 5-95 % range 5.0-11.4 m). Over the first 15-22 strides the
    heading error changes about as our ZUPT-INS's does against Vicon on the PyShoe trials: rms 1.36
    deg against 1.43 deg measured (bench/ins_heading_error.py).
    """

    heading_rw_sigma_rad: float = math.radians(0.3)
    heading_drift_rad_per_s: float = math.radians(2.0) / 60.0
    scale_sigma: float = 0.02
    step_noise_sigma_m: float = 0.02

    @classmethod
    def perfect(cls) -> InsErrorModel:
        """No errors at all: the reported walk is the true one in the walk frame."""
        return cls(0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground-truth poses (n+1, 3): x_m, y_m, heading_rad, including the start, and their times t_s.

    heading_rad of pose 0 is the walker's start heading (the walk frame's x axis); of pose i >= 1 the
    direction of step i.
    """

    poses: np.ndarray
    t_s: np.ndarray

    def positions_m(self) -> np.ndarray:
        return self.poses[:, :2]

    def in_frame(self, pose) -> Truth:
        """These poses in the frame whose origin and x axis are ``pose`` (x_m, y_m, heading_rad)."""
        x0, y0, h0 = (float(v) for v in pose)
        c, s = math.cos(h0), math.sin(h0)
        dx, dy = self.poses[:, 0] - x0, self.poses[:, 1] - y0
        heading = _wrap_rad(self.poses[:, 2] - h0)
        return Truth(np.column_stack([c * dx + s * dy, -s * dx + c * dy, heading]), self.t_s)


@dataclass(frozen=True, eq=False)
class SimulatedWalker:
    """One walker: ``truth`` (building frame), the reported ``walk`` (walk frame, with INS errors),
    ``start_pose`` (x_m, y_m, heading_rad of the walk frame in the building frame) and the drawn errors:
    ``heading_error_rad`` per step and ``scale_factor``."""

    truth: Truth
    walk: Walk
    start_pose: tuple[float, float, float]
    heading_error_rad: np.ndarray
    scale_factor: float

    def truth_in_walk_frame(self) -> Truth:
        return self.truth.in_frame(self.start_pose)

    def dead_reckoning_errors_m(self) -> np.ndarray:
        """Distance (n+1,) between the reported walk's dead-reckoned positions and the truth, walk frame."""
        d = self.walk.positions_m() - self.truth_in_walk_frame().positions_m()
        return np.hypot(d[:, 0], d[:, 1])


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """The floor plan and the walkers of one simulation."""

    floor_plan: FloorPlan
    walkers: tuple[SimulatedWalker, ...]

    @property
    def truth(self) -> Truth:
        """Truth of the first walker (convenience for single-walker runs)."""
        return self.walkers[0].truth

    @property
    def walk(self) -> Walk:
        return self.walkers[0].walk

    @property
    def start_pose(self) -> tuple[float, float, float]:
        return self.walkers[0].start_pose


def _wrap_rad(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _apply_ins(steps_w: np.ndarray, t_s: np.ndarray, ins: InsErrorModel, rng: np.random.Generator):
    """Measured steps (n, 2) from true walk-frame steps, the heading errors (n,) and the scale factor."""
    n = steps_w.shape[0]
    heading_err = (
        np.cumsum(rng.normal(0.0, 1.0, n) * ins.heading_rw_sigma_rad) + ins.heading_drift_rad_per_s * t_s
    )
    scale = 1.0 + ins.scale_sigma * float(rng.normal())
    c, s = np.cos(heading_err), np.sin(heading_err)
    meas = np.column_stack([c * steps_w[:, 0] - s * steps_w[:, 1], s * steps_w[:, 0] + c * steps_w[:, 1]])
    meas = scale * meas + rng.normal(0.0, 1.0, (n, 2)) * ins.step_noise_sigma_m
    return meas, heading_err, scale


def _door_corner_cut_m(half_corridor_m: float, stride_m: float) -> float:
    """How far from a door's centre a stride can cross the door's wall line when it cuts the corner
    between the door and the corridor centreline (from a point u deep, perpendicular to the wall,
    to the centreline half_corridor_m from it): max over u of sqrt(stride^2 - u^2) (u - h) / u."""
    if stride_m <= half_corridor_m:
        return 0.0
    u = np.linspace(half_corridor_m, stride_m, 1025)
    return float(np.max(np.sqrt(np.maximum(stride_m**2 - u**2, 0.0)) * (u - half_corridor_m) / u))


def _stride_fits(layout: OfficeLayout, stride_m: float) -> bool:
    """Whether strides up to stride_m keep to the corridors and doors: corner cuts at doors stay 5 cm
    inside the door, and at 90 deg turns 10 cm clear of the inner wall corner (h sqrt 2 - stride / 2)."""
    h = 0.5 * layout.corridor_width_m
    door_ok = _door_corner_cut_m(h, stride_m) <= 0.5 * layout.door_width_m - 0.05
    return door_ok and h * math.sqrt(2.0) - 0.5 * stride_m >= 0.1


def simulate_office(
    n_steps: int,
    seed: int | np.random.Generator,
    n_walkers: int = 1,
    ins: InsErrorModel | None = None,
    layout: OfficeLayout | None = None,
    stride_min_m: float = 1.2,
    stride_max_m: float = 1.5,
    speed_m_per_s: float = 1.35,
) -> SimulationResult:
    """Simulate ``n_walkers`` walkers of ``n_steps`` strides each in the office of ``layout``.

    Walkers start at centreline points spread around the corridor loop, walking either way, with
    start headings (walk-frame orientations) drawn uniformly; routes as in the module docstring.
    Strides are uniform in [stride_min_m, stride_max_m] (straight-line length), step times follow at
    ``speed_m_per_s`` (about 1 s per step). All randomness comes from ``seed`` (an int or a
    Generator); the floor is fixed by the layout. 1,400 steps take about 23 min like the paper's D6
    (25.7 min) but cover about 1.9 km (D6: 978 m, so with pauses); the mean dead-reckoning error is
    then about 5-11 m.
    """
    if n_steps < 1 or n_walkers < 1:
        raise ValueError("n_steps and n_walkers must be at least 1")
    if not 0.0 < stride_min_m <= stride_max_m <= 3.0:
        raise ValueError("strides must satisfy 0 < stride_min_m <= stride_max_m <= 3 m")
    ins = ins or InsErrorModel()
    plan = office_floor(layout)
    if not _stride_fits(plan.layout, stride_max_m):
        lo, hi = 0.0, stride_max_m
        for _ in range(40):
            lo, hi = ((lo + hi) / 2, hi) if _stride_fits(plan.layout, (lo + hi) / 2) else (lo, (lo + hi) / 2)
        raise ValueError(
            f"stride_max_m {stride_max_m} m is too long for this layout's corridors and doors (strides "
            f"would cut through walls); at most {math.floor(lo * 100) / 100:.2f} m"
        )
    graph = _Graph(plan)
    loop_length_m = float(sum(graph.length[e] for e, _ in graph.loop_cycle()))
    root = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    walkers = []
    for i, rng in enumerate(root.spawn(n_walkers)):
        start_s = (i + rng.uniform(0.1, 0.9)) / n_walkers * loop_length_m
        route = _start_route(plan, graph, rng, start_s, rng.random() < 0.5, stride_max_m)
        strides = rng.uniform(stride_min_m, stride_max_m, n_steps)
        need = float(strides.sum()) * 1.2 + 20.0
        while True:
            route.extend(need)
            xy = _walk_polyline(np.array(route.points), strides)
            if len(xy) == n_steps + 1:
                break
            need *= 1.5
        steps_b = np.diff(xy, axis=0)
        if plan.crosses_wall(xy[:-1], xy[1:]).any():  # the waypoint graph is built so that this cannot happen
            raise RuntimeError("simulated path crosses a wall")
        h0 = float(rng.uniform(-math.pi, math.pi))
        t_s = np.concatenate([[0.0], np.cumsum(strides / speed_m_per_s)])
        headings = np.concatenate([[h0], np.arctan2(steps_b[:, 1], steps_b[:, 0])])
        truth = Truth(np.column_stack([xy, headings]), t_s)
        c, s = math.cos(h0), math.sin(h0)
        steps_w = np.column_stack(
            [c * steps_b[:, 0] + s * steps_b[:, 1], -s * steps_b[:, 0] + c * steps_b[:, 1]]
        )
        meas, heading_err, scale = _apply_ins(steps_w, t_s[1:], ins, rng)
        walk = Walk(meas[:, 0], meas[:, 1], t_s=t_s[1:])
        start = (float(xy[0, 0]), float(xy[0, 1]), h0)
        walkers.append(SimulatedWalker(truth, walk, start, heading_err, scale))
    return SimulationResult(plan, tuple(walkers))
