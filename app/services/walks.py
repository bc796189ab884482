"""Walks: upload (parsed and validated by the engine's walk reader), list, steps, delete."""

from __future__ import annotations

import json

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import ACTIVE_STATUSES, Job, Walk
from app.engine import walk as walk_io
from app.services import scope
from app.services.common import get_or_404, paginate
from app.services.errors import ConflictError, InvalidInputError
from app.services.sites import get_site


def parse_upload(data: bytes, filename: str | None) -> walk_io.Walk:
    """Parse a walk CSV/JSON upload; a bad row becomes a 422 naming its line (CSV) or step (JSON)."""
    fmt = None
    if filename and filename.lower().endswith(".json"):
        fmt = "json"
    elif filename and filename.lower().endswith(".csv"):
        fmt = "csv"
    try:
        return walk_io.parse_walk(data, filename=filename or None, fmt=fmt)
    except walk_io.WalkFormatError as exc:
        raise InvalidInputError(f"invalid walk file: {exc}", field="file", line=exc.line) from None


def create_walk(session: Session, site_id: int, data: bytes, filename: str | None, name: str | None) -> Walk:
    """Validate and store an uploaded walk in its JSON form; commits."""
    get_site(session, site_id, field="site_id")
    filename = (filename or "").replace("\x00", "")[:255]
    walk = parse_upload(data, filename)
    row = Walk(
        site_id=site_id,
        name=(name or filename)[:200],
        filename=filename,
        n_steps=walk.n_steps,
        length_m=walk.length_m,
        walk_json=json.dumps(walk_io.walk_to_json_dict(walk), separators=(",", ":")),
    )
    session.add(row)
    session.commit()
    return row


def get_walk(session: Session, walk_id: int, field: str | None = None) -> Walk:
    return get_or_404(session, Walk, walk_id, "walk", field)


def load_walk(session: Session, walk_id: int, field: str | None = None) -> walk_io.Walk:
    """The engine Walk of a stored walk (start pose included)."""
    return walk_io.parse_walk(get_walk(session, walk_id, field).walk_json, fmt="json")


def list_walks(
    session: Session, limit: int, offset: int, site_id: int | None = None
) -> tuple[list[Walk], int]:
    stmt = scope.restrict(select(Walk).order_by(Walk.id), Walk.site_id)
    if site_id is not None:
        stmt = stmt.where(Walk.site_id == site_id)
    return paginate(session, stmt, limit, offset)


def walk_steps(session: Session, walk_id: int, limit: int, offset: int) -> dict:
    """One page of a walk's steps (dx_m, dy_m and t_s, dz_m when present) and its start pose."""
    doc = json.loads(get_walk(session, walk_id).walk_json)
    steps = doc["steps"]
    return {
        "walk_id": walk_id,
        "start": doc["start"],
        "total": len(steps),
        "limit": limit,
        "offset": offset,
        "steps": steps[offset : offset + limit],
    }


def _jobs_using(session: Session, walk_id: int) -> list[int]:
    active = session.execute(select(Job.id, Job.inputs).where(Job.status.in_(ACTIVE_STATUSES)))
    return [
        jid
        for jid, inputs in active
        if inputs.get("walk_id") == walk_id or walk_id in inputs.get("walk_ids", [])
    ]


def delete_walk(session: Session, walk_id: int) -> None:
    """Delete a walk unless a queued or running job reads it (409); commits."""
    row = get_walk(session, walk_id)
    users = _jobs_using(session, walk_id)
    if users:
        raise ConflictError(
            f"walk {walk_id} is used by queued or running job(s) {users}; "
            "cancel them or wait for them to finish"
        )
    session.delete(row)
    session.commit()
