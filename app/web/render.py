"""``GET /v1/maps/{id}/render.svg`` and ``.png``: a stored map drawn for use outside the pages.

Same drawing as the map page (app/web/svg_map.py, app/web/png.py): hexagons shaded by ``shade``,
the start hexagon (0, 0) red, and, for maps made by a job, the job's paths over it (``paths=false``
leaves them out). Maps never change, so drawn images are cached per app.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from app.api.deps import IdPath, problems
from app.services import maps as map_service
from app.services.errors import InvalidInputError
from app.web import data, png
from app.web.pages import layer_and_overlay, send
from app.web.svg_map import hex_map_svg

#: The render endpoints are not part of the OpenAPI document (openapi/openapi.json).
router = APIRouter(prefix="/v1/maps", tags=["maps"], include_in_schema=False)
Units = Annotated[Literal["bits", "nats"], Query(description="entropy units of the hover values")]
Shade = Annotated[
    Literal["visits", "map_entropy", "step_entropy"],
    Query(description="shade hexagons by edge crossings, map entropy (eq. 28) or step entropy (eq. 31)"),
]
Paths = Annotated[bool, Query(description="draw the paths of the job that made the map")]
CACHE_HEADERS = {"Cache-Control": "private, max-age=600"}
#: an SVG opened on its own may run nothing and load nothing
SVG_HEADERS = {**CACHE_HEADERS, "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'"}
_IMAGE = {200: {"content": {"image/svg+xml": {}, "image/png": {}}}}


def _layer_and_overlay(request: Request, map_id: int, units: str, paths: bool):
    with request.app.state.session_factory() as session:
        row = map_service.get_map(session, map_id)
        layer, overlay = layer_and_overlay(request, session, row, units)
    return layer, overlay if paths else data.MapOverlay()


def _svg_bytes(request: Request, map_id: int, units: str, shade: str, paths: bool, detail: bool) -> bytes:
    layer, overlay = _layer_and_overlay(request, map_id, units, paths)
    ppm = png.default_px_per_m(layer, overlay.paths)
    size = png.image_size_px(layer, overlay.paths, ppm)
    svg = hex_map_svg(
        layer,
        overlay.paths,
        here_m=overlay.here_m,
        shade=shade,
        detail=detail,
        size_px=size,
        label=f"map {map_id}",
    )
    return ('<?xml version="1.0" encoding="UTF-8"?>\n' + svg + "\n").encode()


@router.get(
    "/{map_id}/render.svg",
    operation_id="renderMapSvg",
    response_class=Response,
    responses=_IMAGE | problems(404, 422),
)
async def render_svg(
    request: Request,
    map_id: IdPath,
    units: Units = "bits",
    shade: Shade = "visits",
    paths: Paths = True,
    detail: Annotated[bool, Query(description="per-hexagon counts and entropies as data attributes")] = True,
) -> Response:
    """The map as SVG: one path per hexagon with data-q, data-r (and counts data-c, entropies data-h/s)."""
    cache = data.web_cache(request.app.state)
    key = ("svg", map_id, units, shade, paths, detail)
    body = cache.get(key)
    if body is None:
        body = await run_in_threadpool(_svg_bytes, request, map_id, units, shade, paths, detail)
        cache.put(key, body)
    return send(request, body, "image/svg+xml", headers=SVG_HEADERS)


def _png_bytes(request: Request, map_id: int, shade: str, paths: bool, px_per_m: float | None) -> bytes:
    layer, overlay = _layer_and_overlay(request, map_id, "bits", paths)
    ppm = png.default_px_per_m(layer, overlay.paths) if px_per_m is None else px_per_m
    w, h = png.image_size_px(layer, overlay.paths, ppm)
    if max(w, h) > png.MAX_SIDE_PX:
        _, _, wm, hm = png.view_box_m(layer, overlay.paths)
        raise InvalidInputError(
            f"px_per_m={px_per_m:g} makes a {w} x {h} px image; at most {png.MAX_SIDE_PX} px a side, "
            f"so px_per_m <= {png.MAX_SIDE_PX / max(wm, hm):.3g} for this map",
            field="px_per_m",
        )
    return png.encode_png(png.rasterise(layer, overlay.paths, shade=shade, px_per_m=ppm))


@router.get(
    "/{map_id}/render.png",
    operation_id="renderMapPng",
    response_class=Response,
    responses=_IMAGE | problems(404, 422),
)
async def render_png(
    request: Request,
    map_id: IdPath,
    shade: Shade = "visits",
    paths: Paths = True,
    px_per_m: Annotated[
        float | None, Query(gt=0, le=1000, description="pixels per metre (default: 40, or fit 2048 px)")
    ] = None,
) -> Response:
    """The map as a PNG, same colours as the SVG."""
    cache = data.web_cache(request.app.state)
    key = ("png", map_id, shade, paths, px_per_m)
    body = cache.get(key)
    if body is None:
        body = await run_in_threadpool(_png_bytes, request, map_id, shade, paths, px_per_m)
        cache.put(key, body)
    return Response(body, media_type="image/png", headers=CACHE_HEADERS)
