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
spread only reaches so far: a run whose whole path settled off (every step, not just the start) keeps
that offset in later rounds, and the whole-path alignment removes it (bench/RESULTS.md,
turbo_accuracy.py). The last round runs
each walk ``final_runs_per_walk`` times (own seeds): the mean of the runs' estimates is its transform,
the likeliest run's map its map (:func:`rounds.merge`). A round that stops early by
``tolerance_bits`` is not known to be the last beforehand and keeps one run per walk.

The reference walk re-aligns too. The first map is drawn from one walk's dead reckoning, so it is
turned (and bent) by that walk's early heading error, which nothing in one walk observes. Against
the other walks' consensus its own start pose is found again, and results are reported in the frame
of that pose: the reference walk's own frame, as the transform truth is defined. The working frame
of the rounds (priors, start poses) stays the first map's, so no map is moved between rounds, except
for its scale: the first map also has the reference walk's stride-scale error, and every walk then
stretches its steps by it to fit. Each round's merge scales every walk's path and map about the
walk's own start by the inverse of the walks' mean scale correction, and leaves the starts where the
prior put them (``normalise_scale``, in :func:`rounds.merge`; bench/RESULTS.md, turbo_accuracy.py).

Ambiguous alignment. A building with symmetries gives the round-0 alignment secondary minima (near
pi in Figure 14) that can score within a few per cent of the best; when one wins by mistake the walk
lands tens of metres off. Minima within ``alternative_margin_frac`` of the best are kept, round 1
runs the walk from each, with a heading spread of its own (the width of its basin in the rotation
profile, at most ``start_heading_sigma_deg``: :func:`rounds.own_heading_sigma_deg`), and the run with
the highest marginal likelihood of its steps under the prior (:attr:`FootSlamResult.log_evidence_nats`)
is kept.

Foreign walks. A walk whose best round-0 alignment shares fewer than ``min_shared_hexes`` hexagons
with the walks merged so far, or whose relative map entropy (eq. 35/37) per shared hexagon over
sqrt(walks merged) exceeds ``max_shared_relative_entropy_bits``, is left out of the merge and of the
later rounds (reported as not merged, with the figures); the other walks' runs keep their seeds
(:func:`rounds.run_seed` depends on the walk and round only), so their results are those without it.

The result round. The rounds need not make the merged map more certain: each is one draw of every
walk's posterior, and a round can end with a higher merged map entropy (eq. 26) than an earlier one.
The result (map, paths, transforms, per-walk figures) is the round of lowest merged map entropy, and
says which and why (:func:`rounds.result_reason`); every round's figures are still reported.

The package: :mod:`.model` (transforms, parameters, outcomes, figures, the other-walks prior),
:mod:`.rounds` (the round steps the service fans out) and :mod:`.runner` (:func:`run_turbo`, the
rounds in one call with a process pool).
"""

from app.engine.cancel import Cancelled
from app.engine.turbo import rounds
from app.engine.turbo.model import (
    RoundFigures,
    Transform,
    TurboParams,
    TurboResult,
    WalkFigures,
    WalkOutcome,
    estimate,
    mean_pose,
    other_walks_priors,
    runs_per_walk,
)
from app.engine.turbo.rounds import Run, RunResult, TurboState
from app.engine.turbo.runner import run_turbo

__all__ = [
    "Cancelled",
    "RoundFigures",
    "Run",
    "RunResult",
    "Transform",
    "TurboParams",
    "TurboResult",
    "TurboState",
    "WalkFigures",
    "WalkOutcome",
    "estimate",
    "mean_pose",
    "other_walks_priors",
    "rounds",
    "run_turbo",
    "runs_per_walk",
]
