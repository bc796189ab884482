"""GET /healthz: the API answers, its database does, and the queue has a live worker when jobs wait
(503 when jobs are queued and no worker's heartbeat is fresh: they would wait forever).

Keyless, so it must not be a lever on the database: one probe (in a thread, off the event loop) serves
every call for ``health_cache_s``, and concurrent calls wait for the same probe.
"""

from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import text

from app.api.schemas import Health, QueueStatus
from app.services import workers

router = APIRouter(tags=["health"])


class HealthProbe:
    """The latest probe of the database and the queue, renewed when older than ``max_age_s``."""

    def __init__(self, session_factory, stale_after_s: float, max_age_s: float):
        self.session_factory = session_factory
        self.stale_after_s, self.max_age_s = stale_after_s, max_age_s
        self._lock = asyncio.Lock()
        self._at = -float("inf")
        self._health: workers.QueueHealth | None = None

    def _probe(self) -> workers.QueueHealth:
        with self.session_factory() as session:
            session.execute(text("SELECT 1"))
            return workers.queue_health(session, stale_after_s=self.stale_after_s)

    async def current(self) -> workers.QueueHealth:
        async with self._lock:
            if self._health is None or time.monotonic() - self._at >= self.max_age_s:
                self._health = await run_in_threadpool(self._probe)
                self._at = time.monotonic()
            return self._health


def _probe_of(request: Request) -> HealthProbe:
    state = request.app.state
    probe = getattr(state, "health_probe", None)
    if probe is None:  # made on first use: the event loop that serves it exists by now
        probe = state.health_probe = HealthProbe(
            state.session_factory, state.settings.lease_s, state.settings.health_cache_s
        )
    return probe


@router.get(
    "/healthz",
    operation_id="health",
    responses={503: {"model": Health, "description": "jobs are queued and no worker is alive"}},
)
async def health(request: Request, response: Response) -> Health:
    q = await _probe_of(request).current()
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
