"""The registry of job kinds: ``kind -> JobKind`` (request schema, prepare, handler).

A new kind is one module here defining ``KIND``, imported below and listed in :data:`REGISTRY` (whose
order is the order of the kinds' request schemas in the API).
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.jobs import (
    align,
    footslam,
    imu_to_walk,
    localize,
    site_map_join,
    transform_map,
    turbo_feetslam,
    turbo_footslam_run,
)
from app.jobs.base import JobKind, JobLimits, Prepared
from app.services.errors import InvalidInputError

REGISTRY: dict[str, JobKind] = {
    kind.name: kind
    for kind in (
        footslam.KIND,
        align.KIND,
        turbo_feetslam.KIND,
        turbo_footslam_run.KIND,
        transform_map.KIND,
        imu_to_walk.KIND,
        localize.KIND,
        site_map_join.MERGE_KIND,
        site_map_join.JOIN_KIND,
        site_map_join.REBUILD_KIND,
    )
}


def prepare(session: Session, request, limits: JobLimits) -> Prepared:
    """Check a posted job request (a kind's ``request_model``) with its kind's ``prepare``: its inputs,
    its parameters and its estimated memory and time against ``limits``."""
    kind = REGISTRY.get(request.kind)
    if kind is None or kind.prepare is None:  # the API's schema restricts kinds; this guards direct callers
        raise InvalidInputError(f"unknown job kind {request.kind!r}", field="kind")
    return kind.prepare(session, request, limits)
