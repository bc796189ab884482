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
    #: the start heading spread of this run, rad (an alternative's own, :func:`own_heading_sigma_deg`);
    #: None: ``start_heading_sigma_deg``
    heading_sigma_rad: float | None = None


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
    #: the heading spread (deg) of each of ``alternatives``
    alternative_heading_sigma_deg: list[list[float]] = field(default_factory=list)
    #: why each walk was left out of the merge (None: merged; see :func:`merge_round0`)
    not_merged: list[str | None] = field(default_factory=list)
    #: the round of lowest merged map entropy so far, its walks' outcomes and frame: the result
    best_round: int = 0
    best_outcomes: list[WalkOutcome] = field(default_factory=list)
    best_frame: Transform = Transform()

    def merged_walks(self) -> list[int]:
        """The walks in the merge (all but those :func:`merge_round0` left out)."""
        return [i for i in range(len(self.transforms)) if not (self.not_merged and self.not_merged[i])]


def run_seed(seed: int, n_walks: int, rounds: int, r: int, i: int, repeat: int = 0) -> int:
    """The seed of walk ``i``'s FootSLAM run ``repeat`` in round ``r``, as :func:`runner.run_turbo`
    draws it: repeat 0 is ``SeedSequence(seed).spawn(i + 1)[i].spawn(r + 1)[r]``, the others that
    one's children. Neither ``n_walks`` nor ``rounds`` enters (kept for the callers), so a walk added
    or left out of the merge does not change the other walks' runs."""
    seq = np.random.SeedSequence(seed, spawn_key=(i, r))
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
    merged = state.merged_walks()
    prior_maps = dict(zip(merged, priors([outcomes[i] for i in merged]), strict=True))
    return [
        Run(r, i, run_seed(seed, n_walks, params.rounds, r, i, k), start, prior_maps[i], True, c, k, sigma)
        for i, c, k, start, sigma in round_keys(r, n_walks, params, state)
    ]


def round_keys(r: int, n_walks: int, params: TurboParams, state: TurboState):
    """(walk, candidate, repeat, start pose, heading spread rad or None) of every run of round ``r`` >= 1,
    in the order of the runs: the merged walks' own starts first, repeat by repeat
    (``final_runs_per_walk`` repeats in the last round, one in the others), then round 1's
    alternatives the same way, each with its own spread. A walk's repeats and its candidates' share
    seeds (common random numbers: candidates differ by start only). Walks not merged have no runs."""
    repeats = params.final_runs_per_walk if r == params.rounds else 1
    merged = state.merged_walks()
    keys: list[tuple[int, int, int, Transform, float | None]] = [
        (i, 0, k, state.transforms[i], None) for k in range(repeats) for i in merged
    ]
    if r == 1:
        sigmas = state.alternative_heading_sigma_deg
        keys += [
            (i, c, k, alt, math.radians(sigmas[i][c - 1]) if sigmas and sigmas[i] else None)
            for k in range(repeats)
            for i, alts in enumerate(state.alternatives)
            for c, alt in enumerate(alts, 1)
        ]
    return keys


def footslam_params(
    params: TurboParams, spread_start: bool, heading_sigma_rad: float | None = None
) -> FootSlamParams:
    """The filter parameters of a run: with the Turbo start spread for re-aligned walks (rounds >= 1),
    the heading's ``heading_sigma_rad`` when given (an alternative's own)."""
    if not spread_start:
        return params.footslam
    heading = math.radians(params.start_heading_sigma_deg) if heading_sigma_rad is None else heading_sigma_rad
    return replace(
        params.footslam,
        initial_position_sigma_m=params.start_position_sigma_m,
        initial_heading_sigma_rad=float(heading),
    )


def run(
    walk: Walk, run_: Run, params: TurboParams, progress=None, cancelled: CancelCheck = None
) -> RunResult:
    """One FootSLAM run, from the run's start pose (if any) with its prior, its best path then re-aligned
    to the prior (:func:`realign`); ``progress(status)`` per step, ``cancelled()`` checked throughout
    (raises :class:`app.engine.cancel.Cancelled`)."""
    start = run_.start
    placed = walk.with_start(start.tx_m, start.ty_m, start.rotation_rad) if start is not None else walk
    # a run's entropy series is not part of Turbo's result: skipping it changes no figure
    fs_params = footslam_params(params, run_.spread_start, run_.heading_sigma_rad).without_series()
    # folded onto one plane: the alignment and merges are 2-D (multi-level Turbo: issue 22 item 4)
    res = run_footslam(
        placed, fs_params, run_.seed, run_.prior, params.prior_weight, progress, cancelled, levels=False
    )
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


@dataclass(frozen=True)
class Round0Merge:
    """Round 0's merge (:func:`merge_round0`): the merged map in the first map's frame, each walk's
    transform, the merge order (merged walks only), each walk's alternatives and their heading spreads
    (deg), and why a walk was left out (None: merged)."""

    merged: TransitionMap
    transforms: list[Transform]
    order: list[int]
    alternatives: list[list[Transform]]
    alternative_heading_sigma_deg: list[list[float]]
    not_merged: list[str | None]


def shared_area(
    path_xy_m: np.ndarray, merged: TransitionMap, n_merged: int, res: alignment.PathAlignment
) -> tuple[int, float]:
    """How much area a walk shares with the ``n_merged`` walks merged so far: the hexagons its path,
    moved by the best alignment ``res``, shares with ``merged``, and the alignment's relative map
    entropy (eq. 35/37) per shared hexagon over sqrt(``n_merged``), bits. The divergence grows with the
    merged map's counts (7.5-9.6 bits per shared hexagon against one office walk, 9.6-24 against three:
    bench/RESULTS.md, turbo_foreign.py); the square root keeps a walk of the building merged as the
    merge grows, at the cost of a foreign walk passing sooner."""
    t = Transform(res.rotation_rad, res.tx_m, res.ty_m)
    moved = TransitionMap.from_path(t.apply_points(path_xy_m), merged.hex_radius_m, merged.alpha)
    shared = int(np.isin(moved.keys, merged.keys).sum())
    return shared, float(res.score) / max(shared, 1) / math.sqrt(n_merged)


def merge_round0(
    outcomes: Sequence[WalkOutcome], params: TurboParams, cancelled: CancelCheck = None
) -> Round0Merge:
    """Order by entropy; align each walk's best path to the merged-so-far map; sum in the first frame.

    Also gives each walk's alternatives: other alignment minima (turned beyond three start spreads
    of the best) that score within ``alternative_margin_frac`` of it, such as the secondary minimum
    near pi of a symmetric building (Figure 14). Round 1 runs the walk from each, keeps the likeliest.
    A walk whose best alignment shares fewer than ``min_shared_hexes`` hexagons with the merge, or
    scores above ``max_shared_relative_entropy_bits`` per shared hexagon (eq. 35/37), is not merged
    (tried again once others have joined); if the first map is left alone so, the next one founds it.
    """
    order = entropy_order([o.map for o in outcomes])
    n = len(outcomes)
    best: Round0Merge | None = None
    for founder in order:
        got = _merge_from(founder, order, outcomes, params, cancelled)
        if best is None:
            best = got
        if len(got.order) > 1 or n < 3:
            best = got
            break
    assert best is not None
    return best


def _merge_from(founder, order, outcomes, params: TurboParams, cancelled) -> Round0Merge:
    """Round 0's merge founded by walk ``founder``'s map (see :func:`merge_round0`)."""
    n = len(outcomes)
    transforms: list[Transform] = [Transform()] * n
    alternatives: list[list[Transform]] = [[] for _ in outcomes]
    spreads: list[list[float]] = [[] for _ in outcomes]
    reasons: list[str | None] = [None] * n
    merged = outcomes[founder].map
    joined = [founder]
    pending = [i for i in order if i != founder]
    while pending:
        left = []
        for i in pending:
            path = outcomes[i].best_path[:, :2]
            shift = params.max_shift_m or min(500.0, _extent_m(path) + _map_extent_m(merged) + 2.0)
            res = alignment.align_path(
                path,
                merged,
                rotation_step_deg=params.rotation_step_deg,
                max_shift_m=shift,
                cancelled=cancelled,
            )
            shared, per_hex_bits = shared_area(path, merged, len(joined), res)
            if shared < params.min_shared_hexes or per_hex_bits > params.max_shared_relative_entropy_bits:
                reasons[i] = (
                    f"shares no area with the other walks: best alignment overlap {shared} hexagons, "
                    f"relative map entropy {per_hex_bits:.2f} bits per shared hexagon and sqrt(walks "
                    f"merged) (merged from {params.min_shared_hexes} hexagons and up to "
                    f"{params.max_shared_relative_entropy_bits:g} bits)"
                )
                left.append(i)
                continue
            reasons[i] = None
            transforms[i] = Transform(res.rotation_rad, res.tx_m, res.ty_m)
            alternatives[i], spreads[i] = _alternatives(res, params)
            merged = tm.sum_maps([merged, transforms[i].apply_map(outcomes[i].map)])
            joined.append(i)
        if len(left) == len(pending):
            break
        pending = left
    return Round0Merge(merged, transforms, joined, alternatives, spreads, reasons)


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


def _alternatives(res: alignment.PathAlignment, params: TurboParams) -> tuple[list[Transform], list[float]]:
    """The alignment's other candidates worth a round-1 run (see :func:`merge_round0`): turned beyond
    three start spreads of the best. Shifted ones are left to the spread and the later rounds: a
    shifted candidate can win round 1 with neither start near the truth (bench/RESULTS.md,
    turbo_accuracy.py). Also each one's heading spread, deg (:func:`own_heading_sigma_deg`)."""
    a0, _, _, s0 = res.candidates[0]
    out: list[Transform] = []
    spreads: list[float] = []
    for a, x, y, score in res.candidates[1:]:
        turned = abs(math.degrees(wrap_rad(a - a0))) > 3 * params.start_heading_sigma_deg
        close = score <= s0 + params.alternative_margin_frac * abs(s0)
        if turned and close and len(out) < params.max_alternatives:
            out.append(Transform(a, x, y))
            spreads.append(own_heading_sigma_deg(res, a, score, params))
    return out, spreads


def own_heading_sigma_deg(res: alignment.PathAlignment, rotation_rad: float, score: float, params) -> float:
    """A candidate's own heading uncertainty from the rotation profile (eq. 35/37 per coarse rotation):
    half the half-width of the arc about it whose scores stay within ``alternative_margin_frac`` of its
    own, at least one coarse step and at most ``start_heading_sigma_deg``. A sharp secondary minimum
    (a 180 deg flip that only fits one way) then cannot turn far to win by its spread."""
    rot, prof = res.coarse_rotations_rad, np.asarray(res.coarse_scores, np.float64)
    limit = score + params.alternative_margin_frac * abs(score)
    gap = np.degrees(np.abs(wrap_rad(rot - rotation_rad)))
    outside = gap[~(prof <= limit)]
    half_width_deg = float(outside.min()) if len(outside) else 180.0
    step_deg = float(params.rotation_step_deg)
    return float(min(params.start_heading_sigma_deg, max(step_deg, half_width_deg / 2)))


def merge(
    params: TurboParams,
    state: TurboState | None,
    results: Sequence[RunResult],
    cancelled: CancelCheck = None,
) -> tuple[TurboState, list[WalkOutcome]]:
    """End a round: align, merge and measure the round's ``results`` (in run order).

    Round 0 orders the maps by entropy and aligns each to the merged-so-far map, leaving out a walk
    that shares no area with it; in rounds >= 1 each merged walk's new transform is its best
    particle's start pose, and the maps are summed (see :mod:`app.engine.turbo`). The round of lowest
    merged map entropy (eq. 26) so far is kept as the result. Returns the new state and the walks'
    outcomes of this round. ``cancelled()`` is checked throughout round 0's alignments (raises
    :class:`app.engine.cancel.Cancelled`).
    """
    check(cancelled)
    if state is None:
        outcomes = [WalkOutcome(r.map, r.best_path, Transform(), False, r.log_evidence_nats) for r in results]
        m0 = merge_round0(outcomes, params, cancelled)
        for o, t in zip(outcomes, m0.transforms, strict=True):
            o.transform = t
        reference = m0.order[0]
        included = sorted(m0.order)
        figures = [round_figures(0, m0.merged, None, m0.order, outcomes, Transform(), included)]
        own = [None if r.map.n_hexes == 0 else float(entropy.map_entropy(r.map)) for r in results]
        new = TurboState(
            0,
            list(m0.transforms),
            m0.merged,
            reference,
            figures,
            params.rounds == 0,
            alternatives=m0.alternatives,
            walk_map_entropy_bits=own,
            alternative_heading_sigma_deg=m0.alternative_heading_sigma_deg,
            not_merged=list(m0.not_merged),
            best_round=0,
            best_outcomes=list(outcomes),
            best_frame=Transform(),
        )
        return new, outcomes
    r = state.round + 1
    included = state.merged_walks()
    fresh, scales = _combine(r, params, state, results)
    if params.normalise_scale:
        # round 0's map has the reference walker's stride scale, which the others' corrections
        # follow; each correction has prior mean 0, so their mean is the frame's scale error
        fresh = _scaled(fresh, 1.0 / float(np.exp(np.mean(np.log1p(scales)))))
    # walks left out of the merge keep their round-0 outcome (their own frame); a state recorded
    # before the best round was kept has every walk merged
    outcomes = list(state.best_outcomes) or list(fresh)
    for i, o in zip(included, fresh, strict=True):
        outcomes[i] = o
    merged = tm.sum_maps([outcomes[i].map_common() for i in included])
    ordered = [included[k] for k in entropy_order([outcomes[i].map for i in included])]
    order = [state.reference] + [i for i in ordered if i != state.reference]
    frame = outcomes[state.reference].transform
    figures = [*state.figures, round_figures(r, merged, state.merged, order, outcomes, frame, included)]
    # the working-frame merges: their change is the rounds', not the re-gridding's into the common frame
    change = figures[-1].working_map_entropy_bits - figures[-2].working_map_entropy_bits
    converged = abs(change) < params.tolerance_bits
    better = figures[-1].map_entropy_bits < figures[state.best_round].map_entropy_bits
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
        not_merged=list(state.not_merged),
        best_round=r if better else state.best_round,
        best_outcomes=outcomes if better else list(state.best_outcomes),
        best_frame=frame if better else state.best_frame,
    )
    return new, outcomes


def likeliest_candidate(candidates: Sequence[Sequence[RunResult]]) -> Sequence[RunResult]:
    """Of a walk's candidates (each the runs from one start), the one of highest mean log marginal
    likelihood: the runs whose outcome the merge keeps."""
    return max(candidates, key=lambda g: float(np.mean([x.log_evidence_nats for x in g])))


def _combine(
    r: int, params: TurboParams, state: TurboState, results: Sequence[RunResult]
) -> tuple[list[WalkOutcome], list[float]]:
    """Each merged walk's outcome of round ``r`` >= 1 from its runs (in :func:`round_runs`' order).

    Of a walk's candidates (round 1) the one of highest mean log marginal likelihood over its repeats.
    Its repeats sample the same posterior: the transform is the mean of their (re-aligned) start poses
    (one run's start pose is a single draw: the filter's paths coalesce early; bench/RESULTS.md,
    turbo_accuracy.py), the map and path the likeliest repeat's; also each walk's mean scale
    correction. Not the mean of the repeats' maps: the accumulated map (eq. 9) of k runs is that of k
    times the particles, whose entropy (eq. 26) is higher (1.1 bits on office seed 5), so the last
    round's map would not compare with the single-run rounds' (bench/RESULTS.md, turbo_rounds).
    """
    keys = round_keys(r, len(state.transforms), params, state)
    if len(results) != len(keys):
        raise ValueError(f"round {r} has {len(keys)} runs, got {len(results)} results")
    groups: dict[tuple[int, int], list[RunResult]] = {}
    for (i, c, _, _, _), res in zip(keys, results, strict=True):
        groups.setdefault((i, c), []).append(res)
    outcomes, scales = [], []
    for i in state.merged_walks():
        runs = likeliest_candidate([g for (j, _), g in groups.items() if j == i])
        mean_start = mean_pose(np.array([x.best_path[0] for x in runs]))
        best = max(runs, key=lambda x: x.log_evidence_nats)
        evidence = float(np.mean([x.log_evidence_nats for x in runs]))
        outcomes.append(WalkOutcome(best.map, best.best_path, mean_start, True, evidence))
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


def in_common_frame(
    outcomes: Sequence[WalkOutcome], frame: Transform, included: Sequence[int] | None = None
) -> list[WalkOutcome]:
    """The walks' outcomes moved into the common frame, the reference walk's (``frame``: its start pose in
    the working frame); each map is re-gridded there, so their sum is the result map of the round.
    Walks not in ``included`` (left out of the merge; default: none) stay in their own frame."""
    back = frame.inverse()
    keep = set(range(len(outcomes)) if included is None else included)
    return [
        WalkOutcome(
            back.apply_map(o.map_common()),
            back.apply_poses(o.path_common()),
            back.compose(o.transform),
            True,
            o.log_evidence_nats,
        )
        if i in keep
        else WalkOutcome(o.map, o.best_path, Transform(), False, o.log_evidence_nats)
        for i, o in enumerate(outcomes)
    ]


def round_figures(r, merged, previous, order, outcomes, frame: Transform, included=None) -> RoundFigures:
    """A round's figures (eq. 26, 32): of the result map, the merged walks' (``included``, default all)
    maps moved into the reference walk's frame (``frame``: its start pose in the working frame) and
    summed, the very map :func:`result` gives and the service stores; also of ``merged``, the
    working-frame merge, and its relative map entropy (eq. 35/37) to ``previous``, the last round's, in
    that frame. Transforms and paths in the common frame (a walk left out: its own)."""
    rel = None
    if previous is not None:
        rel = float(entropy.relative_map_entropy(merged, previous))
    included = list(range(len(outcomes))) if included is None else list(included)
    walks = in_common_frame(outcomes, frame, included)
    result_map = tm.sum_maps([walks[i].map for i in included])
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
        result_map=result_map,
    )


def result_reason(figures: Sequence[RoundFigures], best: int) -> str:
    """Why round ``best`` is the result: the lowest merged map entropy (eq. 26) of the rounds; the later
    rounds, which did not lower it, with their figures."""
    h = figures[best].map_entropy_bits
    last = figures[-1].round
    if best == last:
        if last == 0:
            return f"round 0, the only round: merged map entropy {h:.3f} bits"
        return (
            f"round {best}, the last: it has the lowest merged map entropy of rounds 0-{last}, {h:.3f} bits"
        )
    later = ", ".join(f"round {f.round} {f.map_entropy_bits:.3f}" for f in figures if f.round > best)
    return (
        f"round {best}: it has the lowest merged map entropy of rounds 0-{last}, {h:.3f} bits; the later "
        f"rounds did not lower it ({later} bits), so round {best}'s map, paths and transforms are the result"
    )


def result(state: TurboState, outcomes: Sequence[WalkOutcome]) -> TurboResult:
    """The Turbo FeetSLAM result, in the reference walk's frame: the walks' outcomes of the round of
    lowest merged map entropy (``state.best_round``, :func:`result_reason`), whose figures its merged
    map is of (:func:`round_figures`); walks left out of the merge are reported in their own frame."""
    best = state.best_round
    chosen = outcomes if best == state.round or not state.best_outcomes else state.best_outcomes
    frame = state.frame if best == state.round else state.best_frame
    included = state.merged_walks()
    walks = in_common_frame(chosen, frame, included)
    merged = tm.sum_maps([walks[i].map for i in included])  # the walks' maps moved, summed
    last = state.figures[-1]
    return TurboResult(
        merged,
        walks,
        list(state.figures),
        state.reference,
        list(state.walk_map_entropy_bits),
        result_round=best,
        result_reason=result_reason(state.figures, best),
        not_merged=list(state.not_merged) or [None] * len(walks),
        last_round_map=last.result_map if last.result_map is not None else merged,
    )
