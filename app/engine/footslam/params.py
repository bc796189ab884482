"""FootSLAM parameters: every filter setting with its default, bounds and unit, and the estimate of a
run's memory and time from the filter's structure."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Annotated, ClassVar, Literal

from annotated_types import Ge, Gt, Le, MaxLen
from pydantic import AfterValidator, Field
from pydantic.dataclasses import dataclass

from app.engine import params as pt
from app.engine import resampling as rs
from app.engine.hexgrid import max_crossings
from app.engine.params import Int, JobEstimate, Real
from app.engine.transition_map import ALPHA_RANGE, DEFAULT_ALPHA, HEX_RADIUS_RANGE_M
from app.engine.walk import MAX_STEP_M, MAX_STEPS

#: Most particles of one filter (memory and time grow with them: :func:`estimate`).
MAX_PARTICLES = 200_000
#: The entropy series' default stride, steps, up to SERIES_STRIDE_STEPS x SERIES_POINTS steps; on longer
#: walks the stride grows so that the series keeps SERIES_POINTS points (each point reads the whole
#: accumulated map, whose size grows with the walk: at a fixed stride the last fifth of a 20 000-step
#: walk cost 1.24x the first).
SERIES_STRIDE_STEPS = 40
SERIES_POINTS = 250
#: Most snapshot steps of one run (each snapshot is a whole accumulated map).
MAX_SNAPSHOTS = 100
#: The largest weight of a prior map's counts in eq. 18 (a run's prior_weight is > 0 and at most this).
MAX_PRIOR_WEIGHT = 1e6
#: The stride scale spread of a run with a prior map when ``scale_sigma_frac`` is null.
PRIOR_SCALE_SIGMA_FRAC = 0.02
#: The hexagon radii a run accepts, inside the map file's (app/engine/transition_map.py).
HEX_RADIUS_BOUNDS_M = (0.05, 10.0)
Resampling = Literal["systematic", "stratified", "multinomial", "residual"]
assert set(Resampling.__args__) == set(rs.SCHEMES)  # type: ignore[attr-defined]
assert HEX_RADIUS_RANGE_M[0] <= HEX_RADIUS_BOUNDS_M[0] and HEX_RADIUS_BOUNDS_M[1] <= HEX_RADIUS_RANGE_M[1]


def _sorted_unique(steps: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(sorted(set(steps)))


@dataclass(frozen=True, config=pt.CONFIG)
class FootSlamParams:
    """The FootSLAM particle filter's parameters (paper section 2). Error model defaults were tuned on
    the office simulator (``app.engine.sim``; bench/RESULTS.md, footslam_accuracy.py)."""

    LABEL: ClassVar[str] = "FootSLAM"

    n_particles: Annotated[
        Int,
        Ge(1),
        Le(MAX_PARTICLES),
        Field(description="particles of the filter (the paper uses 10 000); memory and time grow with them"),
    ] = 10_000
    hex_radius_m: Annotated[
        Real,
        Ge(HEX_RADIUS_BOUNDS_M[0]),
        Le(HEX_RADIUS_BOUNDS_M[1]),
        Field(description="hexagon radius R, centre to vertex, m (paper 5.1.1: 0.5 m)"),
    ] = 0.5
    alpha: Annotated[
        Real,
        Ge(ALPHA_RANGE[0]),
        Le(ALPHA_RANGE[1]),
        Field(description="Dirichlet prior count per edge, alpha_ij of eq. 18 (paper: 0.8), dimensionless"),
    ] = DEFAULT_ALPHA
    heading_rw_sigma_rad: Annotated[
        Real,
        Ge(0),
        Le(0.2),
        Field(
            description="standard deviation of the per-step increment of the heading-offset random walk, rad"
        ),
    ] = math.radians(0.3)
    initial_heading_sigma_rad: Annotated[
        Real,
        Ge(0),
        Le(math.pi),
        Field(
            description="standard deviation of the initial heading offset, rad (0: the start heading is "
            "known)"
        ),
    ] = 0.0
    initial_position_sigma_m: Annotated[
        Real,
        Ge(0),
        Le(20),
        Field(
            description="standard deviation of the start position per axis, m (0: the start is known; Turbo "
            "FeetSLAM rounds >= 1 start from an estimated pose and let the prior map correct it)"
        ),
    ] = 0.0
    scale_sigma_frac: Annotated[
        Annotated[Real, Ge(0), Le(0.5)] | None,
        Field(
            description="standard deviation of the stride scale-factor error, drawn once per particle, as "
            "a fraction of a step; null: 0 for a walk alone, whose map does not observe its stride scale "
            "(a map scaled about the start explains the revisits as well), and 0.02 with a prior map "
            "(Turbo FeetSLAM rounds), which fixes the scale (bench/RESULTS.md, footslam_calibration.py)"
        ),
    ] = 0.02
    step_noise_sigma_m: Annotated[
        Real,
        Ge(0),
        Le(MAX_STEP_M),
        Field(description="standard deviation of the additive white noise on each step, per axis, m"),
    ] = 0.02
    self_calibrate: Annotated[
        pt.Bool,
        Field(
            description="learn the odometry errors: each particle carries its own heading-noise factor "
            "(log-uniform within heading_rw_prior_factor of heading_rw_sigma_rad), heading drift and "
            "stride scale error, kept by resampling and spread by Liu-West shrinkage (off by default: "
            "better on the calibration bench's buildings, but it turned one office walk's whole map; "
            "bench/RESULTS.md)"
        ),
    ] = False
    heading_rw_prior_factor: Annotated[
        Real,
        Ge(1),
        Le(10),
        Field(description="self-calibration: the heading noise prior spans sigma/f .. sigma*f, factor"),
    ] = 3.0
    heading_drift_prior_sigma_rad: Annotated[
        Real,
        Ge(0),
        Le(0.05),
        Field(
            description="self-calibration: standard deviation of the heading drift prior, rad per step (0 "
            "measured better: a drawn drift turns the later map more than it corrects a real one; "
            "bench/RESULTS.md)"
        ),
    ] = math.radians(0.01)
    calibration_shrinkage: Annotated[
        Real,
        Gt(0),
        Le(1),
        Field(description="self-calibration: Liu-West shrinkage a after each resampling (1: no jitter)"),
    ] = 0.98
    use_walk_sigmas: Annotated[
        pt.Bool,
        Field(
            description="shape each step's heading and step noise by the walk's heading_sigma_rad and "
            "pos_sigma_m (IMU walks) relative to their medians; the two sigmas above keep the level"
        ),
    ] = True
    crossing_reference_prob: Annotated[
        Real,
        Gt(0),
        Le(1),
        Field(
            description="each crossing's eq. 18 factor is divided by this reference probability; 1 gives "
            "eq. 18 "
            "exactly. The default 1/6 (the uniform, map-free transition probability) makes the weight a "
            "likelihood ratio against a uniform random walk, which removes the bias of eq. 18 towards "
            "particles "
            "that cross fewer edges (shrunk scale, grid-aligned headings); see app/engine/footslam/filter.py"
        ),
    ] = 1.0 / 6.0
    ess_threshold_frac: Annotated[
        Real,
        Ge(0),
        Le(1),
        Field(
            description="resample when the effective sample size falls below this fraction of n_particles. "
            "0.3: "
            "fewer resamplings keep more distinct early histories for the loop closures to choose from "
            "(bench/RESULTS.md, footslam_accuracy.py)"
        ),
    ] = 0.3
    resampling: Annotated[Resampling, Field(description="resampling scheme (app/engine/resampling.py)")] = (
        "systematic"
    )
    entropy_stride_steps: Annotated[
        Annotated[Int, Ge(1), Le(MAX_STEPS)] | None,
        Field(
            description="the entropy time series is computed every this many steps (and at step 0 and the "
            "last step); each point costs a few filter steps, more as the map grows; null: every "
            f"{SERIES_STRIDE_STEPS} steps, or every n_steps / {SERIES_POINTS} steps on a walk longer than "
            f"{SERIES_STRIDE_STEPS * SERIES_POINTS} steps"
        ),
    ] = None
    snapshot_steps: Annotated[
        tuple[Annotated[Int, Ge(0), Le(MAX_STEPS)], ...],
        MaxLen(MAX_SNAPSHOTS),
        AfterValidator(_sorted_unique),
        Field(
            description="steps at which to keep a snapshot of the accumulated map (0 = before the first step)"
        ),
    ] = ()

    def stride_steps(self, n_steps: int) -> int:
        """The entropy series' stride for a walk of ``n_steps``: ``entropy_stride_steps``, or by default
        :data:`SERIES_STRIDE_STEPS`, coarser on long walks so that the series keeps about
        :data:`SERIES_POINTS` points and the per-step cost stays flat (bench/RESULTS.md,
        footslam_bench.py)."""
        if self.entropy_stride_steps is not None:
            return int(self.entropy_stride_steps)
        return max(SERIES_STRIDE_STEPS, -(-int(n_steps) // SERIES_POINTS))

    def without_series(self) -> FootSlamParams:
        """These parameters with the entropy series kept at its first and last steps only: for runs
        whose series nobody reads (Turbo's, the localising runs), each skipped point an accumulated
        map (eq. 9) of every particle. The filter's results are the same."""
        return replace(self, entropy_stride_steps=MAX_STEPS)

    def scale_sigma(self, has_prior: bool) -> float:
        """The stride scale spread a run uses: ``scale_sigma_frac``, or when it is null
        :data:`PRIOR_SCALE_SIGMA_FRAC` with a prior map and 0 without (bench/RESULTS.md,
        footslam_calibration.py: a spread without a prior only draws the path's scale at random)."""
        if self.scale_sigma_frac is not None:
            return float(self.scale_sigma_frac)
        return PRIOR_SCALE_SIGMA_FRAC if has_prior else 0.0

    @classmethod
    def from_dict(cls, data: Mapping | None) -> FootSlamParams:
        """Parameters from a JSON-like dict; an unknown key or a bad value raises
        :class:`app.engine.params.ParamsError` (a ValueError) naming the field."""
        return pt.from_dict(cls, data)

    def to_dict(self) -> dict:
        """The parameters as JSON data (what a job stores)."""
        return pt.to_dict(self)


# -- cost estimate --------------------------------------------------------------------------------------
#: Pool bytes per particle (map nodes and leaves, poses, roots and the particle state) and per particle
#: and step as the pools grow: upper bounds of the pools measured on office walks of 300 and 1 400
#: steps, 14.4 KB + 4.4 B per step per particle (bench/RESULTS.md, footslam_bench.py).
_BYTES_PER_PARTICLE = 18_000
_BYTES_PER_PARTICLE_STEP = 8.0
#: Pools and buffers that do not grow with the particles (the smallest pools, the walk's arrays).
_BYTES_FIXED = 4 * 2**20
#: A conservative speed of the filter: particle-steps per second on one worker (footslam_bench.py
#: measured 1.1 M on the loaded 2-core machine and 4 M on an idle one; bench/RESULTS.md).
PARTICLE_STEPS_PER_S = 0.5e6
#: One entropy series point or snapshot costs about this many filter steps (bench/RESULTS.md,
#: footslam_bench.py: 12 ms against 3 ms a step at 10 000 particles).
_STEPS_PER_SERIES_POINT = 4.0
#: Fixed cost of a step whatever the particles (Python around the kernels), seconds.
_SECONDS_PER_STEP = 2e-4
#: A stored map's bytes per hexagon (q, r as int64 and six float64 counts) and the hexagons a step
#: can add at most (the edges it crosses, bounded by the longest step a walk may have).
_MAP_BYTES_PER_HEX = 64


def estimate(params: FootSlamParams, n_steps: int, longest_step_m: float = MAX_STEP_M) -> JobEstimate:
    """Memory (bytes) and time (seconds) of one FootSLAM run over ``n_steps`` steps at most.

    Memory: the particles' map and path pools (``n_particles x (a + b n_steps)`` bytes, the constants
    above), the walk's arrays, the crossing buffers (two chunks of ``4 x 2 x max_crossings`` int64) and the
    snapshots (each a map of at most one hexagon per crossing so far). Time: particle-steps, plus the
    entropy series points and snapshots, at :data:`PARTICLE_STEPS_PER_S`.
    """
    n = params.n_particles
    cap = max_crossings(longest_step_m * 1.5 + 1.0, params.hex_radius_m)
    crossing_buffers = 2 * 4 * 2 * cap * 8
    hexes_at_most = 1 + n_steps * max_crossings(longest_step_m, params.hex_radius_m)
    snapshot_bytes = len(params.snapshot_steps) * hexes_at_most * _MAP_BYTES_PER_HEX
    particles = n * (_BYTES_PER_PARTICLE + _BYTES_PER_PARTICLE_STEP * n_steps)
    walk = n_steps * 10 * 8  # steps, headings, the mean path, ESS and series rows
    memory = _BYTES_FIXED + particles + walk + crossing_buffers + snapshot_bytes
    points = n_steps // params.stride_steps(n_steps) + 2 + len(params.snapshot_steps)
    particle_steps = n * (n_steps + _STEPS_PER_SERIES_POINT * points)
    seconds = particle_steps / PARTICLE_STEPS_PER_S + _SECONDS_PER_STEP * n_steps
    return JobEstimate(
        int(memory),
        float(seconds),
        memory_advice="fewer particles (n_particles), fewer snapshot_steps or a shorter walk",
        time_advice="fewer particles (n_particles), a larger entropy_stride_steps or a shorter walk",
    )
