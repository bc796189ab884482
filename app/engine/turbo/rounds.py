"""Turbo FeetSLAM's rounds (paper 5.2.2) as steps that can run elsewhere: the FootSLAM runs of a round
(:func:`round_runs`, :func:`run`), the merge that ends it (:func:`merge`) and the result (:func:`result`).

:func:`app.engine.turbo.runner.run_turbo` is the loop over these steps in one process, its runs in a
process pool; the service runs each :class:`Run` as a child job on any worker and the merge in the
parent job, :class:`TurboState` being what the parent keeps between rounds. Every run's seed comes
from ``SeedSequence(seed)`` (:func:`run_seed`), so both give the same result for a seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from app.engine import alignment, entropy
from app.engine import transition_map as tm
from app.engine.cancel import CancelCheck, check
from app.engine.footslam import FootSlamParams, run_footslam
from app.engine.hexgrid import hex_to_point
from app.engine.transition_map import TransitionMap
from app.engine.turbo.model import (
    RoundFigures,
    Transform,
    TurboParams,
    TurboResult,
    WalkOutcome,
    mean_pose,
    other_walks_priors,
    wrap_rad,
)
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
    #: the filter's effective sample size after the last step and its lowest, particles (NaN: unknown)
    ess_final: float = math.nan
    ess_min: float = math.nan
    #: how many times the run resampled its particles (-1: unknown)
    resamplings: int = -1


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
    #: each walk's round-0 alignment alternatives, tried in round 1 (see :func:`merge_round0`)
    alternatives: list[list[Transform]] = field(default_factory=list)
    #: each walk's round-0 map's entropy (eq. 26, its own frame; None for an empty map)
    walk_map_entropy_bits: list[float | None] = field(default_factory=list)


def run_seed(seed: int, n_walks: int, rounds: int, r: int, i: int, repeat: int = 0) -> int:
    """The seed of walk ``i``'s FootSLAM run ``repeat`` in round ``r``, as :func:`runner.run_turbo`
    draws it: repeat 0 from ``SeedSequence(seed).spawn(...)``, the others from that one's children."""
    seq = np.random.SeedSequence(seed).spawn(n_walks * (rounds + 1))[r * n_walks + i]
    if repeat:
        seq = seq.spawn(repeat)[repeat - 1]
    return int(seq.generate_state(1)[0])


def priors(outcomes: Sequence[WalkOutcome]) -> list[TransitionMap | None]:
    """Each walk's prior for the next round: the *other* walks' maps in the common frame (their mean)."""
    return other_walks_priors([o.map_common() for o in outcomes])


def round_runs(
    n_walks: int,
    params: TurboParams,
    seed: int,
    state: TurboState | None,
    outcomes: Sequence[WalkOutcome] | None = None,
) -> list[Run]:
    """The runs of the round after ``state`` (round 0 when ``state`` is None); rounds >= 1 need the
    last round's ``outcomes`` for the priors."""
    if state is None:
        return [Run(0, i, run_seed(seed, n_walks, params.rounds, 0, i), None, None) for i in range(n_walks)]
    r = state.round + 1
    if outcomes is None:
        raise ValueError("rounds >= 1 need the previous round's outcomes for their priors")
    prior_maps = priors(outcomes)
    return [
        Run(r, i, run_seed(seed, n_walks, params.rounds, r, i, k), start, prior_maps[i], True, c, k)
        for i, c, k, start in round_keys(r, n_walks, params, state)
    ]


def round_keys(r: int, n_walks: int, params: TurboParams, state: TurboState):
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


def run(
    walk: Walk, run_: Run, params: TurboParams, progress=None, cancelled: CancelCheck = None
) -> RunResult:
    """One FootSLAM run, from the run's start pose (if any) with its prior, its best path then re-aligned
    to the prior (:func:`realign`); ``progress(status)`` per step, ``cancelled()`` checked throughout
    (raises :class:`app.engine.cancel.Cancelled`)."""
    start = run_.start
    placed = walk.with_start(start.tx_m, start.ty_m, start.rotation_rad) if start is not None else walk
    fs_params = footslam_params(params, run_.spread_start)
    res = run_footslam(placed, fs_params, run_.seed, run_.prior, params.prior_weight, progress, cancelled)
    tmap, path = res.accumulated_map, res.best_path
    if run_.prior is not None:  # rounds >= 1: re-align the whole path to the others' map
        fix = realign(path, run_.prior, params, cancelled)
        if fix != Transform():
            tmap, path = fix.apply_map(tmap), fix.apply_poses(path)
    ess = res.ess
    return RunResult(
        tmap,
        path,
        res.log_evidence_nats,
        res.best_scale_error_frac,
        float(ess[-1]) if len(ess) else math.nan,
        float(ess.min()) if len(ess) else math.nan,
        int(len(res.resample_steps)),
    )


def entropy_order(maps: Sequence[TransitionMap]) -> list[int]:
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
    outcomes: Sequence[WalkOutcome], params: TurboParams, cancelled: CancelCheck = None
) -> tuple[TransitionMap, list[Transform], list[int], list[list[Transform]]]:
    """Order by entropy; align each walk's best path to the merged-so-far map; sum in the first frame.

    Also returns each walk's alternatives: other alignment minima (turned beyond three start spreads
    of the best) that score within ``alternative_margin_frac`` of it, such as the secondary minimum
    near pi of a symmetric building (Figure 14). Round 1 runs the walk from each, keeps the likeliest.
    """
    order = entropy_order([o.map for o in outcomes])
    transforms: list[Transform] = [Transform()] * len(outcomes)
    alternatives: list[list[Transform]] = [[] for _ in outcomes]
    merged = outcomes[order[0]].map
    for i in order[1:]:
        path = outcomes[i].best_path[:, :2]
        shift = params.max_shift_m or min(500.0, _extent_m(path) + _map_extent_m(merged) + 2.0)
        res = alignment.align_path(
            path, merged, rotation_step_deg=params.rotation_step_deg, max_shift_m=shift, cancelled=cancelled
        )
        transforms[i] = Transform(res.rotation_rad, res.tx_m, res.ty_m)
        alternatives[i] = _alternatives(res, params)
        merged = tm.sum_maps([merged, transforms[i].apply_map(outcomes[i].map)])
    return merged, transforms, order, alternatives


def realign(
    path: np.ndarray, prior: TransitionMap, params: TurboParams, cancelled: CancelCheck = None
) -> Transform:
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
        cancelled=cancelled,
    )
    px, py = float(pivot[0]), float(pivot[1])
    # rotation about the pivot, then the shift
    about_pivot = Transform(res.rotation_rad).compose(Transform(0.0, -px, -py))
    return Transform(0.0, px + res.tx_m, py + res.ty_m).compose(about_pivot)


def _alternatives(res: alignment.PathAlignment, params: TurboParams) -> list[Transform]:
    """The alignment's other candidates worth a round-1 run (see :func:`merge_round0`): turned beyond
    three start spreads of the best. Shifted ones are left to the spread and the later rounds: a
    shifted candidate can win round 1 with neither start near the truth (bench/RESULTS.md,
    turbo_accuracy.py)."""
    a0, _, _, s0 = res.candidates[0]
    out: list[Transform] = []
    for a, x, y, score in res.candidates[1:]:
        turned = abs(math.degrees(wrap_rad(a - a0))) > 3 * params.start_heading_sigma_deg
        close = score <= s0 + params.alternative_margin_frac * abs(s0)
        if turned and close and len(out) < params.max_alternatives:
            out.append(Transform(a, x, y))
    return out


def merge(
    params: TurboParams,
    state: TurboState | None,
    results: Sequence[RunResult],
    cancelled: CancelCheck = None,
) -> tuple[TurboState, list[WalkOutcome]]:
    """End a round: align, merge and measure the round's ``results`` (in walk order).

    Round 0 orders the maps by entropy and aligns each to the merged-so-far map; in rounds >= 1 each
    walk's new transform is its best particle's start pose, and the maps are summed (see
    :mod:`app.engine.turbo`). Returns the new state and the walks' outcomes of this round.
    ``cancelled()`` is checked throughout round 0's alignments (raises
    :class:`app.engine.cancel.Cancelled`).
    """
    check(cancelled)
    if state is None:
        outcomes = [WalkOutcome(r.map, r.best_path, Transform(), False, r.log_evidence_nats) for r in results]
        merged, transforms, order, alternatives = merge_round0(outcomes, params, cancelled)
        for o, t in zip(outcomes, transforms, strict=True):
            o.transform = t
        reference = order[0]
        figures = [round_figures(0, merged, None, order, outcomes, Transform())]
        own = [None if r.map.n_hexes == 0 else float(entropy.map_entropy(r.map)) for r in results]
        new = TurboState(
            0,
            list(transforms),
            merged,
            reference,
            figures,
            params.rounds == 0,
            alternatives=alternatives,
            walk_map_entropy_bits=own,
        )
        return new, outcomes
    r = state.round + 1
    outcomes, scales = _combine(r, params, state, results)
    if params.normalise_scale:
        # round 0's map has the reference walker's stride scale, which the others' corrections
        # follow; each correction has prior mean 0, so their mean is the frame's scale error
        outcomes = _scaled(outcomes, 1.0 / float(np.exp(np.mean(np.log1p(scales)))))
    merged = tm.sum_maps([o.map_common() for o in outcomes])
    ordered = entropy_order([o.map for o in outcomes])
    order = [state.reference] + [i for i in ordered if i != state.reference]
    frame = outcomes[state.reference].transform
    figures = [*state.figures, round_figures(r, merged, state.merged, order, outcomes, frame)]
    # the working-frame merges: their change is the rounds', not the re-gridding's into the common frame
    change = figures[-1].working_map_entropy_bits - figures[-2].working_map_entropy_bits
    converged = abs(change) < params.tolerance_bits
    transforms = [o.transform for o in outcomes]
    finished = r == params.rounds or converged
    new = TurboState(
        r,
        transforms,
        merged,
        state.reference,
        figures,
        finished,
        frame,
        walk_map_entropy_bits=list(state.walk_map_entropy_bits),
    )
    return new, outcomes


def likeliest_candidate(candidates: Sequence[Sequence[RunResult]]) -> Sequence[RunResult]:
    """Of a walk's candidates (each the runs from one start), the one of highest mean log marginal
    likelihood: the runs whose outcome the merge keeps."""
    return max(candidates, key=lambda g: float(np.mean([x.log_evidence_nats for x in g])))


def _combine(
    r: int, params: TurboParams, state: TurboState, results: Sequence[RunResult]
) -> tuple[list[WalkOutcome], list[float]]:
    """Each walk's outcome of round ``r`` >= 1 from its runs (in :func:`round_runs`' order).

    Of a walk's candidates (round 1) the one of highest mean log marginal likelihood over its repeats.
    Its repeats sample the same posterior, so they are averaged: the transform is the mean of their
    (re-aligned) start poses, the map the mean of their maps (eq. 9 over all their particles), the path
    the likeliest repeat's; also each walk's mean scale correction. One run's start pose is a single
    draw (the filter's paths coalesce early; bench/RESULTS.md, turbo_accuracy.py).
    """
    keys = round_keys(r, len(state.transforms), params, state)
    if len(results) != len(keys):
        raise ValueError(f"round {r} has {len(keys)} runs, got {len(results)} results")
    groups: dict[tuple[int, int], list[RunResult]] = {}
    for (i, c, _, _), res in zip(keys, results, strict=True):
        groups.setdefault((i, c), []).append(res)
    outcomes, scales = [], []
    for i in range(len(state.transforms)):
        runs = likeliest_candidate([g for (j, _), g in groups.items() if j == i])
        mean_start = mean_pose(np.array([x.best_path[0] for x in runs]))
        k = len(runs)
        tmap = runs[0].map if k == 1 else tm.weighted_sum([x.map for x in runs], [1 / k] * k)
        best = max(runs, key=lambda x: x.log_evidence_nats)
        evidence = float(np.mean([x.log_evidence_nats for x in runs]))
        outcomes.append(WalkOutcome(tmap, best.best_path, mean_start, True, evidence))
        scales.append(float(np.mean([x.scale_error_frac for x in runs])))
    return outcomes, scales


def _scaled(outcomes: Sequence[WalkOutcome], factor: float) -> list[WalkOutcome]:
    """The outcomes (native, in the working frame) with each path and map scaled by ``factor`` about
    the walk's own start; the starts (transforms) stay where the prior placed them. The scale
    correction is a property of a path's strides: scaling the starts too, about one walk's, shrank
    the whole frame a little every round (bench/RESULTS.md, turbo_accuracy.py)."""
    if factor == 1.0:
        return list(outcomes)
    out = []
    for o in outcomes:
        t = o.transform
        p = np.array([t.tx_m, t.ty_m])
        path = o.best_path.copy()
        path[:, :2] = p + factor * (path[:, :2] - p)
        out.append(WalkOutcome(o.map.scaled(factor, (t.tx_m, t.ty_m)), path, t, True, o.log_evidence_nats))
    return out


def in_common_frame(outcomes: Sequence[WalkOutcome], frame: Transform) -> list[WalkOutcome]:
    """The walks' outcomes moved into the common frame, the reference walk's (``frame``: its start pose in
    the working frame); each map is re-gridded there, so their sum is the result map of the round."""
    back = frame.inverse()
    return [
        WalkOutcome(
            back.apply_map(o.map_common()),
            back.apply_poses(o.path_common()),
            back.compose(o.transform),
            True,
            o.log_evidence_nats,
        )
        for o in outcomes
    ]


def round_figures(r, merged, previous, order, outcomes, frame: Transform) -> RoundFigures:
    """A round's figures (eq. 26, 32): of the result map, the walks' maps moved into the reference walk's
    frame (``frame``: its start pose in the working frame) and summed, the very map :func:`result` gives
    and the service stores; also of ``merged``, the working-frame merge, and its relative map entropy
    (eq. 35/37) to ``previous``, the last round's, in that frame. Transforms and paths in the common frame."""
    rel = None
    if previous is not None:
        rel = float(entropy.relative_map_entropy(merged, previous))
    walks = in_common_frame(outcomes, frame)
    result_map = tm.sum_maps([o.map for o in walks])
    return RoundFigures(
        r,
        float(entropy.map_entropy(result_map)),
        float(entropy.step_entropy_rate(result_map)),
        rel,
        list(order),
        [o.transform for o in walks],
        [o.best_path for o in walks],
        float(entropy.map_entropy(merged)),
        float(entropy.step_entropy_rate(merged)),
    )


def result(state: TurboState, outcomes: Sequence[WalkOutcome]) -> TurboResult:
    """The Turbo FeetSLAM result once ``state.finished``, in the reference walk's frame: its merged map
    is the one the last round's figures are of (:func:`round_figures`)."""
    walks = in_common_frame(outcomes, state.frame)
    merged = tm.sum_maps([o.map for o in walks])  # the walks' maps moved, summed: the merge in that frame
    return TurboResult(merged, walks, list(state.figures), state.reference, list(state.walk_map_entropy_bits))
