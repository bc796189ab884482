"""Turbo FeetSLAM's data: transforms between walk frames, its parameters, a walk's outcome, a round's
figures and the result; the other-walks prior every round >= 1 runs against."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np

from app.engine import transition_map as tm
from app.engine.footslam import FootSlamParams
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
        (x, y), = self.apply_points(np.array([[other.tx_m, other.ty_m]]))
        return Transform(float(wrap_rad(self.rotation_rad + other.rotation_rad)), float(x), float(y))

    def inverse(self) -> Transform:
        c, s = math.cos(-self.rotation_rad), math.sin(-self.rotation_rad)
        return Transform(
            -self.rotation_rad, -(c * self.tx_m - s * self.ty_m), -(s * self.tx_m + c * self.ty_m)
        )

    def as_dict(self) -> dict:
        return {"rotation_rad": self.rotation_rad, "tx_m": self.tx_m, "ty_m": self.ty_m}


def wrap_rad(a):
    """Angles (rad) wrapped into [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class TurboParams:
    """Turbo FeetSLAM settings; ``footslam`` holds the per-walk filter parameters."""

    rounds: int = 3
    #: stop early when the merged map's entropy changes by less than this (bits) between rounds
    tolerance_bits: float = 1e-3
    #: weight of the prior (the mean of the other walks' maps) in each walk's FootSLAM run
    prior_weight: float = 1.0
    #: coarse rotation step of the round-0 alignment (refined to 0.5 deg around the best candidates)
    rotation_step_deg: float = 2.0
    #: largest translation searched when aligning; None: large enough for both maps' extents
    max_shift_m: float | None = None
    #: rounds >= 1 start each walk at its estimated transform with this spread (per axis, metres, and
    #: heading, degrees); the prior map picks the start pose, which re-aligns the walk. Wide enough
    #: for round 0's errors: a narrow spread leaves the start poses where round 0 put them
    #: (bench/RESULTS.md, turbo_accuracy.py)
    start_position_sigma_m: float = 1.0
    start_heading_sigma_deg: float = 8.0
    #: rounds >= 1: each run's best path is re-aligned to its prior within +/- this rotation (degrees,
    #: at 1 deg, refined to 0.5) and +/- this shift (metres) around where the run put it; 0 turns it off
    realign_rotation_deg: float = 10.0
    realign_shift_m: float = 5.0
    #: the last round runs every walk this many times (own seeds) and averages the runs: one run's
    #: start pose is a single posterior draw; averaging in every round >= 1 cost more time and did no
    #: better (bench/RESULTS.md, turbo_accuracy.py)
    final_runs_per_walk: int = 4
    #: after each round >= 1, scale every walk's path and map about its start by the inverse of the
    #: walks' mean stride-scale correction: round 0's map has the reference walk's own scale error
    #: (one walker's, 2 % sd in the simulator), which no walk can see; every walk's correction has
    #: prior mean 0, so their mean is the frame's scale and what is left is the walkers' mean error
    normalise_scale: bool = True
    #: round-0 alignment minima within this fraction of the best score are tried in round 1 too ...
    alternative_margin_frac: float = 0.05
    #: ... at most this many per walk; round 1 keeps the run of highest marginal likelihood
    max_alternatives: int = 2
    #: parallel FootSLAM processes per round (1: run in this process)
    processes: int = 2
    footslam: FootSlamParams = field(default_factory=FootSlamParams)

    @classmethod
    def from_dict(cls, data: dict | None) -> TurboParams:
        data = dict(data or {})
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown Turbo FeetSLAM parameter(s): {', '.join(sorted(unknown))}")
        fs = data.pop("footslam", None)
        params = cls(**data, footslam=FootSlamParams.from_dict(fs or {}))
        params.validate()
        return params

    def validate(self) -> None:
        if not (isinstance(self.rounds, int) and 0 <= self.rounds <= 20):
            raise ValueError("rounds must be an integer from 0 to 20")
        if not (self.tolerance_bits >= 0 and math.isfinite(self.tolerance_bits)):
            raise ValueError("tolerance_bits must be a finite number >= 0")
        if not (self.prior_weight > 0 and math.isfinite(self.prior_weight)):
            raise ValueError("prior_weight must be a positive finite number")
        if not (0 < self.rotation_step_deg <= 90):
            raise ValueError("rotation_step_deg must be in (0, 90]")
        if self.max_shift_m is not None and not (0 < self.max_shift_m <= 500):
            raise ValueError("max_shift_m must be in (0, 500] m or null")
        if not (0 <= self.start_position_sigma_m <= 20 and 0 <= self.start_heading_sigma_deg <= 45):
            raise ValueError(
                "start_position_sigma_m must be in [0, 20] m and start_heading_sigma_deg in [0, 45]"
            )
        if not (0 <= self.realign_rotation_deg <= 45 and 0 <= self.realign_shift_m <= 20):
            raise ValueError("realign_rotation_deg must be in [0, 45] and realign_shift_m in [0, 20] m")
        if not (isinstance(self.final_runs_per_walk, int) and 1 <= self.final_runs_per_walk <= 8):
            raise ValueError("final_runs_per_walk must be an integer from 1 to 8")
        if not isinstance(self.normalise_scale, bool):
            raise ValueError("normalise_scale must be true or false")
        if not (0 <= self.alternative_margin_frac <= 1):
            raise ValueError("alternative_margin_frac must be in [0, 1]")
        if not (isinstance(self.max_alternatives, int) and 0 <= self.max_alternatives <= 3):
            raise ValueError("max_alternatives must be an integer from 0 to 3")
        if not (isinstance(self.processes, int) and 1 <= self.processes <= 64):
            raise ValueError("processes must be an integer from 1 to 64")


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

    def map_common(self) -> TransitionMap:
        return self.map if self.native else self.transform.apply_map(self.map)

    def path_common(self) -> np.ndarray:
        return self.best_path if self.native else self.transform.apply_poses(self.best_path)


@dataclass
class RoundFigures:
    round: int
    map_entropy_bits: float
    step_entropy_rate_bits: float
    #: relative map entropy (eq. 35/37) of this round's merged map to the previous round's; None in round 0
    relative_map_entropy_bits: float | None
    merge_order: list[int]
    transforms: list[Transform]
    #: each walk's best path (n+1, 3) in the common frame after this round
    paths_common: list[np.ndarray]


@dataclass
class TurboResult:
    merged_map: TransitionMap
    walks: list[WalkOutcome]
    rounds: list[RoundFigures]
    reference_walk: int

    def transforms(self) -> list[Transform]:
        return [w.transform for w in self.walks]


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
