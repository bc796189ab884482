"""GET /healthz: the API answers, its database does, and the queue has a live worker when jobs wait
(503 when jobs are queued and no worker's heartbeat is fresh: they would wait forever)."""

from __future__ import annotations

from fastapi import APIRouter, Response
from sqlalchemy import text

from app.api.deps import SessionDep, SettingsDep
from app.api.schemas import Health, QueueStatus
from app.services import workers

router = APIRouter(tags=["health"])


@router.get(
    "/healthz",
    operation_id="health",
    responses={503: {"model": Health, "description": "jobs are queued and no worker is alive"}},
)
def health(session: SessionDep, settings: SettingsDep, response: Response) -> Health:
    session.execute(text("SELECT 1"))
    q = workers.queue_health(session, stale_after_s=settings.lease_s)
    if q.stuck:
        response.status_code = 503
    return Health(
        status="no-worker" if q.stuck else "ok",
        database="ok",
        queue=QueueStatus(
            queued=q.queued,
            running=q.running,
            oldest_queued_age_s=q.oldest_queued_age_s,
            live_workers=q.live_workers,
        ),
    )
