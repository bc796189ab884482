"""Job artifacts: named JSON outputs of a job that are not maps (best path, entropy series), and the
internal records of a Turbo FeetSLAM job (a round's state, each run's prior and result)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import delete, select, update
from sqlalchemy.orm import Session

from app.db.models import JobArtifact
from app.services.common import rowcount


def add_artifact(session: Session, job_id: int, name: str, data: Any) -> None:
    """Stage a job output (used by the handlers' writers, inside the success transaction); a second
    output of the same name for the same job violates the unique key, so each is written once."""
    session.add(JobArtifact(job_id=job_id, name=name, data=data))


def put_artifact(session: Session, job_id: int, name: str, data: Any) -> None:
    """Stage ``data`` as the job's artifact ``name``, replacing an earlier one (a parent's state)."""
    n = rowcount(
        session.execute(
            update(JobArtifact)
            .where(JobArtifact.job_id == job_id, JobArtifact.name == name)
            .values(data=data)
            .execution_options(synchronize_session=False)
        )
    )
    if n == 0:
        add_artifact(session, job_id, name, data)


def artifact_data(session: Session, job_id: int, name: str) -> Any | None:
    """The data of the job's artifact ``name``, or None if it has none."""
    return session.scalar(
        select(JobArtifact.data).where(JobArtifact.job_id == job_id, JobArtifact.name == name)
    )


def drop_artifacts(session: Session, job_ids: list[int], name: str) -> None:
    """Stage the deletion of artifact ``name`` of these jobs (inputs no longer needed)."""
    session.execute(
        delete(JobArtifact)
        .where(JobArtifact.job_id.in_(job_ids), JobArtifact.name == name)
        .execution_options(synchronize_session=False)
    )
