"""/v1/keys: access keys for admins (create, list, revoke), the caller's own key, and /v1/session,
which puts a key into the browser's HttpOnly cookie for the pages (and takes it out again)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Request, Response
from fastapi.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from app.api.auth import KEY_COOKIE, Admin, authenticate, lookup_key
from app.api.deps import IdQuery, Limit, Offset, SessionDep, problems
from app.api.schemas import CurrentKey, KeyCreate, KeyCreated, KeyOut, KeyPage, SessionCreate
from app.services import keys as service
from app.services import scope
from app.services.scope import Principal

router = APIRouter(prefix="/v1/keys", tags=["keys"])
session_router = APIRouter(prefix="/v1/session", tags=["keys"])
KeyIdPath = Annotated[str, Path(pattern=r"^[0-9a-f]{12}$", description="the key's public id")]


@router.post(
    "", status_code=201, operation_id="createKey", responses=problems(404, 422), dependencies=[Admin]
)
def create_key(body: KeyCreate, session: SessionDep) -> KeyCreated:
    """A new key of a site (or, by a global admin, a global key); its text is in ``key``, this once."""
    site_id = body.site_id if "site_id" in body.model_fields_set else scope.own_site()
    row, text = service.create_key(session, site_id, body.role, body.name)
    return KeyCreated(**KeyOut.model_validate(row).model_dump(), key=text)


@router.get("", operation_id="listKeys", responses=problems(422), dependencies=[Admin])
def list_keys(session: SessionDep, limit: Limit = 50, offset: Offset = 0, site_id: IdQuery = None) -> KeyPage:
    """The keys of the caller's site (a global admin: every key), revoked ones included."""
    items, total = service.list_keys(session, limit, offset, site_id)
    return KeyPage(items=[KeyOut.model_validate(k) for k in items], total=total, limit=limit, offset=offset)


@router.get("/current", operation_id="getCurrentKey")
def current_key(principal: Annotated[Principal, Depends(authenticate)]) -> CurrentKey:
    """The key this request was made with: its id, site and role."""
    return CurrentKey(id=principal.key_id, site_id=principal.site_id, role=principal.role)


@router.delete("/{key_id}", operation_id="revokeKey", responses=problems(404, 409, 422), dependencies=[Admin])
def revoke_key(request: Request, session: SessionDep, key_id: KeyIdPath) -> KeyOut:
    """Revoke a key: its next request gets 401 (from other API processes within ``key_cache_s``)."""
    row = service.revoke_key(session, key_id)
    request.app.state.key_cache.forget(key_id)
    return KeyOut.model_validate(row)


@session_router.post("", status_code=204, operation_id="createSession", responses=problems(422))
async def create_session(body: SessionCreate, request: Request) -> Response:
    """Check a key and keep it in the browser's ``feetslam_key`` cookie (HttpOnly, SameSite=Strict), so
    that the pages ask for it once; 401 if it is not a valid key."""
    principal = await run_in_threadpool(lookup_key, request.app.state.session_factory, body.key.strip())
    if principal is None:
        raise HTTPException(401, "the access key is not valid or has been revoked")
    response = Response(status_code=204)
    response.set_cookie(
        KEY_COOKIE,
        body.key.strip(),
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
        path="/",
    )
    return response


@session_router.delete("", status_code=204, operation_id="deleteSession")
def delete_session() -> Response:
    """Forget the key cookie (log out of the pages)."""
    response = Response(status_code=204)
    response.delete_cookie(KEY_COOKIE, path="/", httponly=True, samesite="strict")
    return response
