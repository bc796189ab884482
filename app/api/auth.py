"""Access keys on requests: who is calling (401 without a valid key), whether their role may do it (403),
and the caller's site made the scope of every use case run for the request (app/services/scope.py).

A key comes as ``Authorization: Bearer fs_<id>_<secret>`` or, for the browser pages, in the cookie
``feetslam_key`` (HttpOnly, SameSite=Strict, set by ``POST /v1/session``). A state-changing request
authenticated by the cookie must come from the service's own origin. A browser asking for a page
without a key is sent to ``/login?next=<page>``.

A verified key is remembered by the API process for ``key_cache_s`` (default 2 s), so that the hot
read paths do not pay a database round trip per request; a key revoked through this process's API is
forgotten at once, one revoked elsewhere (another process, `feetslam keys revoke`) within that time.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Annotated
from urllib.parse import quote, urlsplit

from fastapi import Depends, FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.db.models import Job, Map, Site, Walk
from app.services import keys as key_service
from app.services import scope
from app.services.common import site_of
from app.services.errors import ForbiddenError, NotFoundError
from app.services.scope import Principal

KEY_COOKIE = "feetslam_key"
#: Paths answered without a key: the health check, the API's documentation, the login page.
PUBLIC_PATHS = frozenset({"/healthz", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json", "/login"})
#: Static assets of the pages (style sheet, script, icon): no site data, needed by the login page.
PUBLIC_PREFIXES = ("/static/", "/docs-assets/")
LOGIN_PATH = "/login"
_SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
_WWW_AUTHENTICATE = {"WWW-Authenticate": 'Bearer realm="feetslam"'}


class LoginRedirect(Exception):
    """A browser asked for a page without a valid key: answered with a redirect to the login page."""

    def __init__(self, next_path: str):
        super().__init__(next_path)
        self.next_path = next_path


def is_public(path: str) -> bool:
    return path in PUBLIC_PATHS or path.startswith(PUBLIC_PREFIXES)


def _wants_page(request: Request) -> bool:
    return (
        request.method == "GET"
        and not request.url.path.startswith("/v1/")
        and "text/html" in request.headers.get("accept", "")
    )


def _unauthorized(request: Request, detail: str) -> Exception:
    if _wants_page(request):
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        return LoginRedirect(target)
    return StarletteHTTPException(401, detail, headers=_WWW_AUTHENTICATE)


def _same_origin(request: Request) -> bool:
    """False when the browser says the request comes from another site (cookie-borne CSRF)."""
    if request.headers.get("sec-fetch-site", "same-origin") not in ("same-origin", "none"):
        return False
    origin = request.headers.get("origin")
    return origin is None or urlsplit(origin).netloc == request.headers.get("host", "")


class KeyCache:
    """Verified keys of this process for ``ttl_s`` seconds (never failures), at most ``size`` of them."""

    def __init__(self, ttl_s: float, size: int = 4096):
        self.ttl_s, self.size = ttl_s, size
        self._items: dict[str, tuple[Principal, float]] = {}
        self._lock = threading.Lock()

    def get(self, text: str) -> Principal | None:
        hit = self._items.get(text)
        if hit is None or hit[1] < time.monotonic():
            return None
        return hit[0]

    def put(self, text: str, principal: Principal) -> None:
        if self.ttl_s <= 0:
            return
        with self._lock:
            if len(self._items) >= self.size:
                self._items.clear()
            self._items[text] = (principal, time.monotonic() + self.ttl_s)

    def forget(self, key_id: str) -> None:
        with self._lock:
            self._items = {t: v for t, v in self._items.items() if v[0].key_id != key_id}


def lookup_key(session_factory, text: str) -> Principal | None:
    with session_factory() as session:
        return key_service.authenticate(session, text)


async def authenticate(request: Request) -> Principal:
    """The caller's principal (401 without a valid key); also makes it the scope of the request."""
    known = getattr(request.state, "principal", None)
    if known is not None:
        scope.set_principal(known)
        return known
    header = request.headers.get("authorization")
    from_cookie = header is None
    if header is not None:
        kind, _, text = header.partition(" ")
        if kind.lower() != "bearer" or not text.strip():
            raise _unauthorized(request, "send the access key as 'Authorization: Bearer fs_<id>_<secret>'")
    else:
        text = request.cookies.get(KEY_COOKIE, "")
        if not text:
            raise _unauthorized(
                request, "this endpoint needs an access key: send 'Authorization: Bearer fs_<id>_<secret>'"
            )
    text = text.strip()
    cache: KeyCache = request.app.state.key_cache
    principal = cache.get(text)
    if principal is None:
        principal = await run_in_threadpool(lookup_key, request.app.state.session_factory, text)
        if principal is None:
            raise _unauthorized(request, "the access key is not valid or has been revoked")
        cache.put(text, principal)
    if from_cookie and request.method not in _SAFE_METHODS and not _same_origin(request):
        raise ForbiddenError("a request authenticated by the key cookie must come from this service's pages")
    request.state.principal = principal
    scope.set_principal(principal)
    return principal


def require(role: str) -> Callable:
    """A dependency admitting keys of ``role`` or above (403 for a lower role)."""

    async def dependency(principal: Annotated[Principal, Depends(authenticate)]) -> Principal:
        if not principal.allows(role):
            raise ForbiddenError(
                f"this needs a key of role {role} or above; this key's role is {principal.role}"
            )
        return principal

    dependency.__name__ = f"require_{role}"
    return dependency


_require_admin = require("admin")


async def require_global_admin(principal: Annotated[Principal, Depends(_require_admin)]) -> Principal:
    if not principal.is_global:
        raise ForbiddenError("only a global admin key (one of no site) can do this")
    return principal


_PATH_IDS = {"site_id": (Site, "site"), "walk_id": (Walk, "walk"), "map_id": (Map, "map")}
_PATH_IDS |= {"other_id": (Map, "map"), "job_id": (Job, "job")}


def _invisible_path_id(session_factory, path_params: dict) -> NotFoundError | None:
    with session_factory() as session:
        for name, raw in path_params.items():
            if name not in _PATH_IDS or not str(raw).isdigit():
                continue
            model, resource = _PATH_IDS[name]
            row = session.get(model, int(raw))
            if row is not None and not scope.site_visible(site_of(row)):
                return NotFoundError(resource, int(raw))
    return None


async def page_access(request: Request) -> None:
    """For the routers of other packages (the browser pages, the render endpoints): a reader key,
    except on public paths. Under /v1/ every site, walk, map or job id in the path is also checked
    against the key's site before the endpoint runs (the problem+json 404 of a missing id), whatever
    the endpoint then does with it (e.g. a cache keyed by id); the HTML pages answer another site's id
    themselves, through the scoped use cases, with their own page for an unknown id."""
    if is_public(request.url.path):
        return
    principal = await authenticate(request)
    if not principal.allows("reader"):  # every role reads; kept for symmetry with require()
        raise ForbiddenError("this needs a reader key")
    if principal.site_id is not None and request.path_params and request.url.path.startswith("/v1/"):
        problem = await run_in_threadpool(
            _invisible_path_id, request.app.state.session_factory, dict(request.path_params)
        )
        if problem is not None:
            raise problem


def install(app: FastAPI) -> None:
    """Register the redirect of key-less browsers to the login page."""

    @app.exception_handler(LoginRedirect)
    async def _login(request: Request, exc: LoginRedirect):
        return RedirectResponse(f"{LOGIN_PATH}?next={quote(exc.next_path, safe='/')}", status_code=303)


Reader = Depends(require("reader"))
Contributor = Depends(require("contributor"))
Admin = Depends(require("admin"))
GlobalAdmin = Depends(require_global_admin)
