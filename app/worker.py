"""The job worker: claims one job at a time from the jobs table, runs its kind's handler, keeps the
lease alive from a heartbeat thread (progress and cancel flag every ``heartbeat_s``), and commits the
results in the transaction that marks the job succeeded (or, for a step that fanned out child jobs,
waiting for them). Any number of workers, on any number of hosts, share one database's queue.
Handlers run in the internal scope (app/services/scope.py): a job reads what its inputs name, of any site.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import traceback
import uuid

from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.models import Job
from app.engine.cancel import Cancelled
from app.jobs import REGISTRY
from app.jobs.base import JobFailed, JobInterrupted, JobKind, JobSnapshot
from app.services import queue, scope, workers

log = logging.getLogger("feetslam.worker")


class _Lease(threading.Thread):
    """Renews one claimed job's lease every ``heartbeat_s``, writing the latest progress and message."""

    def __init__(self, session_factory: sessionmaker[Session], job_id: int, token: str, settings: Settings):
        super().__init__(name=f"lease-{job_id}", daemon=True)
        self._factory = session_factory
        self.job_id, self.token = job_id, token
        self.lease_s, self.heartbeat_s = settings.lease_s, settings.heartbeat_s
        self.progress, self.message = 0.0, "started"
        self.cancel_requested = False
        self.lost = False
        self._done = threading.Event()

    def report(self, fraction: float, message: str) -> None:
        self.progress, self.message = float(fraction), str(message)

    def beat(self) -> None:
        try:
            with self._factory() as session:
                flag = queue.heartbeat(
                    session, self.job_id, self.token, self.lease_s, self.progress, self.message
                )
        except Exception:  # a busy database: try again at the next beat, well within the lease
            log.exception("heartbeat of job %s failed", self.job_id)
            return
        if flag is None:
            self.lost = True
        elif flag:
            self.cancel_requested = True

    def run(self) -> None:
        while not self._done.wait(self.heartbeat_s):
            self.beat()
            if self.lost:
                return

    def stop(self) -> None:
        self._done.set()
        self.join()


class Worker:
    """Runs jobs from the database behind ``session_factory``; ``stop`` ends the loop (and the job)."""

    def __init__(
        self,
        session_factory: sessionmaker[Session],
        settings: Settings,
        worker_id: str | None = None,
        registry: dict[str, JobKind] | None = None,
    ):
        self.session_factory = session_factory
        self.settings = settings
        self.worker_id = worker_id or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.registry = REGISTRY if registry is None else registry
        self.stop = threading.Event()
        #: the job being run now (reported with the worker's heartbeat)
        self.current_job: int | None = None

    def run_forever(self) -> None:
        log.info("worker %s polling every %.2f s", self.worker_id, self.settings.poll_interval_s)
        beat = threading.Thread(target=self._beat_forever, name="worker-heartbeat", daemon=True)
        beat.start()
        try:
            while not self.stop.is_set():
                try:
                    ran = self.run_once()
                except Exception:  # database unavailable or similar: wait and retry
                    log.exception("worker loop error")
                    ran = None
                if ran is None:
                    self.stop.wait(self.settings.poll_interval_s)
        finally:
            self.stop.set()
            beat.join()
            try:
                with self.session_factory() as session:
                    workers.deregister(session, self.worker_id)
            except Exception:  # the row then ages out; /healthz counts only fresh heartbeats
                log.exception("worker %s could not deregister", self.worker_id)

    def _beat_forever(self) -> None:
        """This worker's liveness row, renewed every ``heartbeat_s`` while it runs (idle or busy)."""
        registered = False
        while True:
            try:
                with self.session_factory() as session:
                    if not registered or not workers.beat(session, self.worker_id, self.current_job):
                        workers.register(session, self.worker_id, socket.gethostname(), os.getpid())
                        registered = True
            except Exception:  # a busy or unreachable database: try again at the next beat
                log.exception("worker heartbeat failed")
            if self.stop.wait(self.settings.heartbeat_s):
                return

    def run_once(self) -> int | None:
        """Claim and run one job; returns its id, or None when nothing was runnable."""
        with self.session_factory() as session:
            claim = queue.claim_next(session, self.worker_id, self.settings.lease_s)
            if claim is None:
                return None
            job_id, token = claim
            row = session.get(Job, job_id)
            snap = JobSnapshot(
                row.id, row.kind, row.site_id, dict(row.inputs), dict(row.params), row.attempts, row.parent_id
            )
        log.info("job %s (%s) claimed, attempt %s", job_id, snap.kind, snap.attempts)
        self.current_job = job_id
        try:
            with scope.internal():
                self._run(snap, token)
        finally:
            self.current_job = None
        return job_id

    def _run(self, job: JobSnapshot, token: str) -> None:
        lease = _Lease(self.session_factory, job.id, token, self.settings)
        lease.start()

        def is_cancelled() -> bool:
            return lease.cancel_requested or lease.lost or self.stop.is_set()

        outcome, detail, writer = "failed", "", None
        t0 = time.monotonic()
        try:
            kind = self.registry.get(job.kind)
            if kind is None:
                raise JobFailed(f"this worker has no handler for job kind {job.kind!r}")
            writer = kind.handler(self.session_factory, job, lease.report, is_cancelled)
            outcome = "interrupted" if is_cancelled() else "succeeded"
        except (JobInterrupted, Cancelled):  # a handler's own look, or the engine's (app/engine/cancel.py)
            outcome = "interrupted"
        except JobFailed as exc:
            outcome, detail = "failed", str(exc)
        except Exception as exc:
            outcome, detail = "error", f"{type(exc).__name__}: {exc}"
            log.error("job %s raised\n%s", job.id, traceback.format_exc())
        try:
            with self.session_factory() as session:
                if outcome == "interrupted" or lease.lost:
                    self._interrupted(session, job, token, lease)
                elif outcome == "succeeded":
                    try:
                        # a cancel requested after the last look at the flag still wins here
                        status = queue.finish_succeeded(session, job.id, token, writer)
                    except Exception as exc:  # the writer failed: nothing of it was committed
                        log.error("job %s: writing results failed\n%s", job.id, traceback.format_exc())
                        detail = f"storing the results failed: {type(exc).__name__}: {exc}"
                        status = queue.finish_failed(session, job.id, token, detail, retry=True)
                        log.info("job %s -> %s", job.id, status)
                        return
                    log.info("job %s %s in %.2f s", job.id, status or "lost its lease", time.monotonic() - t0)
                else:
                    status = queue.finish_failed(session, job.id, token, detail, retry=outcome == "error")
                    log.info("job %s: %s -> %s", job.id, detail, status)
        finally:
            lease.stop()

    def _interrupted(self, session: Session, job: JobSnapshot, token: str, lease: _Lease) -> None:
        if lease.lost:
            log.warning("job %s: lease lost (another worker took it over); results dropped", job.id)
        elif lease.cancel_requested:
            queue.finish_cancelled(session, job.id, token)
            log.info("job %s cancelled", job.id)
        else:
            queue.release(session, job.id, token)
            log.info("job %s released (worker stopping)", job.id)
