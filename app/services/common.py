"""Helpers shared by the use cases: pagination, fetch-or-404 (scoped to the caller's site), the row
count of an UPDATE or DELETE."""

from __future__ import annotations

from typing import Any, TypeVar, cast

from sqlalchemy import CursorResult, Result, Select, func, select
from sqlalchemy.orm import Session

from app.db.models import Site
from app.services import scope
from app.services.errors import NotFoundError

T = TypeVar("T")


def site_of(row) -> int | None:
    """The site a row belongs to (a site is its own)."""
    return row.id if isinstance(row, Site) else row.site_id


def get_or_404(
    session: Session, model: type[T], ident: int | str, resource: str, field: str | None = None
) -> T:
    """The row with primary key ``ident`` or NotFoundError naming the resource (and the request field);
    a row of a site the caller may not see is not found either, with the very same error."""
    row = session.get(model, ident)
    if row is None or not scope.site_visible(site_of(row)):
        raise NotFoundError(resource, ident, field=field)
    return row


def rowcount(result: Result[Any]) -> int:
    """The rows matched by an UPDATE or DELETE run with ``Session.execute``: it returns a CursorResult
    for them, but SQLAlchemy types its result as a plain Result, which has no ``rowcount``."""
    return cast(CursorResult[Any], result).rowcount


def paginate(session: Session, stmt: Select, limit: int, offset: int) -> tuple[list, int]:
    """One page of ``stmt`` (already ordered, selecting one entity) and the total number of rows it
    selects, counted by the same statement (``count(*) OVER ()``): a page and its total are of one
    snapshot. As two statements, a row added between them under PostgreSQL's read committed gave a
    page with more items than its total (bench/site_map_load.py under load). A page past the end
    has no row to carry the count: then it is counted on its own."""
    rows = session.execute(stmt.add_columns(func.count().over()).limit(limit).offset(offset)).all()
    if rows:
        return [row[0] for row in rows], int(rows[0][-1])
    total = session.scalar(select(func.count()).select_from(stmt.order_by(None).subquery()))
    return [], int(total or 0)
