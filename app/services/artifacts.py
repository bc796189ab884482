"""Job artifacts: named JSON outputs of a job that are not maps (best path, entropy series)."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from app.db.models import JobArtifact


def add_artifact(session: Session, job_id: int, name: str, data: Any) -> None:
    """Stage a job output (used by the handlers' writers, inside the success transaction)."""
    session.add(JobArtifact(job_id=job_id, name=name, data=data))
