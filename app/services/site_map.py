"""A site's living map: its versions, the contributions offered to it, and their joining.

Every accepted contribution (an uploaded map of a site, a finished FootSLAM walk job's map) is
recorded as a :class:`SiteMapContribution`. On a site with automatic joining (the default) it gets a
``site_map_join`` job in the same transaction, so a contribution is never lost between its upload and
its join; on a manual site it is held until :func:`join_held`. The queue runs the join jobs (and
``merge_maps`` jobs) of one site one at a time in order (:data:`app.services.queue.SITE_SERIAL_KINDS`),
each writing at most one version, in its success transaction: (site, version) is unique, and a writer
checks that the version it merged into is still the current one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy import exists, func, select
from sqlalchemy.orm import Session

from app.db.base import utcnow
from app.db.models import (
    MAP_JOINING,
    Job,
    JobStatus,
    Map,
    Site,
    SiteMapContribution,
    SiteMapVersion,
)
from app.engine import suggestions
from app.services import queue
from app.services.common import paginate
from app.services.errors import ConflictError, InvalidInputError, NotFoundError
from app.services.jobs import JOIN_KIND
from app.services.sites import get_site

#: attempts of a join job (a worker dying mid-join leaves it to another)
JOIN_MAX_ATTEMPTS = 3
REBUILD_KIND = "site_map_rebuild"


class NoSiteMapError(NotFoundError):
    """A site without any version of its map yet (404)."""

    def __init__(self, site_id: int):
        super().__init__("map of site", site_id)
        self.detail = (
            f"site {site_id} has no map yet: upload a finished map to it or run FootSLAM on one of its "
            "walks, and the first contribution starts its map"
        )
        self.args = (self.detail,)


def contribute(
    session: Session,
    site_id: int,
    kind: str,
    map_id: int,
    walk_id: int | None = None,
    source_job_id: int | None = None,
) -> SiteMapContribution:
    """Stage a contribution of map ``map_id`` to its site's map and, if the site joins automatically,
    its join job (the caller commits both with the map)."""
    site = session.get_one(Site, site_id)
    held = site.map_joining == "manual"
    row = SiteMapContribution(
        site_id=site_id,
        kind=kind,
        map_id=map_id,
        walk_id=walk_id,
        source_job_id=source_job_id,
        status="held" if held else "pending",
    )
    session.add(row)
    session.flush()
    if not held:
        _queue_join(session, row)
    return row


def _queue_join(session: Session, row: SiteMapContribution) -> None:
    job = queue.enqueue(
        session,
        JOIN_KIND,
        site_id=row.site_id,
        inputs={"contribution_id": row.id},
        params={},
        max_attempts=JOIN_MAX_ATTEMPTS,
    )
    row.join_job_id = job.id
    row.status = "pending"


def _held(session: Session, site_id: int) -> list[SiteMapContribution]:
    """The site's held contributions and those whose join job failed or was cancelled, oldest first."""
    rows = list(
        session.scalars(
            select(SiteMapContribution)
            .where(
                SiteMapContribution.site_id == site_id, SiteMapContribution.status.in_(("held", "pending"))
            )
            .order_by(SiteMapContribution.id)
        )
    )
    ids = {r.join_job_id for r in rows if r.join_job_id is not None}
    jobs = {j.id: j for j in session.scalars(select(Job).where(Job.id.in_(ids)))} if ids else {}
    return [
        r
        for r in rows
        if r.status == "held" or contribution_status(r, jobs.get(r.join_job_id or 0))[0] == "failed"
    ]


def held_count(session: Session, site_id: int) -> int:
    """How many contributions :func:`join_held` would queue (the site page's join button)."""
    return len(_held(session, site_id))


def join_held(session: Session, site_id: int) -> list[int]:
    """Queue a join job for each held contribution of the site, and again for each whose join job
    failed or was cancelled, oldest first; their ids. Commits."""
    get_site(session, site_id)
    held = _held(session, site_id)
    for row in held:
        _queue_join(session, row)
    session.commit()
    return [row.id for row in held]


def queue_rebuild(session: Session, site_id: int, params: dict, max_attempts: int) -> Job:
    """Queue a rebuild of the site map (app/jobs/site_map_join.py): after the joins queued before it;
    commits. 404 for an unknown site or a site without a map yet."""
    get_site(session, site_id)
    if current_version(session, site_id) is None:
        raise NoSiteMapError(site_id)
    job = queue.enqueue(
        session, REBUILD_KIND, site_id=site_id, inputs={}, params=params, max_attempts=max_attempts
    )
    session.commit()
    return job


def set_joining(session: Session, site_id: int, mode: str) -> Site:
    """Set how the site's contributions join its map ("automatic" or "manual"); commits."""
    if mode not in MAP_JOINING:
        raise InvalidInputError(f"map_joining must be one of {', '.join(MAP_JOINING)}", field="map_joining")
    site = get_site(session, site_id)
    site.map_joining = mode
    session.commit()
    return site


def current_version(session: Session, site_id: int) -> SiteMapVersion | None:
    return session.scalar(
        select(SiteMapVersion)
        .where(SiteMapVersion.site_id == site_id)
        .order_by(SiteMapVersion.version.desc())
        .limit(1)
    )


def merged_count(session: Session, site_id: int) -> int:
    """How many contributions the site's current map holds."""
    n = session.scalar(
        select(func.count())
        .select_from(SiteMapContribution)
        .where(SiteMapContribution.site_id == site_id, SiteMapContribution.status == "merged")
    )
    return int(n or 0)


def merged_scores(session: Session, site_id: int) -> list[float]:
    """The alignment scores of the contributions in the site's current map that joined by alignment
    (the founder has none): they set the next join's limit (:func:`app.engine.merge.score_limit_bits`)."""
    return [
        float(s or 0.0)
        for s in session.scalars(
            select(SiteMapContribution.alignment_bits_per_hex)
            .where(
                SiteMapContribution.site_id == site_id,
                SiteMapContribution.status == "merged",
                SiteMapContribution.alignment_bits_per_hex.is_not(None),
            )
            .order_by(SiteMapContribution.id)
        )
    ]


def contribution_status(row: SiteMapContribution, job: Job | None) -> tuple[str, str | None]:
    """A contribution's status and reason as clients see them: a pending one whose join job ended
    without joining it (failed or cancelled) is "failed" with the job's error."""
    if row.status == "pending" and job is not None and job.status in (JobStatus.FAILED, JobStatus.CANCELLED):
        return "failed", f"its join job {job.id} {job.status}: {job.error or job.message}"
    return row.status, row.reason


def contribution_dict(row: SiteMapContribution, job: Job | None) -> dict:
    status, reason = contribution_status(row, job)
    transform = None
    if row.rotation_rad is not None:
        transform = {"rotation_rad": row.rotation_rad, "tx_m": row.tx_m, "ty_m": row.ty_m}
    return {
        "id": row.id,
        "kind": row.kind,
        "map_id": row.map_id,
        "walk_id": row.walk_id,
        "source_job_id": row.source_job_id,
        "join_job_id": row.join_job_id,
        "status": status,
        "reason": reason,
        "version": row.version,
        "transform": transform,
        "shared_hexes": row.shared_hexes,
        "alignment_bits_per_hex": row.alignment_bits_per_hex,
        "created_at": row.created_at,
        "joined_at": row.joined_at,
    }


def _with_jobs(session: Session, rows: list[SiteMapContribution]) -> list[dict]:
    ids = {r.join_job_id for r in rows if r.join_job_id is not None}
    jobs = {j.id: j for j in session.scalars(select(Job).where(Job.id.in_(ids)))} if ids else {}
    return [contribution_dict(r, jobs.get(r.join_job_id) if r.join_job_id else None) for r in rows]


def _version_dict(v: SiteMapVersion, rows: list[SiteMapContribution]) -> dict:
    """One version with what changed: ``rows`` are the contributions it decided (id order)."""
    return {
        "version": v.version,
        "map_id": v.map_id,
        "change": v.change,
        "job_id": v.job_id,
        "map_entropy_bits": v.map_entropy_bits,
        "step_entropy_rate_bits": v.step_entropy_rate_bits,
        "relative_map_entropy_bits": v.relative_map_entropy_bits,
        "created_at": v.created_at,
        "added": [r.id for r in rows if r.status == "merged"],
        "not_merged": [
            {"contribution_id": r.id, "reason": r.reason} for r in rows if r.status == "not_merged"
        ],
    }


def get_site_map(session: Session, site_id: int) -> dict:
    """The current version with the contributions in it (each with its transform into the site frame);
    404 for an unknown site and, distinctly, for a site with no map yet."""
    get_site(session, site_id)
    v = current_version(session, site_id)
    if v is None:
        raise NoSiteMapError(site_id)
    merged = list(
        session.scalars(
            select(SiteMapContribution)
            .where(SiteMapContribution.site_id == site_id, SiteMapContribution.status == "merged")
            .order_by(SiteMapContribution.version, SiteMapContribution.id)
        )
    )
    hexes = session.scalar(select(Map.n_hexes).where(Map.id == v.map_id))
    return {
        "site_id": site_id,
        "version": v.version,
        "map_id": v.map_id,
        "hexes": int(hexes or 0),
        "map_entropy_bits": v.map_entropy_bits,
        "step_entropy_rate_bits": v.step_entropy_rate_bits,
        "created_at": v.created_at,
        "contributions": _with_jobs(session, merged),
    }


def list_versions(session: Session, site_id: int, limit: int, offset: int) -> tuple[list[dict], int]:
    """The site's map versions, oldest first, each with what changed."""
    get_site(session, site_id)
    stmt = select(SiteMapVersion).where(SiteMapVersion.site_id == site_id).order_by(SiteMapVersion.version)
    items, total = paginate(session, stmt, limit, offset)
    decided: dict[int, list[SiteMapContribution]] = {v.version: [] for v in items}
    if decided:  # one query for the page's versions, not one per version
        for r in session.scalars(
            select(SiteMapContribution)
            .where(SiteMapContribution.site_id == site_id, SiteMapContribution.version.in_(list(decided)))
            .order_by(SiteMapContribution.id)
        ):
            decided[int(r.version or 0)].append(r)  # never None here: version IN the page's
    return [_version_dict(v, decided[v.version]) for v in items], total


def list_contributions(
    session: Session, site_id: int, limit: int, offset: int, status: str | None = None
) -> tuple[list[dict], int]:
    """Every contribution offered to the site's map, oldest first (optionally one status)."""
    get_site(session, site_id)
    stmt = (
        select(SiteMapContribution)
        .where(SiteMapContribution.site_id == site_id)
        .order_by(SiteMapContribution.id)
    )
    # "failed" is derived: pending, with a join job that ended without joining it (contribution_status);
    # filtered in the query, so that the page and its total hold only contributions in that state
    join_ended = exists().where(
        Job.id == SiteMapContribution.join_job_id, Job.status.in_((JobStatus.FAILED, JobStatus.CANCELLED))
    )
    if status == "failed":
        stmt = stmt.where(SiteMapContribution.status == "pending", join_ended)
    elif status == "pending":
        stmt = stmt.where(SiteMapContribution.status == "pending", ~join_ended)
    elif status is not None:
        stmt = stmt.where(SiteMapContribution.status == status)
    items, total = paginate(session, stmt, limit, offset)
    return _with_jobs(session, items), total


# -- for the join jobs (app/jobs/site_map_join.py, app/jobs/merge_maps.py) ---------------------------
@dataclass(frozen=True)
class Outcome:
    """What a join decided for one contribution: merged (with its transform) or not (with a reason)."""

    contribution_id: int
    merged: bool
    rotation_rad: float | None = None
    tx_m: float | None = None
    ty_m: float | None = None
    shared_hexes: int | None = None
    reason: str | None = None
    alignment_bits_per_hex: float | None = None


def check_current(session: Session, site_id: int, expected: int) -> None:
    """Raise unless the site's current version is still ``expected`` (0: none): a join merged into a
    version that another writer has since replaced must start again (the queue retries it)."""
    v = current_version(session, site_id)
    now = v.version if v is not None else 0
    if now != expected:
        raise ConflictError(f"site {site_id}'s map is at version {now}, not {expected}; joining again")


def record(
    session: Session,
    site_id: int,
    expected: int,
    outcomes: list[Outcome],
    new_version: dict | None,
) -> SiteMapVersion | None:
    """Stage a join's result: the new version (``new_version``: map_id, change, job_id, figures) if
    any, and each contribution's outcome at it (or at the current version if none was made)."""
    check_current(session, site_id, expected)
    row = None
    at = expected
    if new_version is not None:
        at = expected + 1
        row = SiteMapVersion(site_id=site_id, version=at, **new_version)
        session.add(row)
    now = utcnow()
    for o in outcomes:
        c = session.get_one(SiteMapContribution, o.contribution_id)
        c.status = "merged" if o.merged else "not_merged"
        c.version = at if at else None
        c.reason = o.reason
        c.rotation_rad, c.tx_m, c.ty_m, c.shared_hexes = o.rotation_rad, o.tx_m, o.ty_m, o.shared_hexes
        c.alignment_bits_per_hex = o.alignment_bits_per_hex
        c.joined_at = now
    session.flush()
    return row


# -- where to walk next (issue 21 item 3) -------------------------------------------------------------
def map_suggestions(
    session: Session,
    site_id: int,
    limit: int,
    crossings: int = suggestions.DEFAULT_CROSSINGS,
    frontier_min_exit_prob: float = suggestions.DEFAULT_FRONTIER_MIN_EXIT_PROB,
    thin_max_count: float = suggestions.DEFAULT_THIN_MAX_COUNT,
    area_radius_hexes: int = suggestions.DEFAULT_AREA_RADIUS_HEXES,
    cache=None,
) -> dict:
    """The current site map's per-hexagon entropy layer (eq. 28) and its ``limit`` areas of highest
    expected gain (app/engine/suggestions.py), in the site frame; 404 for an unknown site and for a
    site with no map yet."""
    from app.services import maps as map_service  # maps imports this module

    get_site(session, site_id)
    v = current_version(session, site_id)
    if v is None:
        raise NoSiteMapError(site_id)
    tmap = map_service.load_map(session, v.map_id, cache)
    if tmap.n_hexes == 0:
        raise InvalidInputError(f"site {site_id}'s map (map {v.map_id}) has no hexagons to suggest walks in")
    res = suggestions.suggest(tmap, crossings, frontier_min_exit_prob, thin_max_count, area_radius_hexes)
    layer = res.layer
    kinds = np.where(layer.frontier, "frontier", np.where(layer.thin, "thin", ""))
    hexes = [
        {
            "q": int(q),
            "r": int(r),
            "entropy_bits": float(h),
            "total_count": float(c),
            "expected_gain_bits": float(g),
            "kind": k or None,
        }
        for (q, r), h, c, g, k in zip(
            layer.qr.tolist(),
            layer.entropy_bits.tolist(),
            layer.total_count.tolist(),
            layer.expected_gain_bits.tolist(),
            kinds.tolist(),
            strict=True,
        )
    ]
    areas = [
        {
            "rank": i + 1,
            "kind": a.kind,
            "x_m": a.x_m,
            "y_m": a.y_m,
            "expected_gain_bits": a.expected_gain_bits,
            "hexes": [{"q": q, "r": r} for q, r in a.qr],
        }
        for i, a in enumerate(res.areas[:limit])
    ]
    return {
        "site_id": site_id,
        "version": v.version,
        "map_id": v.map_id,
        "units": "bits",
        "hex_radius_m": tmap.hex_radius_m,
        "crossings": crossings,
        "map_entropy_bits": res.map_entropy_bits,
        "total_areas": len(res.areas),
        "areas": areas,
        "hexes": hexes,
    }
