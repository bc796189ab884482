"""Job kind ``transform_map``: a stored map moved by a rigid transform and re-discretised (paper 5.1.1)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy.orm import Session

from app.engine import alignment_params as ap
from app.engine.alignment_params import MapTransformParams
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


class TransformMapRequest(BaseModel):
    """Move map ``map_id`` by a rotation about ``pivot_m`` then a translation."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["transform_map"]
    map_id: DbId
    params: params_field(MapTransformParams) = Field(  # type: ignore[valid-type]
        default_factory=dict, description="the transform (app/engine/alignment_params.py)"
    )


def prepare(session: Session, req: TransformMapRequest, limits: JobLimits) -> Prepared:
    src = map_service.get_map(session, req.map_id, field="map_id")
    params = parse_params(MapTransformParams, req.params)
    what = f"moving map {src.id} ({src.n_hexes:,} hexagons)"
    check_estimate(ap.estimate_transform(src.n_hexes), limits, what)
    return Prepared(site_id=src.site_id, inputs={"map_id": req.map_id}, params=params.to_dict())


def handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    p = MapTransformParams.from_dict(job.params)
    with session_factory() as session:
        tmap = map_service.load_map(session, job.inputs["map_id"])
    report_progress(0.1, f"transforming {tmap.n_hexes} hexagons")
    moved = tmap.transformed(p.rotation_rad, p.tx_m, p.ty_m, p.pivot_m)
    if is_cancelled():
        raise JobInterrupted()
    report_progress(0.9, "storing the transformed map")

    def write(session: Session) -> dict:
        row = map_service.add_map(
            session,
            moved,
            site_id=job.site_id,
            name=f"map {job.inputs['map_id']} transformed",
            origin="job",
            job_id=job.id,
            role="transformed",
        )
        return {"maps": {"transformed": row.id}, "hexes": row.n_hexes, "figures": row.figures}

    return write


KIND = JobKind("transform_map", TransformMapRequest, prepare, handler)
