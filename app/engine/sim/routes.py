"""Walkers' routes through the office floor (:mod:`.floorplan`): the corridor centreline graph, the
waypoint polyline a walker follows and the strides along it.

A walker follows a random route on the corridor centreline graph (:attr:`FloorPlan.graph_edges`):
at each junction it picks a next corridor (taking the cross corridor or the wing with a set
probability, and heading for any corridor it has not walked for a while by the shortest way), enters
rooms through their doors on the way, and sometimes turns round. The waypoints are centreline points
with small lateral offsets, door and room-interior points, so the path never crosses a wall; it is
walked in strides of 1.2-1.5 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.engine.sim.floorplan import FloorPlan, OfficeLayout


class CorridorGraph:
    """The corridor centreline graph: node positions, edges, per-node incident edges, all-pairs
    shortest distances (Floyd-Warshall), and the doors along each edge with their distance from the
    edge's first node."""

    def __init__(self, plan: FloorPlan):
        if plan.graph_nodes_m is None or plan.graph_edges is None:
            raise ValueError("the floor plan has no corridor graph (build it with office_floor)")
        self.nodes: np.ndarray = plan.graph_nodes_m
        self.edges: np.ndarray = plan.graph_edges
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
        self.doors_on: list[list[tuple[float, int]]] = [[] for _ in self.edges]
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
class RouteBuilder:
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
    graph: CorridorGraph
    points: list = field(default_factory=list)
    last_room: int = -1
    length_m: float = 0.0
    last_walked_m: np.ndarray = field(init=False)  # route length at which each edge was last walked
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
        (:func:`door_corner_cut_m`)."""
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


def start_route(
    plan: FloorPlan, graph: CorridorGraph, rng, s_m: float, forward: bool, stride_max_m: float = 1.5
) -> RouteBuilder:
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
        route = RouteBuilder(plan, rng, node=b, edge=e, t_m=t, graph=graph)
    else:
        route = RouteBuilder(plan, rng, node=a, edge=e, t_m=float(graph.length[e]) - t, graph=graph)
    route.clear_m = max(route.clear_m, stride_max_m)
    route.door_side_margin_m = max(route.door_side_margin_m, 0.7 * stride_max_m)
    return route


def walk_polyline(points: np.ndarray, strides_m: np.ndarray) -> np.ndarray:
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


def door_corner_cut_m(half_corridor_m: float, stride_m: float) -> float:
    """How far from a door's centre a stride can cross the door's wall line when it cuts the corner
    between the door and the corridor centreline (from a point u deep, perpendicular to the wall,
    to the centreline half_corridor_m from it): max over u of sqrt(stride^2 - u^2) (u - h) / u."""
    if stride_m <= half_corridor_m:
        return 0.0
    u = np.linspace(half_corridor_m, stride_m, 1025)
    return float(np.max(np.sqrt(np.maximum(stride_m**2 - u**2, 0.0)) * (u - half_corridor_m) / u))


def stride_fits(layout: OfficeLayout, stride_m: float) -> bool:
    """Whether strides up to stride_m keep to the corridors and doors: corner cuts at doors stay 5 cm
    inside the door, and at 90 deg turns 10 cm clear of the inner wall corner (h sqrt 2 - stride / 2)."""
    h = 0.5 * layout.corridor_width_m
    door_ok = door_corner_cut_m(h, stride_m) <= 0.5 * layout.door_width_m - 0.05
    return door_ok and h * math.sqrt(2.0) - 0.5 * stride_m >= 0.1
