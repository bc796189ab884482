"""Access keys: create (shown once), authenticate, list, revoke, and the first admin key of a fresh
database.

A key reads ``fs_<id>_<secret>``: ``id`` is 12 hex digits stored in clear (it names the key in lists
and revocations), ``secret`` is 32 random bytes in base64url. Only the SHA-256 of the secret is
stored, compared in constant time. A fast hash is enough here, unlike for passwords: a slow hash
(bcrypt, scrypt) only slows down guessing of *low-entropy* secrets, and guessing 256 random bits is out
of reach at any hash speed, so SHA-256 keeps every request's check at microseconds.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.base import utcnow
from app.db.models import KEY_ROLES, ApiKey
from app.services import scope
from app.services.common import get_or_404, paginate
from app.services.errors import ConflictError, ForbiddenError, InvalidInputError
from app.services.scope import Principal
from app.services.sites import get_site

PREFIX = "fs"
_ID_HEX = 12
_SECRET_BYTES = 32
_KEY_RE = re.compile(rf"^{PREFIX}_([0-9a-f]{{{_ID_HEX}}})_([A-Za-z0-9_-]{{43}})$")


def secret_sha256(secret: str) -> str:
    return hashlib.sha256(secret.encode("ascii")).hexdigest()


def parse_key(text: str) -> tuple[str, str] | None:
    """``(id, secret)`` of a well-formed key text, else None."""
    m = _KEY_RE.match(text.strip())
    return (m.group(1), m.group(2)) if m else None


def create_key(session: Session, site_id: int | None, role: str, name: str = "") -> tuple[ApiKey, str]:
    """Store a new key of ``site_id`` (None: global) and ``role``; returns the row and the key text,
    which exists nowhere else afterwards. A site key's holder may create keys of its own site only,
    a global key (or the internal scope) global keys too."""
    if role not in KEY_ROLES:
        raise InvalidInputError(f"role must be one of {', '.join(KEY_ROLES)}, got {role!r}", field="role")
    if site_id is None and not scope.is_global():
        if scope.current() is None:
            raise ForbiddenError("only a global key can create global keys")
        raise ForbiddenError("a site key cannot create global keys; give the site_id of your site")
    if site_id is not None:
        get_site(session, site_id, field="site_id")  # another site's id: 404, as if it did not exist
    key_id = secrets.token_hex(_ID_HEX // 2)
    while session.get(ApiKey, key_id) is not None:  # 48 random bits: a clash is all but impossible
        key_id = secrets.token_hex(_ID_HEX // 2)
    secret = secrets.token_urlsafe(_SECRET_BYTES)
    row = ApiKey(id=key_id, site_id=site_id, role=role, name=name, secret_sha256=secret_sha256(secret))
    session.add(row)
    session.commit()
    return row, f"{PREFIX}_{key_id}_{secret}"


def authenticate(session: Session, text: str) -> Principal | None:
    """The principal of a valid, unrevoked key; None for anything else (same answer for every cause)."""
    parsed = parse_key(text)
    if parsed is None:
        return None
    key_id, secret = parsed
    row = session.get(ApiKey, key_id)
    expected = row.secret_sha256 if row is not None else "0" * 64
    # compare even for an unknown id, so that timing does not tell which ids exist
    matches = hmac.compare_digest(secret_sha256(secret), expected)
    if row is None or not matches or row.revoked_at is not None:
        return None
    return Principal(key_id=row.id, site_id=row.site_id, role=row.role)


def get_key(session: Session, key_id: str) -> ApiKey:
    return get_or_404(session, ApiKey, key_id, "key")


def list_keys(session: Session, limit: int, offset: int, site_id: int | None = None):
    """The keys the caller may see (a site admin: its site's), oldest first; never their secrets."""
    stmt = scope.restrict(select(ApiKey).order_by(ApiKey.created_at, ApiKey.id), ApiKey.site_id)
    if site_id is not None:
        stmt = stmt.where(ApiKey.site_id == site_id)
    return paginate(session, stmt, limit, offset)


def revoke_key(session: Session, key_id: str) -> ApiKey:
    """Revoke a key at once (its next request gets 401); 409 if it was revoked already. Commits."""
    row = get_key(session, key_id)
    if row.revoked_at is not None:
        raise ConflictError(f"key {key_id} was revoked already")
    row.revoked_at = utcnow()
    session.commit()
    return row


def bootstrap_admin_key(session: Session) -> str | None:
    """On a database that never had a key: create a global admin key and return its text, else None."""
    if session.scalar(select(func.count()).select_from(ApiKey)):
        return None
    _, text = create_key(session, None, "admin", "first admin key (created by feetslam serve)")
    return text
