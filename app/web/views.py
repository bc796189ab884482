"""HTML of the pages' parts: the map viewer and entropy box, site tables and forms, job sections and the
result views of FootSLAM (Figs. 8-11), map alignment (Figs. 12-14) and Turbo FeetSLAM jobs.

Builders take plain data (rows, layers, artifacts) and return HTML strings; routing is app/web/pages.py.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Sequence
from urllib.parse import urlencode

import numpy as np
from annotated_types import Ge, Gt, Le, Lt

from app.db.models import ACTIVE_STATUSES, JobStatus
from app.engine.alignment_params import AlignParams
from app.engine.footslam.filter import SCALE_NOT_OBSERVED
from app.engine.footslam.params import FootSlamParams
from app.engine.imu.params import ZuptParams
from app.engine.params import field_infos
from app.engine.turbo.model import TurboParams
from app.web import colours
from app.web.data import MapOverlay
from app.web.html import (
    entropy_value,
    esc,
    link,
    name,
    name_link,
    option,
    pretty_json,
    progress_bar,
    table,
    when,
)
from app.web.plots import Series, VLine, index_plot, line_plot
from app.web.scale import make_frame
from app.web.svg_map import (
    OVERLAY_OPACITY,
    HexLayer,
    OverlayMap,
    centres_of,
    hex_map_svg,
    legend_html,
    overlay_svg,
    view_box_of,
)

#: not finished: the job page polls and offers "cancel" (a "waiting" Turbo parent runs its child jobs)
ACTIVE = ACTIVE_STATUSES
NATS_PER_BIT = math.log(2.0)
SHADE_NAMES = {
    "visits": "edge crossings",
    "map_entropy": "map entropy per hexagon",
    "step_entropy": "step entropy per hexagon",
}


def href(path: str, **query) -> str:
    q = {k: v for k, v in query.items() if v is not None}
    return path + ("?" + urlencode(q) if q else "")


def units_switch(path: str, units: str, **query) -> str:
    """Links to the same page in bits and in nats (the current one not a link)."""
    parts = []
    for u in ("bits", "nats"):
        parts.append(f"<strong>{u}</strong>" if u == units else link(href(path, units=u, **query), u))
    return f'<span class="units-switch">units: {" | ".join(parts)}</span>'


# -- map viewer -----------------------------------------------------------------------------------------
def map_viewer(layer: HexLayer, svg: str, overlay: MapOverlay, shade: str, caption: str = "") -> str:
    """The zoomable map (wheel + drag, hover box with the six counts), shading switch, legends."""
    options = "".join(
        f'<option value="{m}"{" selected" if m == shade else ""}>{SHADE_NAMES[m]}</option>'
        for m in colours.SHADES
    )
    keys = "".join(
        f'<li><span class="swatch-line" style="background:{esc(p.colour)}"></span>{esc(p.label)}</li>'
        for p in {p.label: p for p in overlay.paths}.values()  # a path drawn in runs: one key
    )
    keys = (
        f'<li><span class="swatch-hex" style="background:{colours.START_RED}"></span>'
        "start hexagon (0, 0)</li>" + keys
    )
    if overlay.here_m is not None:
        keys += (
            f'<li><span class="swatch-dot" style="background:{colours.START_RED}"></span>'
            "current position</li>"
        )
    return (
        f'<div class="map-viewer" data-hexmap data-shade="{esc(shade)}">'
        '<div class="toolbar">'
        f'<label>shade by <select data-role="shade">{options}</select></label>'
        '<span class="zoom"><button type="button" data-zoom="in" title="zoom in">+</button>'
        '<button type="button" data-zoom="out" title="zoom out">&minus;</button>'
        '<button type="button" data-zoom="reset" title="whole map">reset</button></span>'
        '<span class="hint">wheel to zoom, drag to pan, hover a hexagon for its counts</span></div>'
        f'<div class="map-canvas">{svg}<div class="hex-tip" hidden></div>'
        '<div class="scale-bar" data-role="scale-bar">'
        '<span class="scale-bar-line"></span><span class="scale-bar-label"></span></div></div>'
        f'<div class="map-keys">{legend_html(layer)}<ul class="path-keys">{keys}</ul></div>'
        + (f'<p class="caption">{caption}</p>' if caption else "")
        + "</div>"
    )


#: the largest map a page draws as SVG (one path per hexagon); larger ones are shown as a PNG render
PAGE_SVG_MAX_HEXES = 50_000


def map_svg(layer: HexLayer, overlay: MapOverlay, shade: str, detail: bool = True) -> str:
    return hex_map_svg(layer, overlay.paths, here_m=overlay.here_m, shade=shade, detail=detail)


def entropy_box(map_id: int, figures: dict | None, units: str, n_hexes: int, switch: str = "") -> str:
    """Map entropy (eq. 26) and step entropy rate (eq. 32) exactly as GET /v1/maps/{id}/entropy gives
    them: 4 decimals shown, the raw value in ``data-value``."""
    if figures is None:
        values = '<p class="undefined">This map has no hexagons: its entropy is undefined (eq. 26).</p>'
    else:
        values = (
            "<dl>"
            "<dt>map entropy <i>h</i>(<b>M</b> | P<sub>0:k</sub>) (eq. 26)</dt>"
            f"<dd>{entropy_value(figures['map_entropy'], units, f'map-entropy-{map_id}')}</dd>"
            "<dt>step entropy rate <i>H</i>(P<sub>k</sub> | P<sub>0:k-1</sub>) (eq. 32)</dt>"
            f"<dd>{entropy_value(figures['step_entropy_rate'], units, f'step-entropy-rate-{map_id}')}</dd>"
            f"<dt>hexagons</dt><dd>{n_hexes:,}</dd></dl>"
        )
    return (
        f'<aside class="entropy-box" data-map-id="{map_id}" data-units="{esc(units)}">'
        f"<h3>Map {map_id}</h3>{values}{switch}"
        '<p class="note">Unvisited hexagon (prior alpha = 0.8 only): -7.0403 bits = -4.8800 nats. '
        'Erratum 1: the paper\'s "-4.79 bits" maximum is in nats (-ln 120). '
        "Highest step entropy rate: log2 6 = 2.5850 bits.</p></aside>"
    )


def levels_section(map_id: int, levels: list[dict], units: str, shade: str, level: int | None) -> str:
    """A multi-level map's level selector (the building folded onto one plane, or one level) and each
    level's figures: eqs. 26 and 32 over its prisms' eight faces (app/engine/level_map.py)."""
    picks = [
        "<strong>all levels (folded)</strong>"
        if level is None
        else link(href(f"/maps/{map_id}", units=units, shade=shade), "all levels (folded)")
    ]
    for lv in levels:
        L = lv["level"]
        text = f"level {L}"
        picks.append(
            f"<strong>{text}</strong>"
            if L == level
            else link(href(f"/maps/{map_id}", units=units, shade=shade, level=L), text)
        )
    rows = [
        (
            str(lv["level"]),
            "" if lv["height_m"] is None else f"{lv['height_m']:.2f}",
            f"{lv['cells']:,}",
            entropy_value(lv[units]["map_entropy"], units, f"level-map-entropy-{lv['level']}"),
            entropy_value(lv[units]["step_entropy_rate"], units, f"level-step-entropy-rate-{lv['level']}"),
        )
        for lv in levels
    ]
    heads = ["level", "floor height (m)", "prisms", "map entropy", "step entropy rate"]
    return (
        f'<nav class="level-selector" data-level="{"" if level is None else level}">show: '
        + " | ".join(picks)
        + "</nav>"
        + table(heads, rows, "levels")
        + '<p class="note">Each level\'s cells are prisms with eight faces (six sides, up, down), the prior '
        "alpha on each; the entropy box gives the building's figures over every prism, or the chosen "
        "level's. The folded view draws all levels summed onto one plane, as the 2-D operations "
        "(alignment, merges) read the map.</p>"
    )


def cells(row) -> str:
    """A stored map's size: its hexagons, or a multi-level map's prisms and levels."""
    levels = (row.figures or {}).get("levels")
    if levels:
        return f"{row.n_hexes:,} prisms on {len(levels)} levels"
    return f"{row.n_hexes:,} hexagons"


def map_meta(row, job_kind: str | None) -> str:
    origin = "uploaded"
    if row.origin == "job" and row.job_id is not None:
        kind = f" ({esc(job_kind)})" if job_kind else ""
        origin = f"made by {link(f'/jobs/{row.job_id}', f'job {row.job_id}')}{kind}, role {esc(row.role)}"
    site = link(f"/sites/{row.site_id}", f"site {row.site_id}") if row.site_id else "no site"
    return (
        '<p class="meta">'
        f"{site}; {origin}; {cells(row)} of radius {row.hex_radius_m:g} m; "
        f"prior alpha {row.alpha:g}; created {when(row.created_at)}</p>"
    )


def downloads(map_id: int, units: str, shade: str) -> str:
    return (
        '<p class="downloads">download: '
        f"{link(href(f'/v1/maps/{map_id}/render.svg', units=units, shade=shade), 'SVG')} | "
        f"{link(href(f'/v1/maps/{map_id}/render.png', units=units, shade=shade), 'PNG')} | "
        f"{link(f'/v1/maps/{map_id}/file', 'map file (feetslam-hexmap)')} | "
        f"{link(href(f'/v1/maps/{map_id}/entropy', units=units), 'entropy (JSON)')}</p>"
    )


def map_section(
    map_id: int, layer: HexLayer, svg: str, overlay, figures, units, shade, switch="", caption=""
):
    """Viewer and entropy box side by side."""
    return (
        '<div class="map-layout">'
        f"{map_viewer(layer, svg, overlay, shade, caption)}"
        f"{entropy_box(map_id, figures, units, layer.n_hexes, switch)}</div>"
    )


def map_raster(map_id: int, n_hexes: int, figures, units: str, shade: str, switch: str = "") -> str:
    """A map too large to draw one SVG path per hexagon: the server's PNG render beside the entropy box
    (the page stays small: a 10^6-hexagon map's SVG page was 139 MB)."""
    src = f"/v1/maps/{map_id}/render.png?shade={shade}&paths=false"
    return (
        '<div class="map-layout"><figure class="map-raster">'
        f'<img data-src="{esc(src)}" alt="map {map_id}">'
        f"<figcaption>{n_hexes:,} hexagons: drawn as an image (pages draw at most "
        f"{PAGE_SVG_MAX_HEXES:,} as SVG); zoom in the downloaded file or render.svg</figcaption></figure>"
        f"{entropy_box(map_id, figures, units, n_hexes, switch)}</div>"
    )


def thumbnail(map_id: int, caption: str, units: str, paths: bool = False) -> str:
    """A small map image loaded by the page script (so that it goes through the one fetch helper);
    ``paths`` draws the job's paths over it (snapshots), which would hide a small map's hexagons."""
    src = f"/v1/maps/{map_id}/render.svg?detail=0&units={units}&paths={'true' if paths else 'false'}"
    return (
        f'<figure class="thumb"><a href="/maps/{map_id}?units={units}">'
        f'<img data-src="{esc(src)}" alt="map {map_id}"></a><figcaption>{caption}</figcaption></figure>'
    )


# -- index and site pages -------------------------------------------------------------------------------
def sites_table(sites, counts) -> str:
    rows = [
        (
            name_link(f"/sites/{s.id}", s.name),
            name(s.description, "name text"),
            str(counts[s.id]["walks"]),
            str(counts[s.id]["maps"]),
            str(counts[s.id]["jobs"]),
            when(s.created_at),
        )
        for s in sites
    ]
    return table(["site", "description", "walks", "maps", "jobs", "created"], rows, "sites")


def create_site_form() -> str:
    return (
        '<form class="card" data-action="create-site"><h3>New site</h3>'
        '<label>name <input name="name" required maxlength="200"></label>'
        '<label>description <input name="description" maxlength="10000"></label>'
        '<button type="submit">create site</button></form>'
    )


def upload_walk_form(site_id: int) -> str:
    """A walk file or a raw IMU recording (``format=imu``: the ZUPT-aided INS turns it into steps);
    the fields are the ``uploadWalk`` operation's form fields, with its defaults."""
    return (
        f'<form class="card" data-action="upload-walk" data-site-id="{site_id}"><h3>Upload a walk</h3>'
        "<label>file (walk CSV <code>dx_m,dy_m</code> or JSON, or a raw IMU CSV) "
        '<input type="file" name="file" accept=".csv,.json,text/csv,application/json" required></label>'
        '<label>name <input name="name" maxlength="200"></label>'
        '<label>format <select name="format"><option value="walk" selected>walk (steps)</option>'
        '<option value="imu">raw foot-mounted IMU recording</option></select></label>'
        "<details><summary>walk CSV without a header row</summary>"
        '<label>its columns, in order <input name="columns" maxlength="100" '
        'placeholder="e.g. length_m,heading_rad"></label></details>'
        "<details><summary>IMU recording: columns and units</summary>"
        '<label>time column, s <input name="time_col" value="t_s" maxlength="100" required></label>'
        '<label>accelerometer columns <input name="accel_cols" value="ax,ay,az" required></label>'
        '<label>accelerometer unit <select name="accel_units"><option value="m/s^2" selected>m/s²</option>'
        '<option value="g">g</option></select></label>'
        '<label>gyroscope columns <input name="gyro_cols" value="gx,gy,gz" required></label>'
        '<label>gyroscope unit <select name="gyro_units"><option value="rad/s" selected>rad/s</option>'
        '<option value="deg/s">deg/s</option></select></label>'
        '<label>sample rate, Hz (a file without a time column) <input name="rate_hz" type="number" '
        'min="0.1" max="100000" step="any"></label></details>'
        "<details><summary>IMU recording: zero-velocity detector and filter (empty: the default)</summary>"
        + "".join(zupt_input(field) for field in field_infos(ZuptParams))
        + "</details>"
        '<button type="submit">upload walk</button></form>'
    )


def zupt_input(field: str) -> str:
    """One ZUPT parameter of the IMU upload form, named ``zupt.<field>``: a choice for a literal, else
    a number input left empty (the default, shown as its placeholder) with the field's bounds. The
    page's script sends the ones filled in as the ``imu_params`` JSON object."""
    info = field_infos(ZuptParams)[field]
    desc = esc(info.description or field)
    annotation = info.annotation
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Literal:
        opts = "".join(
            f'<option value="{a}"{" selected" if a == info.default else ""}>{a}</option>' for a in args
        )
        return f'<label title="{desc}">{field} <select name="zupt.{field}">{opts}</select></label>'
    metadata = list(info.metadata)
    for a in args:  # X | None: the bounds are on X
        metadata += list(getattr(a, "__metadata__", ()))
    attrs = [f'name="zupt.{field}"', 'type="number"', 'step="any"']
    attrs.append(f'placeholder="{"estimated" if info.default is None else f"{info.default:g}"}"')
    attrs += _bound_attrs(metadata)
    return f'<label title="{desc}">{field} <input {" ".join(attrs)}></label>'


def upload_map_form(site_id: int | None, sites=()) -> str:
    if site_id is not None:
        site_field = f'<input type="hidden" name="site_id" value="{site_id}">'
    else:
        opts = "".join(option(s.id, "", s.name) for s in sites)
        site_field = (
            f'<label>site <select name="site_id"><option value="">(none)</option>{opts}</select></label>'
        )
    return (
        '<form class="card" data-action="upload-map"><h3>Upload a map</h3>'
        "<label>map file (feetslam-hexmap JSON) "
        '<input type="file" name="file" accept=".json,application/json" required></label>'
        f'{site_field}<label>name <input name="name" maxlength="200"></label>'
        '<button type="submit">upload map</button></form>'
    )


def _bound_attrs(metadata) -> list[str]:
    """The HTML min/max attributes of a parameter's annotated_types bounds."""
    attrs = []
    for m in metadata:
        for kind, attr, html in ((Ge, "ge", "min"), (Gt, "gt", "min"), (Le, "le", "max"), (Lt, "lt", "max")):
            if isinstance(m, kind):
                attrs.append(f'{html}="{getattr(m, attr):g}"')
    return attrs


def param_input(cls: type, name: str, label: str, default=None) -> str:
    """A number input named after parameter ``name`` of the engine's parameter class ``cls``, with its
    default (or ``default``) and bounds, so the form posts what the API documents."""
    info = field_infos(cls)[name]
    value = info.default if default is None else default
    attrs = [f'name="{name}"', 'type="number"', f'value="{value:g}"']
    attrs += _bound_attrs(info.metadata)
    attrs.append('step="1"' if info.annotation is int else 'step="any"')
    return f"<label>{label} <input {' '.join(attrs)}></label>"


def _seed_input() -> str:
    return '<label>seed <input name="seed" type="number" min="0" value="0"></label>'


def run_footslam_form(walk) -> str:
    """Start a FootSLAM job on the walk; the fields are FootSlamParams fields (the API's params)."""
    return (
        f'<form class="inline" data-action="run-footslam" data-walk-id="{walk.id}">'
        + param_input(FootSlamParams, "n_particles", "particles")
        + _seed_input()
        + '<label>snapshots at steps <input name="snapshot_steps" placeholder="e.g. 50, 100" '
        'pattern="[0-9 ,]*"></label>'
        '<button type="submit">run FootSLAM</button></form>'
    )


def run_turbo_form(walks) -> str:
    """Start a Turbo FeetSLAM job (paper 5.2.2) on some of the site's walks; ``n_particles`` is the
    per-walk FootSLAM parameter (params.footslam.n_particles), the others TurboParams fields."""
    if not walks:
        return ""
    checks = "".join(
        f'<label class="check"><input type="checkbox" name="walk_ids" value="{w.id}" checked> '
        f"walk {w.id} {name(w.name)}</label>"
        for w in walks
    )
    return (
        '<form class="card" data-action="run-turbo"><h3>Merge walks: Turbo FeetSLAM</h3>'
        f"<fieldset><legend>walks</legend>{checks}</fieldset>"
        + param_input(FootSlamParams, "n_particles", "particles per walk", TurboParams().footslam.n_particles)
        + param_input(TurboParams, "rounds", "rounds")
        + param_input(TurboParams, "rotation_step_deg", "rotation step (deg)")
        + _seed_input()
        + '<button type="submit">run Turbo FeetSLAM</button></form>'
    )


def align_form(maps) -> str:
    """Start an alignment job: map P moved onto reference map Q by the KL grid search (paper 5.2.2);
    the fields are AlignParams fields."""
    usable = [m for m in maps if m.n_hexes]
    if not usable:
        return ""
    opts = "".join(option(m.id, f"map {m.id} ", m.name) for m in usable)
    second = "".join(option(m.id, f"map {m.id} ", m.name, i == 1) for i, m in enumerate(usable))
    metrics = (
        ("relative_map_entropy", "relative map entropy (eq. 35/37)"),
        ("relative_step_entropy_rate", "relative step entropy rate (eq. 40)"),
    )
    default = AlignParams().metric
    metric_opts = "".join(
        f'<option value="{v}"{" selected" if v == default else ""}>{t}</option>' for v, t in metrics
    )
    return (
        '<form class="card" data-action="run-align"><h3>Align two maps</h3>'
        f'<label>map P (moved) <select name="map_id">{opts}</select></label>'
        f'<label>reference map Q <select name="reference_map_id">{second}</select></label>'
        f'<label>metric <select name="metric">{metric_opts}</select></label>'
        + param_input(AlignParams, "rotation_step_deg", "rotation step (deg)")
        + param_input(AlignParams, "max_shift_m", "largest shift (m)")
        + '<button type="submit">align</button></form>'
    )


def walks_table(walks) -> str:
    rows = [
        (
            f'<span id="walk-{w.id}">{w.id}</span>',
            name(w.name),
            f"{w.n_steps:,}",
            f"{w.length_m:.1f}",
            when(w.created_at),
            run_footslam_form(w),
        )
        for w in walks
    ]
    return table(["walk", "name", "steps", "length (m)", "uploaded", "run"], rows, "walks")


def maps_table(maps, units: str) -> str:
    rows = []
    for m in maps:
        fig = (m.figures or {}).get(units)
        origin = "uploaded" if m.origin == "uploaded" else link(f"/jobs/{m.job_id}", f"job {m.job_id}")
        rows.append(
            (
                link(f"/maps/{m.id}?units={units}", f"map {m.id}"),
                name(m.name),
                origin,
                esc(m.role),
                f"{m.n_hexes:,}",
                entropy_value(fig["map_entropy"] if fig else None, units),
                entropy_value(fig["step_entropy_rate"] if fig else None, units),
                when(m.created_at),
            )
        )
    return table(
        ["map", "name", "origin", "role", "hexagons", "map entropy", "step entropy rate", "created"],
        rows,
        "maps",
    )


def jobs_table(jobs) -> str:
    rows = [
        (
            link(f"/jobs/{j.id}", f"job {j.id}"),
            esc(j.kind),
            f'<span class="status status-{esc(j.status)}">{esc(j.status)}</span>',
            progress_bar(j.progress, j.status),
            name(j.message, "name text"),
            when(j.created_at),
        )
        for j in jobs
    ]
    return table(["job", "kind", "status", "progress", "message", "created"], rows, "jobs")


def more(shown: int, total: int, what: str) -> str:
    return f'<p class="more">showing {shown} of {total} {what}</p>' if total > shown else ""


# -- job pages ----------------------------------------------------------------------------------------
def _input_links(job, deleted: frozenset = frozenset()) -> str:
    """The job's inputs, each map and walk linked; those in ``deleted`` ((what, id) pairs) named
    "(deleted)" without a link."""

    def walk(v) -> str:
        if ("walk", v) in deleted:
            return f"{esc(v)} (deleted)"
        return link(f"/sites/{job.site_id}#walk-{v}", v)

    parts = []
    for key, value in sorted(job.inputs.items()):
        if key in ("map_id", "prior_map_id", "reference_map_id", "other_id") and isinstance(value, int):
            shown = f"{value} (deleted)" if ("map", value) in deleted else link(f"/maps/{value}", value)
            parts.append(f"{esc(key)} {shown}")
        elif key == "walk_id" and isinstance(value, int) and job.site_id:
            parts.append(f"{esc(key)} {walk(value)}")
        elif key == "walk_ids" and isinstance(value, list) and job.site_id:
            walks = ", ".join(walk(v) for v in value)
            parts.append(f"{esc(key)} {walks}")
        elif key in ("map_ids", "walk_ids") and isinstance(value, list):
            parts.append(f"{esc(key)} {esc(', '.join(str(v) for v in value))}")
        elif value is not None:
            parts.append(f"{esc(key)} {esc(value)}")
    return "; ".join(parts)


def job_head(job, deleted: frozenset = frozenset()) -> str:
    """Status, live progress bar (the page script polls GET /v1/jobs/{id}), inputs (``deleted``: those
    deleted since, see :func:`_input_links`) and parameters."""
    cancel = ""
    if job.status in ACTIVE:
        cancel = f'<button type="button" data-action="cancel-job" data-job-id="{job.id}">cancel</button>'
    site = link(f"/sites/{job.site_id}", f"site {job.site_id}") if job.site_id else "no site"
    return (
        f'<section class="job-head" data-job-id="{job.id}" data-status="{esc(job.status)}">'
        f'<div class="job-progress">{progress_bar(job.progress, job.status)}'
        f'<span class="status status-{esc(job.status)}" data-role="status">{esc(job.status)}</span>'
        f'<span class="message" data-role="message">{esc(job.message)}</span>{cancel}</div>'
        f'<p class="meta">{esc(job.kind)} job on {site}; inputs: {_input_links(job, deleted)}; '
        + (f"attempt {job.attempts} of {job.max_attempts}; " if job.attempts else "")
        + f"created {when(job.created_at)}"
        + (f", started {when(job.started_at)}" if job.started_at else "")
        + (f", finished {when(job.finished_at)}" if job.finished_at else "")
        + "</p>"
        f"<details><summary>parameters</summary>{pretty_json(job.params)}</details></section>"
    )


def job_not_done(job) -> str:
    if job.status in ACTIVE:
        return '<p class="waiting">The results appear here when the job has finished.</p>'
    if job.status == JobStatus.FAILED:
        return f'<div class="error-box"><h2>Failed</h2><pre>{esc(job.error or job.last_error)}</pre></div>'
    return '<p class="cancelled">The job was cancelled; it has no results.</p>'


def _scale(values, units: str, series_units: str) -> np.ndarray:
    v = np.asarray(values, np.float64)
    if series_units == units:
        return v
    return v * NATS_PER_BIT if units == "nats" else v / NATS_PER_BIT


#: what the entropy series' ``hexes`` counts (app/engine/footslam/filter.py: the accumulated map's n_hexes)
HEXES_TITLE = "Distinct hexagons in the accumulated map (eq. 9)"
HEXES_AXIS = "hexagons in accumulated map"
#: resampling steps marked on the hexagon plot at most (more would grey it out)
MAX_RESAMPLE_MARKS = 60


def entropy_series_plots(
    series: dict, units: str, resample_steps: Sequence[int] = (), best_map_hexes: int | None = None
) -> str:
    """Figures 9 and 10: map entropy and step entropy rate of the accumulated map against the step;
    then the number of distinct hexagons of the accumulated map, with the resampling steps marked when
    there are few enough to tell apart."""
    marks = [VLine(float(k), f"resampled after step {k}", "#bbbbbb") for k in resample_steps]
    marks = marks if len(marks) <= MAX_RESAMPLE_MARKS else []
    step = np.asarray(series["step"], np.float64)
    su = series.get("units", "bits")
    h = _scale(series["map_entropy"], units, su)
    rate = _scale(series["step_entropy_rate"], units, su)
    return (
        '<div class="plots">'
        + line_plot(
            [Series("map entropy", step, h)],
            title="Map entropy of the accumulated map (eq. 26, Fig. 9)",
            x_label="step k",
            y_label=f"map entropy ({units})",
            plot_id="plot-map-entropy",
        )
        + line_plot(
            [Series("step entropy rate", step, rate, "#33a02c")],
            title="Step entropy rate of the accumulated map (eq. 32, Fig. 10)",
            x_label="step k",
            y_label=f"step entropy rate ({units})",
            plot_id="plot-step-entropy-rate",
        )
        + line_plot(
            [Series(HEXES_AXIS, step, np.asarray(series["hexes"], np.float64), "#6a3d9a")],
            title=HEXES_TITLE,
            x_label="step k",
            y_label=HEXES_AXIS,
            vlines=marks,
            plot_id="plot-hexes",
        )
        + "</div>"
        + hexes_note(best_map_hexes, bool(marks))
    )


def hexes_note(best_map_hexes: int | None, marked: bool) -> str:
    """What the hexagon count is, and why it falls."""
    best = (
        f" The best particle's own map has {best_map_hexes:,} hexagons." if best_map_hexes is not None else ""
    )
    marks = " (grey lines)" if marked else ""
    return (
        '<p class="note" id="hexes-note">Distinct hexagons in the accumulated posterior map (eq. 9) at step '
        "<i>k</i>: the hexagons crossed in the map of at least one particle of non-zero weight, with the "
        "start hexagon; not a count of visits. It grows while the particles' paths spread out and falls "
        f"when resampling{marks} drops the particles that explored hexagons the others did not.{best}</p>"
    )


def ess_section(ess: dict | None, result: dict, n_particles: int | None) -> str:
    """The effective sample size per step (after each weight update, before resampling)."""
    if ess and ess.get("ess"):
        values = np.asarray(ess["ess"], np.float64)
        steps = np.asarray(ess.get("step") or np.arange(1, len(values) + 1), np.float64)
        marks = [
            VLine(float(s), f"resampled after step {s}", "#bbbbbb") for s in ess.get("resample_steps", [])
        ]
        plot = line_plot(
            [Series("ESS", steps, values, "#e31a1c")],
            title="Effective sample size",
            x_label="step k",
            y_label="effective sample size (particles)",
            vlines=marks[:200],
            plot_id="plot-ess",
        )
    else:
        plot = ""
    final = result.get("final_ess")
    of = f" of {n_particles:,} particles" if n_particles else ""
    text = "not recorded" if final is None else f"{final:,.1f}{of}"
    note = "" if plot else " The per-step series is shown when the job stores its <code>ess</code> artifact."
    line = (
        f'<p class="ess">Effective sample size after the last step: <span id="final-ess">{esc(text)}</span>; '
        f"{int(result.get('resamples', 0))} resampling(s).{note}</p>"
    )
    return f'{line}<div class="plots">{plot}</div>' if plot else line


def snapshots_section(snaps: Sequence[tuple[int, object]], best_map_id: int | None, units: str) -> str:
    """Figure 11: the accumulated map at each snapshot step with the best path so far and the current
    position in red; then the best particle's final map."""
    figs = []
    for step, row in snaps:
        fig = (row.figures or {}).get(units)
        values = (
            f"map entropy {entropy_value(fig['map_entropy'], units)}, "
            f"step entropy rate {entropy_value(fig['step_entropy_rate'], units)}"
            if fig
            else ""
        )
        figs.append(
            thumbnail(row.id, f"step k = {step}: {row.n_hexes:,} hexagons; {values}", units, paths=True)
        )
    if best_map_id is not None:
        figs.append(thumbnail(best_map_id, "the best particle's map at the end", units))
    note = (
        ""
        if snaps
        else '<p class="note">No snapshots were recorded: set <code>snapshot_steps</code> when starting '
        "the job (and the job stores them as maps with role <code>snapshot-&lt;step&gt;</code>).</p>"
    )
    return f'{note}<div class="thumbs">{"".join(figs)}</div>'


def footslam_summary(result: dict) -> str:
    """Steps, best particle, resamplings; the learnt odometry errors (self-calibration) and the
    warnings (a map fork, app/engine/forks.py)."""
    out = (
        '<p class="summary">'
        f"{int(result.get('steps_done', 0)):,} of {int(result.get('n_steps', 0)):,} steps; "
        f"best particle {result.get('best_particle')}; {int(result.get('resamples', 0))} resampling(s).</p>"
    )
    cal = result.get("calibration")
    if cal:
        out += (
            '<p class="calibration">learnt odometry errors: heading noise '
            f"{math.degrees(cal['heading_rw_sigma_rad']):.3f} deg/step, drift "
            f"{math.degrees(cal['heading_drift_rad_per_step']):+.4f} deg/step, stride scale "
            + (
                SCALE_NOT_OBSERVED
                if cal.get("scale_error_frac") is None
                else f"{100 * cal['scale_error_frac']:+.2f} %"
            )
            + "</p>"
        )
    for text in result.get("warnings") or []:
        out += f'<p class="warning" role="alert">warning: {esc(text)}</p>'
    return out


def _profile_axis(profile: dict) -> tuple[str, np.ndarray, str]:
    axis = profile.get("axis", "")
    if axis == "rotation_rad" or (not axis and len(set(profile["rotation_rad"])) > 1):
        return "rotation", np.degrees(np.asarray(profile["rotation_rad"], np.float64)), "rotation (deg)"
    if axis == "ty_m":
        return "y", np.asarray(profile["ty_m"], np.float64), "shift along y (m)"
    return "x", np.asarray(profile["tx_m"], np.float64), "shift along x (m)"


def alignment_plots(al: dict, ident: str = "align") -> str:
    """Figures 12-14: the score against x shift, y shift and rotation through the optimum."""
    metric = al.get("metric", "relative_map_entropy")
    units = al.get("units", "bits")
    name = (
        "relative map entropy (eq. 35/37)"
        if metric == "relative_map_entropy"
        else "relative step entropy rate (eq. 40)"
    )
    best = {
        "x": al.get("tx_m", 0.0),
        "y": al.get("ty_m", 0.0),
        "rotation": math.degrees(al.get("rotation_rad", 0.0)),
    }
    figure = {"x": "Fig. 12", "y": "Fig. 13", "rotation": "Fig. 14"}
    out = []
    for key in ("profile_x", "profile_y", "profile_rotation"):
        prof = al.get(key)
        if not prof:
            continue
        which, xs, xlabel = _profile_axis({"axis": _AXES[key], **prof})
        out.append(
            line_plot(
                [Series(name, xs, np.asarray(prof["score"], np.float64), "#1f78b4")],
                title=f"{name} against {xlabel.split(' (')[0]} ({figure[which]})",
                x_label=xlabel,
                y_label=f"{metric.replace('_', ' ')} ({units})",
                vlines=[VLine(float(best[which]), f"optimum {best[which]:.3f}")],
                plot_id=f"{ident}-{which}",
            )
        )
    return f'<div class="plots">{"".join(out)}</div>'


_AXES = {"profile_x": "tx_m", "profile_y": "ty_m", "profile_rotation": "rotation_rad"}
#: colours of the alignment overlay: reference map Q, then map P after alignment
OVERLAY_Q = "#1f78b4"
OVERLAY_P = "#e66101"
#: the overlay's map area fits this many pixels
OVERLAY_PX = (860, 680)


def _fill_swatch(*colours_: str) -> str:
    layers = "".join(f'<span style="background:{c};opacity:{OVERLAY_OPACITY}"></span>' for c in colours_)
    return f'<span class="swatch-fill">{layers}</span>'


def alignment_overlay(reference, reference_qr: np.ndarray, aligned, aligned_qr: np.ndarray) -> str:
    """Map P after alignment (the job's ``aligned`` map) over the reference map Q, each in its colour,
    where both have a hexagon both colours show; metre axes and a scale bar; a legend."""
    radius = float(reference.hex_radius_m)
    centres = centres_of(np.vstack([reference_qr, aligned_qr]).reshape(-1, 2), radius)
    view = view_box_of(centres, radius)
    ppm = min(40.0, OVERLAY_PX[0] / view[2], OVERLAY_PX[1] / view[3])
    maps = [
        OverlayMap(reference_qr, OVERLAY_Q, f"reference map Q (map {reference.id})", "reference"),
        OverlayMap(aligned_qr, OVERLAY_P, f"map P after alignment (map {aligned.id})", "aligned"),
    ]
    svg = overlay_svg(maps, radius, make_frame(view, ppm, axes=True), "map P aligned onto reference map Q")
    both = len({*map(tuple, reference_qr.tolist())} & {*map(tuple, aligned_qr.tolist())})

    def named(row) -> str:
        return link(f"/maps/{row.id}", f"map {row.id}") + (f" ({name(row.name)})" if row.name else "")

    keys = (
        f"<li>{_fill_swatch(OVERLAY_Q)}reference map Q: {named(reference)}, "
        f"{len(reference_qr):,} hexagons</li>"
        f"<li>{_fill_swatch(OVERLAY_P)}map P moved by the best transform: {named(aligned)}, "
        f"{len(aligned_qr):,} hexagons</li>"
        f"<li>{_fill_swatch(OVERLAY_Q, OVERLAY_P)}in both: {both:,} hexagons</li>"
    )
    return (
        f'<figure class="overlay" id="align-overlay">{svg}<figcaption>'
        f'<ul class="overlay-keys">{keys}</ul></figcaption></figure>'
    )


def alignment_summary(al: dict) -> str:
    metric = al.get("metric", "relative_map_entropy")
    score = al.get(metric)
    units = al.get("units", "bits")
    return (
        '<p class="summary">Best transform: rotate by '
        f"{math.degrees(al.get('rotation_rad', 0.0)):.1f} deg about "
        f"({', '.join(f'{v:g}' for v in al.get('pivot_m', (0, 0)))}) m, then shift by "
        f"({al.get('tx_m', 0.0):.3f}, {al.get('ty_m', 0.0):.3f}) m; {esc(metric.replace('_', ' '))} "
        f"{entropy_value(score, units) if score is not None else 'n/a'}.</p>"
    )


def rounds_section(rounds: list[dict], units: str, series_units: str = "bits") -> str:
    """The per-round figures of Turbo FeetSLAM: merged map entropy (eq. 26), step entropy rate
    (eq. 32) and the relative map entropy (eq. 35/37) of each round's merged map to the previous one."""
    r = np.asarray([x["round"] for x in rounds], np.float64)
    su = series_units
    h = _scale([x["map_entropy"] for x in rounds], units, su)
    rate = _scale([x["step_entropy_rate"] for x in rounds], units, su)
    previous = [x.get("relative_map_entropy", x.get("relative_map_entropy_to_previous")) for x in rounds]
    rel = _scale([np.nan if v is None else v for v in previous], units, su)
    rows = [
        (
            str(x["round"]),
            entropy_value(float(hh), units),
            entropy_value(float(rr), units),
            "" if np.isnan(dd) else entropy_value(float(dd), units),
            link(f"/maps/{int(x['map_id'])}?units={units}", f"map {int(x['map_id'])}")
            if x.get("map_id")
            else "",
        )
        for x, hh, rr, dd in zip(rounds, h, rate, rel, strict=True)
    ]
    plots = [
        index_plot(
            r,
            h,
            "map entropy",
            "#1f78b4",
            title="Merged map entropy per round (eq. 26)",
            x_label="round",
            y_label=f"map entropy ({units})",
            plot_id="plot-round-map-entropy",
        ),
        index_plot(
            r,
            rate,
            "step entropy rate",
            "#33a02c",
            title="Merged map step entropy rate per round (eq. 32)",
            x_label="round",
            y_label=f"step entropy rate ({units})",
            plot_id="plot-round-step-entropy-rate",
        ),
    ]
    if np.isfinite(rel).any():
        plots.append(
            index_plot(
                r,
                rel,
                "relative map entropy",
                "#e31a1c",
                title="Change between rounds: d(merged_r || merged_r-1) (eq. 35/37)",
                x_label="round",
                y_label=f"relative map entropy ({units})",
                plot_id="plot-round-relative",
            )
        )
    heads = ["round", "map entropy", "step entropy rate", "relative map entropy to previous", "merged map"]
    tab = table(heads, rows, "rounds")
    # results stored before the working-frame figures were named apart had the working frame's only
    note = (
        '<p class="note">Map entropy and step entropy rate: of the round\'s merged map as stored (linked), '
        "in the common frame, the walks' maps re-gridded there; the relative map entropy compares the "
        "round's merge with the previous one's in the working frame (the first map's), where the rounds "
        "merge without re-gridding.</p>"
        if all("working_map_entropy_bits" in x for x in rounds)
        else ""
    )
    return f'{tab}{note}<div class="plots">{"".join(plots)}</div>'


def result_round_note(result_round: int, reason: str) -> str:
    """Which Turbo round is the result (the lowest merged map entropy, eq. 26) and why."""
    return (
        f'<p class="note" id="result-round" data-round="{int(result_round)}"><b>Result:</b> {esc(reason)}</p>'
    )


def walk_transforms(
    walk_ids: list[str],
    transforms: dict,
    walk_maps: dict,
    reference: str | None,
    figures: dict | None = None,
    units: str = "bits",
) -> str:
    """Each walk's colour, its transform into the common frame, its map there and its figures
    (``figures``: the result's ``walks`` by walk id): its own round-0 map's entropy (eq. 26), the last
    round's log marginal likelihood and whether it was merged (results stored before them: blank)."""
    figures = figures or {}
    rows = []
    for i, wid in enumerate(walk_ids):
        t = transforms.get(wid, {})
        map_id = walk_maps.get(wid)
        f = figures.get(wid, {})
        own = f.get("round0_map_entropy_bits")
        evidence = f.get("last_round_log_evidence_nats")
        merged = (
            "" if "merged" not in f else "yes" if f["merged"] else f"no: {f.get('not_merged_reason') or ''}"
        )
        rows.append(
            (
                f'<span class="swatch-line" style="background:{colours.path_colour(i)}"></span>'
                f"walk {esc(wid)}" + (" (common frame)" if wid == reference else ""),
                f"{math.degrees(float(t.get('rotation_rad', 0.0))):.1f}",
                f"{float(t.get('tx_m', 0.0)):.3f}",
                f"{float(t.get('ty_m', 0.0)):.3f}",
                link(f"/maps/{map_id}", f"map {map_id}") if map_id else "",
                "" if own is None else entropy_value(float(_scale([own], units, "bits")[0]), units),
                "" if evidence is None else f"{float(evidence):.3f}",
                esc(merged),
            )
        )
    heads = [
        "walk",
        "rotation (deg)",
        "shift x (m)",
        "shift y (m)",
        "its map in the common frame",
        "its own map entropy (round 0)",
        "log evidence, last round (nats)",
        "merged",
    ]
    return table(heads, rows, "transforms")


def turbo_not_done(job, rounds_done: int) -> str:
    """The note over a Turbo FeetSLAM job that has not succeeded: what of it there is to see."""
    if job.status in ACTIVE:
        if not rounds_done:
            return job_not_done(job)
        return (
            f'<p class="waiting">{rounds_done} round(s) finished so far, shown below; the result appears '
            "here when the job has finished.</p>"
        )
    if not rounds_done:
        return job_not_done(job)
    last = rounds_done - 1
    why = "was cancelled" if job.status == JobStatus.CANCELLED else "failed"
    error = (
        f'<div class="error-box"><pre>{esc(job.error or job.last_error)}</pre></div>'
        if job.status == JobStatus.FAILED
        else ""
    )
    return (
        f'<p class="{esc(job.status)}">The job {why} after round {last}; the rounds it finished are '
        f"below.</p>{error}"
    )


def child_jobs_section(children) -> str:
    """A Turbo FeetSLAM job's child jobs (its FootSLAM runs), each linked, round by round."""
    rows = []
    for c in children:
        inputs = c.inputs or {}
        run = (
            f"candidate {int(inputs['candidate'])}, " if inputs.get("candidate") else ""
        ) + f"repeat {int(inputs.get('repeat', 0))}"
        rows.append(
            (
                esc(inputs.get("round", "")),
                link(f"/sites/{c.site_id}#walk-{inputs['walk_id']}", f"walk {inputs['walk_id']}")
                if "walk_id" in inputs and c.site_id
                else esc(inputs.get("walk_id", "")),
                esc(run),
                link(f"/jobs/{c.id}", f"job {c.id}"),
                f'<span class="status status-{esc(c.status)}">{esc(c.status)}</span>',
            )
        )
    done = sum(c.status == JobStatus.SUCCEEDED for c in children)
    return f"<h3>Child jobs ({done} of {len(children)} succeeded)</h3>" + table(
        ["round", "walk", "run", "job", "status"], rows, "child-jobs"
    )


def maps_made(maps, units: str) -> str:
    return "<h3>Maps made by this job</h3>" + maps_table(maps, units)


def generic_result(job) -> str:
    return f"<h3>Result</h3>{pretty_json(job.result)}"
