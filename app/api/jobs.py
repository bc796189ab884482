"""/v1/jobs: post a job (202), follow it, cancel it, fetch its non-map outputs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Query, Response

from app.api.auth import Contributor, Reader
from app.api.deps import IdPath, IdQuery, Limit, Offset, SessionDep, SettingsDep, problems
from app.api.schemas import TEXT_PATTERN, EntropySeries, JobOut, JobPage, JobPath, JobRequest, JobStatus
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
    """Cancel a queued or waiting job (and its child jobs) now, or ask the worker running it to stop at
    its next step (409 if finished)."""
    return JobOut.model_validate(service.cancel_job(session, job_id))


@router.get("/{job_id}/path", operation_id="getJobPath", responses=problems(404, 409, 422))
def get_job_path(session: SessionDep, job_id: IdPath) -> JobPath:
    """The best particle's path of a finished FootSLAM job."""
    return JobPath(job_id=job_id, **service.get_artifact(session, job_id, "path"))


@router.get("/{job_id}/entropy-series", operation_id="getJobEntropySeries", responses=problems(404, 409, 422))
def get_job_entropy_series(session: SessionDep, job_id: IdPath) -> EntropySeries:
    """The map entropy series recorded while a FootSLAM job ran."""
    return EntropySeries(job_id=job_id, **service.get_artifact(session, job_id, "entropy_series"))
