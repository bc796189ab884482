"""FootSLAM: the Rao-Blackwellized particle filter that learns a hexagon transition map (paper section 2).

Model (paper 2.1-2.3, FootSLAM reference). Every particle carries a pose, its own odometry error
state and its own transition map. The error state is a heading offset ``theta`` doing a Gaussian
random walk per step (``heading_rw_sigma_rad``), a stride scale-factor error ``s`` drawn once per
particle (``scale_sigma_frac``; by default only with a prior map, the only thing that observes it)
and additive white 2-D noise per step (``step_noise_sigma_m``). The particle's own step is
``(1 + s) R(theta) z_k + n_k`` for the measured step ``z_k``; it moves by it and counts every hexagon
edge the step crosses, symmetrically (C_ij = C_ji). The weight update is
eq. (18): the product over the crossed edges of (C_ij + alpha) / (C_i + 6 alpha) from the particle's
counts *before* this step (a step inside one hexagon multiplies by 1), each factor divided by
``crossing_reference_prob``. With 1 that is eq. 18 as printed; it favours particles that cross
fewer edges in new territory (every crossing there costs about 1/6 against 1 for not crossing),
so the static scale factors collapse onto the smallest drawn and maps shrink (bench/RESULTS.md,
footslam_accuracy.py). The default 1/6 (the map-free
uniform transition probability) makes each factor a likelihood ratio against a uniform random
walk: particles whose step counts differ only in the number of unmapped crossings are no longer
told apart, and revisits still reward matching transitions. An optional prior map (Turbo
FeetSLAM) adds ``prior_weight`` times its counts to C_ij and C_i in that formula; it is not part of
the maps the filter outputs. Log-weights; systematic resampling when the effective sample size
drops below ``ess_threshold_frac * n_particles``. All randomness comes from one seeded
``numpy.random.Generator``, drawn vectorised per step outside the kernels (the per-step noise as
raw 64-bit words, which the kernel turns into normals: :mod:`app.engine.normal`), so a seed gives
the same map and path whatever the number of numba threads.

Its map structure (per-particle roots, shared copy-on-write nodes and leaves, the pose tree) is
:mod:`app.engine.footslam.maptree`; the numba kernels of a step are :mod:`app.engine.footslam.kernels`.

The entropy time series (map entropy eq. 26/28 and step entropy rate eq. 32 of the accumulated map
eq. 9, in bits, see erratum 1 of the reference README) is computed every ``entropy_stride_steps``
steps (default 40, coarser on walks over 10 000 steps: :meth:`FootSlamParams.stride_steps`; one point
costs a few filter steps, so the series stays a small share of the filter's time; bench/RESULTS.md,
footslam_bench.py), at step 0 (the unvisited start hexagon:
-7.0403 bits and log2 6 bits) and at the last step; snapshots
(Fig. 11) likewise at the requested steps. Weights used: the normalised weights after the step's
update, before resampling.

Headings: the walk's measured heading of step k is the direction of its step vector (a zero-length
step keeps the previous one); a particle's pose heading is that plus its offset ``theta``. The
filter works in the frame of ``Walk.positions_m()`` (the start pose applied) and starts every
particle at the known start pose (``initial_position_sigma_m`` / ``initial_heading_sigma_rad``
spread it, for Turbo FeetSLAM rounds that start from an estimated pose).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numba
import numpy as np

from app.engine import entropy, hexgrid
from app.engine import levels as lv
from app.engine import resampling as rs
from app.engine.cancel import CancelCheck, check
from app.engine.footslam import maptree as mt
from app.engine.footslam.kernels import normalise_kernel, resample_kernel, step_kernel, vertical_kernel
from app.engine.footslam.maptree import EMPTY_KEY, LEAF_LEN, MAX_COUNT, NODE_CHILDREN
from app.engine.footslam.params import FootSlamParams
from app.engine.level_map import LevelMap
from app.engine.transition_map import MapMismatchError, TransitionMap

CHUNK_PARTICLES = 128  #: particles per chunk of the parallel step (fixed: results do not depend on threads)
MAX_CHUNKS = 64
_OFF_Q = hexgrid.NEIGHBOUR_OFFSETS[:, 0].copy()  #: axial offset of the neighbour across edge k
_OFF_R = hexgrid.NEIGHBOUR_OFFSETS[:, 1].copy()
LEVEL_Q = 1 << 16  #: hexagon columns between two levels' layers of one map (app/engine/level_map.py)
SHADOW_LEVELS = 1 << 12  #: the vertical faces above level L are counted in layer L + this (vertical_kernel)


@dataclass(frozen=True)
class StepStatus:
    """What one filter step reports: its index (1-based), the walk length, the ESS after the update."""

    step: int
    n_steps: int
    ess: float
    resampled: bool


#: dtype of :attr:`FootSlamResult.entropy_series`
ENTROPY_SERIES_DTYPE = np.dtype(
    [
        ("step", np.int64),
        ("map_entropy_bits", np.float64),
        ("step_entropy_rate_bits", np.float64),
        ("hexes", np.int64),
    ]
)


@dataclass
class FootSlamResult:
    """Filter outputs after ``steps_done`` steps (all of the walk unless it was stopped early).

    ``best_path`` and ``mean_path`` are (steps_done + 1, 3) arrays of x_m, y_m, heading_rad; ``ess``
    is (steps_done,); ``entropy_series`` a structured array (:data:`ENTROPY_SERIES_DTYPE`).
    """

    accumulated_map: TransitionMap
    best_map: TransitionMap
    best_path: np.ndarray
    mean_path: np.ndarray
    entropy_series: np.ndarray
    snapshots: dict[int, TransitionMap]
    ess: np.ndarray
    weights: np.ndarray
    best_particle: int
    steps_done: int
    n_steps: int
    resample_steps: np.ndarray
    #: log of the filter's estimate of the marginal likelihood of the steps (nats): the product over
    #: resampling epochs of the mean unnormalised weight. Its weights are eq. 18 factors divided by
    #: ``crossing_reference_prob``, so it is a likelihood ratio against a uniform random walk; runs of
    #: one walk with one prior but different start poses compare by it (Turbo FeetSLAM's candidates).
    log_evidence_nats: float = 0.0
    #: the best particle's stride scale-factor error s (its steps are (1 + s) R z)
    best_scale_error_frac: float = 0.0
    #: the odometry errors learnt by the particles (:meth:`FootSlam.calibration`), weighted means
    calibration: dict[str, float | None] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    #: the walk's floors when it has heights (:mod:`app.engine.levels`); with more than one, the maps
    #: hold each level in its own layer and ``level_map`` is the accumulated map split into levels
    levels: lv.Levels | None = None
    level_map: LevelMap | None = None


# -- the filter ---------------------------------------------------------------------------------------------
#: the per-step noise from a walk's own sigmas stays within these factors of the parameters
WALK_SIGMA_RANGE = (0.25, 4.0)
#: how a result says that the particles did not draw a stride scale (:meth:`FootSlam.calibration`)
SCALE_NOT_OBSERVED = "not observed (a walk alone; a prior map observes it)"
#: a stride the IMU pipeline flagged (re-detected stance, split, still long) gets this much more
FLAGGED_NOISE_FACTOR = 2.0


def step_noise(walk_or_steps, params: FootSlamParams, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-step heading random-walk and step-noise sigmas (rad, m): the parameters, shaped by the
    walk's ``heading_sigma_rad`` and ``pos_sigma_m`` when it has them and ``use_walk_sigmas`` is on.

    The EKF's sigmas say which strides are less certain (long running strides, re-detected stances)
    but not the level of the odometry error FootSLAM must allow for (the INS's noise model is not the
    walker's), so each step gets the parameter times its sigma over the walk's median sigma, within
    :data:`WALK_SIGMA_RANGE`, and flagged strides :data:`FLAGGED_NOISE_FACTOR` times that.
    """
    heading = np.full(n_steps, params.heading_rw_sigma_rad)
    step = np.full(n_steps, params.step_noise_sigma_m)
    if not params.use_walk_sigmas:
        return heading, step
    flag = getattr(walk_or_steps, "flag", None)
    boost = np.where(np.asarray(flag) > 0, FLAGGED_NOISE_FACTOR, 1.0) if flag is not None else 1.0
    for out, name in ((heading, "heading_sigma_rad"), (step, "pos_sigma_m")):
        sigma = getattr(walk_or_steps, name, None)
        if sigma is None:
            continue
        sigma = np.asarray(sigma, np.float64)
        median = float(np.median(sigma))
        rel = sigma / median if median > 0 else np.ones(n_steps)
        out *= np.clip(rel, *WALK_SIGMA_RANGE) * boost
    return heading, step


def _walk_steps(walk_or_steps) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float]]:
    """Measured steps (n, 2) in the filter frame, measured pose headings (n+1,), start pose."""
    if hasattr(walk_or_steps, "dx_m") and hasattr(walk_or_steps, "dy_m"):
        w = walk_or_steps
        h0 = float(getattr(w, "start_heading_rad", 0.0))
        c, s = math.cos(h0), math.sin(h0)
        dx = np.asarray(w.dx_m, np.float64)
        dy = np.asarray(w.dy_m, np.float64)
        steps = np.stack([c * dx - s * dy, s * dx + c * dy], axis=1)
        start = (float(getattr(w, "start_x_m", 0.0)), float(getattr(w, "start_y_m", 0.0)), h0)
    else:
        steps = np.asarray(walk_or_steps, np.float64)
        if steps.ndim != 2 or steps.shape[1] != 2:
            raise ValueError(f"steps must be an (n, 2) array of dx_m, dy_m, got shape {steps.shape}")
        start = (0.0, 0.0, 0.0)
    if len(steps) == 0:
        raise ValueError("the walk has no steps")
    if not np.all(np.isfinite(steps)):
        raise ValueError("steps must be finite")
    length = np.hypot(steps[:, 0], steps[:, 1])
    heading = np.arctan2(steps[:, 1], steps[:, 0])
    # A zero-length step keeps the previous heading (the start heading at first).
    idx = np.where(length > 0, np.arange(len(steps)), -1)
    idx = np.maximum.accumulate(idx)
    headings = np.concatenate([[start[2]], np.where(idx >= 0, heading[np.maximum(idx, 0)], start[2])])
    return steps, headings, start


def _wrap_rad(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class FootSlam:
    """The FootSLAM filter as an iterator: each ``next()`` runs one step and returns a :class:`StepStatus`.

    ``FootSlam(walk_or_steps, params, seed, prior_map=None, prior_weight=1.0)``: a ``Walk`` (or an
    (n, 2) array of measured steps dx_m, dy_m starting at (0, 0, 0)), :class:`FootSlamParams`, an
    integer seed (or a ``numpy.random.Generator``), an optional prior map (Turbo FeetSLAM, same
    hexagon radius) whose counts times ``prior_weight`` are added in eq. 18. A walk with heights
    (``dz_m``) through more than one floor keeps each level apart (3-D FootSLAM) unless ``levels`` is
    False, which folds it onto one plane (what Turbo FeetSLAM and the service do until they handle
    multi-level maps). Stop iterating at any step to cancel; :meth:`result` gives the outputs up to
    the steps done so far.
    """

    def __init__(self, walk_or_steps, params: FootSlamParams | None = None, seed=0, prior_map=None,
                 prior_weight: float = 1.0, levels: bool = True):  # fmt: skip
        self.params = params = params if params is not None else FootSlamParams()
        if not isinstance(params, FootSlamParams):
            raise TypeError("params must be a FootSlamParams")
        self._steps, self._headings, start = _walk_steps(walk_or_steps)
        self.n_steps = len(self._steps)
        self._heading_sigma, self._step_sigma = step_noise(walk_or_steps, params, self.n_steps)
        dz = getattr(walk_or_steps, "dz_m", None)
        lengths = np.hypot(self._steps[:, 0], self._steps[:, 1])
        #: the walk's floors (:mod:`app.engine.levels`); None without heights
        self.levels = lv.detect_levels(dz, lengths) if dz is not None and levels else None
        self._level = self.levels.level if self.levels is not None and self.levels.n_levels > 1 else None
        self._level_dx = LEVEL_Q * hexgrid.SQRT3 * float(params.hex_radius_m)
        bad = [s for s in params.snapshot_steps if s > self.n_steps]
        if bad:
            raise ValueError(f"snapshot_steps {bad[0]} is beyond the walk's {self.n_steps} steps")
        self._rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        n = params.n_particles
        self._radius = float(params.hex_radius_m)
        self._alpha = float(params.alpha)
        self._log_ref = -math.log(params.crossing_reference_prob)
        self._setup_prior(prior_map, prior_weight)

        # particle state (struct of arrays): float rows x, y, heading offset and its cos and sin, scale
        # error, heading-noise factor and heading drift per step (the calibrated odometry errors);
        # integer rows q, r (the current hexagon). Resampling gathers the rows in place.
        self._sf = np.empty((8, n))
        self._si = np.empty((2, n), np.int64)
        self._x, self._y, self._th, self._hc, self._hs, self._sc, self._hw, self._hd = self._sf
        self._q, self._r = self._si
        self._x[:] = start[0]
        self._y[:] = start[1]
        q0, r0 = hexgrid.point_to_hex(start[0], start[1], self._radius)
        self._start_qr = (int(q0), int(r0))
        if params.initial_position_sigma_m > 0:
            self._x += params.initial_position_sigma_m * self._rng.standard_normal(n)
            self._y += params.initial_position_sigma_m * self._rng.standard_normal(n)
        q, r = hexgrid.point_to_hex(self._x, self._y, self._radius)
        self._q[:] = q
        self._r[:] = r
        self._th[:] = params.initial_heading_sigma_rad * self._rng.standard_normal(n)
        self._hc[:] = np.cos(self._th)
        self._hs[:] = np.sin(self._th)
        self._scale_sigma = params.scale_sigma(self._has_prior)
        self._sc[:] = self._scale_sigma * self._rng.standard_normal(n)
        self._hw[:] = 1.0
        self._hd[:] = 0.0
        if params.self_calibrate:
            f = math.log(params.heading_rw_prior_factor)
            self._hw[:] = np.exp(self._rng.uniform(-f, f, n))
            self._hd[:] = params.heading_drift_prior_sigma_rad * self._rng.standard_normal(n)
        self._logw = np.zeros(n)
        self._W = np.full(n, 1.0 / n)
        self._log_evidence = self._log_mean = 0.0
        self._tok = np.arange(n, dtype=np.int64)
        self._next_token = n
        longest = float(np.max(np.hypot(self._steps[:, 0], self._steps[:, 1])))
        self._cap = hexgrid.max_crossings(longest * 1.5 + 1.0, self._radius)

        # chunks of the parallel step
        n_chunks = int(min(MAX_CHUNKS, max(1, -(-n // CHUNK_PARTICLES))))
        self._bounds = np.linspace(0, n, n_chunks + 1).round().astype(np.int64)
        self._resume = np.zeros(n_chunks, np.int64)
        self._status = np.zeros(n_chunks, np.int64)
        self._stats = np.zeros((n_chunks, 4), np.int64)  # node new, node copy, leaf new, leaf copy
        # per-chunk buffers (crossings q, r, edge and a scratch): allocated here, not per particle in
        # the kernel, where an allocation costs more than the step (bench/RESULTS.md, footslam_bench.py)
        self._cross = np.empty((n_chunks, 4, 2 * self._cap), np.int64)

        # map pools: per-particle roots, global nodes and leaves with per-chunk free stacks
        self._root_keys = np.full((n, 16), EMPTY_KEY, np.int64)
        self._root_vals = np.full((n, 16), -1, np.int32)
        self._root_n = np.zeros(n, np.int64)
        self._reserved: dict[str, np.ndarray] = {}
        self._node_child = np.empty((0, NODE_CHILDREN), np.int32)
        self._node_owner = np.empty(0, np.int64)
        self._leaf_counts = np.empty((0, LEAF_LEN), np.uint16)
        self._leaf_owner = np.empty(0, np.int64)
        self._leaf_key = np.empty(0, np.int64)
        self._n_collections = 0
        self._node_w = np.zeros(0)  # scratch of the accumulated map, zero between uses
        self._leaf_w = np.zeros(0)
        self._live = (0, 0)
        self._collect(nodes_wanted=max(256, 8 * n), leaves_wanted=max(1024, 8 * n))  # grows as needed
        # pose tree (reference counted): one shared start pose
        self._pose_xyt = np.empty((0, 3))  # x_m, y_m, heading offset_rad
        self._pose_parent = np.empty(0, np.int32)
        self._pose_free = np.empty(0, np.int32)
        self._pose_top = 0
        self._n_pose_collections = 0
        self._grow_poses(8 * n + 16)
        if params.initial_position_sigma_m > 0 or params.initial_heading_sigma_rad > 0:
            # each particle its own start pose (x, y, initial heading offset)
            self._pose_top -= n
            self._cur = self._pose_free[self._pose_top : self._pose_top + n].astype(np.int32)
            self._pose_xyt[self._cur] = np.stack([self._x, self._y, self._th], axis=1)
            self._pose_parent[self._cur] = -1
        else:
            self._pose_top -= 1
            p0 = self._pose_free[self._pose_top]
            self._pose_xyt[p0] = (start[0], start[1], 0.0)
            self._pose_parent[p0] = -1
            self._cur = np.full(n, p0, np.int32)

        # outputs so far
        self.steps_done = 0
        self._ess = np.empty(self.n_steps)
        self._mean = np.empty((self.n_steps + 1, 3))
        self._mean[0] = start
        self._resampled: list[int] = []
        self._series: list[tuple] = []
        self._snapshots: dict[int, TransitionMap] = {}
        self._best = 0
        self._timings = {"step": 0.0, "resample": 0.0, "metrics": 0.0, "collect": 0.0}
        self._observe(0)

    # -- pools --------------------------------------------------------------------------------------
    def _setup_prior(self, prior_map, prior_weight) -> None:
        w = prior_weight
        if isinstance(w, bool) or not isinstance(w, int | float | np.integer | np.floating):
            raise ValueError(f"prior_weight must be a number, got {prior_weight!r}")
        w = float(w)
        if not math.isfinite(w) or w < 0:
            raise ValueError(f"prior_weight must be a finite number >= 0, got {prior_weight!r}")
        self._has_prior = not (prior_map is None or w == 0 or prior_map.n_hexes == 0)
        if not self._has_prior:
            self._prior_keys = np.full(1, EMPTY_KEY, np.int64)
            self._prior_rows = np.zeros(1, np.int32)
            self._prior_counts = np.zeros((1, 6))
            self._prior_tot = np.zeros(1)
            return
        if not isinstance(prior_map, TransitionMap):
            raise TypeError("prior_map must be a TransitionMap")
        if prior_map.hex_radius_m != self._radius:
            raise MapMismatchError(
                f"prior map hexagon radius {prior_map.hex_radius_m} m differs from the filter's "
                f"{self._radius} m"
            )
        counts = prior_map.counts * float(w)
        cap = 1 << max(2, int(np.ceil(np.log2(2 * prior_map.n_hexes + 1))))
        self._prior_keys, self._prior_rows = mt.build_hash(prior_map.keys, cap)
        self._prior_counts = np.ascontiguousarray(counts)
        self._prior_tot = counts.sum(axis=1)

    def _collect(self, nodes_wanted: int = 0, leaves_wanted: int = 0) -> None:
        """Mark-and-sweep of nodes and leaves; grow a pool whose free part is under half; refill stacks.

        Free indices are dealt to the chunks in contiguous, equal shares (deterministic).
        """
        node_live = np.zeros(len(self._node_owner), np.bool_)
        leaf_live = np.zeros(len(self._leaf_owner), np.bool_)
        mt.mark_kernel(self._root_keys, self._root_vals, self._node_child, node_live, leaf_live)
        n_chunks = len(self._bounds) - 1
        floor = n_chunks * (8 * self._cap + 16)  # every chunk can always finish one particle
        live_nodes, live_leaves = int(node_live.sum()), int(leaf_live.sum())
        self._live = (live_nodes, live_leaves)
        want_nodes = max(nodes_wanted, 4 * live_nodes + floor)
        if len(node_live) < want_nodes:
            size = max(want_nodes, 2 * len(node_live))
            self._grow("_node_child", size)
            self._grow("_node_owner", size)
            node_live = np.concatenate([node_live, np.zeros(size - len(node_live), np.bool_)])
        want_leaves = max(leaves_wanted, 2 * live_leaves + floor)
        if len(leaf_live) < want_leaves:
            size = max(want_leaves, 2 * len(leaf_live))
            self._grow("_leaf_counts", size)
            self._grow("_leaf_owner", size)
            self._grow("_leaf_key", size)
            leaf_live = np.concatenate([leaf_live, np.zeros(size - len(leaf_live), np.bool_)])
        self._node_free, self._node_top = mt.deal(np.flatnonzero(~node_live), n_chunks)
        self._leaf_free, self._leaf_top = mt.deal(np.flatnonzero(~leaf_live), n_chunks)
        self._n_collections += 1

    def _collect_poses(self) -> None:
        """Mark the poses on the particles' paths, free the rest; grow the pool when over half is live."""
        live = np.zeros(len(self._pose_parent), np.bool_)
        n_live = mt.mark_poses_kernel(self._cur, self._pose_parent, live)
        free = np.flatnonzero(~live).astype(np.int32)
        self._pose_free[: len(free)] = free[::-1]  # lowest index popped first
        self._pose_top = len(free)
        self._n_pose_collections += 1
        n = self.params.n_particles
        if len(free) < max(n, n_live):
            self._grow_poses(max(n, 2 * n_live + n - len(free)))

    def _grow_poses(self, extra: int) -> None:
        old = len(self._pose_parent)
        for name in ("_pose_xyt", "_pose_parent"):
            self._grow(name, old + extra)
        free = np.empty(old + extra, np.int32)
        free[:extra] = np.arange(old + extra - 1, old - 1, -1, dtype=np.int32)
        free[extra : extra + self._pose_top] = self._pose_free[: self._pose_top]
        self._pose_free = free
        self._pose_top += extra

    def _grow(self, name: str, n: int) -> None:
        """Give pool array ``name`` n rows, keeping its rows. A pool is a prefix of a reservation of 4x
        the rows asked for in anonymous memory whose pages cost nothing until written, so growing
        mostly copies nothing (and the pools get no transparent huge pages, whose first touch stalls
        every growth: bench/RESULTS.md, footslam_bench.py)."""
        arr = getattr(self, name)
        full = self._reserved.get(name)
        if full is None or len(full) < n:
            full = mt.reserve(4 * n, arr.shape[1:], arr.dtype)
            full[: len(arr)] = arr
            self._reserved[name] = full
        setattr(self, name, full[:n])

    def _grow_roots(self) -> None:
        n, cap = self._root_keys.shape
        keys = np.full((n, 2 * cap), EMPTY_KEY, np.int64)
        vals = np.full((n, 2 * cap), -1, np.int32)
        mt.rehash_kernel(self._root_keys, self._root_vals, keys, vals)
        self._root_keys, self._root_vals = keys, vals

    # -- stepping -------------------------------------------------------------------------------------
    def __iter__(self) -> Iterator[StepStatus]:
        return self

    def __next__(self) -> StepStatus:
        if self.steps_done >= self.n_steps:
            raise StopIteration
        return self.step()

    def step(self) -> StepStatus:
        """Run the next step of the walk (propagate, weight, count, maybe resample)."""
        if self.steps_done >= self.n_steps:
            raise RuntimeError("the walk is finished")
        p = self.params
        n = p.n_particles
        k = self.steps_done
        dx, dy = self._steps[k]
        t0 = time.perf_counter()
        # three N(0, 1) per particle (heading walk, step noise x, y): raw words of the seeded generator,
        # made normal in the parallel kernel (app/engine/normal.py)
        words = self._rng.bit_generator.random_raw(3 * n).reshape(3, n)
        if self._level is not None and self._level[k + 1] != self._level[k]:
            self._change_level(int(self._level[k]), int(self._level[k + 1] - self._level[k]))
        if self._pose_top < n:
            self._collect_poses()
        self._run_chunks(
            lambda: step_kernel(
                self._bounds, self._resume, self._status, self._cross, dx, dy, words,
                self._heading_sigma[k], self._step_sigma[k], self._radius, self._alpha, self._log_ref,
                self._x, self._y, self._th, self._hc, self._hs, self._sc, self._hw, self._hd,
                self._q, self._r,
                self._logw, self._tok,
                self._root_keys, self._root_vals, self._root_n,
                self._node_child, self._node_owner, self._node_free, self._node_top,
                self._leaf_counts, self._leaf_owner, self._leaf_key, self._leaf_free, self._leaf_top,
                self._prior_keys, self._prior_rows, self._prior_counts, self._prior_tot,
                _OFF_Q, _OFF_R,
                self._pose_xyt, self._pose_parent,
                self._pose_free, self._pose_top, self._cur, self._stats,
            )
        )  # fmt: skip
        self._pose_top -= n
        ess, mx, my, mth, best, self._log_mean = normalise_kernel(
            self._bounds, self._logw, self._x, self._y, self._hc, self._hs, self._W
        )
        self._best = int(best)
        self._ess[k] = ess
        level_x = 0.0 if self._level is None else float(self._level[k + 1]) * self._level_dx
        self._mean[k + 1] = (mx - level_x, my, _wrap_rad(self._headings[k + 1] + mth))
        self.steps_done = k + 1
        t1 = time.perf_counter()
        self._observe(k + 1)
        t2 = time.perf_counter()
        resampled = ess < p.ess_threshold_frac * n
        if resampled:
            self._resample()
        t3 = time.perf_counter()
        self._timings["step"] += t1 - t0
        self._timings["metrics"] += t2 - t1
        self._timings["resample"] += t3 - t2
        return StepStatus(k + 1, self.n_steps, float(ess), bool(resampled))

    def _run_chunks(self, kernel) -> None:
        """Call a chunked kernel until every chunk is done, fixing what stopped one (pools, root, buffer)."""
        self._resume[:] = self._bounds[:-1]
        self._status[:] = -1
        while True:
            with numba.parallel_chunksize(2):  # dynamic: a descheduled thread holds 2 chunks only
                kernel()
            if not self._status.any():
                return
            if np.any(self._status == 4):
                raise OverflowError(
                    f"a particle crossed one hexagon edge more than {MAX_COUNT} times (counts are uint16); "
                    "this filter cannot continue"
                )
            if np.any(self._status == 3):
                self._cap *= 2  # a step crossed more edges than the buffer holds
                self._cross = np.empty((len(self._bounds) - 1, 4, 2 * self._cap), np.int64)
            if np.any(self._status == 2):
                self._grow_roots()
            if np.any(self._status == 1):
                tc = time.perf_counter()
                self._collect()
                self._timings["collect"] += time.perf_counter() - tc
            self._status[self._status != 0] = -1

    def _change_level(self, level0: int, d: int) -> None:
        """Every particle through the vertical faces from level ``level0`` to ``level0 + d`` (weights and
        counts: :func:`vertical_kernel`), then into the same hexagon of the new level's layer."""
        self._run_chunks(
            lambda: vertical_kernel(
                self._bounds, self._resume, self._status, level0, d, LEVEL_Q, SHADOW_LEVELS,
                self._q, self._r, self._alpha, self._logw, self._tok,
                self._root_keys, self._root_vals, self._root_n,
                self._node_child, self._node_owner, self._node_free, self._node_top,
                self._leaf_counts, self._leaf_owner, self._leaf_key, self._leaf_free, self._leaf_top,
                self._prior_keys, self._prior_rows, self._prior_counts, self._stats,
            )
        )  # fmt: skip
        self._x += d * self._level_dx

    @property
    def log_evidence_nats(self) -> float:
        """Log marginal likelihood estimate of the steps done so far (see :class:`FootSlamResult`)."""
        return self._log_evidence + self._log_mean

    def _resample(self) -> None:
        drawn = rs.resample(self.params.resampling, self._W, self.params.n_particles, self._rng)
        anc = rs.survivors_in_place(drawn)
        self._next_token = resample_kernel(
            anc, self._root_keys, self._root_vals, self._root_n, self._tok, self._next_token,
            self._cur, self._sf, self._si,
        )  # fmt: skip
        if self.params.self_calibrate:
            self._jitter_calibration()
        self._log_evidence += self._log_mean  # the epoch's factor, before the weights are reset
        self._log_mean = 0.0
        self._logw[:] = 0.0
        self._W[:] = 1.0 / self.params.n_particles
        # The best particle survives in its own slot (W_best >= 1/n gives it a copy with systematic
        # resampling); with another scheme it may not, then the most copied one stands in.
        if anc[self._best] != self._best:
            self._best = int(np.argmax(np.bincount(anc, minlength=len(anc))))
        self._resampled.append(self.steps_done)

    def _jitter_calibration(self) -> None:
        """Liu and West (2001) kernel shrinkage of the per-particle error parameters after resampling:
        theta <- a theta + (1 - a) mean + sqrt(1 - a^2) sd eps, which keeps their mean and spread
        while the copies of one ancestor part (log heading-noise factor, drift, scale error)."""
        a = self.params.calibration_shrinkage
        n = self.params.n_particles
        for row, log in ((self._hw, True), (self._hd, False), (self._sc, False)):
            v = np.log(row) if log else row
            mean, sd = float(v.mean()), float(v.std())
            if sd == 0.0:  # one value (a parameter not drawn): nothing to spread
                continue
            v = a * v + (1.0 - a) * mean + math.sqrt(1.0 - a * a) * sd * self._rng.standard_normal(n)
            row[:] = np.exp(v) if log else v

    def calibration(self, weights: np.ndarray | None = None) -> dict[str, float | None]:
        """The walk's odometry errors as the particles learnt them (weighted means): heading noise
        (rad per step: the parameter times each particle's factor), heading drift of the walk (rad per
        step, the opposite of the particles' correction) and stride scale error e (measured strides
        are (1 + e) times the true ones; the particles scale them by 1 + s, so e = 1 / (1 + s) - 1),
        None when the particles did not draw a scale (a walk alone: its map does not observe it)."""
        W = self._W if weights is None else np.asarray(weights, np.float64)
        scale = float(1.0 / (1.0 + np.sum(W * self._sc)) - 1.0) if self._scale_sigma > 0 else None
        return {
            "heading_rw_sigma_rad": float(np.sum(W * self._hw) * self.params.heading_rw_sigma_rad),
            "heading_drift_rad_per_step": -float(np.sum(W * self._hd)),
            "scale_error_frac": scale,
        }

    def _observe(self, k: int) -> None:
        """Entropy series point and snapshot at step k, if due."""
        p = self.params
        want_series = k % p.stride_steps(self.n_steps) == 0 or k == self.n_steps
        want_snap = k in p.snapshot_steps
        if not (want_series or want_snap):
            return
        acc = self.accumulated_map()
        if want_series:
            self._series.append(_series_row(k, acc if self._level is None else self.split_levels(acc)))
        if want_snap:
            self._snapshots[k] = acc

    # -- maps and paths ---------------------------------------------------------------------------------
    def split_levels(self, tmap: TransitionMap) -> LevelMap:
        """A layered map of this walk (its accumulated or a particle's map) as levels with their floor
        heights."""
        heights = {}
        if self.levels is not None:
            heights = {
                i - self.levels.start_level: float(h) for i, h in enumerate(self.levels.floor_heights_m)
            }
        return LevelMap.from_layered(tmap, LEVEL_Q, SHADOW_LEVELS, heights)

    def accumulated_map(self, weights: np.ndarray | None = None) -> TransitionMap:
        """The accumulated posterior map (eq. 9) with the current normalised weights (or given ones)."""
        W = self._W if weights is None else np.asarray(weights, np.float64)
        if len(self._node_w) != len(self._node_owner) or len(self._leaf_w) != len(self._leaf_owner):
            self._node_w = np.zeros(len(self._node_owner))
            self._leaf_w = np.zeros(len(self._leaf_owner))
        keys, order, order_w, start = mt.accumulate_kernel(
            W, self._root_keys, self._root_vals, self._node_child, self._leaf_key, self._leaf_counts,
            self._node_w, self._leaf_w,
        )  # fmt: skip
        with numba.parallel_chunksize(1):
            sums = mt.sum_patches_kernel(order, order_w, start, self._leaf_counts)
        return mt.patches_to_map(keys, sums, self._start_qr, self._radius, self._alpha)

    def particle_map(self, m: int) -> TransitionMap:
        """The transition map of particle m (integer counts as float64), with the start hexagon."""
        found: list[int] = []
        for s in range(self._root_keys.shape[1]):
            if self._root_keys[m, s] != EMPTY_KEY:
                children = self._node_child[self._root_vals[m, s]]
                found.extend(int(c) for c in children if c >= 0)
        leaves = np.array(sorted(found, key=lambda c: self._leaf_key[c]), np.int64)
        keys = self._leaf_key[leaves]
        return mt.patches_to_map(keys, self._leaf_counts[leaves], self._start_qr, self._radius, self._alpha)

    def particle_path(self, m: int) -> np.ndarray:
        """Poses (steps_done + 1, 3) x_m, y_m, heading_rad of particle m, from the start."""
        out = np.empty((self.steps_done + 1, 3))
        p = int(self._cur[m])
        i = self.steps_done
        while p >= 0:
            out[i] = self._pose_xyt[p]
            p = int(self._pose_parent[p])
            i -= 1
        out[:, 2] = _wrap_rad(out[:, 2] + self._headings[: self.steps_done + 1])
        if self._level is not None:
            out[:, 0] -= self._level[: self.steps_done + 1] * self._level_dx
        return out

    def position_spread_m(self) -> float:
        """Weighted spread of the particles' current positions about their weighted mean, m:
        sqrt(sum_m W_m |x_m - mean|^2) (a walk with several levels: within each level's own plane)."""
        x = self._x.copy()
        if self._level is not None:
            x -= float(self._level[self.steps_done]) * self._level_dx
        mx, my = float(np.dot(self._W, x)), float(np.dot(self._W, self._y))
        return math.sqrt(max(float(np.dot(self._W, (x - mx) ** 2 + (self._y - my) ** 2)), 0.0))

    @property
    def best_particle(self) -> int:
        """Index of the particle with the highest current weight."""
        return self._best

    def pool_stats(self) -> dict[str, int]:
        """Sizes of the pools, live patches (as of the last collection) and copy-on-write counters."""
        st = self._stats.sum(axis=0)
        return {
            "leaves_allocated": len(self._leaf_owner),
            "nodes_allocated": len(self._node_owner),
            "leaves_live_at_last_collection": self._live[1],
            "nodes_live_at_last_collection": self._live[0],
            "collections": self._n_collections,
            "poses_allocated": len(self._pose_parent),
            "pose_collections": self._n_pose_collections,
            "root_capacity": int(self._root_keys.shape[1]),
            "nodes_created": int(st[0]),
            "nodes_copied": int(st[1]),
            "leaves_created": int(st[2]),
            "leaves_copied": int(st[3]),
            "pool_bytes": int(
                self._leaf_counts.nbytes + self._leaf_owner.nbytes + self._leaf_key.nbytes
                + self._node_child.nbytes + self._node_owner.nbytes + self._root_keys.nbytes
                + self._root_vals.nbytes + self._pose_xyt.nbytes + self._pose_parent.nbytes
            ),
        }  # fmt: skip

    def result(self) -> FootSlamResult:
        """Outputs after the steps done so far (eq. 9 map with the current weights, best particle...)."""
        k = self.steps_done
        acc = self.accumulated_map()
        series = np.array(self._series, dtype=ENTROPY_SERIES_DTYPE)
        level_map = None if self._level is None else self.split_levels(acc)
        if series["step"][-1] != k:  # stopped early: close the series at the last step done
            row = _series_row(k, acc if level_map is None else level_map)
            series = np.concatenate([series, np.array([row], dtype=ENTROPY_SERIES_DTYPE)])
        best = self._best
        return FootSlamResult(
            accumulated_map=acc,
            best_map=self.particle_map(best),
            best_path=self.particle_path(best),
            mean_path=self._mean[: k + 1].copy(),
            entropy_series=series,
            snapshots=dict(self._snapshots),
            ess=self._ess[:k].copy(),
            weights=self._W.copy(),
            best_particle=best,
            steps_done=k,
            n_steps=self.n_steps,
            resample_steps=np.array(self._resampled, np.int64),
            log_evidence_nats=self.log_evidence_nats,
            best_scale_error_frac=float(self._sc[best]),
            calibration=self.calibration(),
            timings_s=dict(self._timings),
            levels=self.levels,
            level_map=level_map,
        )


def _series_row(k: int, acc: TransitionMap | LevelMap) -> tuple:
    """(step, map entropy eq. 26, step entropy rate eq. 32, hexagons or prisms) of the accumulated
    map, in bits (a multi-level map: over the prisms of the whole building)."""
    if isinstance(acc, LevelMap):
        return (k, float(acc.map_entropy()), float(acc.step_entropy_rate()), acc.n_prisms())
    h = entropy.map_entropy_from_counts(acc.counts, acc.alpha, "bits")
    rate = entropy.step_entropy_rate_from_counts(acc.counts, acc.alpha, "bits")
    return (k, float(h), float(rate), acc.n_hexes)


def run_footslam(walk_or_steps, params: FootSlamParams | None = None, seed=0, prior_map=None,
                 prior_weight: float = 1.0, progress=None,
                 cancelled: CancelCheck = None, levels: bool = True) -> FootSlamResult:  # fmt: skip
    """Run the whole walk and return the result; ``progress(status)`` is called after every step and
    ``cancelled()`` before every step and before the result is built (it raises
    :class:`app.engine.cancel.Cancelled` once that answers True)."""
    fs = FootSlam(walk_or_steps, params, seed, prior_map, prior_weight, levels)
    check(cancelled)
    for status in fs:
        if progress is not None:
            progress(status)
        check(cancelled)
    return fs.result()
