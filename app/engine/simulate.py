"""Synthetic office floor and walkers, like the paper's Figure 5 data sets, with a foot-mounted INS model.

The floor (:func:`office_floor`) is a rectangular corridor loop around a central block, with rooms on
both sides of the corridor (outside the loop and inside the block), each with one door. A walker
follows a random route of corridor laps and room visits on a waypoint graph (corridor centreline,
door and room-interior points), so the path never crosses a wall, in strides of 1.2-1.5 m.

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
    """Sizes of the synthetic office (metres); the door positions are drawn from ``door_seed``.

    Defaults: outer size 60 m x 25 m, a 2 m corridor loop, outer rooms 5 m deep and about 4 m wide,
    the central block split into two rows of rooms back to back, 1 m doors.
    """

    length_m: float = 60.0
    width_m: float = 25.0
    corridor_width_m: float = 2.0
    room_width_m: float = 4.0
    outer_room_depth_m: float = 5.0
    door_width_m: float = 1.0
    door_seed: int = 0

    def __post_init__(self):
        block_depth_m = self.width_m - 2 * (self.outer_room_depth_m + self.corridor_width_m)
        if min(self.length_m, self.width_m, self.corridor_width_m, self.room_width_m) <= 0:
            raise ValueError("office sizes must be positive")
        if self.outer_room_depth_m < 3.0 or block_depth_m < 6.0:
            raise ValueError(
                "rooms must be at least 3 m deep (width_m too small for the corridors and rooms)"
            )
        if self.corridor_width_m < 1.5:
            raise ValueError("corridor_width_m must be at least 1.5 m")
        if not 0.6 <= self.door_width_m <= min(self.room_width_m - 2.0, 2 * self.corridor_width_m):
            raise ValueError("door_width_m must be between 0.6 m and room_width_m - 2 m")
        if self.length_m - 2 * self.corridor_width_m < 2 * self.room_width_m:
            raise ValueError("length_m too small for the corridor loop and rooms")


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """Walls as segments ``walls`` (n, 2, 2) and the walkable rectangles, all in the building frame.

    ``corridors`` (4, 4) and ``rooms`` (m, 4) are rectangles ``x0_m, y0_m, x1_m, y1_m``; room i has
    the door segment ``doors[i]`` (2, 2) in its corridor-side wall, and ``door_inward[i]`` is the unit
    vector from the door into the room. ``loop_corners_m`` (4, 2) is the corridor centreline,
    counter-clockwise from its south-west corner.
    """

    walls: np.ndarray
    corridors: np.ndarray
    rooms: np.ndarray
    doors: np.ndarray
    door_inward: np.ndarray
    loop_corners_m: np.ndarray
    layout: OfficeLayout = field(default_factory=OfficeLayout)

    @property
    def regions(self) -> np.ndarray:
        """All walkable rectangles (corridors then rooms), (k, 4)."""
        return np.concatenate([self.corridors, self.rooms])

    def contains(self, x_m, y_m) -> np.ndarray:
        """Whether each point lies in a corridor or room (closed rectangles); vectorised."""
        x = np.asarray(x_m, np.float64)[..., None]
        y = np.asarray(y_m, np.float64)[..., None]
        g = self.regions
        inside = (
            (x >= g[:, 0] - _EPS_M)
            & (x <= g[:, 2] + _EPS_M)
            & (y >= g[:, 1] - _EPS_M)
            & (y <= g[:, 3] + _EPS_M)
        )
        return inside.any(axis=-1)

    def region_index(self, x_m, y_m) -> np.ndarray:
        """Index into :attr:`regions` of the first rectangle holding each point, -1 outside."""
        x = np.asarray(x_m, np.float64)[..., None]
        y = np.asarray(y_m, np.float64)[..., None]
        g = self.regions
        inside = (
            (x >= g[:, 0] - _EPS_M)
            & (x <= g[:, 2] + _EPS_M)
            & (y >= g[:, 1] - _EPS_M)
            & (y <= g[:, 3] + _EPS_M)
        )
        return np.where(inside.any(axis=-1), inside.argmax(axis=-1), -1)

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


def _wall_with_gaps(y_m: float, lo: float, hi: float, gaps: list[tuple[float, float]]):
    """Segments of the horizontal wall line y = y_m from x = lo to hi, minus the door gaps."""
    segs, cur = [], lo
    for g0, g1 in sorted(gaps):
        if g0 > cur:
            segs.append((cur, g0))
        cur = max(cur, g1)
    if hi > cur:
        segs.append((cur, hi))
    return [((a, y_m), (b, y_m)) for a, b in segs]


def office_floor(layout: OfficeLayout | None = None) -> FloorPlan:
    """Build the office of :class:`OfficeLayout` (deterministic given the layout and its door seed)."""
    lay = layout or OfficeLayout()
    rng = np.random.default_rng(lay.door_seed)
    L, W, cw, d = lay.length_m, lay.width_m, lay.corridor_width_m, lay.outer_room_depth_m
    y_s_out, y_s_in, y_n_in, y_n_out = d, d + cw, W - d - cw, W - d
    y_mid = 0.5 * (y_s_in + y_n_in)
    half_door = 0.5 * lay.door_width_m

    rooms, doors, inward = [], [], []
    walls: list = []
    gaps: dict[str, list[tuple[float, float]]] = {"s_out": [], "s_in": [], "n_in": [], "n_out": []}

    def add_row(x0, x1, y0, y1, door_y, key, into):
        n = max(1, int(round((x1 - x0) / lay.room_width_m)))
        xs = np.linspace(x0, x1, n + 1)
        for k in range(n):
            a, b = xs[k], xs[k + 1]
            lo, hi = a + 1.0, b - 1.0  # door centre at least 1 m from the side walls
            lo, hi = max(lo, 0.5 * cw + half_door), min(hi, L - 0.5 * cw - half_door)
            cx = float(rng.uniform(lo, hi)) if hi > lo else 0.5 * (a + b)
            rooms.append((a, y0, b, y1))
            doors.append(((cx - half_door, door_y), (cx + half_door, door_y)))
            inward.append((0.0, into))
            gaps[key].append((cx - half_door, cx + half_door))
        walls.extend(((x, y0), (x, y1)) for x in xs[1:-1])  # partitions between neighbouring rooms

    add_row(0.0, L, 0.0, y_s_out, y_s_out, "s_out", -1.0)
    add_row(cw, L - cw, y_s_in, y_mid, y_s_in, "s_in", 1.0)
    add_row(cw, L - cw, y_mid, y_n_in, y_n_in, "n_in", -1.0)
    add_row(0.0, L, y_n_out, W, y_n_out, "n_out", 1.0)

    walls += [((0, 0), (L, 0)), ((L, 0), (L, W)), ((L, W), (0, W)), ((0, W), (0, 0))]  # outer boundary
    walls += [
        ((cw, y_s_in), (cw, y_n_in)),
        ((L - cw, y_s_in), (L - cw, y_n_in)),
        ((cw, y_mid), (L - cw, y_mid)),
    ]
    walls += _wall_with_gaps(y_s_out, 0.0, L, gaps["s_out"])
    walls += _wall_with_gaps(y_s_in, cw, L - cw, gaps["s_in"])
    walls += _wall_with_gaps(y_n_in, cw, L - cw, gaps["n_in"])
    walls += _wall_with_gaps(y_n_out, 0.0, L, gaps["n_out"])

    corridors = [
        (0, y_s_out, L, y_s_in),
        (0, y_n_in, L, y_n_out),
        (0, y_s_out, cw, y_n_out),
        (L - cw, y_s_out, L, y_n_out),
    ]
    ys, yn, xw, xe = y_s_out + 0.5 * cw, y_n_in + 0.5 * cw, 0.5 * cw, L - 0.5 * cw
    return FloorPlan(
        walls=np.array(walls, np.float64),
        corridors=np.array(corridors, np.float64),
        rooms=np.array(rooms, np.float64),
        doors=np.array(doors, np.float64),
        door_inward=np.array(inward, np.float64),
        loop_corners_m=np.array([(xw, ys), (xe, ys), (xe, yn), (xw, yn)], np.float64),
        layout=lay,
    )


# -- the corridor loop and routes -----------------------------------------------------------------------


class _Loop:
    """Arc-length parametrisation of the corridor centreline (counter-clockwise, s = 0 at corner 0)."""

    def __init__(self, corners: np.ndarray):
        self.corners = corners
        self.sides = np.diff(np.vstack([corners, corners[:1]]), axis=0)
        self.side_len = np.hypot(self.sides[:, 0], self.sides[:, 1])
        self.corner_s = np.concatenate([[0.0], np.cumsum(self.side_len)[:-1]])
        self.length = float(self.side_len.sum())

    def point(self, s: float, offset_m: float = 0.0) -> tuple[float, float]:
        """Point at arc length s, shifted by offset_m towards the loop's inside (left of travel)."""
        s = s % self.length
        k = min(int(np.searchsorted(self.corner_s, s, side="right") - 1), 3)
        u = self.sides[k] / self.side_len[k]
        p = self.corners[k] + u * (s - self.corner_s[k])
        return float(p[0] - offset_m * u[1]), float(p[1] + offset_m * u[0])

    def project(self, x: float, y: float) -> float:
        """Arc length of the centreline point nearest (x, y)."""
        best, best_s = math.inf, 0.0
        for k in range(4):
            u = self.sides[k] / self.side_len[k]
            t = float(np.clip(np.dot((x, y) - self.corners[k], u), 0.0, self.side_len[k]))
            p = self.corners[k] + u * t
            dist = math.hypot(p[0] - x, p[1] - y)
            if dist < best:
                best, best_s = dist, self.corner_s[k] + t
        return best_s


@dataclass
class _RouteBuilder:
    """Appends corridor travel and room visits to a waypoint polyline, drawing choices from ``rng``."""

    plan: FloorPlan
    loop: _Loop
    rng: np.random.Generator
    s: float
    direction: int
    points: list = field(default_factory=list)
    last_room: int = -1
    length_m: float = 0.0
    door_s: np.ndarray = field(default=None)

    # route mix: probability that the next leg is a room visit (else a 0.5-1.2 lap), that the walker
    # turns round after a leg, and that it heads for a room the short way instead of straight on
    p_room = 0.55
    p_turn = 0.15
    p_short_way = 0.35
    corridor_offset_max_m = 0.35
    node_spacing_m = (3.0, 6.0)
    clear_m = 1.5  # no lateral offsets this close to corners and doors
    room_margin_m = 0.6

    def __post_init__(self):
        centres = self.plan.doors.mean(axis=1)
        self.door_s = np.array([self.loop.project(x, y) for x, y in centres])
        self.points.append(self.loop.point(self.s))

    def _add(self, p):
        q = self.points[-1]
        self.length_m += math.hypot(p[0] - q[0], p[1] - q[1])
        self.points.append((float(p[0]), float(p[1])))

    def _travel(self, distance_m: float):
        """Walk distance_m along the corridor in self.direction, through the corners, with offsets."""
        L, s0, d = self.loop.length, self.s, self.direction
        anchors = [0.0]
        # corners passed, as distances from the start
        rel = ((self.loop.corner_s - s0) * d) % L
        anchors += sorted(
            r + k * L for r in rel for k in range(int(distance_m // L) + 1) if 0.0 < r + k * L < distance_m
        )
        anchors.append(distance_m)
        for a, b in zip(anchors[:-1], anchors[1:], strict=True):
            t = a + self.clear_m
            while t < b - self.clear_m:
                off = self.rng.uniform(-self.corridor_offset_max_m, self.corridor_offset_max_m)
                self._add(self.loop.point(s0 + d * t, off))
                t += self.rng.uniform(*self.node_spacing_m)
            if b > a:
                self._add(self.loop.point(s0 + d * b))
        self.s = (s0 + d * distance_m) % L

    def _visit(self, room: int):
        """Enter the room straight through its door, wander 2-4 interior points, leave the same way."""
        L = self.loop.length
        target = self.door_s[room]
        ahead = ((target - self.s) * self.direction) % L
        if self.rng.random() < self.p_short_way and ahead > 0.5 * L:
            self.direction = -self.direction
            ahead = L - ahead
        self._travel(ahead)
        centre = self.plan.doors[room].mean(axis=0)
        into = self.plan.door_inward[room]
        x0, y0, x1, y1 = self.plan.rooms[room]
        depth = min(1.5, 0.5 * min(x1 - x0, y1 - y0))
        inside = centre + into * depth
        self._add(centre)
        self._add(inside)
        m = self.room_margin_m
        for _ in range(int(self.rng.integers(2, 5))):
            self._add((self.rng.uniform(x0 + m, x1 - m), self.rng.uniform(y0 + m, y1 - m)))
        self._add(inside)
        self._add(centre)
        self._add(self.loop.point(target))
        self.last_room = room

    def extend(self, min_length_m: float):
        """Add legs until the route is at least min_length_m long."""
        n_rooms = len(self.plan.rooms)
        while self.length_m < min_length_m:
            if self.rng.random() < self.p_room:
                room = int(self.rng.integers(n_rooms - 1))
                room += room >= self.last_room >= 0  # never the same room twice in a row
                self._visit(room)
            else:
                self._travel(self.rng.uniform(0.5, 1.2) * self.loop.length)
            if self.rng.random() < self.p_turn:
                self.direction = -self.direction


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
    (mean error 7.8 m over 600 walkers, 5-95 % range 4.9-11.1 m).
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
    start headings (walk-frame orientations) drawn uniformly. Strides are uniform in
    [stride_min_m, stride_max_m] (straight-line length), step times follow at ``speed_m_per_s``
    (about 1 s per step). All randomness comes from ``seed`` (an int or a Generator); the floor is
    fixed by the layout. 1,400 steps take about 23 min like the paper's D6 (25.7 min) but cover about
    1.9 km (D6: 978 m, so with pauses); the mean dead-reckoning error is then about 5-11 m.
    """
    if n_steps < 1 or n_walkers < 1:
        raise ValueError("n_steps and n_walkers must be at least 1")
    if not 0.0 < stride_min_m <= stride_max_m <= 3.0:
        raise ValueError("strides must satisfy 0 < stride_min_m <= stride_max_m <= 3 m")
    ins = ins or InsErrorModel()
    plan = office_floor(layout)
    loop = _Loop(plan.loop_corners_m)
    root = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    walkers = []
    for i, rng in enumerate(root.spawn(n_walkers)):
        start_s = (i + rng.uniform(0.1, 0.9)) / n_walkers * loop.length
        route = _RouteBuilder(plan, loop, rng, start_s, 1 if rng.random() < 0.5 else -1)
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
