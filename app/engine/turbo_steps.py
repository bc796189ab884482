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


@dataclass(frozen=True)
class RunResult:
    """What a run gives the merge: the accumulated map (eq. 9), the best particle's path (its start is
    the walk's transform after rounds >= 1) and the run's marginal likelihood."""

    map: TransitionMap
    best_path: np.ndarray
    #: the run's log marginal likelihood (FootSlamResult.log_evidence_nats): picks among candidates
    log_evidence_nats: float = 0.0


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


def run_seed(seed: int, n_walks: int, rounds: int, r: int, i: int) -> int:
    """The seed of walk ``i``'s FootSLAM run in round ``r``, as :func:`feetslam.run_turbo` draws it."""
    seeds = np.random.SeedSequence(seed).spawn(n_walks * (rounds + 1))
    return int(seeds[r * n_walks + i].generate_state(1)[0])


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
    seeds = [run_seed(seed, n_walks, params.rounds, r, i) for i in range(n_walks)]
    starts = state.transforms
    runs = [Run(r, i, seeds[i], starts[i], prior_maps[i], spread_start=True) for i in range(n_walks)]
    if r == 1:  # the alternatives after the walks' own runs, with the same seed (common random numbers)
        runs += [
            Run(r, i, seeds[i], alt, prior_maps[i], spread_start=True, candidate=k)
            for i, alts in enumerate(state.alternatives)
            for k, alt in enumerate(alts, 1)
        ]
    return runs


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
    """One FootSLAM run, from the run's start pose (if any) with its prior; ``progress(status)`` per step."""
    start = run_.start
    placed = walk.with_start(start.tx_m, start.ty_m, start.rotation_rad) if start is not None else walk
    fs_params = footslam_params(params, run_.spread_start)
    res = run_footslam(placed, fs_params, run_.seed, run_.prior, params.prior_weight, progress)
    return RunResult(res.accumulated_map, res.best_path, res.log_evidence_nats)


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
    results = _likeliest(results, state.alternatives if r == 1 else [])
    # rounds >= 1 ran in the common frame: the best particle's start pose is the walk's transform
    outcomes = [
        WalkOutcome(res.map, res.best_path, _start_pose(res.best_path), native=True) for res in results
    ]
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


def _likeliest(results: Sequence[RunResult], alternatives: Sequence[Sequence[Transform]]) -> list[RunResult]:
    """Per walk the run of highest marginal likelihood: its own (``results[:n]``) or an alternative's
    (the rest, in :func:`round_runs`' order)."""
    n = len(alternatives) if alternatives else len(results)
    best = list(results[:n])
    rest = iter(results[n:])
    for i, alts in enumerate(alternatives):
        for _ in alts:
            res = next(rest)
            if res.log_evidence_nats > best[i].log_evidence_nats:
                best[i] = res
    return best


def _start_pose(best_path: np.ndarray) -> Transform:
    return Transform(float(best_path[0, 2]), float(best_path[0, 0]), float(best_path[0, 1]))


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
