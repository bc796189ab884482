"""Turbo FeetSLAM (paper 5.2.2) cut into rounds that can run elsewhere: the FootSLAM runs of a round
(:func:`round_runs`, :func:`run`) and the merge that ends the round (:func:`merge`).

Composed in order (:func:`run_in_steps`) the steps give exactly :func:`feetslam.run_turbo` for the same
seed: the same per-run seeds ``SeedSequence(seed).spawn(n * (rounds + 1))[r * n + i]``, the same start
poses, start spreads and priors, the same alignment, merge order and early stop, all taken from
app/engine/feetslam.py. The service runs each :class:`Run` as a child job on any worker and the merge
in the parent job; :class:`TurboState` is what the parent keeps between rounds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from app.engine import feetslam as turbo
from app.engine import transition_map as tm
from app.engine.feetslam import RoundFigures, Transform, TurboParams, TurboResult, WalkOutcome
from app.engine.footslam import FootSlamParams, run_footslam
from app.engine.transition_map import TransitionMap
from app.engine.walk import Walk


@dataclass(frozen=True)
class Run:
    """One FootSLAM run of a round: walk ``index`` of round ``round``, its seed, start and prior."""

    round: int
    index: int
    seed: int
    #: the start pose in the common frame (rounds >= 1), None in round 0 (the walk's own frame)
    start: Transform | None
    #: the other walks' maps in the common frame (rounds >= 1 with several walks), else None
    prior: TransitionMap | None
    #: start from a spread of poses around ``start`` (rounds >= 1)
    spread_start: bool = False
    #: 0: the walk's transform; k >= 1: its k-th round-0 alternative (round 1 only)
    candidate: int = 0
    #: which of the walk's ``final_runs_per_walk`` runs from that start (last round), each with its own seed
    repeat: int = 0


@dataclass(frozen=True)
class RunResult:
    """What a run gives the merge: the accumulated map (eq. 9), the best particle's path (rounds >= 1:
    re-aligned, its start the run's estimate of the walk's transform), the run's marginal likelihood
    and the best particle's scale correction."""

    map: TransitionMap
    best_path: np.ndarray
    #: the run's log marginal likelihood (FootSlamResult.log_evidence_nats): picks among candidates
    log_evidence_nats: float = 0.0
    #: the best particle's stride scale correction (FootSlamResult.best_scale_error_frac)
    scale_error_frac: float = 0.0


@dataclass
class TurboState:
    """Everything the next round and the final result need after the merge of round ``round``."""

    round: int
    #: each walk's transform into the common frame: the start pose of its next run
    transforms: list[Transform]
    merged: TransitionMap
    reference: int
    figures: list[RoundFigures]
    finished: bool
    #: the reference walk's estimated start pose in the working frame (the first map's frame) after
    #: this round; results are reported in the frame this pose defines (see :func:`result`)
    frame: Transform = Transform()
    #: each walk's round-0 alignment alternatives, tried in round 1 (see feetslam.merge_round0)
    alternatives: list[list[Transform]] = field(default_factory=list)


def run_seed(seed: int, n_walks: int, rounds: int, r: int, i: int, repeat: int = 0) -> int:
    """The seed of walk ``i``'s FootSLAM run ``repeat`` in round ``r``, as :func:`feetslam.run_turbo`
    draws it: repeat 0 from ``SeedSequence(seed).spawn(...)``, the others from that one's children."""
    seq = np.random.SeedSequence(seed).spawn(n_walks * (rounds + 1))[r * n_walks + i]
    if repeat:
        seq = seq.spawn(repeat)[repeat - 1]
    return int(seq.generate_state(1)[0])


def priors(outcomes: Sequence[WalkOutcome]) -> list[TransitionMap | None]:
    """Each walk's prior for the next round: the *other* walks' maps in the common frame (their mean)."""
    return turbo.other_walks_priors([o.map_common() for o in outcomes])


def round_runs(
    n_walks: int,
    params: TurboParams,
    seed: int,
    state: TurboState | None,
    outcomes: Sequence[WalkOutcome] | None = None,
) -> list[Run]:
    """The runs of the round after ``state`` (round 0 when ``state`` is None); rounds >= 1 need the
    last round's ``outcomes`` for the priors."""
    r = 0 if state is None else state.round + 1
    if r == 0:
        return [Run(0, i, run_seed(seed, n_walks, params.rounds, 0, i), None, None) for i in range(n_walks)]
    if outcomes is None:
        raise ValueError("rounds >= 1 need the previous round's outcomes for their priors")
    prior_maps = priors(outcomes)
    return [
        Run(r, i, run_seed(seed, n_walks, params.rounds, r, i, k), start, prior_maps[i], True, c, k)
        for i, c, k, start in _round_keys(r, n_walks, params, state)
    ]


def _round_keys(r: int, n_walks: int, params: TurboParams, state: TurboState):
    """(walk, candidate, repeat, start pose) of every run of round ``r`` >= 1, in the order of the runs:
    the walks' own starts first, repeat by repeat (``final_runs_per_walk`` repeats in the last round,
    one in the others), then round 1's alternatives the same way. A walk's repeats and its candidates'
    share seeds (common random numbers: candidates differ by start only)."""
    repeats = params.final_runs_per_walk if r == params.rounds else 1
    keys = [(i, 0, k, state.transforms[i]) for k in range(repeats) for i in range(n_walks)]
    if r == 1:
        keys += [
            (i, c, k, alt)
            for k in range(repeats)
            for i, alts in enumerate(state.alternatives)
            for c, alt in enumerate(alts, 1)
        ]
    return keys


def footslam_params(params: TurboParams, spread_start: bool) -> FootSlamParams:
    """The filter parameters of a run: with the Turbo start spread for re-aligned walks (rounds >= 1)."""
    if not spread_start:
        return params.footslam
    return replace(
        params.footslam,
        initial_position_sigma_m=params.start_position_sigma_m,
        initial_heading_sigma_rad=math.radians(params.start_heading_sigma_deg),
    )


def run(walk: Walk, run_: Run, params: TurboParams, progress=None) -> RunResult:
    """One FootSLAM run, from the run's start pose (if any) with its prior, its best path then re-aligned
    to the prior (:func:`feetslam.realign`); ``progress(status)`` per step."""
    start = run_.start
    placed = walk.with_start(start.tx_m, start.ty_m, start.rotation_rad) if start is not None else walk
    fs_params = footslam_params(params, run_.spread_start)
    res = run_footslam(placed, fs_params, run_.seed, run_.prior, params.prior_weight, progress)
    tmap, path = res.accumulated_map, res.best_path
    if run_.prior is not None:  # rounds >= 1: re-align the whole path to the others' map (feetslam docs)
        fix = turbo.realign(path, run_.prior, params)
        if fix != Transform():
            tmap, path = fix.apply_map(tmap), fix.apply_poses(path)
    return RunResult(tmap, path, res.log_evidence_nats, res.best_scale_error_frac)


def merge(
    params: TurboParams, state: TurboState | None, results: Sequence[RunResult]
) -> tuple[TurboState, list[WalkOutcome]]:
    """End a round: align, merge and measure the round's ``results`` (in walk order).

    Round 0 orders the maps by entropy and aligns each to the merged-so-far map; in rounds >= 1 each
    walk's new transform is its best particle's start pose, and the maps are summed (see
    :mod:`app.engine.feetslam`). Returns the new state and the walks' outcomes of this round.
    """
    if state is None:
        outcomes = [WalkOutcome(r.map, r.best_path, Transform(), native=False) for r in results]
        merged, transforms, order, alternatives = turbo.merge_round0(outcomes, params)
        for o, t in zip(outcomes, transforms, strict=True):
            o.transform = t
        reference = order[0]
        figures = [turbo._figures(0, merged, None, order, outcomes, Transform())]
        new = TurboState(
            0, list(transforms), merged, reference, figures, params.rounds == 0, alternatives=alternatives
        )
        return new, outcomes
    r = state.round + 1
    outcomes, scales = _combine(r, params, state, results)
    if params.normalise_scale:
        # round 0's map has the reference walker's stride scale, which the others' corrections
        # follow; each correction has prior mean 0, so their mean is the frame's scale error
        outcomes = _scaled(outcomes, 1.0 / float(np.exp(np.mean(np.log1p(scales)))))
    merged = tm.sum_maps([o.map_common() for o in outcomes])
    ordered = turbo._entropy_order([o.map for o in outcomes])
    order = [state.reference] + [i for i in ordered if i != state.reference]
    frame = outcomes[state.reference].transform
    figures = [*state.figures, turbo._figures(r, merged, state.merged, order, outcomes, frame)]
    converged = abs(figures[-1].map_entropy_bits - figures[-2].map_entropy_bits) < params.tolerance_bits
    transforms = [o.transform for o in outcomes]
    finished = r == params.rounds or converged
    new = TurboState(r, transforms, merged, state.reference, figures, finished, frame)
    return new, outcomes


def _combine(
    r: int, params: TurboParams, state: TurboState, results: Sequence[RunResult]
) -> tuple[list[WalkOutcome], list[float]]:
    """Each walk's outcome of round ``r`` >= 1 from its runs (in :func:`round_runs`' order).

    Of a walk's candidates (round 1) the one of highest mean log marginal likelihood over its repeats.
    Its repeats sample the same posterior, so they are averaged: the transform is the mean of their
    (re-aligned) start poses, the map the mean of their maps (eq. 9 over all their particles), the path
    the likeliest repeat's; also each walk's mean scale correction. One run's start pose is a single
    draw (the filter's paths coalesce early): from one round-2 state of office seed 8, four runs'
    worst errors were 0.6-1.7 m, their mean's 0.9 m.
    """
    keys = _round_keys(r, len(state.transforms), params, state)
    if len(results) != len(keys):
        raise ValueError(f"round {r} has {len(keys)} runs, got {len(results)} results")
    groups: dict[tuple[int, int], list[RunResult]] = {}
    for (i, c, _, _), res in zip(keys, results, strict=True):
        groups.setdefault((i, c), []).append(res)
    outcomes, scales = [], []
    for i in range(len(state.transforms)):
        runs = max(
            (g for (j, _), g in groups.items() if j == i),
            key=lambda g: float(np.mean([x.log_evidence_nats for x in g])),
        )
        mean_start = mean_pose(np.array([x.best_path[0] for x in runs]))
        k = len(runs)
        tmap = runs[0].map if k == 1 else tm.weighted_sum([x.map for x in runs], [1 / k] * k)
        best = max(runs, key=lambda x: x.log_evidence_nats)
        outcomes.append(WalkOutcome(tmap, best.best_path, mean_start, native=True))
        scales.append(float(np.mean([x.scale_error_frac for x in runs])))
    return outcomes, scales


def mean_pose(poses: np.ndarray) -> Transform:
    """The mean of poses (k, 3) x_m, y_m, heading_rad as a transform: mean position, circular mean heading."""
    heading = float(np.angle(np.mean(np.exp(1j * poses[:, 2]))))
    return Transform(heading, float(poses[:, 0].mean()), float(poses[:, 1].mean()))


def _scaled(outcomes: Sequence[WalkOutcome], factor: float) -> list[WalkOutcome]:
    """The outcomes (native, in the working frame) with each path and map scaled by ``factor`` about
    the walk's own start; the starts (transforms) stay where the prior placed them. The scale
    correction is a property of a path's strides. Scaling the starts too, about one walk's, shrank
    the frame every round by the ~1 % the paths came out larger than their prior (office seed 1:
    0.9911, 0.9829, 0.9740 in rounds 1-3, the walkers' mean scale being 0.9997; with own starts
    0.9966, 0.9998, 1.0009)."""
    if factor == 1.0:
        return list(outcomes)
    out = []
    for o in outcomes:
        t = o.transform
        p = np.array([t.tx_m, t.ty_m])
        path = o.best_path.copy()
        path[:, :2] = p + factor * (path[:, :2] - p)
        out.append(WalkOutcome(o.map.scaled(factor, (t.tx_m, t.ty_m)), path, t, native=True))
    return out


def result(state: TurboState, outcomes: Sequence[WalkOutcome]) -> TurboResult:
    """The Turbo FeetSLAM result once ``state.finished``, in the reference walk's frame."""
    back = state.frame.inverse()
    walks = [
        WalkOutcome(
            back.apply_map(o.map_common()), back.apply_poses(o.path_common()), back.compose(o.transform), True
        )
        for o in outcomes
    ]
    merged = tm.sum_maps([o.map for o in walks])  # the walks' maps moved, summed: the merge in that frame
    return TurboResult(merged, walks, list(state.figures), state.reference)


def run_in_steps(walks: Sequence[Walk], params: TurboParams, seed: int = 0) -> TurboResult:
    """The rounds one after another in this process: the composition the service distributes."""
    params.validate()
    state, outcomes = None, None
    while state is None or not state.finished:
        runs = round_runs(len(walks), params, seed, state, outcomes)
        results = [run(walks[x.index], x, params) for x in runs]
        state, outcomes = merge(params, state, results)
    return result(state, outcomes)
