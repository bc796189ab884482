"""HTML of the site map page: the current version's summary, the version history (map entropy eq. 26,
step entropy rate eq. 32 and relative map entropy eq. 35/37 per version), the contributions with their
status, and the rebuild and join buttons.

Builders take the service functions' dicts (app/services/site_map.py) and return HTML strings.
"""

from __future__ import annotations

import math

import numpy as np

from app.web.html import entropy_value, esc, link, table, when
from app.web.plots import index_plot

NATS_PER_BIT = math.log(2.0)


def _in_units(value_bits: float | None, units: str) -> float | None:
    if value_bits is None:
        return None
    return value_bits * NATS_PER_BIT if units == "nats" else value_bits


def _series(versions: list[dict], key: str, units: str) -> np.ndarray:
    return np.asarray(
        [np.nan if (v := _in_units(x[key], units)) is None else v for x in versions], np.float64
    )


def summary(site_map: dict | None, units: str, joining: str) -> str:
    """The current version in a sentence and its figures; a site without a map says how to start it."""
    mode = (
        "every accepted walk or map joins automatically"
        if joining == "automatic"
        else "contributions are held until someone joins them (manual joining)"
    )
    if site_map is None:
        return (
            '<p class="lead" id="site-map-summary" data-version="0">No map yet: the first walk or map '
            f"uploaded to this site starts it ({mode}).</p>"
        )
    v, map_id = site_map["version"], site_map["map_id"]
    full = link(f"/maps/{map_id}?units={units}", f"map {map_id}")
    return (
        f'<p class="lead" id="site-map-summary" data-version="{v}" data-map-id="{map_id}">'
        f"Version {v}: {len(site_map['contributions'])} contributions merged, "
        f"{site_map['hexes']:,} hexagons, map entropy "
        f"{entropy_value(_in_units(site_map['map_entropy_bits'], units), units, 'site-map-entropy')}, "
        "step entropy rate "
        f"{entropy_value(_in_units(site_map['step_entropy_rate_bits'], units), units, 'site-map-rate')}; "
        f"{mode}. The map alone: {full}.</p>"
    )


def history(versions: list[dict], units: str) -> str:
    """The version history: a table and the figures plotted against the version number."""
    if not versions:
        return ""
    x = np.asarray([v["version"] for v in versions], np.float64)
    h = _series(versions, "map_entropy_bits", units)
    rate = _series(versions, "step_entropy_rate_bits", units)
    rel = _series(versions, "relative_map_entropy_bits", units)
    plots = [
        index_plot(
            x,
            h,
            "map entropy",
            "#1f78b4",
            title="Site map entropy per version (eq. 26)",
            x_label="version",
            y_label=f"map entropy ({units})",
            plot_id="plot-version-map-entropy",
        ),
        index_plot(
            x,
            rate,
            "step entropy rate",
            "#33a02c",
            title="Site map step entropy rate per version (eq. 32)",
            x_label="version",
            y_label=f"step entropy rate ({units})",
            plot_id="plot-version-step-entropy-rate",
        ),
    ]
    if np.isfinite(rel).any():
        plots.append(
            index_plot(
                x,
                rel,
                "relative map entropy",
                "#e31a1c",
                title="Change from the previous version: d(v || v-1) (eq. 35/37)",
                x_label="version",
                y_label=f"relative map entropy ({units})",
                plot_id="plot-version-relative",
            )
        )
    rows = [
        (
            str(v["version"]),
            esc(v["change"]),
            link(f"/maps/{v['map_id']}?units={units}", f"map {v['map_id']}"),
            entropy_value(_in_units(v["map_entropy_bits"], units), units),
            entropy_value(_in_units(v["step_entropy_rate_bits"], units), units),
            ""
            if v["relative_map_entropy_bits"] is None
            else entropy_value(_in_units(v["relative_map_entropy_bits"], units), units),
            esc(", ".join(str(c) for c in v["added"])),
            esc(", ".join(str(c["contribution_id"]) for c in v["not_merged"])),
            link(f"/jobs/{v['job_id']}", f"job {v['job_id']}") if v["job_id"] else "",
            when(v["created_at"]),
        )
        for v in reversed(versions)
    ]
    heads = [
        "version",
        "change",
        "map",
        "map entropy",
        "step entropy rate",
        "relative map entropy to previous",
        "contributions added",
        "not merged",
        "job",
        "created",
    ]
    return f'<div class="plots">{"".join(plots)}</div>{table(heads, rows, "site-map-versions")}'


def _transform(t: dict | None) -> str:
    if t is None:
        return ""
    return f"{math.degrees(t['rotation_rad']):.2f}°, ({t['tx_m']:.2f}, {t['ty_m']:.2f}) m"


def contributions(items: list[dict]) -> str:
    """Every contribution offered to the site map, newest first, with its status and reason."""
    rows = []
    for c in reversed(items):
        source = (
            link(f"/maps/{c['map_id']}", f"map {c['map_id']}")
            if c["kind"] == "map"
            else f"walk {c['walk_id']}"
        )
        if c["source_job_id"]:
            source += " via " + link(f"/jobs/{c['source_job_id']}", f"job {c['source_job_id']}")
        rows.append(
            (
                f'<span id="contribution-{c["id"]}">{c["id"]}</span>',
                esc(c["kind"]),
                source,
                f'<span class="status status-{esc(c["status"])}">{esc(c["status"])}</span>',
                esc(c["reason"] or ""),
                "" if c["version"] is None else str(c["version"]),
                esc(_transform(c["transform"])),
                "" if c["shared_hexes"] is None else f"{c['shared_hexes']:,}",
                "" if c["alignment_bits_per_hex"] is None else f"{c['alignment_bits_per_hex']:.2f}",
                link(f"/jobs/{c['join_job_id']}", f"job {c['join_job_id']}") if c["join_job_id"] else "",
            )
        )
    heads = [
        "contribution",
        "kind",
        "source",
        "status",
        "reason",
        "version",
        "transform into the site frame",
        "shared hexagons",
        "alignment score, bits per shared hexagon",
        "join job",
    ]
    return table(heads, rows, "site-map-contributions")


def actions(site_id: int, has_map: bool, held: int) -> str:
    """Rebuild (a new version merged afresh from every contribution) and join the ``held`` contributions
    (held by manual joining, or whose join job failed)."""
    parts = []
    if held:
        parts.append(
            f'<button type="button" data-action="join-site-map" data-site-id="{site_id}">join the '
            f"{held} held or failed contributions</button>"
        )
    if has_map:
        parts.append(
            f'<button type="button" data-action="rebuild-site-map" data-site-id="{site_id}">rebuild the '
            "map from every contribution</button>"
            '<span class="note"> (a new version merged afresh, ordered by map entropy, so that the order '
            "the contributions came in no longer matters)</span>"
        )
    return f'<p class="site-map-actions">{"".join(parts)}</p>' if parts else ""


def suggestions_table(areas: list[dict]) -> str:
    """The ranked areas where more walks would lower the map entropy most (eq. 26), as outlined on the
    map: magenta frontier, cyan thinly walked."""
    rows = [
        (
            str(a["rank"]),
            esc(a["kind"]),
            f"({a['x_m']:.1f}, {a['y_m']:.1f})",
            str(len(a["hexes"])),
            entropy_value(a["expected_gain_bits"], "bits", f"suggestion-gain-{a['rank']}"),
        )
        for a in areas
    ]
    heads = ["rank", "kind", "centre in the site frame (m)", "hexagons", "expected drop of map entropy"]
    return (
        table(heads, rows, "site-map-suggestions")
        + '<p class="note">Outlined on the map: magenta, frontier hexagons (walked, next to unmapped '
        "ones that the map expects a walker to step into); cyan, thinly walked hexagons. The expected "
        "drop is of the map entropy (eq. 26) if each hexagon of the area saw more crossings drawn from "
        "its posterior predictive (Dirichlet-multinomial, eq. 18), computed exactly.</p>"
    )
