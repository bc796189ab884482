"""Request dependencies: a database session per request, the settings, the map cache."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from sqlalchemy.orm import Session

from app.config import Settings
from app.services.maps import MapCache


def get_db(request: Request) -> Iterator[Session]:
    with request.app.state.session_factory() as session:
        yield session


def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def get_map_cache(request: Request) -> MapCache:
    return request.app.state.map_cache


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
MapCacheDep = Annotated[MapCache, Depends(get_map_cache)]
Limit = Annotated[int, Query(ge=1, le=500, description="page size")]
Offset = Annotated[int, Query(ge=0, le=2**31 - 1, description="items to skip")]
MAX_ID = 2**31 - 1
#: An id in a path or query (bounded so that every dialect's INTEGER holds it).
IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
IdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID)]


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
