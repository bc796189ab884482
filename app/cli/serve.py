"""`feetslam serve`: migrate the database, start the embedded worker(s) and serve the API.

Defaults: http://127.0.0.1:8000, SQLite under ./var, one worker process (``--workers N``). On a
database that has no access key yet, it creates a global admin key and prints it (once).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

from app.cli import UsageError
from app.cli.migrate import migrate, settings_from


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("serve", help="start the API and its worker(s)", description=__doc__)
    p.add_argument(
        "--database-url", help="SQLAlchemy URL (default: FEETSLAM_DATABASE_URL or ./var/feetslam.db)"
    )
    p.add_argument("--host", help="address to bind (default 127.0.0.1; FEETSLAM_HOST)")
    p.add_argument("--port", type=int, help="port (default 8000; FEETSLAM_PORT)")
    p.add_argument(
        "--workers", type=int, default=1, help="worker processes to start with the API (default 1)"
    )
    p.add_argument("--access-log", action="store_true", help="log every request")
    p.set_defaults(func=run)


def start_worker(database_url: str) -> subprocess.Popen:
    """Spawn one `feetslam worker` process on ``database_url`` that stops when this process does."""
    env = dict(os.environ, FEETSLAM_DATABASE_URL=database_url)
    cmd = [sys.executable, "-m", "app", "worker", "--parent-pid", str(os.getpid())]
    return subprocess.Popen(cmd, env=env)


def start_workers(n: int, database_url: str) -> list[subprocess.Popen]:
    return [start_worker(database_url) for _ in range(n)]


class Supervisor(threading.Thread):
    """Restarts embedded workers that exit (killed, out of memory, crashed) while `serve` runs; a worker
    that keeps dying at once is restarted after a delay doubling up to a minute, not in a tight loop."""

    def __init__(self, procs: list[subprocess.Popen], database_url: str, interval_s: float = 1.0):
        super().__init__(name="worker-supervisor", daemon=True)
        self.procs, self.database_url, self.interval_s = procs, database_url, interval_s
        self.stopping = threading.Event()
        self.restarts = 0

    def run(self) -> None:
        n = len(self.procs)
        started, backoff, retry_at = [time.monotonic()] * n, [0.0] * n, [0.0] * n
        while not self.stopping.wait(self.interval_s):
            for i, p in enumerate(self.procs):
                code = p.poll()
                if code is None:
                    continue
                now = time.monotonic()
                if retry_at[i] == 0.0:  # just found dead
                    died_young = now - started[i] < 10.0
                    backoff[i] = min(60.0, max(1.0, 2 * backoff[i])) if died_young else 0.0
                    retry_at[i] = now + backoff[i]
                    print(
                        f"worker pid {p.pid} exited with code {code}; restarting it in {backoff[i]:.0f} s",
                        file=sys.stderr,
                        flush=True,
                    )
                if now < retry_at[i] or self.stopping.is_set():
                    continue
                self.procs[i] = start_worker(self.database_url)
                started[i], retry_at[i] = now, 0.0
                self.restarts += 1

    def stop(self) -> None:
        self.stopping.set()
        if self.is_alive():
            self.join()


def stop_workers(procs: list[subprocess.Popen], timeout_s: float = 10.0) -> None:
    """SIGTERM every worker (each hands its job back to the queue), then SIGKILL stragglers."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


#: The line of `serve`'s output that carries the first admin key starts with this.
KEY_LINE_PREFIX = "admin key: "


def bootstrap_key(app) -> str | None:
    """The first admin key of a database without keys (created now), else None."""
    from app.services import scope
    from app.services.keys import bootstrap_admin_key

    with scope.internal(), app.state.session_factory() as session:
        return bootstrap_admin_key(session)


def run(args) -> int:
    import uvicorn

    from app.api import slow_clients
    from app.main import create_app

    if args.workers < 0:
        raise UsageError("--workers must be 0 or more")
    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    settings = settings_from(args).model_copy(update=overrides)
    revision = migrate(settings.database_url)
    app = create_app(settings)
    first_key = bootstrap_key(app)
    procs = start_workers(args.workers, settings.database_url)
    supervisor = Supervisor(procs, settings.database_url)
    supervisor.start()
    scheme = "https" if settings.ssl_certfile else "http"
    print(
        f"feetslam serving on {scheme}://{settings.host}:{settings.port} "
        f"(database {settings.database_url} at revision {revision}, {args.workers} worker(s))",
        flush=True,
    )
    if first_key:
        print(
            "a fresh database: created a global admin key (every site; creates sites and keys). "
            f"It is shown only now, keep it:\n{KEY_LINE_PREFIX}{first_key}",
            flush=True,
        )
    # uvicorn shuts down gracefully on SIGTERM/SIGINT and then re-raises the signal to the handler that
    # was installed before it: this one, so that the workers are stopped and the exit code is 0.
    previous = signal.signal(signal.SIGTERM, _stop_serving)
    try:
        uvicorn.run(
            app,
            host=settings.host,
            port=settings.port,
            access_log=args.access_log,
            log_level="info",
            http=slow_clients.head_deadline_protocol(settings.header_timeout_s),
            proxy_headers=False,  # the app has its own ProxyHeadersMiddleware (app/main.py)
            ssl_certfile=settings.ssl_certfile,
            ssl_keyfile=settings.ssl_keyfile,
        )
    except (_StopServing, KeyboardInterrupt):
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        supervisor.stop()
        stop_workers(procs)
    return 0


class _StopServing(Exception):
    pass


def _stop_serving(signum, frame):
    raise _StopServing()
