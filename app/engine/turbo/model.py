"""Turbo FeetSLAM's data: transforms between walk frames, its parameters, a walk's outcome, a round's
figures and the result; the other-walks prior every round >= 1 runs against."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, ClassVar

import numpy as np
from annotated_types import Ge, Gt, Le
from pydantic import Field
from pydantic.dataclasses import dataclass as pydantic_dataclass

from app.engine import params as pt
from app.engine import transition_map as tm
from app.engine.alignment_params import MIN_ROTATION_STEP_DEG, estimate_path
from app.engine.footslam import FootSlamParams
from app.engine.footslam.params import MAX_PRIOR_WEIGHT
from app.engine.footslam.params import estimate as fs_estimate
from app.engine.params import Bool, Int, JobEstimate, Real
from app.engine.transition_map import TransitionMap


@dataclass(frozen=True)
class Transform:
    """Rigid transform of a walk frame into the common frame (rotation about the origin, then shift)."""

    rotation_rad: float = 0.0
    tx_m: float = 0.0
    ty_m: float = 0.0

    def apply_points(self, xy_m: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        xy = np.asarray(xy_m, np.float64)
        return np.stack([c * xy[:, 0] - s * xy[:, 1] + self.tx_m, s * xy[:, 0] + c * xy[:, 1] + self.ty_m], 1)

    def apply_poses(self, poses: np.ndarray) -> np.ndarray:
        """Poses (n, 3) x_m, y_m, heading_rad moved into the common frame."""
        out = np.array(poses, np.float64, copy=True)
        out[:, :2] = self.apply_points(out[:, :2])
        out[:, 2] = wrap_rad(out[:, 2] + self.rotation_rad)
        return out

    def apply_map(self, tmap: TransitionMap) -> TransitionMap:
        return tmap.transformed(self.rotation_rad, self.tx_m, self.ty_m, (0.0, 0.0))

    def compose(self, other: Transform) -> Transform:
        """``self`` after ``other``: the transform that applies ``other`` first."""
        ((x, y),) = self.apply_points(np.array([[other.tx_m, other.ty_m]]))
        return Transform(float(wrap_rad(self.rotation_rad + other.rotation_rad)), float(x), float(y))

    def inverse(self) -> Transform:
        c, s = math.cos(-self.rotation_rad), math.sin(-self.rotation_rad)
        return Transform(
            -self.rotation_rad, -(c * self.tx_m - s * self.ty_m), -(s * self.tx_m + c * self.ty_m)
        )

    def as_dict(self) -> dict:
        return {"rotation_rad": self.rotation_rad, "tx_m": self.tx_m, "ty_m": self.ty_m}


#: Most Turbo rounds after round 0.
MAX_ROUNDS = 20


def wrap_rad(a):
    """Angles (rad) wrapped into [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@pydantic_dataclass(frozen=True, config=pt.CONFIG)
class TurboParams:
    """Turbo FeetSLAM's parameters (paper 5.2.2); ``footslam`` holds the per-walk filter parameters."""

    LABEL: ClassVar[str] = "Turbo FeetSLAM"

    rounds: Annotated[
        Int, Ge(0), Le(MAX_ROUNDS), Field(description="Turbo rounds after round 0 (each re-runs every walk)")
    ] = 3
    tolerance_bits: Annotated[
        Real,
        Ge(0),
        Le(10),
        Field(
            description="stop early when the merged map's entropy changes by less than this between "
            "rounds, bits"
        ),
    ] = 1e-3
    prior_weight: Annotated[
        Real,
        Gt(0),
        Le(MAX_PRIOR_WEIGHT),
        Field(
            description="weight of the prior (the mean of the other walks' maps) in each walk's FootSLAM "
            "run, dimensionless"
        ),
    ] = 1.0
    rotation_step_deg: Annotated[
        Real,
        Ge(MIN_ROTATION_STEP_DEG),
        Le(90),
        Field(
            description="coarse rotation step of the round-0 alignment, deg (refined to 0.5 deg around the "
            "best candidates)"
        ),
    ] = 2.0
    max_shift_m: Annotated[
        Annotated[Real, Gt(0), Le(500)] | None,
        Field(
            description="largest translation searched when aligning, m; null: large enough for both maps' "
            "extents",
        ),
    ] = None
    start_position_sigma_m: Annotated[
        Real,
        Ge(0),
        Le(20),
        Field(
            description="rounds >= 1 start each walk at its estimated transform with this spread per axis, "
            "m; the "
            "prior map picks the start pose, which re-aligns the walk. Wide enough for round 0's errors "
            "(bench/RESULTS.md, turbo_accuracy.py)"
        ),
    ] = 1.0
    start_heading_sigma_deg: Annotated[
        Real, Ge(0), Le(45), Field(description="rounds >= 1: the spread of each walk's start heading, deg")
    ] = 8.0
    realign_rotation_deg: Annotated[
        Real,
        Ge(0),
        Le(45),
        Field(
            description="rounds >= 1: each run's best path is re-aligned to its prior within +/- this "
            "rotation, "
            "deg (at 1 deg, refined to 0.5); 0 with realign_shift_m 0 turns it off"
        ),
    ] = 10.0
    realign_shift_m: Annotated[
        Real, Ge(0), Le(20), Field(description="rounds >= 1: ... and within +/- this shift, m")
    ] = 5.0
    final_runs_per_walk: Annotated[
        Int,
        Ge(1),
        Le(8),
        Field(
            description="the last round runs every walk this many times (own seeds) and averages the runs "
            "(bench/RESULTS.md, turbo_accuracy.py)"
        ),
    ] = 4
    normalise_scale: Annotated[
        Bool,
        Field(
            description="after each round >= 1, scale every walk's path and map about its start by the "
            "inverse "
            "of the walks' mean stride-scale correction (round 0's map has the reference walker's scale "
            "error)"
        ),
    ] = True
    alternative_margin_frac: Annotated[
        Real,
        Ge(0),
        Le(1),
        Field(
            description="round-0 alignment minima within this fraction of the best score are tried in "
            "round 1 too"
        ),
    ] = 0.05
    min_shared_hexes: Annotated[
        Int,
        Ge(0),
        Le(10_000),
        Field(
            description="round 0 leaves a walk out of the merge when its best alignment shares fewer "
            "hexagons than this with the walks merged so far"
        ),
    ] = 10
    max_shared_relative_entropy_bits: Annotated[
        Real,
        Gt(0),
        Le(1000),
        Field(
            description="... or when that alignment's relative map entropy (eq. 35/37) per shared hexagon, "
            "over the square root of the number of walks merged so far, exceeds this, bits (chosen on "
            "simulated tuning seeds: bench/RESULTS.md, turbo_foreign.py)"
        ),
    ] = 17.5
    max_alternatives: Annotated[
        Int,
        Ge(0),
        Le(3),
        Field(
            description="at most this many alternatives per walk; round 1 keeps the run of highest "
            "marginal likelihood"
        ),
    ] = 2
    processes: Annotated[
        Int,
        Ge(1),
        Le(64),
        Field(
            description="parallel FootSLAM processes per round of run_turbo (1: in this process); the "
            "service's workers are its parallelism and do not use it"
        ),
    ] = 2
    footslam: Annotated[FootSlamParams, Field(description="the FootSLAM parameters of every walk's runs")] = (
        field(default_factory=FootSlamParams)
    )

    @classmethod
    def from_dict(cls, data: Mapping | None) -> TurboParams:
        """Parameters from a JSON-like dict (FootSLAM's under ``footslam``); an unknown key or a bad
        value raises :class:`app.engine.params.ParamsError` (a ValueError) naming the field."""
        return pt.from_dict(cls, data)

    def to_dict(self) -> dict:
        """The parameters as JSON data (what a job stores)."""
        return pt.to_dict(self)


@dataclass
class WalkOutcome:
    """One walk's latest FootSLAM result and its transform into the common frame.

    ``native``: the run was made in the common frame already (rounds >= 1; map and path are there,
    ``transform`` is the estimated start pose: the mean of the runs' re-aligned ones); otherwise map
    and path are in the walk's own frame. The transform is the start pose of the next round's runs.
    """

    map: TransitionMap
    best_path: np.ndarray
    transform: Transform = field(default_factory=Transform)
    native: bool = False
    #: the mean log marginal likelihood of the runs the merge kept (FootSlamResult.log_evidence_nats)
    log_evidence_nats: float = math.nan

    def map_common(self) -> TransitionMap:
        return self.map if self.native else self.transform.apply_map(self.map)

    def path_common(self) -> np.ndarray:
        return self.best_path if self.native else self.transform.apply_poses(self.best_path)


@dataclass
class RoundFigures:
    """A round's figures. Two merged maps: the round's *result*, the walks' maps moved into the common
    frame (the reference walk's, re-gridded) and summed, which is the map written and stored, and the
    round's merge in the *working* frame (the first map's), which the rounds run in and never re-grid."""

    round: int
    #: map entropy (eq. 26) and step entropy rate (eq. 32) of the result map (common frame, as stored)
    map_entropy_bits: float
    step_entropy_rate_bits: float
    #: relative map entropy (eq. 35/37) of this round's working-frame merge to the previous round's
    #: (both in the working frame, so the change is not the frame's); None in round 0
    relative_map_entropy_bits: float | None
    merge_order: list[int]
    transforms: list[Transform]
    #: each walk's best path (n+1, 3) in the common frame after this round
    paths_common: list[np.ndarray]
    #: map entropy and step entropy rate of the working-frame merge; ``tolerance_bits`` compares these
    working_map_entropy_bits: float = math.nan
    working_step_entropy_rate_bits: float = math.nan
    #: the result map these figures are of (None: not kept, e.g. a round read back from a job's record)
    result_map: TransitionMap | None = field(default=None, repr=False)


@dataclass(frozen=True)
class WalkFigures:
    """One walk's figures in the result: its own round-0 map's entropy (eq. 26, its own frame, before
    any prior), the result round's log marginal likelihood (its runs the merge kept), its transform and
    whether it was merged."""

    round0_map_entropy_bits: float | None
    #: None when unknown (an outcome made without its runs' evidence)
    last_round_log_evidence_nats: float | None
    transform: Transform
    merged: bool = True
    #: why the walk was left out of the merged map (None when merged)
    not_merged_reason: str | None = None

    def as_dict(self) -> dict:
        return {
            "round0_map_entropy_bits": self.round0_map_entropy_bits,
            "last_round_log_evidence_nats": self.last_round_log_evidence_nats,
            **self.transform.as_dict(),
            "merged": self.merged,
            "not_merged_reason": self.not_merged_reason,
        }


@dataclass
class TurboResult:
    """The result in the common frame: ``merged_map`` is the sum of the walks' maps there, the map the
    last round's ``map_entropy_bits`` is of."""

    merged_map: TransitionMap
    walks: list[WalkOutcome]
    rounds: list[RoundFigures]
    reference_walk: int
    #: each walk's round-0 map's entropy (its own frame; None for an empty map)
    round0_map_entropy_bits: list[float | None] = field(default_factory=list)
    #: the round whose map, paths and transforms these are (lowest merged map entropy) and why
    result_round: int = -1
    result_reason: str = ""
    #: why each walk was left out of the merge (None: merged)
    not_merged: list[str | None] = field(default_factory=list)
    #: the last round's merged map (the result's when ``result_round`` is the last)
    last_round_map: TransitionMap | None = None

    def __post_init__(self) -> None:
        if self.result_round < 0 and self.rounds:
            self.result_round = self.rounds[-1].round

    def transforms(self) -> list[Transform]:
        return [w.transform for w in self.walks]

    def walk_figures(self) -> list[WalkFigures]:
        """Each walk's figures (of the result round); a walk left out of ``merged_map`` says why."""
        h0 = self.round0_map_entropy_bits or [None] * len(self.walks)
        reasons = self.not_merged or [None] * len(self.walks)
        out = []
        for h, w, why in zip(h0, self.walks, reasons, strict=True):
            evidence = None if math.isnan(w.log_evidence_nats) else float(w.log_evidence_nats)
            out.append(WalkFigures(h, evidence, w.transform, why is None, why))
        return out


def other_walks_priors(common: Sequence[TransitionMap]) -> list[TransitionMap | None]:
    """Each walk's prior: the mean of the *other* walks' maps in the common frame (never its own).

    The mean, not the sum, so the prior's strength (times ``prior_weight``) does not grow with the
    number of walks (with the sum, round 1's paths came out worse than round 0's: bench/RESULTS.md,
    turbo_accuracy.py).
    """
    n = len(common)
    if n < 2:
        return [None] * n
    w = [1.0 / (n - 1)] * (n - 1)
    return [tm.weighted_sum([m for j, m in enumerate(common) if j != i], w) for i in range(n)]


def mean_pose(poses: np.ndarray) -> Transform:
    """The mean of poses (k, 3) x_m, y_m, heading_rad as a transform: mean position, circular mean heading."""
    heading = float(np.angle(np.mean(np.exp(1j * poses[:, 2]))))
    return Transform(heading, float(poses[:, 0].mean()), float(poses[:, 1].mean()))


# -- cost estimate --------------------------------------------------------------------------------------
def runs_per_walk(params: TurboParams) -> int:
    """FootSLAM runs of one walk at most: one in each round before the last, ``final_runs_per_walk`` in
    the last, and round 1's alternatives (``max_alternatives`` candidates, each repeated like the walk)."""
    if params.rounds == 0:
        return 1
    final = params.final_runs_per_walk
    alternatives = params.max_alternatives * (final if params.rounds == 1 else 1)
    return params.rounds + final + alternatives


def estimate(params: TurboParams, walk_steps: Sequence[int]) -> JobEstimate:
    """Memory (bytes) and time (seconds on one worker) of a Turbo FeetSLAM job over walks of these
    numbers of steps: every FootSLAM run (:func:`runs_per_walk` per walk,
    :func:`app.engine.footslam.params.estimate`) and every path alignment (round 0's of each walk but
    the first, a re-alignment after each run of rounds >= 1: :func:`app.engine.alignment_params.
    estimate_path`). Memory is the largest single part: the service runs each FootSLAM run as its
    own child job, one at a time per worker."""
    fs = params.footslam
    total = JobEstimate(0, 0.0, "", "")
    per_walk = runs_per_walk(params)
    merged_steps = sum(walk_steps)
    for i, steps in enumerate(walk_steps):
        run_fs = fs_estimate(fs, steps)
        total = total + JobEstimate(
            run_fs.memory_bytes,
            per_walk * run_fs.seconds,
            "fewer particles (footslam.n_particles)",
            "fewer particles (footslam.n_particles), fewer rounds or final_runs_per_walk, or fewer walks",
        )
        if i > 0:
            shift = params.max_shift_m or 500.0
            total = total + estimate_path(
                params.rotation_step_deg, shift, fs.hex_radius_m, steps, merged_steps
            )
        if params.rounds > 0 and (params.realign_rotation_deg > 0 or params.realign_shift_m > 0):
            realign = estimate_path(
                1.0,
                max(params.realign_shift_m, 2 * fs.hex_radius_m),
                fs.hex_radius_m,
                steps,
                merged_steps,
                rotations=2 * math.ceil(params.realign_rotation_deg) + 1,
            )
            total = total + JobEstimate(
                realign.memory_bytes,
                (per_walk - 1) * realign.seconds,
                "a smaller realign_rotation_deg or realign_shift_m",
                "a smaller realign_rotation_deg or realign_shift_m, or fewer rounds",
            )
    return total
