"""``GET /v1/maps/{id}/render.svg`` and ``.png``: a stored map drawn for use outside the pages.

Same drawing as the map page (app/web/svg_map.py, app/web/png.py): hexagons shaded by ``shade``,
the start hexagon (0, 0) red, and, for maps made by a job, the job's paths over it (``paths=false``
leaves them out); below the map a scale bar of a round number of metres (``scale_bar=false`` leaves
it out) and, with ``axes=true``, metre axes on the left and bottom edges (app/web/scale.py). The SVG
and the PNG of the same query have the same size and layout. Maps never change, so drawn images are
cached per app.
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
from app.web.scale import Frame, make_frame
from app.web.svg_map import hex_map_svg

router = APIRouter(prefix="/v1/maps", tags=["maps"])
Units = Annotated[Literal["bits", "nats"], Query(description="entropy units of the hover values")]
Shade = Annotated[
    Literal["visits", "map_entropy", "step_entropy"],
    Query(description="shade hexagons by edge crossings, map entropy (eq. 28) or step entropy (eq. 31)"),
]
Paths = Annotated[bool, Query(description="draw the paths of the job that made the map")]
ScaleBar = Annotated[
    bool,
    Query(description="draw a scale bar of a round number of metres (1, 2, 5, 10, 20 ...) below the map"),
]
Axes = Annotated[
    bool, Query(description="draw metre axes (x_m, y_m in the map's frame) on the left and bottom")
]
PxPerM = Annotated[
    float | None,
    Query(gt=0, le=1000, description="pixels per metre (default: 40, or less so that the map fits 2048 px)"),
]
CACHE_HEADERS = {"Cache-Control": "private, max-age=600"}
#: an SVG opened on its own may run nothing and load nothing
SVG_HEADERS = {**CACHE_HEADERS, "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'"}
_SVG = {
    200: {
        "description": "The map as an SVG document",
        "content": {"image/svg+xml": {"schema": {"type": "string"}}},
    }
}
_PNG = {
    200: {
        "description": "The map as an 8-bit RGB PNG image",
        "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
    }
}


def _layer_and_overlay(request: Request, map_id: int, units: str, paths: bool):
    with request.app.state.session_factory() as session:
        row = map_service.get_map(session, map_id)
        layer, overlay = layer_and_overlay(request, session, row, units)
    return layer, overlay if paths else data.MapOverlay()


def _frame(layer, overlay, px_per_m: float | None, scale_bar: bool, axes: bool) -> Frame:
    """The image's layout; a 422 naming ``px_per_m`` if the image would be over 4096 px a side."""
    view = png.view_box_m(layer, overlay.paths)
    ppm = png.default_px_per_m(layer, overlay.paths) if px_per_m is None else px_per_m
    frame = make_frame(view, ppm, scale_bar=scale_bar, axes=axes)
    w, h = frame.width_px, frame.height_px
    if max(w, h) > png.MAX_SIDE_PX:
        margin = max(w - frame.map_px[0], h - frame.map_px[1])
        raise InvalidInputError(
            f"px_per_m={ppm:g} makes a {w} x {h} px image; at most {png.MAX_SIDE_PX} px a side, "
            f"so px_per_m <= {(png.MAX_SIDE_PX - margin) / max(view[2], view[3]):.3g} for this map",
            field="px_per_m",
        )
    return frame


def _svg_bytes(
    request: Request,
    map_id: int,
    units: str,
    shade: str,
    paths: bool,
    detail: bool,
    px_per_m,
    scale_bar,
    axes,
) -> bytes:
    layer, overlay = _layer_and_overlay(request, map_id, units, paths)
    svg = hex_map_svg(
        layer,
        overlay.paths,
        here_m=overlay.here_m,
        shade=shade,
        detail=detail,
        frame=_frame(layer, overlay, px_per_m, scale_bar, axes),
        label=f"map {map_id}",
    )
    return ('<?xml version="1.0" encoding="UTF-8"?>\n' + svg + "\n").encode()


@router.get(
    "/{map_id}/render.svg",
    operation_id="renderMapSvg",
    response_class=Response,
    responses=_SVG | problems(404, 422),
)
async def render_svg(
    request: Request,
    map_id: IdPath,
    units: Units = "bits",
    shade: Shade = "visits",
    paths: Paths = True,
    detail: Annotated[bool, Query(description="per-hexagon counts and entropies as data attributes")] = True,
    px_per_m: PxPerM = None,
    scale_bar: ScaleBar = True,
    axes: Axes = False,
) -> Response:
    """The map as an SVG document in metres (y up is SVG -y): one path per hexagon with data-q, data-r
    (and counts data-c, entropies data-h/s), the scale bar ``g.scale-bar[data-length-m]``, optional axes;
    ``width``/``height`` are the PNG's pixels for the same query."""
    cache = data.web_cache(request.app.state)
    args = (units, shade, paths, detail, px_per_m, scale_bar, axes)
    key = ("svg", map_id, *args)
    body = cache.get(key)
    if body is None:
        body = await run_in_threadpool(_svg_bytes, request, map_id, *args)
        cache.put(key, body)
    return send(request, body, "image/svg+xml", headers=SVG_HEADERS)


def _png_bytes(request: Request, map_id: int, shade: str, paths: bool, px_per_m, scale_bar, axes) -> bytes:
    layer, overlay = _layer_and_overlay(request, map_id, "bits", paths)
    frame = _frame(layer, overlay, px_per_m, scale_bar, axes)
    return png.encode_png(png.framed(layer, overlay.paths, frame, shade=shade))


@router.get(
    "/{map_id}/render.png",
    operation_id="renderMapPng",
    response_class=Response,
    responses=_PNG | problems(404, 422),
)
async def render_png(
    request: Request,
    map_id: IdPath,
    shade: Shade = "visits",
    paths: Paths = True,
    px_per_m: PxPerM = None,
    scale_bar: ScaleBar = True,
    axes: Axes = False,
) -> Response:
    """The map as a PNG, same colours and layout as the SVG; the scale bar is a run of
    round(length x px_per_m) pixels."""
    cache = data.web_cache(request.app.state)
    args = (shade, paths, px_per_m, scale_bar, axes)
    key = ("png", map_id, *args)
    body = cache.get(key)
    if body is None:
        body = await run_in_threadpool(_png_bytes, request, map_id, *args)
        cache.put(key, body)
    return Response(body, media_type="image/png", headers=CACHE_HEADERS)
