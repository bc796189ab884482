"""Localising a walk on a site map without changing the map (issue 21 item 4).

FootSLAM of the walk with the site map only as prior (eq. 18: the map's counts times ``prior_weight``
are added to each particle's own counts C_ij and C_i; the particles' own maps are never written back),
started in the site frame:

1. **The walk's own run.** FootSLAM of the walk alone, in its own frame (its map, its best path and
   its log evidence, the baseline of the confidence below).
2. **The start pose.** Given (``start``, site frame) or found by aligning the own run's best path to
   the site map with the KL grid search (eq. 35/37, :func:`app.engine.alignment.align_path`, as
   :func:`app.engine.merge.align_to` aligns a walk's contribution): its transform T moves the walk's
   own start pose into the site frame. The spread the alignment leaves: the heading's from the rotation
   profile (:func:`app.engine.turbo.rounds.own_heading_sigma_deg`, half the half-width of the arc of
   rotations scoring within ``alternative_margin_frac`` of the best, at least one coarse step and at
   most ``start_heading_sigma_deg``), the position's ``start_position_sigma_m`` per axis (the grid's
   translations are sub-hexagon, but the own map's drift leaves metres).
   The alignment's best score alone can pick a turned or shifted copy of a nearly symmetric building,
   so its best ``start_candidates`` distinct candidates (``PathAlignment.candidates``, each with its
   own heading spread) are all tried.
3. **The localising run.** FootSLAM of the walk placed at each start pose, particles spread by those
   sigmas, the site map as prior (as Turbo FeetSLAM's rounds >= 1 pass the other walks' maps:
   :func:`app.engine.turbo.rounds.run`), one seed for all (common random numbers); the run of highest
   log evidence is kept, as Turbo's round 1 picks among its alternatives (tests/worker/
   test_localize.py and CHANGELOG: at 1 000 particles the right start's run had 165 nats against at
   most 129 for the others).

The result: the best particle's path in the site frame, and how confident it is:

- ``log_evidence_per_step_nats`` of the localising run and ``own_log_evidence_per_step_nats`` of the
  own run (each the filter's log marginal likelihood of the steps over the steps: both are likelihood
  ratios against a uniform random walk, :class:`app.engine.footslam.FootSlamResult`), and their
  difference ``evidence_gain_per_step_nats``: > 0 when the site map predicts the walk's steps better
  than the walk's own map learnt on the way does (the walk is where the map says it is);
- ``end_spread_m``: the weighted spread of the particles' positions at the last step;
- ``mapped_step_frac``: the fraction of the path's poses after the start whose hexagon the site map
  holds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Annotated, ClassVar

import numpy as np
from annotated_types import Ge, Gt, Le
from pydantic import Field
from pydantic.dataclasses import dataclass as pydantic_dataclass

from app.engine import alignment, hexgrid
from app.engine import params as pt
from app.engine.alignment_params import MIN_ROTATION_STEP_DEG, estimate_path
from app.engine.cancel import CancelCheck, check
from app.engine.footslam import FootSlam, FootSlamParams
from app.engine.footslam.params import MAX_PRIOR_WEIGHT
from app.engine.footslam.params import estimate as fs_estimate
from app.engine.params import Int, JobEstimate, Real
from app.engine.transition_map import MapMismatchError, TransitionMap
from app.engine.turbo.model import Transform, TurboParams, wrap_rad
from app.engine.turbo.rounds import own_heading_sigma_deg
from app.engine.walk import Walk


def _default_footslam() -> FootSlamParams:
    return FootSlamParams(n_particles=1000)


@pydantic_dataclass(frozen=True, config=pt.CONFIG)
class LocalizeParams:
    """How a walk is localised on a site map (module docstring); ``footslam`` holds both runs' filter
    parameters (the localising run's start spread comes from the fields here)."""

    LABEL: ClassVar[str] = "localisation"

    prior_weight: Annotated[
        Real,
        Gt(0),
        Le(MAX_PRIOR_WEIGHT),
        Field(description="weight of the site map's counts in eq. 18, dimensionless"),
    ] = 1.0
    rotation_step_deg: Annotated[
        Real,
        Ge(MIN_ROTATION_STEP_DEG),
        Le(90),
        Field(description="coarse rotation step of the start alignment, deg (refined to 0.5 deg)"),
    ] = 2.0
    max_shift_m: Annotated[
        Annotated[Real, Gt(0), Le(500)] | None,
        Field(description="largest translation of the start alignment, m; null: both extents"),
    ] = None
    start_position_sigma_m: Annotated[
        Real,
        Ge(0),
        Le(20),
        Field(description="spread of the start position per axis, m (aligned or given start)"),
    ] = 1.0
    start_heading_sigma_deg: Annotated[
        Real,
        Ge(0),
        Le(45),
        Field(
            description="spread of a given start heading, deg; an aligned start's is the rotation "
            "profile's (module docstring), at most this"
        ),
    ] = 8.0
    start_candidates: Annotated[
        Int,
        Ge(1),
        Le(8),
        Field(
            description="an aligned start: localising runs from this many of the alignment's best "
            "distinct candidates (a turned or shifted copy of a symmetric building can score nearly as "
            "well); the run of highest log evidence is kept (the path alignment gives at most 6)"
        ),
    ] = 6
    alternative_margin_frac: Annotated[
        Real,
        Ge(0),
        Le(1),
        Field(
            description="rotations scoring within this fraction of the best set the aligned heading spread"
        ),
    ] = 0.05
    footslam: Annotated[FootSlamParams, Field(description="the FootSLAM parameters of both runs")] = field(
        default_factory=_default_footslam
    )

    @classmethod
    def from_dict(cls, data: Mapping | None) -> LocalizeParams:
        return pt.from_dict(cls, data)

    def to_dict(self) -> dict:
        return pt.to_dict(self)


def estimate(params: LocalizeParams, n_steps: int, map_hexes: int, aligned: bool = True) -> JobEstimate:
    """Memory and time: the walk's own FootSLAM run, one localising run per start candidate and, for
    an aligned start, one path alignment onto a map of ``map_hexes`` hexagons (as walked in about that
    many steps)."""
    fs = fs_estimate(params.footslam, n_steps)
    runs = 1 + (params.start_candidates if aligned else 1)
    shift = params.max_shift_m or 500.0
    al = estimate_path(params.rotation_step_deg, shift, params.footslam.hex_radius_m, n_steps, map_hexes)
    if not aligned:
        al = JobEstimate(0, 0.0, "", "")
    return JobEstimate(
        max(fs.memory_bytes, al.memory_bytes),
        runs * fs.seconds + al.seconds,
        "fewer particles (footslam.n_particles) or a shorter walk",
        "fewer particles (footslam.n_particles), fewer start_candidates, a given start pose, or a "
        "shorter walk",
    )


@dataclass(frozen=True, eq=False)
class Localization:
    """A walk localised on a site map (module docstring): its best path (n + 1, 3) x_m, y_m,
    heading_rad in the site frame, which hexagons of it the map holds, the start used and how it was
    found, and the confidence figures."""

    path: np.ndarray
    in_mapped_hex: np.ndarray
    start: tuple[float, float, float]
    start_from: str
    start_position_sigma_m: float
    start_heading_sigma_rad: float
    transform: Transform | None
    alignment_score_bits: float | None
    log_evidence_per_step_nats: float
    own_log_evidence_per_step_nats: float
    end_spread_m: float
    mapped_step_frac: float
    steps: int
    best_particle: int
    final_ess: float
    #: every start tried (x_m, y_m, heading_rad, alignment score, log evidence of its run) and which won
    candidates: list[dict] = field(default_factory=list)
    chosen: int = 0

    @property
    def evidence_gain_per_step_nats(self) -> float:
        return self.log_evidence_per_step_nats - self.own_log_evidence_per_step_nats


def _run(fs: FootSlam, progress: Callable[[float, str], None] | None, lo: float, hi: float, what: str,
         cancelled: CancelCheck):  # fmt: skip
    check(cancelled)
    for status in fs:
        if progress is not None:
            progress(
                lo + (hi - lo) * status.step / status.n_steps, f"{what}: step {status.step}/{status.n_steps}"
            )
        check(cancelled)
    return fs.result()


def _extent_m(xy: np.ndarray) -> float:
    return float(np.max(np.hypot(xy[:, 0], xy[:, 1]))) if len(xy) else 0.0


def localising_run(
    walk: Walk,
    site_map: TransitionMap,
    start: tuple[float, float, float],
    heading_sigma_rad: float,
    params: LocalizeParams,
    seed: int,
    progress: Callable[[float, str], None] | None = None,
    cancelled: CancelCheck = None,
    band: tuple[float, float, str] = (0.0, 1.0, "localising"),
):
    """Step 3 of the module docstring from one start pose (x_m, y_m, heading_rad, site frame): FootSLAM
    of the walk placed there, its particles spread by ``start_position_sigma_m`` and
    ``heading_sigma_rad``, the site map as prior (eq. 18); ``progress`` goes from ``band``'s first
    fraction to its second, with its message. Returns (FootSlamResult, end spread m)."""
    placed = walk.with_start(float(start[0]), float(start[1]), float(wrap_rad(start[2])))
    run_params = replace(
        params.footslam.without_series(),  # the series is not read: a join or a localize job's result
        initial_position_sigma_m=params.start_position_sigma_m,
        initial_heading_sigma_rad=float(heading_sigma_rad),
    )
    fs = FootSlam(placed, run_params, seed, site_map, params.prior_weight, levels=False)
    got = _run(fs, progress, *band, cancelled)
    return got, fs.position_spread_m()


def localize(
    walk: Walk,
    site_map: TransitionMap,
    params: LocalizeParams | None = None,
    seed: int = 0,
    start: tuple[float, float, float] | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: CancelCheck = None,
) -> Localization:
    """Localise ``walk`` on ``site_map`` (module docstring); ``start`` (x_m, y_m, heading_rad in the
    site frame) skips the alignment. The map is read, never changed. ``cancelled()`` is checked between
    steps (raises :class:`app.engine.cancel.Cancelled`). Bad input: ValueError (MapMismatchError for a
    map of another hexagon radius)."""
    params = params or LocalizeParams()
    fsp = params.footslam
    if site_map.n_hexes == 0:
        raise ValueError("the site map has no hexagons; nothing to localise on")
    if site_map.hex_radius_m != fsp.hex_radius_m:
        raise MapMismatchError(
            f"the site map has hexagon radius {site_map.hex_radius_m} m but footslam.hex_radius_m is "
            f"{fsp.hex_radius_m} m; they must match"
        )
    own_seed, loc_seed = (
        int(s.generate_state(1, np.uint64)[0]) for s in np.random.SeedSequence(seed).spawn(2)
    )
    own = _run(
        FootSlam(walk, fsp.without_series(), own_seed, levels=False),
        progress,
        0.0,
        0.45,
        "the walk's own run",
        cancelled,
    )
    heading_sigma = math.radians(params.start_heading_sigma_deg)
    starts: list[tuple[tuple[float, float, float], Transform | None, float | None, float]] = []
    if start is None:
        if progress is not None:
            progress(0.45, "aligning the walk's own path to the site map (eq. 35/37)")
        xy = own.best_path[:, :2]
        x, y = hexgrid.hex_to_point(site_map.qr[:, 0], site_map.qr[:, 1], site_map.hex_radius_m)
        shift = params.max_shift_m or min(500.0, _extent_m(xy) + _extent_m(np.stack([x, y], 1)) + 2.0)
        res = alignment.align_path(
            xy, site_map, rotation_step_deg=params.rotation_step_deg, max_shift_m=shift, cancelled=cancelled
        )
        turbo = TurboParams(
            rotation_step_deg=params.rotation_step_deg,
            start_heading_sigma_deg=params.start_heading_sigma_deg,
            alternative_margin_frac=params.alternative_margin_frac,
        )
        for a, tx, ty, cand_score in res.candidates[: params.start_candidates]:
            t = Transform(a, tx, ty)
            (pose,) = t.apply_poses(own.best_path[:1])
            sigma = math.radians(own_heading_sigma_deg(res, a, cand_score, turbo))
            starts.append(((float(pose[0]), float(pose[1]), float(pose[2])), t, float(cand_score), sigma))
        start_from = "aligned"
    else:
        given = (float(start[0]), float(start[1]), float(start[2]))
        if not all(math.isfinite(v) for v in given):
            raise ValueError("the start pose must be finite")
        starts.append((given, None, None, heading_sigma))
        start_from = "given"
    # one localising run per start candidate (common random numbers: one seed), the likeliest kept
    # (the highest log evidence, as Turbo FeetSLAM's round 1 picks among its alternatives)
    runs = []
    for i, (pose, _, _, sigma) in enumerate(starts):
        lo = 0.5 + 0.48 * i / len(starts)
        got, spread = localising_run(
            walk,
            site_map,
            pose,
            sigma,
            params,
            loc_seed,
            progress,
            cancelled,
            (lo, lo + 0.48 / len(starts), f"localising from start {i + 1}/{len(starts)}"),
        )
        runs.append((float(got.log_evidence_nats), i, got, spread))
    best = max(runs, key=lambda run: (run[0], -run[1]))
    _, chosen, res_loc, spread_m = best
    start, transform, score, heading_sigma = starts[chosen]
    candidates = [
        {
            "start_x_m": p[0],
            "start_y_m": p[1],
            "start_heading_rad": p[2],
            "alignment_score_bits": sc,
            "log_evidence_nats": ev,
        }
        for (p, _, sc, _), (ev, _, _, _) in zip(starts, runs, strict=True)
    ]
    path = res_loc.best_path
    q, r = hexgrid.point_to_hex(path[:, 0], path[:, 1], site_map.hex_radius_m)
    mapped = site_map.lookup(np.stack([q, r], 1)) >= 0
    n = max(int(res_loc.steps_done), 1)
    return Localization(
        path=path,
        in_mapped_hex=mapped,
        start=start,
        start_from=start_from,
        start_position_sigma_m=float(params.start_position_sigma_m),
        start_heading_sigma_rad=float(heading_sigma),
        transform=transform,
        alignment_score_bits=score,
        log_evidence_per_step_nats=float(res_loc.log_evidence_nats) / n,
        own_log_evidence_per_step_nats=float(own.log_evidence_nats) / max(int(own.steps_done), 1),
        end_spread_m=spread_m,
        mapped_step_frac=float(mapped[1:].mean()) if len(mapped) > 1 else float(mapped[0]),
        steps=int(res_loc.steps_done),
        best_particle=int(res_loc.best_particle),
        final_ess=float(res_loc.ess[-1]) if len(res_loc.ess) else math.nan,
        candidates=candidates,
        chosen=chosen,
    )
