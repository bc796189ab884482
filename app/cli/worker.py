"""`feetslam worker`: run queued jobs from the database, one at a time, until stopped (SIGTERM/SIGINT)."""

from __future__ import annotations

import logging
import os
import signal
import threading

from app.cli.migrate import settings_from


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("worker", help="run queued jobs", description=__doc__)
    p.add_argument(
        "--database-url", help="SQLAlchemy URL (default: FEETSLAM_DATABASE_URL or ./var/feetslam.db)"
    )
    p.add_argument("--once", action="store_true", help="run at most one job, then exit")
    p.add_argument("--parent-pid", type=int, help="stop when this process is gone (used by `feetslam serve`)")
    p.set_defaults(func=run)


def _watch_parent(pid: int, stop: threading.Event, interval_s: float = 1.0) -> None:
    while not stop.wait(interval_s):
        if os.getppid() != pid:
            stop.set()


def run(args) -> int:
    from app.db.session import engine_for, make_session_factory
    from app.worker import Worker

    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker %(process)d %(levelname)s %(message)s")
    settings = settings_from(args)
    if settings.worker_nice:
        os.nice(settings.worker_nice)
    engine = engine_for(settings)
    worker = Worker(make_session_factory(engine), settings)
    if args.once:
        worker.run_once()
        return 0
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: worker.stop.set())
    if args.parent_pid:
        threading.Thread(target=_watch_parent, args=(args.parent_pid, worker.stop), daemon=True).start()
    worker.run_forever()
    engine.dispose()
    return 0
