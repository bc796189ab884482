"""Job kind ``turbo_feetslam``: Turbo FeetSLAM over several walks of one site (paper 5.2.2).

Outputs: the merged map (common frame) and each walk's last FootSLAM map moved into the common frame,
as maps; the transforms and per-round figures (map entropy eq. 26, step entropy rate eq. 32, relative
map entropy eq. 35/37 to the previous round, in bits) in the result; the walks' best paths in the
common frame as the ``paths`` artifact.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Walk
from app.engine import feetslam as turbo
from app.jobs.base import DbId, JobInterrupted, JobKind, JobSnapshot, Prepared
from app.jobs.footslam import MAX_PARTICLES
from app.services import maps as map_service
from app.services import walks as walk_service
from app.services.artifacts import add_artifact
from app.services.errors import InvalidInputError, NotFoundError

MAX_WALKS = 50


class TurboRequest(BaseModel):
    """Run Turbo FeetSLAM on walks ``walk_ids`` (all of one site) with ``params`` (TurboParams)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["turbo_feetslam"]
    walk_ids: list[DbId] = Field(min_length=1, max_length=MAX_WALKS)
    params: dict = Field(
        default_factory=dict, description="TurboParams, with FootSLAM params under 'footslam'"
    )
    seed: int = Field(0, ge=0, le=2**63 - 1)


def parse_params(params: dict) -> turbo.TurboParams:
    try:
        parsed = turbo.TurboParams.from_dict(params)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"params: {exc}", field="params") from None
    if parsed.footslam.n_particles > MAX_PARTICLES:
        raise InvalidInputError(
            f"params.footslam.n_particles: at most {MAX_PARTICLES} particles per walk",
            field="params.footslam.n_particles",
        )
    return parsed


def prepare(session: Session, req: TurboRequest) -> Prepared:
    if len(set(req.walk_ids)) != len(req.walk_ids):
        raise InvalidInputError("walk_ids lists a walk more than once", field="walk_ids")
    rows = {w.id: w for w in session.scalars(select(Walk).where(Walk.id.in_(req.walk_ids)))}
    missing = [i for i in req.walk_ids if i not in rows]
    if missing:
        raise NotFoundError("walk", missing[0], field="walk_ids")
    sites = {rows[i].site_id for i in req.walk_ids}
    if len(sites) > 1:
        raise InvalidInputError(
            f"the walks belong to different sites {sorted(sites)}; Turbo FeetSLAM merges walks of one site",
            field="walk_ids",
        )
    params = parse_params(req.params)
    doc = dict(vars(params))
    doc["footslam"] = params.footslam.to_dict()
    return Prepared(
        site_id=sites.pop(), inputs={"walk_ids": list(req.walk_ids), "seed": req.seed}, params=doc
    )


def handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    params = turbo.TurboParams.from_dict(job.params)
    walk_ids = list(job.inputs["walk_ids"])
    with session_factory() as session:
        walks = [walk_service.load_walk(session, i) for i in walk_ids]
    try:
        res = turbo.run_turbo(
            walks, params, job.inputs.get("seed", 0), progress=report_progress, cancelled=is_cancelled
        )
    except turbo.Cancelled:
        raise JobInterrupted() from None
    report_progress(0.99, "storing the maps")
    walk_maps = [o.map_common() for o in res.walks]

    def write(session: Session) -> dict:
        merged = map_service.add_map(
            session,
            res.merged_map,
            site_id=job.site_id,
            name=f"Turbo FeetSLAM job {job.id} (merged)",
            origin="job",
            job_id=job.id,
            role="merged",
        )
        per_walk = {}
        for wid, tmap in zip(walk_ids, walk_maps, strict=True):
            row = map_service.add_map(
                session,
                tmap,
                site_id=job.site_id,
                name=f"walk {wid} in the common frame",
                origin="job",
                job_id=job.id,
                role=f"walk {wid}",
            )
            per_walk[str(wid)] = row.id
        add_artifact(
            session,
            job.id,
            "paths",
            {
                str(wid): {"x_m": p[:, 0].tolist(), "y_m": p[:, 1].tolist(), "heading_rad": p[:, 2].tolist()}
                for wid, p in zip(walk_ids, (o.path_common() for o in res.walks), strict=True)
            },
        )
        return {
            "maps": {"merged": merged.id, "walks": per_walk},
            "reference_walk_id": walk_ids[res.reference_walk],
            "transforms": {str(w): o.transform.as_dict() for w, o in zip(walk_ids, res.walks, strict=True)},
            "rounds": [
                {
                    "round": f.round,
                    "map_entropy": f.map_entropy_bits,
                    "step_entropy_rate": f.step_entropy_rate_bits,
                    "relative_map_entropy": f.relative_map_entropy_bits,
                    "merge_order_walk_ids": [walk_ids[i] for i in f.merge_order],
                }
                for f in res.rounds
            ],
            "units": "bits",
        }

    return write


KIND = JobKind("turbo_feetslam", TurboRequest, prepare, handler)
