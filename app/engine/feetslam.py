"""Turbo FeetSLAM: collaborative merging of many walks of one building (paper 5.2.2 and its reference).

Round 0 runs FootSLAM on every walk alone. The maps are ordered by map entropy over their common
hexagon set (5.1.2), lowest first; each in turn is aligned (KL grid search, eq. 35/37) to the map
merged so far and added to it, in the frame of the first map (the common frame). Rounds 1..n re-run
FootSLAM on every walk with a prior made of all the *other* walks' maps, then re-align and re-merge.
The FootSLAM runs of a round are independent and run in parallel processes.

Frames. A transform maps a walk's own frame into the common frame: rotate by ``rotation_rad`` about
the walk's start (the origin of its frame), then translate by ``(tx_m, ty_m)``. Moving a map
re-discretises it (blurring it at angles off multiples of 60 deg), so both steps avoid it where the
maths allows: alignment moves the walk's best *path* and re-counts its crossings
(:func:`alignment.align_path`), and rounds >= 1 run each walk directly in the common frame, starting
at its transform as start pose, with the others' maps as prior there. That is the paper's "prior
transformed into the walk's frame", expressed in the other frame: the same filtering problem, with no
map moved. Re-alignment in rounds >= 1: each walk starts at its transform with a spread of start
poses (``start_position_sigma_m``, ``start_heading_sigma_deg``); the others' map as prior selects
the particles whose start fits. Then the run's best path is aligned once more, locally (within
``realign_rotation_deg`` and ``realign_shift_m``), to that prior by the same KL search; the path and
map moved by the correction, their start pose is the run's estimate of the walk's transform. A start
spread only reaches so far: on the office walks one run settled with its whole path 3.6 m off (every
step, not just the start) and kept that offset in later rounds; the whole-path alignment brought it
to 0.6 m and left the runs that fitted already within 0.1 m of where they were. The last round runs
each walk ``final_runs_per_walk`` times (own seeds): the mean of the runs' estimates is its transform
and the mean of their maps its map (:func:`turbo_steps._combine`). A round that stops early by
``tolerance_bits`` is not known to be the last beforehand and keeps one run per walk.

The reference walk re-aligns too. The first map is drawn from one walk's dead reckoning, so it is
turned (and bent) by that walk's early heading error, which nothing in one walk observes (on the
office walks by up to 6 deg). Against the other walks' consensus its own start pose is found again,
and results are reported in the frame of that pose: the reference walk's own frame, as the transform
truth is defined. The working frame of the rounds (priors, start poses) stays the first map's, so no
map is moved between rounds, except for its scale: the first map also has the reference walk's
stride-scale error, and every walk then stretches its steps by it to fit. Each round's merge scales
every walk's path and map about the walk's own start by the inverse of the walks' mean scale
correction, and leaves the starts where the prior put them (``normalise_scale``; on office seeds 6
and 7 the frames were 1.6-3.7 % too large without it; scaled about the reference start instead,
the starts shrank by about 1 % a round, see :func:`turbo_steps._scaled`).

Ambiguous alignment. A building with symmetries gives the round-0 alignment secondary minima (near
pi in Figure 14) that can score within a few per cent of the best; when one wins by mistake the walk
lands tens of metres off. Minima within ``alternative_margin_frac`` of the best are kept, round 1
runs the walk from each, and the run with the highest marginal likelihood of its steps under the
prior (:attr:`FootSlamResult.log_evidence_nats`) is kept.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields

import numpy as np

from app.engine import alignment, entropy
from app.engine import transition_map as tm
from app.engine.footslam import FootSlamParams
from app.engine.hexgrid import hex_to_point
from app.engine.transition_map import TransitionMap
from app.engine.walk import Walk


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
        out[:, 2] = _wrap(out[:, 2] + self.rotation_rad)
        return out

    def apply_map(self, tmap: TransitionMap) -> TransitionMap:
        return tmap.transformed(self.rotation_rad, self.tx_m, self.ty_m, (0.0, 0.0))

    def compose(self, other: Transform) -> Transform:
        """``self`` after ``other``: the transform that applies ``other`` first."""
        (x, y), = self.apply_points(np.array([[other.tx_m, other.ty_m]]))
        return Transform(float(_wrap(self.rotation_rad + other.rotation_rad)), float(x), float(y))

    def inverse(self) -> Transform:
        c, s = math.cos(-self.rotation_rad), math.sin(-self.rotation_rad)
        return Transform(
            -self.rotation_rad, -(c * self.tx_m - s * self.ty_m), -(s * self.tx_m + c * self.ty_m)
        )

    def as_dict(self) -> dict:
        return {"rotation_rad": self.rotation_rad, "tx_m": self.tx_m, "ty_m": self.ty_m}


def _wrap(a):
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
    #: for round 0's errors (up to ~3 m and ~5 deg on the office walks): with 0.5 m and 1 deg the
    #: start poses hardly moved from round 0's (bench/turbo_accuracy.py)
    start_position_sigma_m: float = 1.0
    start_heading_sigma_deg: float = 8.0
    #: rounds >= 1: each run's best path is re-aligned to its prior within +/- this rotation (degrees,
    #: at 1 deg, refined to 0.5) and +/- this shift (metres) around where the run put it; 0 turns it off
    realign_rotation_deg: float = 10.0
    realign_shift_m: float = 5.0
    #: the last round runs every walk this many times (own seeds) and averages the runs: one run's
    #: start pose is a single posterior draw. From the same round-2 state of the office walks, the
    #: last round's worst transform error over four single runs was 0.58-1.69 m / 1.97-3.61 deg and
    #: 0.94 m / 2.15 deg for their mean (seed 8; seed 7: 0.92-1.85 m, 0.86 m). In the whole bench
    #: the worst heading error fell on seeds 5-7 (2.28 -> 1.41, 2.99 -> 2.13, 2.96 -> 2.17 deg) and
    #: rose on seed 8 (2.68 -> 3.74), whose error is the reference walk's unobservable start heading.
    #: Averaging in every round >= 1 (3 runs) cost 2.5x the time and did no better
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
    number of walks: on 6 simulated office walks the sum made round 1's paths worse than round 0's.
    """
    n = len(common)
    if n < 2:
        return [None] * n
    w = [1.0 / (n - 1)] * (n - 1)
    return [tm.weighted_sum([m for j, m in enumerate(common) if j != i], w) for i in range(n)]


def _entropy_order(maps: Sequence[TransitionMap]) -> list[int]:
    """Indices of maps by map entropy over their common hexagon set (5.1.2), lowest first."""
    padded = tm.common_hexes(list(maps))
    h = [float(entropy.map_entropy(m)) for m in padded]
    return sorted(range(len(maps)), key=lambda i: (h[i], i))


def _extent_m(xy: np.ndarray) -> float:
    return float(np.max(np.hypot(xy[:, 0], xy[:, 1]))) if len(xy) else 0.0


def _map_extent_m(tmap: TransitionMap) -> float:
    x, y = hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1], tmap.hex_radius_m)
    return _extent_m(np.stack([x, y], 1))


def merge_round0(
    outcomes: Sequence[WalkOutcome], params: TurboParams
) -> tuple[TransitionMap, list[Transform], list[int], list[list[Transform]]]:
    """Order by entropy; align each walk's best path to the merged-so-far map; sum in the first frame.

    Also returns each walk's alternatives: other alignment minima (turned beyond three start spreads
    of the best) that score within ``alternative_margin_frac`` of it, such as the secondary minimum
    near pi of a symmetric building (Figure 14). Round 1 runs the walk from each, keeps the likeliest.
    """
    order = _entropy_order([o.map for o in outcomes])
    transforms: list[Transform] = [Transform()] * len(outcomes)
    alternatives: list[list[Transform]] = [[] for _ in outcomes]
    merged = outcomes[order[0]].map
    for i in order[1:]:
        path = outcomes[i].best_path[:, :2]
        shift = params.max_shift_m or min(500.0, _extent_m(path) + _map_extent_m(merged) + 2.0)
        res = alignment.align_path(
            path, merged, rotation_step_deg=params.rotation_step_deg, max_shift_m=shift
        )
        transforms[i] = Transform(res.rotation_rad, res.tx_m, res.ty_m)
        alternatives[i] = _alternatives(res, params)
        merged = tm.sum_maps([merged, transforms[i].apply_map(outcomes[i].map)])
    return merged, transforms, order, alternatives


def realign(path: np.ndarray, prior: TransitionMap, params: TurboParams) -> Transform:
    """The correction that best aligns a run's best path (n+1, 3), already in the common frame, to its
    prior (eq. 35/37): a local KL search about the path's centroid, the identity among the candidates."""
    if params.realign_rotation_deg <= 0 and params.realign_shift_m <= 0:
        return Transform()
    xy = path[:, :2]
    pivot = xy.mean(axis=0)
    span = params.realign_rotation_deg
    res = alignment.align_path(
        xy,
        prior,
        rotations_rad=np.radians(np.arange(-span, span + 0.5, 1.0)),
        max_shift_m=max(params.realign_shift_m, 2 * prior.hex_radius_m),
        pivot_m=pivot,
        secondary_minima=0,
    )
    px, py = float(pivot[0]), float(pivot[1])
    # rotation about the pivot, then the shift
    about_pivot = Transform(res.rotation_rad).compose(Transform(0.0, -px, -py))
    return Transform(0.0, px + res.tx_m, py + res.ty_m).compose(about_pivot)


def _alternatives(res: alignment.PathAlignment, params: TurboParams) -> list[Transform]:
    """The alignment's other candidates worth a round-1 run (see :func:`merge_round0`): turned beyond
    three start spreads of the best. Shifted ones are left to the spread and the later rounds: on the
    office walks a candidate 4 m along a corridor won round 1 over a best 3 m off, with neither
    start within the spread of the truth, and the walk ended 6.7 m off instead of 0.4 m."""
    a0, _, _, s0 = res.candidates[0]
    out: list[Transform] = []
    for a, x, y, score in res.candidates[1:]:
        turned = abs(math.degrees(_wrap(a - a0))) > 3 * params.start_heading_sigma_deg
        close = score <= s0 + params.alternative_margin_frac * abs(s0)
        if turned and close and len(out) < params.max_alternatives:
            out.append(Transform(a, x, y))
    return out


def run_turbo(
    walks: Sequence[Walk],
    params: TurboParams | None = None,
    seed: int = 0,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> TurboResult:
    """Run Turbo FeetSLAM on several walks of one building (see the module docstring).

    The rounds are the steps of :mod:`app.engine.turbo_steps` (which the service fans out as child
    jobs), run here with the FootSLAM runs of a round in parallel processes. Deterministic for a
    seed: every run has its own seed from ``SeedSequence(seed)``. ``progress(fraction, message)`` is
    called after every run; ``cancelled()`` is checked between runs and raises :class:`Cancelled`.
    """
    from app.engine import turbo_steps as steps  # imports this module: a function-level import

    params = params or TurboParams()
    params.validate()
    if len(walks) < 1:
        raise ValueError("Turbo FeetSLAM needs at least one walk")
    n = len(walks)
    total = n * (params.rounds + 1) + 1
    done = 0

    def report(msg):
        if progress is not None:
            progress(min(done / total, 1.0), msg)

    def check():
        if cancelled is not None and cancelled():
            raise Cancelled()

    def run_round(runs) -> list:
        nonlocal done
        tasks = [(walks[x.index], x, params) for x in runs]
        results = []
        if params.processes > 1 and n > 1:
            # spawn, not fork: forking a process whose numba/OpenMP runtime is live is unsafe
            ctx = multiprocessing.get_context("spawn")
            workers = min(params.processes, n)
            with ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_share_cores, initargs=(workers,)
            ) as pool:
                futures = [pool.submit(_run_task, t) for t in tasks]
                try:
                    for f in futures:
                        results.append(f.result())
                        done += n / len(runs)
                        report(f"round {runs[0].round}: FootSLAM {len(results)}/{len(runs)}")
                        check()
                finally:
                    for f in futures:
                        f.cancel()
        else:
            for t in tasks:
                results.append(_run_task(t))
                done += n / len(runs)
                report(f"round {runs[0].round}: FootSLAM {len(results)}/{len(runs)}")
                check()
        return results

    state = outcomes = None
    while state is None or not state.finished:
        check()
        state, outcomes = steps.merge(
            params, state, run_round(steps.round_runs(n, params, seed, state, outcomes))
        )
    done = total
    report("done")
    return steps.result(state, outcomes)


def _share_cores(workers: int) -> None:
    """Give each pool process its share of the cores for numba's threads: oversubscribed, OpenMP
    threads that spin between parallel regions take the CPU from the other processes."""
    import os

    import numba

    numba.set_num_threads(max(1, min(numba.config.NUMBA_NUM_THREADS, (os.cpu_count() or 1) // workers)))


def _run_task(args):
    from app.engine import turbo_steps as steps

    walk, run_, params = args
    return steps.run(walk, run_, params)


class Cancelled(Exception):
    """The caller asked to stop; raised between FootSLAM runs."""


def _figures(r, merged, previous, order, outcomes, frame: Transform) -> RoundFigures:
    """A round's figures: entropies of the merged map, transforms and paths in the reference walk's
    frame (``frame``: its start pose in the working frame)."""
    back = frame.inverse()
    rel = None
    if previous is not None:
        rel = float(entropy.relative_map_entropy(merged, previous))
    return RoundFigures(
        r,
        float(entropy.map_entropy(merged)),
        float(entropy.step_entropy_rate(merged)),
        rel,
        list(order),
        [back.compose(o.transform) for o in outcomes],
        [back.apply_poses(o.path_common()) for o in outcomes],
    )
