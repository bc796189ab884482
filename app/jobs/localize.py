"""Job kind ``localize``: localise a walk on its site's map without changing the map (issue 21 item 4).

FootSLAM of the walk with the site map's current version only as prior (eq. 18), from a given start
pose in the site frame or one found by aligning the walk's own FootSLAM path to the site map (eq.
35/37); :mod:`app.engine.localize` has the definitions. Outputs: the best path in the site frame as
the artifact ``localization`` (GET /v1/jobs/{id}/localization, with which of its poses lie in mapped
hexagons) and ``path`` (GET /v1/jobs/{id}/path), and in ``result`` how confident it is. It stores no
map and contributes nothing to the site map: the site map's versions and current map stay as they are.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator
from sqlalchemy.orm import Session

from app.engine import localize as engine
from app.engine.localize import LocalizeParams
from app.engine.transition_map import MapMismatchError
from app.jobs.base import (
    DbId,
    JobFailed,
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


class StartPoseIn(BaseModel):
    """A start pose in the site frame."""

    model_config = ConfigDict(extra="forbid")

    x_m: float = Field(ge=-1e6, le=1e6)
    y_m: float = Field(ge=-1e6, le=1e6)
    heading_rad: float = Field(ge=-100, le=100)

    @field_validator("x_m", "y_m", "heading_rad")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v


class LocalizeRequest(BaseModel):
    """Localise walk ``walk_id`` on its site's current map (the map only as prior: it does not change)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["localize"]
    walk_id: DbId
    params: params_field(LocalizeParams) = Field(  # type: ignore[valid-type]
        default_factory=dict, description="the localisation's parameters (app/engine/localize.py)"
    )
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of the filters' random generators")
    start: StartPoseIn | None = Field(
        None,
        description="the walk's start pose in the site frame; null: found by aligning the walk's own "
        "FootSLAM path to the site map (eq. 35/37)",
    )


def prepare(session: Session, req: LocalizeRequest, limits: JobLimits) -> Prepared:
    walk = walk_service.get_walk(session, req.walk_id, field="walk_id")
    walk_service.require_ready(session, walk)
    params = parse_params(LocalizeParams, req.params)
    if walk.site_id is None:
        raise InvalidInputError(f"walk {walk.id} belongs to no site; it has no site map", field="walk_id")
    version = site_map.current_version(session, walk.site_id)
    if version is None:
        raise site_map.NoSiteMapError(walk.site_id)
    prior = map_service.get_map(session, version.map_id)
    if prior.hex_radius_m != params.footslam.hex_radius_m:
        raise InvalidInputError(
            f"site {walk.site_id}'s map has hexagon radius {prior.hex_radius_m} m but "
            f"params.footslam.hex_radius_m is {params.footslam.hex_radius_m} m; they must match",
            field="params.footslam.hex_radius_m",
        )
    if prior.n_hexes == 0:
        raise InvalidInputError(f"site {walk.site_id}'s map has no hexagons to localise on", field="walk_id")
    estimate = engine.estimate(params, walk.n_steps, prior.n_hexes, aligned=req.start is None)
    what = (
        f"localising walk {walk.id} ({walk.n_steps:,} steps) with {params.footslam.n_particles:,} particles "
        f"on site {walk.site_id}'s map ({prior.n_hexes:,} hexagons)"
    )
    check_estimate(estimate, limits, what)
    inputs = {
        "walk_id": req.walk_id,
        "seed": req.seed,
        "start": req.start.model_dump() if req.start is not None else None,
        # the site map's version at posting: the job localises on it even if the map grows meanwhile
        "prior_map_id": version.map_id,
        "site_map_version": version.version,
    }
    return Prepared(site_id=walk.site_id, inputs=inputs, params=params.to_dict())


def handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    params = LocalizeParams.from_dict(job.params)
    with session_factory() as session:
        walk = walk_service.load_walk(session, job.inputs["walk_id"])
        prior = map_service.load_map(session, job.inputs["prior_map_id"])
    s = job.inputs.get("start")
    start = (s["x_m"], s["y_m"], s["heading_rad"]) if s else None
    report_progress(0.0, f"localising walk {job.inputs['walk_id']} ({walk.n_steps} steps) on the site map")
    try:
        loc = engine.localize(
            walk, prior, params, int(job.inputs.get("seed", 0)), start, report_progress, is_cancelled
        )
    except (ValueError, MapMismatchError) as exc:
        raise JobFailed(str(exc)) from None
    path = loc.path
    doc = {
        "site_id": job.site_id,
        "site_map_version": job.inputs["site_map_version"],
        "map_id": job.inputs["prior_map_id"],
        "particle": loc.best_particle,
        "x_m": path[:, 0].tolist(),
        "y_m": path[:, 1].tolist(),
        "heading_rad": path[:, 2].tolist(),
        "in_mapped_hex": loc.in_mapped_hex.tolist(),
    }
    transform = loc.transform.as_dict() if loc.transform is not None else None

    def write(session: Session) -> dict:
        add_artifact(session, job.id, "localization", doc)
        add_artifact(
            session,
            job.id,
            "path",
            {k: doc[k] for k in ("particle", "x_m", "y_m", "heading_rad")},
        )
        return {
            "frame": "site",
            "site_map_version": job.inputs["site_map_version"],
            "map_id": job.inputs["prior_map_id"],
            "steps": loc.steps,
            "start": {"x_m": loc.start[0], "y_m": loc.start[1], "heading_rad": loc.start[2]},
            "start_from": loc.start_from,
            "start_position_sigma_m": loc.start_position_sigma_m,
            "start_heading_sigma_rad": loc.start_heading_sigma_rad,
            "transform": transform,
            "alignment_score_bits": loc.alignment_score_bits,
            "start_candidates": loc.candidates,
            "chosen_candidate": loc.chosen,
            "log_evidence_per_step_nats": loc.log_evidence_per_step_nats,
            "own_log_evidence_per_step_nats": loc.own_log_evidence_per_step_nats,
            "evidence_gain_per_step_nats": loc.evidence_gain_per_step_nats,
            "end_spread_m": loc.end_spread_m,
            "mapped_step_frac": loc.mapped_step_frac,
            "final_ess": loc.final_ess if math.isfinite(loc.final_ess) else None,
        }

    return write


KIND = JobKind("localize", LocalizeRequest, prepare, handler)
