"""Who is asking, and what they may see: the request's access key as a :class:`Principal` and the
site scoping that every use case applies (row-level access in the service layer).

The API authenticates each request and sets its principal here (app/api/auth.py); the use cases read
it, so the JSON API and the browser pages (which call app/services directly) are scoped alike. A key
of one site sees only that site: anything of another site answers exactly like an id that does not
exist (404). Without a principal a use case sees nothing: lists are empty, ids answer 404, and what
only a global key may do is forbidden. The service's own work (the workers, the CLI) runs as
:data:`INTERNAL`, which sees every site, by ``with scope.internal():``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from contextvars import ContextVar, Token
from dataclasses import dataclass

from sqlalchemy import Select, false

from app.db.models import KEY_ROLES


@dataclass(frozen=True)
class Principal:
    """An authenticated key: its id, its site (None: a global key) and its role."""

    key_id: str
    site_id: int | None
    role: str

    def allows(self, role: str) -> bool:
        """True if this key's role is ``role`` or above (reader < contributor < admin)."""
        return KEY_ROLES.index(self.role) >= KEY_ROLES.index(role)

    @property
    def is_global(self) -> bool:
        return self.site_id is None


#: The principal of the service's own work (workers, the CLI): every site, like a global admin key.
INTERNAL = Principal(key_id="internal", site_id=None, role="admin")

_current: ContextVar[Principal | None] = ContextVar("feetslam_principal", default=None)


def set_principal(principal: Principal | None) -> Token:
    """Make ``principal`` the caller of the use cases run from this context (one request)."""
    return _current.set(principal)


def reset(token: Token) -> None:
    _current.reset(token)


@contextmanager
def acting_as(principal: Principal) -> Iterator[Principal]:
    """Run the use cases called inside the ``with`` block as ``principal``."""
    token = _current.set(principal)
    try:
        yield principal
    finally:
        _current.reset(token)


def internal() -> AbstractContextManager[Principal]:
    """``with scope.internal():`` runs the use cases inside as :data:`INTERNAL` (every site)."""
    return acting_as(INTERNAL)


def current() -> Principal | None:
    return _current.get()


def is_global() -> bool:
    """True if the caller sees every site (a global key or :data:`INTERNAL`); False without a caller."""
    p = _current.get()
    return p is not None and p.site_id is None


def site_visible(site_id: int | None) -> bool:
    """True if the caller may see a row of site ``site_id`` (None: a row of no site, global keys only);
    always False without a caller."""
    p = _current.get()
    return p is not None and (p.site_id is None or site_id == p.site_id)


def restrict(stmt: Select, site_column) -> Select:
    """``stmt`` limited to the rows the caller may see, by their ``site_column`` (none without a caller)."""
    p = _current.get()
    if p is None:
        return stmt.where(false())
    if p.site_id is None:
        return stmt
    return stmt.where(site_column == p.site_id)


def own_site() -> int | None:
    """The caller's site if it holds a site key, else None (a global key, internal, or no caller)."""
    p = _current.get()
    return None if p is None else p.site_id
