"""Sites: the buildings or venues that walks and maps belong to."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Site
from app.services import scope
from app.services.common import get_or_404, paginate
from app.services.errors import ConflictError, ForbiddenError


def create_site(session: Session, name: str, description: str = "") -> Site:
    """Add a site (names are unique, 409 otherwise) and commit; a global key (or internal) only."""
    if not scope.is_global():
        raise ForbiddenError("only a global key can create sites")
    if session.scalar(select(Site.id).where(Site.name == name)) is not None:
        raise ConflictError(f"a site named {name!r} already exists; choose another name", field="name")
    site = Site(name=name, description=description)
    session.add(site)
    session.commit()
    return site


def list_sites(session: Session, limit: int, offset: int) -> tuple[list[Site], int]:
    """The sites the caller may see (a site key: its own), by id."""
    return paginate(session, scope.restrict(select(Site).order_by(Site.id), Site.id), limit, offset)


def get_site(session: Session, site_id: int, field: str | None = None) -> Site:
    return get_or_404(session, Site, site_id, "site", field)
