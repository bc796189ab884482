"""Helpers shared by the use cases: pagination and fetch-or-404."""

from __future__ import annotations

from typing import TypeVar

from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

from app.services.errors import NotFoundError

T = TypeVar("T")


def get_or_404(session: Session, model: type[T], ident: int, resource: str, field: str | None = None) -> T:
    """The row with primary key ``ident`` or NotFoundError naming the resource (and the request field)."""
    row = session.get(model, ident)
    if row is None:
        raise NotFoundError(resource, ident, field=field)
    return row


def paginate(session: Session, stmt: Select, limit: int, offset: int) -> tuple[list, int]:
    """One page of ``stmt`` (already ordered) and the total number of rows it selects."""
    total = session.scalar(select(func.count()).select_from(stmt.order_by(None).subquery()))
    items = list(session.scalars(stmt.limit(limit).offset(offset)))
    return items, int(total or 0)
