"""Job kind ``align``: the rigid transform of map ``map_id`` onto ``reference_map_id`` that minimises a
relative entropy (paper 4.2 / 5.2.2: eq. 35 with corrected eq. 37, or eq. 40), and the aligned map."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy.orm import Session

from app.engine import alignment
from app.engine import alignment_params as ap
from app.engine.alignment_params import AlignParams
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
from app.services.artifacts import add_artifact
from app.services.errors import InvalidInputError


class AlignRequest(BaseModel):
    """Align map ``map_id`` (P) onto ``reference_map_id`` (Q)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["align"]
    map_id: DbId
    reference_map_id: DbId
    params: params_field(AlignParams) = Field(  # type: ignore[valid-type]
        default_factory=dict, description="the alignment's parameters (app/engine/alignment_params.py)"
    )


def prepare(session: Session, req: AlignRequest, limits: JobLimits) -> Prepared:
    p = map_service.get_map(session, req.map_id, field="map_id")
    q = map_service.get_map(session, req.reference_map_id, field="reference_map_id")
    params = parse_params(AlignParams, req.params)
    if p.hex_radius_m != q.hex_radius_m:
        raise InvalidInputError(
            f"map {p.id} has hexagon radius {p.hex_radius_m} m, map {q.id} {q.hex_radius_m} m; "
            "they must match",
            field="reference_map_id",
        )
    for row, field in ((p, "map_id"), (q, "reference_map_id")):
        if row.n_hexes == 0:
            raise InvalidInputError(f"map {row.id} has no hexagons; it cannot be aligned", field=field)
    check_estimate(
        ap.estimate(params, p.hex_radius_m, p.n_hexes, q.n_hexes),
        limits,
        f"aligning map {p.id} ({p.n_hexes:,} hexagons) onto map {q.id} ({q.n_hexes:,}) with "
        f"{ap.rotation_count(params.rotation_step_deg):,} rotations within {params.max_shift_m:g} m",
    )
    return Prepared(
        site_id=p.site_id,
        inputs={"map_id": req.map_id, "reference_map_id": req.reference_map_id},
        params=params.to_dict(),
    )


def handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    params = AlignParams.from_dict(job.params)
    with session_factory() as session:
        p = map_service.load_map(session, job.inputs["map_id"])
        q = map_service.load_map(session, job.inputs["reference_map_id"])
    report_progress(
        0.05, f"searching rotations every {params.rotation_step_deg} deg, shifts to {params.max_shift_m} m"
    )
    try:
        res = alignment.align_maps(
            p,
            q,
            rotation_step_deg=params.rotation_step_deg,
            max_shift_m=params.max_shift_m,
            pivot_m=params.pivot_m,
            metric=params.metric,
            units=params.units,
            sub_cells=params.sub_cells,
            cancelled=is_cancelled,
        )
    except (ValueError, MapMismatchError) as exc:
        raise JobFailed(str(exc)) from None
    report_progress(0.9, "storing the aligned map")
    aligned = alignment.apply_alignment(p, res)
    doc = res.to_json_dict()

    def write(session: Session) -> dict:
        row = map_service.add_map(
            session,
            aligned,
            site_id=job.site_id,
            name=f"map {job.inputs['map_id']} aligned to map {job.inputs['reference_map_id']}",
            origin="job",
            job_id=job.id,
            role="aligned",
        )
        add_artifact(session, job.id, "alignment", doc)
        transform = {k: doc[k] for k in ("rotation_rad", "tx_m", "ty_m", "pivot_m")}
        return {
            "maps": {"aligned": row.id},
            "transform": transform,
            "metric": res.metric,
            "score": float(res.score),
            "units": res.units,
        }

    return write


KIND = JobKind("align", AlignRequest, prepare, handler)
