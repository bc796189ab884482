"""Worker liveness and the queue's health: each worker's heartbeat row, and what /healthz reports
(queued jobs, the oldest one's age, live workers). Jobs queued with no live worker make it 503."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from app.db.base import utcnow
from app.db.models import Job, JobStatus, WorkerRow
from app.services.common import rowcount

#: rows of workers silent this long (killed without deregistering) are removed when another registers
FORGET_AFTER = dt.timedelta(days=1)


def register(session: Session, worker_id: str, host: str, pid: int) -> None:
    """Record a starting worker (again, if a row of a previous run with its id is left); commits."""
    stale = utcnow() - FORGET_AFTER
    session.execute(delete(WorkerRow).where((WorkerRow.id == worker_id) | (WorkerRow.heartbeat_at < stale)))
    now = utcnow()
    session.add(WorkerRow(id=worker_id, host=host, pid=pid, started_at=now, heartbeat_at=now))
    session.commit()


def beat(session: Session, worker_id: str, job_id: int | None) -> bool:
    """Renew a worker's heartbeat; False if its row is gone (then it registers again). Commits."""
    n = rowcount(
        session.execute(
            update(WorkerRow).where(WorkerRow.id == worker_id).values(heartbeat_at=utcnow(), job_id=job_id)
        )
    )
    session.commit()
    return bool(n)


def deregister(session: Session, worker_id: str) -> None:
    session.execute(delete(WorkerRow).where(WorkerRow.id == worker_id))
    session.commit()


@dataclass(frozen=True)
class QueueHealth:
    queued: int
    running: int
    #: age of the oldest queued job, seconds (None: nothing queued)
    oldest_queued_age_s: float | None
    #: workers whose heartbeat is younger than ``stale_after_s``
    live_workers: int

    @property
    def stuck(self) -> bool:
        """Jobs wait and no worker is alive to run them."""
        return self.queued > 0 and self.live_workers == 0


def queue_health(session: Session, stale_after_s: float) -> QueueHealth:
    """The queue as /healthz reports it; workers silent for ``stale_after_s`` count as dead."""
    now = utcnow()
    queued, oldest = session.execute(
        select(func.count(Job.id), func.min(Job.created_at)).where(Job.status == JobStatus.QUEUED)
    ).one()
    running = session.scalar(select(func.count(Job.id)).where(Job.status == JobStatus.RUNNING)) or 0
    fresh = now - dt.timedelta(seconds=stale_after_s)
    live = session.scalar(select(func.count(WorkerRow.id)).where(WorkerRow.heartbeat_at >= fresh)) or 0
    age = None if oldest is None else max(0.0, (now - oldest).total_seconds())
    return QueueHealth(int(queued), int(running), age, int(live))
