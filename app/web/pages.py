"""The browser pages, server-rendered at ``/`` (not part of the OpenAPI document): sites with their
walks, maps and jobs, upload forms, the map page (Fig. 8), job pages with a live progress bar and
their results (FootSLAM: Figs. 9-11; alignment: Figs. 12-14; Turbo FeetSLAM: merged map and rounds).

Pages read through the service functions; the forms and the progress bar talk to the JSON API
from the page script (app/web/static/web.js) through its one fetch helper.
"""

from __future__ import annotations

import gzip
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from sqlalchemy.orm import Session

from app.api.deps import IdPath, SessionDep
from app.db.models import Job, JobStatus
from app.services import maps as map_service
from app.services import site_map as site_map_service
from app.services import sites as site_service
from app.services import walks as walk_service
from app.services.errors import NotFoundError, ServiceError
from app.web import data, html, site_map_views, views
from app.web.svg_map import MarkedArea, hex_map_svg

router = APIRouter(include_in_schema=False)

Units = Annotated[Literal["bits", "nats"], Query(description="bits (default) or nats")]
Level = Annotated[int | None, Query(ge=-1000, le=1000, description="one level of a multi-level map")]
Shade = Annotated[Literal["visits", "map_entropy", "step_entropy"], Query(description="hexagon shading")]
LIST_LIMIT = 200
#: the areas the site map page outlines and lists (GET /v1/sites/{id}/map/suggestions's default)
SUGGESTED_AREAS = 10
#: the site map page plots at most this many versions (the newest)
VERSIONS_LIMIT = 500
#: pages go to the browser compressed when they are at least this big
GZIP_MIN_BYTES = 4096
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' blob: data:; "
    "object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'"
)

_STATIC_DIR = Path(__file__).with_name("static")
_STATIC_TYPES = {".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml"}
STATIC = {p.name: p.read_bytes() for p in sorted(_STATIC_DIR.iterdir()) if p.suffix in _STATIC_TYPES}
html.STATIC_VERSION = hashlib.sha256(b"".join(STATIC.values())).hexdigest()[:10]


def send(request: Request, body: str | bytes, media_type: str, status: int = 200, headers=None) -> Response:
    """A response compressed with gzip when the client accepts it and the body is large."""
    raw = body.encode() if isinstance(body, str) else body
    hdrs = {"Vary": "Accept-Encoding", **(headers or {})}
    if len(raw) >= GZIP_MIN_BYTES and "gzip" in request.headers.get("accept-encoding", ""):
        raw = gzip.compress(raw, compresslevel=1)
        hdrs["Content-Encoding"] = "gzip"
    return Response(raw, status_code=status, media_type=media_type, headers=hdrs)


def _html(request: Request, build: Callable[[], str], title_on_error: str = "Error") -> Response:
    """Render a page; a service error (unknown id, wrong state) becomes an HTML error page."""
    try:
        body, status = build(), 200
    except ServiceError as exc:
        msg = (
            f'<div class="error-box"><p>{html.esc(exc.detail)}</p><p>{html.link("/", "all sites")}</p></div>'
        )
        body, status = html.page(f"{exc.title}", msg), exc.status
    return send(request, body, "text/html; charset=utf-8", status, {"Content-Security-Policy": CSP})


# -- index and sites ------------------------------------------------------------------------------------
def index_html(session: Session, units: str) -> str:
    sites, n_sites = site_service.list_sites(session, LIST_LIMIT, 0)
    counts = data.site_counts(session, [s.id for s in sites])
    jobs, n_jobs = data.site_jobs(session, None, 20)
    loose = data.unsited_maps(session, LIST_LIMIT)
    body = (
        '<section><h2>Sites</h2><p class="lead">A site is a building; its walks (foot-mounted IMU step '
        "logs) become hexagon transition maps with FootSLAM, measured by the map entropy metrics.</p>"
        f"{views.sites_table(sites, counts)}{views.more(len(sites), n_sites, 'sites')}"
        f'<div class="forms">{views.create_site_form()}{views.upload_map_form(None, sites)}</div></section>'
        f"<section><h2>Recent jobs</h2>{views.jobs_table(jobs)}{views.more(len(jobs), n_jobs, 'jobs')}"
        "</section>"
        f"<section><h2>Maps without a site</h2>{views.maps_table(loose, units)}</section>"
    )
    return html.page("Sites", body)


@router.get("/")
def index(request: Request, session: SessionDep, units: Units = "bits") -> Response:
    return _html(request, lambda: index_html(session, units))


def site_html(session: Session, site_id: int, units: str) -> str:
    site = site_service.get_site(session, site_id)
    walks, n_walks = walk_service.list_walks(session, LIST_LIMIT, 0, site_id)
    maps, n_maps = map_service.list_maps(session, LIST_LIMIT, 0, site_id=site_id)
    jobs, n_jobs = data.site_jobs(session, site_id, LIST_LIMIT)
    forms = [
        views.upload_walk_form(site.id),
        views.upload_map_form(site.id),
        views.run_turbo_form(walks),
        views.align_form(maps),
    ]
    site_summary = site_map_views.summary(_site_map(session, site.id), units, site.map_joining)
    site_map_link = html.link(f"/sites/{site.id}/map?units={units}", "its versions and contributions")
    body = (
        f'<p class="lead">{html.esc(site.description)}</p>'
        f"<section><h2>Site map</h2>{site_summary}<p>{site_map_link}</p></section>"
        f"<section><h2>Walks</h2>{views.walks_table(walks)}{views.more(len(walks), n_walks, 'walks')}"
        f'<div class="forms">{"".join(forms)}</div>'
        "</section>"
        f"<section><h2>Maps</h2>{views.units_switch(f'/sites/{site.id}', units)}"
        f"{views.maps_table(maps, units)}{views.more(len(maps), n_maps, 'maps')}</section>"
        f"<section><h2>Jobs</h2>{views.jobs_table(jobs)}{views.more(len(jobs), n_jobs, 'jobs')}</section>"
    )
    return html.page(f"Site {site.name}", body, [(f"/sites/{site.id}", site.name)])


@router.get("/sites/{site_id}")
def site_page(request: Request, session: SessionDep, site_id: IdPath, units: Units = "bits") -> Response:
    return _html(request, lambda: site_html(session, site_id, units))


def _site_map(session: Session, site_id: int) -> dict | None:
    try:
        return site_map_service.get_site_map(session, site_id)
    except site_map_service.NoSiteMapError:
        return None


def _newest(fetch, site_id: int, limit: int) -> tuple[list[dict], int]:
    """The newest ``limit`` items of an oldest-first paginated site listing, oldest first."""
    _, total = fetch(site_id, 1, 0)
    return fetch(site_id, limit, max(0, total - limit))


def suggested_map(request: Request, session: Session, row, units: str, shade: str, areas: list[dict]):
    """(layer, overlay, svg) of a site map version with its suggested areas outlined, cached per map."""
    cache = data.web_cache(request.app.state)
    key = ("drawn-suggested", row.id, units, shade)
    hit = cache.get(key)
    if hit is None:
        layer, overlay = layer_and_overlay(request, session, row, units)
        marks = [
            MarkedArea(
                np.array([(h["q"], h["r"]) for h in a["hexes"]], np.int64).reshape(-1, 2),
                a["rank"],
                a["kind"],
                a["expected_gain_bits"],
            )
            for a in areas
        ]
        svg = hex_map_svg(layer, overlay.paths, here_m=overlay.here_m, shade=shade, marks=marks)
        hit = (layer, overlay, svg)
        cache.put(key, hit)
    return hit


def _suggested_areas(request: Request, session: Session, site_id: int, map_id: int) -> list[dict]:
    """The ranked areas to walk next of the site map's current map, cached per map (maps never change)."""
    cache = data.web_cache(request.app.state)
    key = ("suggested-areas", map_id)
    hit = cache.get(key)
    if hit is None:
        hit = site_map_service.map_suggestions(session, site_id, SUGGESTED_AREAS, cache=cache)["areas"]
        cache.put(key, hit)
    return hit


def site_map_html(request: Request, session: Session, site_id: int, units: str, shade: str) -> str:
    site = site_service.get_site(session, site_id)
    current = _site_map(session, site_id)
    versions, n_versions = _newest(
        lambda s, lim, off: site_map_service.list_versions(session, s, lim, off), site_id, VERSIONS_LIMIT
    )
    contribs, n_contribs = _newest(
        lambda s, lim, off: site_map_service.list_contributions(session, s, lim, off), site_id, LIST_LIMIT
    )
    held = site_map_service.held_count(session, site_id)  # all of them, not only the listed page
    body = site_map_views.summary(current, units, site.map_joining)
    body += site_map_views.actions(site_id, current is not None, held)
    if current is not None:
        row = map_service.get_map(session, current["map_id"])
        areas = _suggested_areas(request, session, site_id, row.id)
        figures = _figures(session, row, units)
        switch = views.units_switch(f"/sites/{site_id}/map", units, shade=shade)
        if row.n_hexes > views.PAGE_SVG_MAX_HEXES:
            body += views.map_raster(row.id, row.n_hexes, figures, units, shade, switch)
        else:
            layer, overlay, svg = suggested_map(request, session, row, units, shade, areas)
            body += views.map_section(row.id, layer, svg, overlay, figures, units, shade, switch)
        body += f"<section><h2>Where to walk next</h2>{site_map_views.suggestions_table(areas)}</section>"
    body += (
        f"<section><h2>Versions</h2>{site_map_views.history(versions, units)}"
        f"{views.more(len(versions), n_versions, 'versions')}</section>"
        f"<section><h2>Contributions</h2>{site_map_views.contributions(contribs)}"
        f"{views.more(len(contribs), n_contribs, 'contributions')}</section>"
    )
    crumbs = [(f"/sites/{site.id}", site.name), (f"/sites/{site.id}/map", "map")]
    return html.page(f"Site {site.name}: map", body, crumbs)


@router.get("/sites/{site_id}/map")
def site_map_page(
    request: Request, session: SessionDep, site_id: IdPath, units: Units = "bits", shade: Shade = "visits"
) -> Response:
    return _html(request, lambda: site_map_html(request, session, site_id, units, shade))


# -- login ----------------------------------------------------------------------------------------------
LOGIN_FORM = (
    '<form class="card login" data-action="login" method="post" action="/login">'
    "<h3>Log in with an access key</h3>"
    '<p class="note">The key (<code>fs_&lt;id&gt;_&lt;secret&gt;</code>) is kept in an HttpOnly cookie of '
    "this browser until you log out. A fresh database's first admin key is printed by "
    "<code>feetslam serve</code>; admins make more with <code>feetslam keys</code>.</p>"
    '<label>access key <input type="password" name="key" required autocomplete="current-password" '
    'spellcheck="false"></label>'
    '<button type="submit">log in</button></form>'
)


@router.get("/login")
def login_page(request: Request) -> Response:
    """The login form (public): the page script posts the key to /v1/session, which sets the cookie,
    then goes on to ``next`` (a path of this site only)."""
    body = html.page("Log in", f'<div class="forms">{LOGIN_FORM}</div>', logout=False)
    return send(request, body, "text/html; charset=utf-8", headers={"Content-Security-Policy": CSP})


# -- maps -----------------------------------------------------------------------------------------------
def drawn_map(request: Request, session: Session, row, units: str, shade: str, detail: bool = True):
    """(layer, overlay, svg) of a stored map, the SVG cached per app (maps never change)."""
    cache = data.web_cache(request.app.state)
    key = ("drawn", row.id, units, shade, detail)
    hit = cache.get(key)
    if hit is None:
        layer, overlay = layer_and_overlay(request, session, row, units)
        hit = (layer, overlay, views.map_svg(layer, overlay, shade, detail))
        cache.put(key, hit)
    return hit


def layer_and_overlay(request: Request, session: Session, row, units: str):
    """A map's drawable layer and the paths over it, cached per app (the SVG and PNG share them)."""
    cache = data.web_cache(request.app.state)
    key = ("layer", row.id, units)
    hit = cache.get(key)
    if hit is None:
        hit = (
            data.map_layer(session, row.id, units),
            data.map_overlay(session, row),
        )
        cache.put(key, hit)
    return hit


def _figures(session: Session, row, units: str) -> dict | None:
    return None if row.figures is None else map_service.map_entropy_figures(session, row.id, units)


def _crumbs(session: Session, site_id: int | None) -> list[tuple[str, str]]:
    if site_id is None:
        return []
    try:
        return [(f"/sites/{site_id}", site_service.get_site(session, site_id).name)]
    except NotFoundError:
        return []


def level_drawn(request: Request, session: Session, row, units: str, shade: str, level: int):
    """(layer, overlay, svg) of one level of a multi-level map, cached like :func:`drawn_map`."""
    cache = data.web_cache(request.app.state)
    key = ("drawn-level", row.id, units, shade, level)
    hit = cache.get(key)
    if hit is None:
        layer = data.level_layer(session, row, level, units)
        overlay = data.level_overlay(session, row, layer_and_overlay(request, session, row, units)[1], level)
        hit = (layer, overlay, views.map_svg(layer, overlay, shade))
        cache.put(key, hit)
    return hit


def map_html(request: Request, session: Session, map_id: int, units: str, shade: str, level=None) -> str:
    row = map_service.get_map(session, map_id)
    job = session.get(Job, row.job_id) if row.job_id else None
    levels = (row.figures or {}).get("levels")
    switch = views.units_switch(f"/maps/{map_id}", units, shade=shade, level=level)
    figures = _figures(session, row, units)
    if level is not None:
        layer, overlay, svg = level_drawn(request, session, row, units, shade, level)
        (lv,) = [x for x in levels if x["level"] == level]
        figures = lv[units]
        section = views.map_section(map_id, layer, svg, overlay, figures, units, shade, switch)
    elif row.n_hexes > views.PAGE_SVG_MAX_HEXES:
        section = views.map_raster(map_id, row.n_hexes, figures, units, shade, switch)
    else:
        layer, overlay, svg = drawn_map(request, session, row, units, shade)
        section = views.map_section(map_id, layer, svg, overlay, figures, units, shade, switch)
    picker = views.levels_section(map_id, levels, units, shade, level) if levels else ""
    body = views.map_meta(row, job.kind if job else None) + picker + section
    body += views.downloads(map_id, units, shade)
    title = f"Map {map_id}" + (f": {row.name}" if row.name else "")
    return html.page(title, body, [*_crumbs(session, row.site_id), (f"/maps/{map_id}", f"map {map_id}")])


@router.get("/maps/{map_id}")
def map_page(
    request: Request,
    session: SessionDep,
    map_id: IdPath,
    units: Units = "bits",
    shade: Shade = "visits",
    level: Level = None,
) -> Response:
    return _html(request, lambda: map_html(request, session, map_id, units, shade, level))


# -- jobs -----------------------------------------------------------------------------------------------
def _map_row(session: Session, map_id) -> object | None:
    try:
        return map_service.get_map(session, int(map_id))
    except (NotFoundError, TypeError, ValueError):
        return None


def footslam_results(request: Request, session: Session, job, units: str, shade: str) -> str:
    arts = data.job_artifacts(session, job.id)
    res = job.result or {}
    made = {r.role: r for r in data.job_maps(session, job.id)}
    out = ["<h2>Results</h2>", views.footslam_summary(res)]
    acc = made.get("accumulated") or _map_row(session, (res.get("maps") or {}).get("accumulated"))
    best = made.get("best") or _map_row(session, (res.get("maps") or {}).get("best"))
    if acc is not None:
        layer, overlay, svg = drawn_map(request, session, acc, units, shade)
        caption = (
            f"Accumulated posterior map (eq. 9) with the best particle's path; "
            f"{html.link(f'/maps/{acc.id}?units={units}', f'map {acc.id}')}"
            + (
                f", best particle's map {html.link(f'/maps/{best.id}?units={units}', f'map {best.id}')}"
                if best
                else ""
            )
        )
        out += [
            "<h3>Accumulated posterior map (Fig. 8)</h3>",
            views.map_section(acc.id, layer, svg, overlay, _figures(session, acc, units), units, shade,
                              views.units_switch(f"/jobs/{job.id}", units), caption),
        ]  # fmt: skip
    if isinstance(arts.get("entropy_series"), dict):
        out += [
            "<h3>Entropy over time (Figs. 9-10)</h3>",
            views.entropy_series_plots(
                arts["entropy_series"],
                units,
                (arts.get("ess") or {}).get("resample_steps") or [],
                best.n_hexes if best is not None else None,
            ),
        ]
    out += [
        "<h3>Effective sample size</h3>",
        views.ess_section(arts.get("ess"), res, (job.params or {}).get("n_particles")),
    ]
    snaps = sorted(
        ((data.snapshot_step(r.role), r) for r in made.values() if data.snapshot_step(r.role) is not None),
        key=lambda t: t[0],
    )
    out += ["<h3>Snapshots (Fig. 11)</h3>", views.snapshots_section(snaps, best.id if best else None, units)]
    return "".join(out)


def alignment_results(request: Request, session: Session, job, units: str, shade: str) -> str:
    """The transform found, Figs. 12-14, and the reference map, the map before and after alignment."""
    al = data.job_artifacts(session, job.id).get("alignment") or job.result or {}
    maps = data.job_maps(session, job.id)
    inputs = job.inputs or {}
    shown = [
        (inputs.get("reference_map_id"), "reference map Q"),
        (inputs.get("map_id"), "map P as uploaded"),
    ] + [(m.id, f"map P {m.role}" if m.role == "aligned" else m.role or m.name) for m in maps]
    thumbs = "".join(
        views.thumbnail(int(mid), f"{html.esc(caption)} (map {int(mid)})", units)
        for mid, caption in shown
        if isinstance(mid, int) and _map_row(session, mid) is not None
    )
    return (
        "<h2>Results</h2>"
        + views.alignment_summary(al)
        + alignment_overlay(request, session, job, maps)
        + "<h3>Relative entropy through the optimum (Figs. 12-14)</h3>"
        + views.alignment_plots(al)
        + f'<div class="thumbs">{thumbs}</div>'
        + (views.maps_made(maps, units) if maps else "")
    )


def alignment_overlay(request: Request, session: Session, job, maps) -> str:
    """The aligned map the job stored over its reference map (cached per app: finished jobs never
    change); nothing if either is gone."""
    aligned = next((m for m in maps if m.role == "aligned"), None)
    reference = _map_row(session, (job.inputs or {}).get("reference_map_id"))
    if aligned is None or reference is None:
        return ""
    cache = data.web_cache(request.app.state)
    key = ("overlay", job.id, aligned.id, reference.id)
    hit = cache.get(key)
    if hit is None:
        ref_qr = data.stored_map(session, reference.id).qr
        hit = "<h3>Map P moved onto reference map Q</h3>" + views.alignment_overlay(
            reference, ref_qr, aligned, data.stored_map(session, aligned.id).qr
        )
        cache.put(key, hit)
    return hit


def turbo_results(request: Request, session: Session, job, units: str, shade: str) -> str:
    """The merged map with the walks' paths, the rounds, the transforms and the child jobs; for a job
    that has not succeeded, what its finished rounds stored (the last one's merged map)."""
    arts = data.job_artifacts(session, job.id)
    res = job.result or {}
    maps = data.job_maps(session, job.id)
    rounds = res.get("rounds") or []
    merged = next((m for m in maps if m.role == "merged"), None)
    if merged is None:
        merged = _map_row(session, (res.get("maps") or {}).get("merged"))
    out = ["<h2>Results</h2>"] if job.status == JobStatus.SUCCEEDED else ["<h2>Finished rounds</h2>"]
    if job.status != JobStatus.SUCCEEDED:
        out.append(views.turbo_not_done(job, len(rounds)))
    if merged is not None:
        layer, overlay, svg = drawn_map(request, session, merged, units, shade)
        last = f" of round {rounds[-1]['round']}" if rounds and merged.role != "merged" else ""
        rr = res.get("result_round")
        if rounds and rr is not None and rr != rounds[-1]["round"]:
            last = f" of round {rr} (the result: the lowest merged map entropy)"
        which = f"Merged map{last}"
        caption = (
            f"{which} in the common frame, each walk's best path in its own colour; "
            f"{html.link(f'/maps/{merged.id}?units={units}', f'map {merged.id}')}"
        )
        out += [
            f"<h3>{which}</h3>",
            views.map_section(merged.id, layer, svg, overlay, _figures(session, merged, units), units, shade,
                              views.units_switch(f"/jobs/{job.id}", units), caption),
        ]  # fmt: skip
    if rounds:
        out += ["<h3>Rounds</h3>", views.rounds_section(rounds, units, res.get("units", "bits"))]
        if res.get("result_reason"):
            out.append(views.result_round_note(res["result_round"], res["result_reason"]))
    walk_ids = data.turbo_walk_ids(job, arts.get("paths"))
    if walk_ids and rounds:
        walk_maps = {str(k): v for k, v in ((res.get("maps") or {}).get("walks") or {}).items()}
        ref = res.get("reference_walk_id")
        figures = {str(w.get("walk_id")): w for w in res.get("walks") or []}
        out += [
            "<h3>Walks: their transforms into the common frame and figures</h3>",
            views.walk_transforms(
                walk_ids,
                res.get("transforms") or {},
                walk_maps,
                None if ref is None else str(ref),
                figures,
                units,
            ),
        ]
    alignments = arts.get("alignments") or []
    if alignments:
        last = max(a.get("round", 0) for a in alignments)
        out.append(f"<h3>Alignment profiles of round {last} (Figs. 12-14)</h3>")
        for i, al in enumerate(a for a in alignments if a.get("round", 0) == last):
            out.append(f"<h4>walk {html.esc(al.get('walk_id', i + 1))}</h4>")
            out += [views.alignment_summary(al), views.alignment_plots(al, f"align-{i}")]
    if maps:
        out.append(views.maps_made(maps, units))
    out.append(views.child_jobs_section(data.child_jobs(session, job.id)))
    return "".join(out)


def results_html(request: Request, session: Session, job, units: str, shade: str) -> str:
    """The results part of a job page, by what the job produced."""
    if job.kind == "turbo_feetslam":  # its finished rounds and child jobs, in any state
        return turbo_results(request, session, job, units, shade)
    if job.status != JobStatus.SUCCEEDED:
        return views.job_not_done(job)
    arts = data.job_artifacts(session, job.id)
    res = job.result or {}
    if job.kind == "footslam" or "entropy_series" in arts:
        return footslam_results(request, session, job, units, shade)
    if job.kind == "turbo_feetslam" or "rounds" in res:
        return turbo_results(request, session, job, units, shade)
    if job.kind == "align" or "alignment" in arts:
        return alignment_results(request, session, job, units, shade)
    maps = data.job_maps(session, job.id)
    thumbs = "".join(views.thumbnail(m.id, html.esc(m.role or m.name), units) for m in maps)
    return (
        "<h2>Results</h2>"
        + (f'<div class="thumbs">{thumbs}</div>{views.maps_made(maps, units)}' if maps else "")
        + views.generic_result(job)
    )


def job_html(request: Request, session: Session, job_id: int, units: str, shade: str) -> str:
    job = data.get_job(session, job_id)
    body = (
        views.job_head(job, data.deleted_inputs(session, job))
        + f'<section id="job-results" data-units="{units}">'
        + results_html(request, session, job, units, shade)
        + "</section>"
    )
    return html.page(
        f"Job {job.id}: {job.kind}",
        body,
        [*_crumbs(session, job.site_id), (f"/jobs/{job.id}", f"job {job.id}")],
    )


@router.get("/jobs/{job_id}")
def job_page(
    request: Request, session: SessionDep, job_id: IdPath, units: Units = "bits", shade: Shade = "visits"
) -> Response:
    return _html(request, lambda: job_html(request, session, job_id, units, shade))


@router.get("/jobs/{job_id}/results")
def job_results(
    request: Request, session: SessionDep, job_id: IdPath, units: Units = "bits", shade: Shade = "visits"
) -> Response:
    """The results fragment the job page fetches once the job has finished."""

    def build():
        return results_html(request, session, data.get_job(session, job_id), units, shade)

    try:
        body, status = build(), 200
    except ServiceError as exc:
        body, status = f'<div class="error-box">{html.esc(exc.detail)}</div>', exc.status
    return send(request, body, "text/html; charset=utf-8", status)


# -- static files ---------------------------------------------------------------------------------------
@router.get("/static/{name}")
def static(name: str) -> Response:
    body = STATIC.get(name)
    if body is None:
        raise NotFoundError("static file", name)
    return Response(
        body,
        media_type=_STATIC_TYPES[Path(name).suffix],
        headers={"Cache-Control": "public, max-age=86400"},
    )


@router.get("/favicon.ico")
def favicon() -> Response:
    """The icon for documents without a ``<link rel="icon">``: a render.svg or .png opened on its own
    makes the browser ask for /favicon.ico."""
    return Response(
        STATIC["favicon.svg"], media_type="image/svg+xml", headers={"Cache-Control": "public, max-age=86400"}
    )


__all__ = ["router", "send"]
