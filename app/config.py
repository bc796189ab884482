"""Service settings, read from ``FEETSLAM_*`` environment variables (pydantic-settings).

The defaults give the one-command local setup: a SQLite file under ``./var``, the API on
127.0.0.1:8000, 50 MB uploads, 30 s job leases renewed every second.
"""

from __future__ import annotations

from functools import lru_cache

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///./var/feetslam.db"


class Settings(BaseSettings):
    """All knobs of the API and the workers; every duration is in seconds."""

    model_config = SettingsConfigDict(env_prefix="FEETSLAM_", extra="ignore")

    database_url: str = DEFAULT_DATABASE_URL
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    #: Largest accepted request body (walk or map upload), bytes; larger uploads get 413 unstored.
    max_upload_bytes: int = Field(50 * 1024 * 1024, gt=0)
    #: A running job's lease: a worker that stops renewing it for this long is presumed dead.
    lease_s: float = Field(30.0, gt=0)
    #: How often a worker renews its lease, writes progress and reads the cancel flag.
    heartbeat_s: float = Field(1.0, gt=0)
    #: How often an idle worker looks for a queued job.
    poll_interval_s: float = Field(0.5, gt=0)
    #: Claims of one job (first run plus retries after a crash or an unexpected error).
    max_attempts: int = Field(3, ge=1)
    #: SQLite busy timeout: how long a writer waits for the database lock.
    sqlite_busy_timeout_s: float = Field(30.0, gt=0)
    #: PostgreSQL: how long opening a connection may take.
    db_connect_timeout_s: float = Field(10.0, gt=0)
    #: PostgreSQL: unacknowledged data for this long (a dead network) fails the connection.
    db_tcp_timeout_s: float = Field(20.0, gt=0)
    #: PostgreSQL: the server ends a transaction left idle this long (its client's network died), so
    #: that the rows it locked are free again; longer than any step inside one of our transactions.
    db_idle_in_transaction_s: float = Field(60.0, gt=0)
    #: Most hexagons one map may have (uploads): bounds the memory and time of everything done with it.
    max_map_hexes: int = Field(200_000, ge=1)
    #: Processes that parse uploads and load stored maps for the API, off its event loop (0: in the
    #: request's thread, as the workers and the CLI do).
    cpu_processes: int = Field(2, ge=0, le=64)
    #: Niceness added to those processes (Linux 0-19): on a host shared with the API, the requests
    #: being answered get the CPU before an upload being parsed.
    cpu_nice: int = Field(5, ge=0, le=19)
    #: Niceness a worker process adds to itself: jobs are batch work, so on a host shared with the API
    #: they take only the CPU that the requests leave (a dedicated worker host loses nothing).
    worker_nice: int = Field(10, ge=0, le=19)
    #: Slow clients: the request head must arrive within this (from connecting or the last response) ...
    header_timeout_s: float = Field(10.0, gt=0)
    #: ... a request body may pause at most this long between chunks ...
    body_timeout_s: float = Field(20.0, gt=0)
    #: ... and must be complete this long after the request started (408 otherwise; nothing is stored).
    body_deadline_s: float = Field(300.0, gt=0)
    #: Proxies trusted to set X-Forwarded-For/-Proto (comma-separated addresses, "*" for any): behind a
    #: TLS proxy the request scheme is https, so the session cookie is Secure.
    forwarded_allow_ips: str = "127.0.0.1"
    #: Serve https directly with this certificate and key (PEM files), instead of behind a proxy.
    ssl_certfile: str | None = None
    ssl_keyfile: str | None = None
    #: /healthz answers from a probe of the database and the queue at most this old: anyone may call
    #: it, so a flood of health checks costs the database one probe per this interval (0: every call).
    health_cache_s: float = Field(1.0, ge=0, le=60)
    #: Responses of immutable maps' figures kept in memory per API process.
    figures_cache_size: int = Field(4096, ge=0)
    #: How long an API process trusts a key it has verified (a revocation elsewhere takes this long).
    key_cache_s: float = Field(2.0, ge=0)
    #: A job whose estimated memory (app/engine estimates from its parameters and inputs) is over this
    #: many bytes is refused when it is posted (422 with the estimate and what to change).
    max_job_memory_bytes: int = Field(2 * 2**30, gt=0)
    #: ... and so is one estimated to take longer than this on one worker (all of a Turbo job's runs).
    max_job_seconds: float = Field(3600.0, gt=0)


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings (environment read once)."""
    return Settings()
