"""Simulated walkers in the office (:mod:`.floorplan`, :mod:`.routes`) with a foot-mounted INS error
model: the truth, the reported walks and :func:`simulate_office`.

Frames. The *building frame* is the floor plan's. Each walker's INS reports steps in its own *walk
frame*: origin at the start position, x axis along the INS's heading zero, which points at the
walker's start heading ``start_pose[2]`` (drawn uniformly: the INS heading reference is arbitrary).
So truth (building) = start pose applied to the noise-free walk, and FootSLAM sees neither the start
position nor the rotation. The reported walk adds the errors of :class:`InsErrorModel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.engine.sim.floorplan import FloorPlan, OfficeLayout, office_floor
from app.engine.sim.routes import CorridorGraph, start_route, stride_fits, walk_polyline
from app.engine.walk import Walk


@dataclass(frozen=True)
class InsErrorModel:
    """Errors of the step odometry that a ZUPT-aided foot-mounted INS reports.

    Measured step i = (1 + scale error) * R(heading error_i) @ true step i + white noise, with
    heading error_i = sum of i random-walk increments N(0, heading_rw_sigma_rad) + drift rate * t_i
    and the scale error N(0, scale_sigma) drawn once per walker. The defaults (0.3 deg per step,
    2 deg/min, 2 %, 2 cm) make 1,400 steps of dead reckoning drift by several metres on average, and
    over the first strides the heading error changes about as our ZUPT-INS's does against Vicon on
    the PyShoe trials (bench/RESULTS.md, ins_heading_error.py and "Measured outside the bench
    scripts").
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
    start headings (walk-frame orientations) drawn uniformly; routes as in the module docstring.
    Strides are uniform in [stride_min_m, stride_max_m] (straight-line length), step times follow at
    ``speed_m_per_s`` (about 1 s per step). All randomness comes from ``seed`` (an int or a
    Generator); the floor is fixed by the layout. 1,400 steps take about 23 min like the paper's D6
    (25.7 min) but cover about 1.9 km (D6: 978 m, so with pauses).
    """
    if n_steps < 1 or n_walkers < 1:
        raise ValueError("n_steps and n_walkers must be at least 1")
    if not 0.0 < stride_min_m <= stride_max_m <= 3.0:
        raise ValueError("strides must satisfy 0 < stride_min_m <= stride_max_m <= 3 m")
    ins = ins or InsErrorModel()
    plan = office_floor(layout)
    if not stride_fits(plan.layout, stride_max_m):
        lo, hi = 0.0, stride_max_m
        for _ in range(40):
            lo, hi = ((lo + hi) / 2, hi) if stride_fits(plan.layout, (lo + hi) / 2) else (lo, (lo + hi) / 2)
        raise ValueError(
            f"stride_max_m {stride_max_m} m is too long for this layout's corridors and doors (strides "
            f"would cut through walls); at most {math.floor(lo * 100) / 100:.2f} m"
        )
    graph = CorridorGraph(plan)
    loop_length_m = float(sum(graph.length[e] for e, _ in graph.loop_cycle()))
    root = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    walkers = []
    for i, rng in enumerate(root.spawn(n_walkers)):
        start_s = (i + rng.uniform(0.1, 0.9)) / n_walkers * loop_length_m
        route = start_route(plan, graph, rng, start_s, rng.random() < 0.5, stride_max_m)
        strides = rng.uniform(stride_min_m, stride_max_m, n_steps)
        need = float(strides.sum()) * 1.2 + 20.0
        while True:
            route.extend(need)
            xy = walk_polyline(np.array(route.points), strides)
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
