"""Jobs as the API sees them: post (already checked by its kind's ``prepare``), list, get, cancel,
artifacts. The job kinds (app/jobs) sit above this layer: the caller looks the kind up and passes what
its ``prepare`` made."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.db.base import utcnow
from app.db.models import Job, JobArtifact, JobStatus
from app.services import queue, scope
from app.services.common import get_or_404, paginate, rowcount
from app.services.errors import ConflictError, NotFoundError


@dataclass(frozen=True)
class Prepared:
    """A posted job after its references and params were checked: what goes into the jobs row."""

    site_id: int | None
    inputs: dict[str, Any]
    params: dict[str, Any]


def create_job(session: Session, kind: str, prepared: Prepared, max_attempts: int) -> Job:
    """Queue a job of ``kind`` as its kind's ``prepare`` checked it; commits."""
    job = queue.enqueue(
        session,
        kind,
        site_id=prepared.site_id,
        inputs=prepared.inputs,
        params=prepared.params,
        max_attempts=max_attempts,
    )
    session.commit()
    return job


def get_job(session: Session, job_id: int) -> Job:
    return get_or_404(session, Job, job_id, "job")


def list_jobs(
    session: Session,
    limit: int,
    offset: int,
    status: str | None = None,
    kind: str | None = None,
    parent_id: int | None = None,
) -> tuple[list[Job], int]:
    """The jobs the caller may see, by id; optionally only one status, kind or parent's children."""
    stmt = scope.restrict(select(Job).order_by(Job.id), Job.site_id)
    if status is not None:
        stmt = stmt.where(Job.status == status)
    if kind is not None:
        stmt = stmt.where(Job.kind == kind)
    if parent_id is not None:
        stmt = stmt.where(Job.parent_id == parent_id)
    return paginate(session, stmt, limit, offset)


def _cancel(session: Session, which) -> int:
    """Cancel the queued or waiting jobs among ``which`` at once, flag the running ones; how many."""
    n = rowcount(
        session.execute(
            update(Job)
            .where(which, Job.status.in_((JobStatus.QUEUED, JobStatus.WAITING)))
            .values(
                status=JobStatus.CANCELLED, cancel_requested=True, message="cancelled", finished_at=utcnow()
            )
            .execution_options(synchronize_session=False)
        )
    )
    n += rowcount(
        session.execute(
            update(Job)
            .where(which, Job.status == JobStatus.RUNNING)
            .values(cancel_requested=True, message="cancel requested")
            .execution_options(synchronize_session=False)
        )
    )
    return int(n)


def cancel_job(session: Session, job_id: int) -> Job:
    """Cancel a queued or waiting job (and its child jobs) at once, or flag a running one for its
    worker; 409 once it has finished."""
    get_job(session, job_id)
    n = _cancel(session, Job.id == job_id)
    if n:
        _cancel(session, Job.parent_id == job_id)
    session.commit()
    job = session.get_one(Job, job_id, populate_existing=True)
    if n == 0:
        raise ConflictError(
            f"job {job_id} has already {job.status}; only queued or running jobs can be cancelled"
        )
    return job


def get_artifact(session: Session, job_id: int, name: str):
    """A job's stored output ``name`` (e.g. the best path): 409 while the job has not succeeded."""
    job = get_job(session, job_id)
    if job.status != JobStatus.SUCCEEDED:
        raise ConflictError(f"job {job_id} is {job.status}; its {name} exists once it has succeeded")
    data = session.scalar(
        select(JobArtifact.data).where(JobArtifact.job_id == job_id, JobArtifact.name == name)
    )
    if data is None:
        raise NotFoundError(f"{name} of job", job_id)
    return data
