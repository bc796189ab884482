"""/v1/walks: upload (multipart), list, get, steps, delete."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Query, Response, UploadFile

from app.api.auth import Admin, Contributor, Reader
from app.api.deps import MAX_ID, IdPath, IdQuery, Limit, Offset, SessionDep, problems
from app.api.schemas import TEXT_PATTERN, WalkOut, WalkPage, WalkSteps
from app.services import walks as service

router = APIRouter(prefix="/v1/walks", tags=["walks"], dependencies=[Reader])


@router.post(
    "",
    status_code=201,
    operation_id="uploadWalk",
    responses=problems(404, 413, 422),
    dependencies=[Contributor],
)
def upload_walk(
    session: SessionDep,
    file: Annotated[UploadFile, File(description="walk CSV or JSON (see app/engine/walk.py)")],
    site_id: Annotated[int, Form(ge=1, le=MAX_ID)],
    name: Annotated[str | None, Form(max_length=200, pattern=TEXT_PATTERN)] = None,
) -> WalkOut:
    data = file.file.read()
    return WalkOut.model_validate(service.create_walk(session, site_id, data, file.filename, name))


@router.get("", operation_id="listWalks", responses=problems(422))
def list_walks(
    session: SessionDep, limit: Limit = 50, offset: Offset = 0, site_id: IdQuery = None
) -> WalkPage:
    items, total = service.list_walks(session, limit, offset, site_id)
    return WalkPage(items=[WalkOut.model_validate(w) for w in items], total=total, limit=limit, offset=offset)


@router.get("/{walk_id}", operation_id="getWalk", responses=problems(404, 422))
def get_walk(session: SessionDep, walk_id: IdPath) -> WalkOut:
    return WalkOut.model_validate(service.get_walk(session, walk_id))


@router.get("/{walk_id}/steps", operation_id="getWalkSteps", responses=problems(404, 422))
def get_walk_steps(
    session: SessionDep,
    walk_id: IdPath,
    limit: Annotated[int, Query(ge=1, le=1_000_000)] = 100_000,
    offset: Offset = 0,
) -> WalkSteps:
    return WalkSteps.model_validate(service.walk_steps(session, walk_id, limit, offset))


@router.delete(
    "/{walk_id}",
    status_code=204,
    operation_id="deleteWalk",
    responses=problems(404, 409, 422),
    dependencies=[Admin],
)
def delete_walk(session: SessionDep, walk_id: IdPath) -> Response:
    service.delete_walk(session, walk_id)
    return Response(status_code=204)
