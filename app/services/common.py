"""Helpers shared by the use cases: pagination and fetch-or-404 (scoped to the caller's site)."""

from __future__ import annotations

from typing import TypeVar

from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

from app.db.models import Site
from app.services import scope
from app.services.errors import NotFoundError

T = TypeVar("T")


def site_of(row) -> int | None:
    """The site a row belongs to (a site is its own)."""
    return row.id if isinstance(row, Site) else row.site_id


def get_or_404(session: Session, model: type[T], ident: int, resource: str, field: str | None = None) -> T:
    """The row with primary key ``ident`` or NotFoundError naming the resource (and the request field);
    a row of a site the caller may not see is not found either, with the very same error."""
    row = session.get(model, ident)
    if row is None or not scope.site_visible(site_of(row)):
        raise NotFoundError(resource, ident, field=field)
    return row


def paginate(session: Session, stmt: Select, limit: int, offset: int) -> tuple[list, int]:
    """One page of ``stmt`` (already ordered) and the total number of rows it selects."""
    total = session.scalar(select(func.count()).select_from(stmt.order_by(None).subquery()))
    items = list(session.scalars(stmt.limit(limit).offset(offset)))
    return items, int(total or 0)
