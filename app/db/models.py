"""Tables: sites, walks (stored as walk JSON text), maps (file stored as JSON text), jobs (the queue,
with child jobs of a parent), job artifacts (paths, entropy series, a Turbo round's state), API
keys (hashed), and each site's map: its versions and the contributions joined into them (or not).
Everything lives in the database so one transaction covers it.
"""

from __future__ import annotations

import datetime as dt
import enum
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.db.base import Base, UTCDateTime, utcnow


class JobStatus(enum.StrEnum):
    """A job's state; "waiting": its child jobs run while it holds no worker (Turbo FeetSLAM rounds)."""

    QUEUED = "queued"
    RUNNING = "running"
    WAITING = "waiting"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


#: Not finished: a "waiting" job holds no worker while its child jobs run (Turbo FeetSLAM rounds).
ACTIVE_STATUSES = (JobStatus.QUEUED, JobStatus.RUNNING, JobStatus.WAITING)
#: Roles of an access key, each allowing everything the previous one does.
KEY_ROLES = ("reader", "contributor", "admin")
#: How a site's contributions join its map: each by a join job as it comes, or when asked to.
MAP_JOINING = ("automatic", "manual")
#: A contribution's state: waiting for its join job, held (manual joining), merged, or not merged.
CONTRIBUTION_STATUSES = ("pending", "held", "merged", "not_merged")
#: What made a site map version.
VERSION_CHANGES = ("contribution_added", "maps_merged", "rebuild")
#: SQLite reuses the largest id after a delete unless the table is AUTOINCREMENT (PostgreSQL never does)
NEVER_REUSE_IDS = {"sqlite_autoincrement": True}


class Site(Base):
    """A building or venue that walks and maps belong to."""

    __tablename__ = "sites"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    #: "automatic": every accepted contribution joins the site map by a join job; "manual": held
    map_joining: Mapped[str] = mapped_column(String(20), default="automatic", server_default="automatic")

    __table_args__ = (
        CheckConstraint(f"map_joining IN ({', '.join(repr(s) for s in MAP_JOINING)})", name="map_joining"),
        NEVER_REUSE_IDS,
    )


class Walk(Base):
    """One uploaded walk: the walk in its JSON form (start pose and steps), step count and length."""

    __tablename__ = "walks"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    filename: Mapped[str] = mapped_column(String(255), default="")
    n_steps: Mapped[int] = mapped_column(Integer)
    length_m: Mapped[float] = mapped_column(Float)
    walk_json: Mapped[str] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    #: "ready", or for a raw IMU upload "pending" until its imu_to_walk job stores the steps, "failed"
    status: Mapped[str] = mapped_column(String(20), default="ready", server_default="ready")
    #: the raw IMU recording (CSV) of an IMU upload and the job converting it (ZUPT, app/engine/imu/zupt.py)
    imu_csv: Mapped[str | None] = mapped_column(Text, default=None)
    job_id: Mapped[int | None] = mapped_column(Integer, default=None)

    __table_args__ = (NEVER_REUSE_IDS,)


class Map(Base):
    """An immutable transition map: the feetslam-hexmap file and its figures (cached at insert)."""

    __tablename__ = "maps"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    site_id: Mapped[int | None] = mapped_column(ForeignKey("sites.id", ondelete="SET NULL"), index=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    origin: Mapped[str] = mapped_column(String(20))  # "uploaded" or "job"
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"), index=True)
    role: Mapped[str] = mapped_column(String(40), default="")  # e.g. "accumulated", "best"
    n_hexes: Mapped[int] = mapped_column(Integer)
    hex_radius_m: Mapped[float] = mapped_column(Float)
    alpha: Mapped[float] = mapped_column(Float)
    map_file: Mapped[str] = mapped_column(Text)
    #: {"bits": {"map_entropy": .., "step_entropy_rate": ..}, "nats": {...}}
    figures: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)

    __table_args__ = (CheckConstraint("origin IN ('uploaded', 'job')", name="origin"), NEVER_REUSE_IDS)


class Job(Base):
    """A unit of engine work; this table is the durable queue (status, lease, attempts, cancel flag)."""

    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    kind: Mapped[str] = mapped_column(String(40))
    #: a :class:`JobStatus` (stored as its text; rows read back hold plain strings, equal to the members)
    status: Mapped[str] = mapped_column(String(20), default=JobStatus.QUEUED)
    #: The job that created this one (a Turbo FeetSLAM round's FootSLAM run); None for posted jobs.
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    site_id: Mapped[int | None] = mapped_column(ForeignKey("sites.id", ondelete="SET NULL"), index=True)
    #: The ids the job reads (walk_id, walk_ids, map_id, ...), as posted.
    inputs: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    params: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(Text, default="")
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    last_error: Mapped[str | None] = mapped_column(Text, nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    #: Fencing token of the current claim: only the holder may heartbeat or finish the job.
    lease_token: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_expires_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, nullable=True)
    heartbeat_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, nullable=True)
    worker_id: Mapped[str | None] = mapped_column(String(100), nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, nullable=True)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, nullable=True)

    __table_args__ = (
        CheckConstraint(f"status IN ({', '.join(repr(s.value) for s in JobStatus)})", name="status"),
        CheckConstraint("progress >= 0 AND progress <= 1", name="progress"),
        Index("ix_jobs_status_created", "status", "created_at"),
        NEVER_REUSE_IDS,
    )


class JobArtifact(Base):
    """A named output of a job that is not a map (best path, entropy series), as JSON."""

    __tablename__ = "job_artifacts"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(40))
    data: Mapped[Any] = mapped_column(JSON)

    __table_args__ = (
        UniqueConstraint("job_id", "name", name="uq_job_artifacts_job_id_name"),
        NEVER_REUSE_IDS,
    )


class ApiKey(Base):
    """An access key: shown once as ``fs_<id>_<secret>``, stored as the SHA-256 of the secret.

    ``site_id`` None is a global key (every site; a global admin creates sites). Revoked keys stay
    (``revoked_at`` set) so that a listing shows what existed.
    """

    __tablename__ = "api_keys"

    id: Mapped[str] = mapped_column(String(16), primary_key=True)
    site_id: Mapped[int | None] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    role: Mapped[str] = mapped_column(String(20))
    name: Mapped[str] = mapped_column(String(200), default="")
    secret_sha256: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    revoked_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, nullable=True)

    __table_args__ = (CheckConstraint("role IN ('reader', 'contributor', 'admin')", name="role"),)


class WorkerRow(Base):
    """A running worker: registered when it starts, its heartbeat renewed every ``heartbeat_s`` (idle or
    busy), removed when it stops cleanly. A worker whose heartbeat is older than a lease is dead."""

    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(100), primary_key=True)
    host: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    heartbeat_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow, index=True)
    #: the job it runs now, if any (informational: the job's own lease is what the queue trusts)
    job_id: Mapped[int | None] = mapped_column(Integer, nullable=True)


class SiteMapVersion(Base):
    """One version of a site's map: the map (in the site frame, the first contribution's), its map
    entropy (eq. 26), step entropy rate (eq. 32) and relative map entropy (eq. 35/37) to the previous
    version, bits, and what made it. (site_id, version) is unique: two joins cannot both write a version."""

    __tablename__ = "site_map_versions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    version: Mapped[int] = mapped_column(Integer)
    #: the version's map; a map that is a version cannot be deleted (409)
    map_id: Mapped[int] = mapped_column(ForeignKey("maps.id", ondelete="RESTRICT"), index=True)
    change: Mapped[str] = mapped_column(String(40))
    #: the join, merge_maps or rebuild job that made it (jobs may be deleted later: no foreign key)
    job_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    map_entropy_bits: Mapped[float] = mapped_column(Float)
    step_entropy_rate_bits: Mapped[float] = mapped_column(Float)
    #: d_KL(this version || the previous one), eq. 35/37; None for version 1
    relative_map_entropy_bits: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)

    __table_args__ = (
        UniqueConstraint("site_id", "version", name="uq_site_map_versions_site_id_version"),
        CheckConstraint(f"change IN ({', '.join(repr(c) for c in VERSION_CHANGES)})", name="change"),
        NEVER_REUSE_IDS,
    )


class SiteMapContribution(Base):
    """A finished map offered to its site's map (an uploaded map, or a FootSLAM walk job's map): its
    join's outcome, the version it joined (or that was current when it was left out) and its transform
    into the site frame (rotation about its own origin, then the shift)."""

    __tablename__ = "site_map_contributions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(20))  # "map" (uploaded) or "walk" (a FootSLAM job's map)
    map_id: Mapped[int | None] = mapped_column(ForeignKey("maps.id", ondelete="SET NULL"), index=True)
    walk_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: the FootSLAM job whose map (and best path) this is
    source_job_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: the job joining it (site_map_join, or merge_maps)
    join_job_id: Mapped[int | None] = mapped_column(Integer, nullable=True, index=True)
    status: Mapped[str] = mapped_column(String(20), default="pending")
    reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    version: Mapped[int | None] = mapped_column(Integer, nullable=True)
    rotation_rad: Mapped[float | None] = mapped_column(Float, nullable=True)
    tx_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    ty_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    shared_hexes: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: its best alignment's score (eq. 35/37 per shared hexagon over sqrt(contributions merged before
    #: it)); null for the one that founded the map. The merged ones' scores set the next joins' limit.
    alignment_bits_per_hex: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    joined_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, nullable=True)

    __table_args__ = (
        CheckConstraint("kind IN ('map', 'walk')", name="kind"),
        CheckConstraint(f"status IN ({', '.join(repr(s) for s in CONTRIBUTION_STATUSES)})", name="status"),
        NEVER_REUSE_IDS,
    )
