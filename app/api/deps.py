"""Request dependencies: a database session per request, the settings, the map cache."""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session

from app.config import Settings
from app.services.errors import InvalidInputError
from app.services.maps import MapCache

# These are async so that FastAPI calls them on the event loop: a plain def dependency costs a trip
# through the thread pool each (two for a generator), which under load waits for the GIL each time.


async def get_db(request: Request) -> AsyncIterator[Session]:
    """A session for the request; it is made here (no I/O until first used) and closed in a thread
    (closing returns its connection, a round trip to the database)."""
    session = request.app.state.session_factory()
    try:
        yield session
    finally:
        await run_in_threadpool(session.close)


async def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


async def get_map_cache(request: Request) -> MapCache:
    return request.app.state.map_cache


#: the ``app.state`` attributes of the per-process caches keyed by map id: the API's figures and the
#: pages' drawings (app/web/data.py)
MAP_CACHES = ("map_cache", "web_cache")


def forget_maps(request: Request, map_ids) -> None:
    """Drop deleted maps from this process's caches (another API process keeps its entries until they
    age out of its LRU)."""
    for name in MAP_CACHES:
        cache = getattr(request.app.state, name, None)
        if isinstance(cache, MapCache):
            cache.forget_maps(map_ids)


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
MapCacheDep = Annotated[MapCache, Depends(get_map_cache)]
Limit = Annotated[int, Query(ge=1, le=500, description="page size")]
Offset = Annotated[int, Query(ge=0, le=2**31 - 1, description="items to skip")]
MAX_ID = 2**31 - 1
#: An id in a path or query (bounded so that every dialect's INTEGER holds it).
IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
IdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID)]


async def single_form_parts(request: Request) -> None:
    """422 for a multipart form that repeats a field (two ``file`` parts): FastAPI would keep the last."""
    form = await request.form()  # the form FastAPI parsed for the endpoint (cached on the request)
    repeated = sorted({k for k in form.keys() if len(form.getlist(k)) > 1})
    if repeated:
        raise InvalidInputError(
            f"field {repeated[0]!r} is sent {len(form.getlist(repeated[0]))} times; send each field once",
            field=repeated[0],
        )


SingleFormParts = Depends(single_form_parts)


def problems(*codes: int) -> dict:
    """OpenAPI ``responses`` entries for problem+json errors."""
    ref = {"$ref": "#/components/schemas/Problem"}
    text = {
        400: "Bad request",
        401: "No valid access key",
        403: "The key's role is too low",
        404: "Unknown id",
        409: "Wrong state",
        413: "Upload too large",
        415: "Unsupported media type",
        422: "Invalid input (the problem names the field)",
    }
    return {
        c: {"description": text[c], "content": {"application/problem+json": {"schema": ref}}} for c in codes
    }
