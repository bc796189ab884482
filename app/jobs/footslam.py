"""Job kind ``footslam``: run the FootSLAM particle filter (paper section 2) on a stored walk.

Outputs: the accumulated posterior map (eq. 9), the best particle's map and, when ``snapshot_steps`` was
set, the accumulated map at each snapshot step (role ``snapshot-<k>``) as maps; the best path, the entropy
series (map entropy eq. 26 and step entropy rate eq. 32, in bits) and the ESS series as job artifacts.
``job.params`` holds the FootSLAM parameters; ``job.inputs`` the walk, seed and optional prior map.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sqlalchemy.orm import Session

from app.engine import forks
from app.engine.footslam import FootSlam, FootSlamParams
from app.engine.footslam import params as fs_params
from app.jobs.base import (
    DbId,
    JobInterrupted,
    JobKind,
    JobLimits,
    JobSnapshot,
    Prepared,
    check_estimate,
    params_field,
    parse_params,
)
from app.services import maps as map_service
from app.services import site_map
from app.services import walks as walk_service
from app.services.artifacts import add_artifact
from app.services.errors import InvalidInputError


class FootSlamRequest(BaseModel):
    """Run FootSLAM on walk ``walk_id`` with ``params`` (FootSlamParams; defaults for the rest)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["footslam"]
    walk_id: DbId
    params: params_field(FootSlamParams) = Field(  # type: ignore[valid-type]
        default_factory=dict, description="the FootSLAM parameters (app/engine/footslam/params.py)"
    )
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of the filter's random generator")
    prior_map_id: DbId | None = Field(None, description="a map of the same site used as prior (eq. 18)")
    prior_weight: float = Field(
        1.0, gt=0, le=fs_params.MAX_PRIOR_WEIGHT, description="weight of the prior map's counts in eq. 18"
    )

    @field_validator("prior_weight")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("prior_weight must be finite")
        return v


def prepare(session: Session, req: FootSlamRequest, limits: JobLimits) -> Prepared:
    walk = walk_service.get_walk(session, req.walk_id, field="walk_id")
    walk_service.require_ready(session, walk)
    params = parse_params(FootSlamParams, req.params)
    if req.prior_map_id is not None:
        prior = map_service.get_map(session, req.prior_map_id, field="prior_map_id")
        if prior.site_id != walk.site_id:
            raise InvalidInputError(
                f"prior map {prior.id} belongs to site {prior.site_id}, walk {walk.id} to site "
                f"{walk.site_id}; use a prior map of the walk's site",
                field="prior_map_id",
            )
        if prior.hex_radius_m != params.hex_radius_m:
            raise InvalidInputError(
                f"prior map {prior.id} has hexagon radius {prior.hex_radius_m} m but params.hex_radius_m is "
                f"{params.hex_radius_m} m; they must match",
                field="prior_map_id",
            )
    if any(s > walk.n_steps for s in params.snapshot_steps):
        raise InvalidInputError(
            f"params.snapshot_steps: beyond the walk's {walk.n_steps} steps", field="params.snapshot_steps"
        )
    estimate = fs_params.estimate(params, walk.n_steps)
    what = f"FootSLAM with {params.n_particles:,} particles on walk {walk.id} ({walk.n_steps:,} steps)"
    check_estimate(estimate, limits, what)
    inputs = {
        "walk_id": req.walk_id,
        "seed": req.seed,
        "prior_map_id": req.prior_map_id,
        "prior_weight": req.prior_weight,
    }
    return Prepared(site_id=walk.site_id, inputs=inputs, params=params.to_dict())


def _ess_artifact(res, n_particles: int) -> dict:
    """The effective sample size after each step and the steps after which the filter resampled,
    for the job page's ESS plot."""
    return {
        "step": list(range(1, len(res.ess) + 1)),
        "ess": np.asarray(res.ess, np.float64).tolist(),
        "n_particles": int(n_particles),
        "resample_steps": [int(s) for s in res.resample_steps],
    }


def handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    params = FootSlamParams.from_dict(job.params)
    with session_factory() as session:
        walk = walk_service.load_walk(session, job.inputs["walk_id"])
        prior_id = job.inputs.get("prior_map_id")
        prior = map_service.load_map(session, prior_id) if prior_id else None
    report_progress(0.0, f"FootSLAM on walk {job.inputs['walk_id']}: {walk.n_steps} steps")
    # a walk through floors (dz_m) keeps each level apart (3-D FootSLAM) and makes multi-level maps
    fs = FootSlam(walk, params, job.inputs.get("seed", 0), prior, job.inputs.get("prior_weight", 1.0))
    for status in fs:
        report_progress(
            0.98 * status.step / status.n_steps, f"step {status.step}/{status.n_steps}, ESS {status.ess:.0f}"
        )
        if is_cancelled():
            raise JobInterrupted()
    report_progress(0.98, "building the maps")
    res = fs.result()
    if is_cancelled():
        raise JobInterrupted()
    report_progress(0.99, "checking the best map for a fork (a turned copy of a corridor)")
    multi = res.level_map is not None
    fork = forks.check_fork(
        fs.split_levels(res.best_map).folded() if multi else res.best_map, cancelled=is_cancelled
    )

    def add(session: Session, tmap, name: str, role: str):
        """A map of the run: as it is for a 2-D walk; split into its levels (format 2) otherwise."""
        got = map_service.measured(fs.split_levels(tmap)) if multi else None
        return map_service.add_map(
            session,
            tmap if got is None else got.tmap,
            site_id=job.site_id,
            name=f"FootSLAM walk {job.inputs['walk_id']} ({name})",
            origin="job",
            job_id=job.id,
            role=role,
            map_file=None if got is None else got.text,
            figures=None if got is None else got.figures,
            cells=None if got is None else got.cells,
        )

    def write(session: Session) -> dict:
        made = {}
        for role, tmap in (("accumulated", res.accumulated_map), ("best", res.best_map)):
            made[role] = add(session, tmap, role, role)
        if job.site_id is not None and job.parent_id is None:  # a finished walk joins its site's map
            site_map.contribute(
                session,
                job.site_id,
                "walk",
                made["accumulated"].id,
                walk_id=int(job.inputs["walk_id"]),
                source_job_id=job.id,
            )
        for step, tmap in sorted(res.snapshots.items()):
            add(session, tmap, f"snapshot at step {step}", f"snapshot-{step}")
        add_artifact(session, job.id, "ess", _ess_artifact(res, params.n_particles))
        path = res.best_path
        add_artifact(
            session,
            job.id,
            "path",
            {
                "particle": int(res.best_particle),
                "x_m": path[:, 0].tolist(),
                "y_m": path[:, 1].tolist(),
                "heading_rad": path[:, 2].tolist(),
                # a walk through floors: each pose's measured height and level (app/engine/levels.py)
                **(
                    {"z_m": res.levels.height_m.tolist(), "level": res.levels.level.tolist()}
                    if multi and res.levels is not None
                    else {}
                ),
            },
        )
        series = res.entropy_series
        add_artifact(
            session,
            job.id,
            "entropy_series",
            {
                "units": "bits",
                "step": series["step"].tolist(),
                "map_entropy": series["map_entropy_bits"].tolist(),
                "step_entropy_rate": series["step_entropy_rate_bits"].tolist(),
                "hexes": series["hexes"].tolist(),
            },
        )
        return {
            "maps": {role: row.id for role, row in made.items()},
            "figures": {role: row.figures["bits"] if row.figures else None for role, row in made.items()},
            "units": "bits",
            "steps_done": int(res.steps_done),
            "n_steps": int(res.n_steps),
            "best_particle": int(res.best_particle),
            "resamples": int(len(res.resample_steps)),
            "final_ess": float(res.ess[-1]) if len(res.ess) else None,
            "log_evidence_nats": float(res.log_evidence_nats),
            "best_scale_error_frac": float(res.best_scale_error_frac),
            # self_calibrate: the walk's odometry errors as the particles learnt them (else null)
            "calibration": res.calibration if params.self_calibrate else None,
            "fork_check": fork.to_json_dict(),
            "warnings": [w for w in [fork.warning()] if w],
        }

    return write


KIND = JobKind("footslam", FootSlamRequest, prepare, handler)
