"""/v1/maps: upload (JSON body or multipart file), metadata, file, entropy figures, comparisons.

Maps never change, so the entropy figures of one map are served from an in-process cache of encoded
responses (the hot path measured by bench/api_bench.py); each entry keeps the sites of its maps and is
served only to keys that may see them.
"""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from app.api.auth import Contributor, Reader
from app.api.deps import MAX_ID, IdPath, IdQuery, Limit, MapCacheDep, Offset, SessionDep, problems
from app.api.schemas import (
    TEXT_PATTERN,
    CommonEntropy,
    CommonEntropyRequest,
    HexEntropies,
    MapComparison,
    MapEntropy,
    MapFile,
    MapOut,
    MapPage,
    Units,
)
from app.services import maps as service
from app.services import scope
from app.services.errors import InvalidInputError, NotFoundError

#: hex-entropies page size: the default and the largest (a page is computed and sent at once)
HEX_PAGE_DEFAULT = 10_000
HEX_PAGE_MAX = 50_000

router = APIRouter(prefix="/v1/maps", tags=["maps"], dependencies=[Reader])
UnitsQuery = Annotated[Units, Query(description="bits (default) or nats")]

_UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/MapFile"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file"],
                    "properties": {
                        "file": {"type": "string", "format": "binary", "description": "feetslam-hexmap file"},
                        "site_id": {"type": "integer", "minimum": 1, "maximum": MAX_ID},
                        "name": {"type": "string", "maxLength": 200},
                    },
                }
            },
        },
    }
}


def _form_int(value, field: str) -> int | None:
    if value is None or value == "":
        return None
    try:
        number = int(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{field} must be an integer id, got {value!r}", field=field) from None
    if not 1 <= number <= MAX_ID:
        raise InvalidInputError(f"{field} must be between 1 and {MAX_ID}", field=field)
    return number


@router.post(
    "",
    status_code=201,
    operation_id="uploadMap",
    responses=problems(404, 413, 415, 422),
    openapi_extra=_UPLOAD_BODY,
    dependencies=[Contributor],
)
async def upload_map(
    request: Request,
    session: SessionDep,
    site_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="site (JSON body form)")] = None,
    name: Annotated[
        str, Query(max_length=200, pattern=TEXT_PATTERN, description="name (JSON body form)")
    ] = "",
) -> MapOut:
    """Store a finished map: the map file as the JSON body, or as multipart field ``file``."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype == "application/json" or ctype.endswith("+json"):
        data = await request.body()
    elif ctype == "multipart/form-data":
        async with request.form(max_files=2, max_fields=10) as form:
            files = form.getlist("file")
            if len(files) > 1:
                raise InvalidInputError(
                    f"field 'file' is sent {len(files)} times; send one map file", field="file"
                )
            upload = form.get("file")
            if isinstance(upload, UploadFile):
                data = await upload.read()
            elif isinstance(upload, str):  # a part sent without a filename
                data = upload.encode()
            else:
                raise InvalidInputError("multipart upload needs the map file in field 'file'", field="file")
            site_id = _form_int(form.get("site_id"), "site_id") if "site_id" in form else site_id
            name = str(form.get("name") or name).replace("\x00", "")[:200]
    else:
        raise HTTPException(
            415, f"send the map file as application/json or multipart/form-data, not {ctype or 'nothing'!r}"
        )
    max_hexes = request.app.state.settings.max_map_hexes
    row = await run_in_threadpool(service.upload_map, session, data, site_id, name, max_hexes)
    return MapOut.of(row)


@router.get("", operation_id="listMaps", responses=problems(422))
def list_maps(
    session: SessionDep,
    limit: Limit = 50,
    offset: Offset = 0,
    site_id: IdQuery = None,
    job_id: IdQuery = None,
) -> MapPage:
    items, total = service.list_maps(session, limit, offset, site_id, job_id)
    return MapPage(items=[MapOut.of(m) for m in items], total=total, limit=limit, offset=offset)


@router.post("/entropy", operation_id="commonMapEntropy", responses=problems(404, 422))
def common_entropy(body: CommonEntropyRequest, session: SessionDep, cache: MapCacheDep) -> CommonEntropy:
    """Each map's map entropy and step entropy rate over the maps' common hexagon set (5.1.2)."""
    return CommonEntropy.model_validate(service.common_entropies(session, body.map_ids, body.units, cache))


@router.get("/{map_id}", operation_id="getMap", responses=problems(404, 422))
def get_map(session: SessionDep, map_id: IdPath) -> MapOut:
    return MapOut.of(service.get_map(session, map_id))


@router.get(
    "/{map_id}/file",
    operation_id="getMapFile",
    responses={200: {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/MapFile"}}}}}
    | problems(404, 422),
    response_class=Response,
)
def get_map_file(session: SessionDep, map_id: IdPath) -> Response:
    """The feetslam-hexmap file of the map, exactly as stored."""
    row = service.get_map(session, map_id)
    return Response(
        row.map_file,
        media_type="application/json",
        headers={"Content-Disposition": f'attachment; filename="map-{map_id}.json"'},
    )


def _entropy_bytes(request: Request, map_id: int, units: str) -> tuple[int | None, bytes]:
    with request.app.state.session_factory() as session:
        site_id = service.get_map(session, map_id).site_id
        figures = service.map_entropy_figures(session, map_id, units)
    return site_id, json.dumps(figures, separators=(",", ":")).encode()


def _visible_or_404(sites: tuple, map_ids: tuple) -> None:
    """A cached answer about maps ``map_ids`` of ``sites``: 404 unless the caller may see them all."""
    for site_id, map_id in zip(sites, map_ids, strict=True):
        if not scope.site_visible(site_id):
            raise NotFoundError("map", map_id)


@router.get(
    "/{map_id}/entropy", operation_id="getMapEntropy", response_model=MapEntropy, responses=problems(404, 422)
)
async def get_map_entropy(request: Request, map_id: IdPath, units: UnitsQuery = "bits") -> Response:
    """Map entropy (eq. 26) and step entropy rate (eq. 32) of the map, in ``units``."""
    cache = request.app.state.map_cache
    key = ("entropy", map_id, units)
    hit = cache.get(key)
    if hit is None:
        hit = await run_in_threadpool(_entropy_bytes, request, map_id, units)
        cache.put(key, hit)
    site_id, body = hit
    _visible_or_404((site_id,), (map_id,))
    return Response(body, media_type="application/json")


@router.get(
    "/{map_id}/hex-entropies",
    operation_id="getMapHexEntropies",
    response_model=HexEntropies,
    responses=problems(404, 422),
)
def get_hex_entropies(
    session: SessionDep,
    cache: MapCacheDep,
    map_id: IdPath,
    units: UnitsQuery = "bits",
    limit: Annotated[int, Query(ge=1, le=HEX_PAGE_MAX, description="hexagons per page")] = HEX_PAGE_DEFAULT,
    offset: Offset = 0,
) -> Response:
    """Each hexagon's map entropy (eq. 28) and step entropy (eq. 31), a page at a time in (q, r) order."""
    body = service.hex_entropies(session, map_id, units, cache, limit, offset)
    return Response(body, media_type="application/json")


@router.get("/{map_id}/compare/{other_id}", operation_id="compareMaps", responses=problems(404, 422))
def compare_maps(
    session: SessionDep,
    cache: MapCacheDep,
    map_id: IdPath,
    other_id: IdPath,
    units: UnitsQuery = "bits",
) -> MapComparison:
    """Relative map entropy (eq. 35/37) and relative step entropy rate (eq. 40) of map || other."""
    key = ("compare", map_id, other_id, units)
    hit = cache.get(key)
    if hit is None:
        out = service.compare_maps(session, map_id, other_id, units, cache)
        sites = (service.get_map(session, map_id).site_id, service.get_map(session, other_id).site_id)
        hit = (sites, out)
        cache.put(key, hit)
    sites, out = hit
    _visible_or_404(sites, (map_id, other_id))
    return MapComparison.model_validate(out)


__all__ = ["router", "MapFile"]
