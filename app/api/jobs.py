"""/v1/jobs: post a job (202), follow it, cancel it, fetch its non-map outputs, delete it."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Query, Request, Response

from app.api.auth import Admin, Contributor, Reader
from app.api.deps import IdPath, IdQuery, Limit, Offset, SessionDep, SettingsDep, forget_maps, problems
from app.api.schemas import (
    TEXT_PATTERN,
    EntropySeries,
    JobLocalization,
    JobOut,
    JobPage,
    JobPath,
    JobPaths,
    JobRequest,
    JobStatus,
)
from app.jobs import REGISTRY, prepare
from app.jobs.base import JobLimits
from app.services import jobs as service

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Reader])
KINDS = ", ".join(sorted(k.name for k in REGISTRY.values() if k.request_model is not None))


@router.post(
    "",
    status_code=202,
    operation_id="createJob",
    responses=problems(404, 409, 422),
    dependencies=[Contributor],
    description=f"Queue a job; kinds available: {KINDS}. Answers 202 with the job to poll; 409 for a walk "
    "whose IMU conversion is pending or failed; 422 naming `params.<field>` for a bad parameter, and for a "
    "job whose estimated memory or time is over the service's limits (FEETSLAM_MAX_JOB_MEMORY_BYTES, "
    "FEETSLAM_MAX_JOB_SECONDS), with the estimate and what to change.",
)
def create_job(
    body: Annotated[JobRequest, Body()], session: SessionDep, settings: SettingsDep, response: Response
) -> JobOut:
    prepared = prepare(session, body, JobLimits.of(settings))
    job = service.create_job(session, body.kind, prepared, settings.max_attempts)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    return JobOut.model_validate(job)


@router.get("", operation_id="listJobs", responses=problems(422))
def list_jobs(
    session: SessionDep,
    limit: Limit = 50,
    offset: Offset = 0,
    status: Annotated[JobStatus | None, Query(description="only jobs in this state")] = None,
    kind: Annotated[str | None, Query(max_length=40, pattern=TEXT_PATTERN)] = None,
    parent_id: IdQuery = None,
) -> JobPage:
    items, total = service.list_jobs(session, limit, offset, status, kind, parent_id)
    return JobPage(items=[JobOut.model_validate(j) for j in items], total=total, limit=limit, offset=offset)


@router.get("/{job_id}", operation_id="getJob", responses=problems(404, 422))
def get_job(session: SessionDep, job_id: IdPath) -> JobOut:
    return JobOut.model_validate(service.get_job(session, job_id))


@router.post(
    "/{job_id}/cancel",
    operation_id="cancelJob",
    responses=problems(404, 409, 422),
    dependencies=[Contributor],
)
def cancel_job(session: SessionDep, job_id: IdPath) -> JobOut:
    """Cancel a queued or waiting job (and its child jobs) now, or ask the worker running it to stop
    within a second of work (409 if finished); it then ends "cancelled" and stores nothing, even if its
    work was done already. A Turbo FeetSLAM job keeps the rounds it finished (their merged maps and
    figures in ``result``)."""
    return JobOut.model_validate(service.cancel_job(session, job_id))


@router.delete(
    "/{job_id}",
    status_code=204,
    operation_id="deleteJob",
    responses=problems(404, 409, 422),
    dependencies=[Admin],
    description="Delete a finished job (an admin key of its site, or a global admin) with its child "
    "jobs, its artifacts and the maps it made, except the maps another job reads: those stay, with "
    "job_id null. 409 while the job (or a child of it) is queued, running or waiting (cancel it "
    "first), and for a child job (it is deleted with its parent). A walk converted by an imu_to_walk "
    "job keeps its steps, with job_id null.",
)
def delete_job(request: Request, session: SessionDep, job_id: IdPath) -> Response:
    deleted = service.delete_job(session, job_id)
    forget_maps(request, [*deleted.map_ids, *deleted.kept_map_ids])  # the kept ones lose their job's paths
    return Response(status_code=204)


@router.get("/{job_id}/path", operation_id="getJobPath", responses=problems(404, 409, 422))
def get_job_path(session: SessionDep, job_id: IdPath) -> JobPath:
    """The best particle's path of a finished FootSLAM job (in the walk's frame), or of a finished
    localize job (in the site frame)."""
    return JobPath(job_id=job_id, **service.get_artifact(session, job_id, "path"))


@router.get("/{job_id}/paths", operation_id="getJobPaths", responses=problems(404, 409, 422))
def get_job_paths(session: SessionDep, job_id: IdPath) -> JobPaths:
    """Every walk's best path by walk id, x_m, y_m, heading_rad from each walk's start: in the common
    frame of a finished (or cancelled after a round) Turbo FeetSLAM job, or a FootSLAM job's one walk."""
    return JobPaths(job_id=job_id, paths=service.get_paths(session, job_id))


@router.get("/{job_id}/entropy-series", operation_id="getJobEntropySeries", responses=problems(404, 409, 422))
def get_job_entropy_series(session: SessionDep, job_id: IdPath) -> EntropySeries:
    """The map entropy series recorded while a FootSLAM job ran."""
    return EntropySeries(job_id=job_id, **service.get_artifact(session, job_id, "entropy_series"))


@router.get("/{job_id}/localization", operation_id="getJobLocalization", responses=problems(404, 409, 422))
def get_job_localization(session: SessionDep, job_id: IdPath) -> JobLocalization:
    """The localised path of a finished localize job: the best particle's poses in the site frame, the
    site map version it was localised on, and which poses lie in mapped hexagons (the confidence
    figures are in the job's ``result``)."""
    return JobLocalization(job_id=job_id, **service.get_artifact(session, job_id, "localization"))
