"""Small HTML building blocks for the server-rendered pages (no template engine needed).

Every piece of user text goes through :func:`esc`; functions return HTML strings.
"""

from __future__ import annotations

import datetime as dt
import html
import json
from collections.abc import Iterable, Sequence

from app.web.svg_map import fmt_entropy

STATIC_VERSION = "1"


def esc(value) -> str:
    return html.escape("" if value is None else str(value), quote=True)


def when(value: dt.datetime | None) -> str:
    return "" if value is None else esc(value.strftime("%Y-%m-%d %H:%M:%S"))


def link(href: str, text) -> str:
    return f'<a href="{esc(href)}">{esc(text)}</a>'


def name(value, cls: str = "name") -> str:
    """A user-given name (site, walk, map): cut with an ellipsis at the width its place allows (CSS
    ``.name``), the full name in the ``title`` shown on hover."""
    text = esc(value)
    return f'<span class="{cls}" title="{text}">{text}</span>' if text else ""


def name_link(href: str, value) -> str:
    """A link whose text is a user-given name, cut like :func:`name`."""
    text = esc(value)
    return f'<a href="{esc(href)}" class="name" title="{text}">{text}</a>'


#: longest name shown whole in a ``<select>``'s option (CSS cannot cut those)
OPTION_CHARS = 48


def option(value, text: str, label, selected: bool = False) -> str:
    """An ``<option>`` showing ``text`` and a user-given name; a name over :data:`OPTION_CHARS` is cut
    with an ellipsis, the full name then in ``title``."""
    full = "" if label is None else str(label)
    title = ""
    if len(full) > OPTION_CHARS:
        title = f' title="{esc(full)}"'
        full = full[: OPTION_CHARS - 1] + "\u2026"
    sel = " selected" if selected else ""
    return f'<option value="{esc(value)}"{title}{sel}>{esc(text)}{esc(full)}</option>'


def table(headers: Sequence[str], rows: Iterable[Sequence[str]], cls: str = "") -> str:
    """A table of already-escaped cells (headers are plain text)."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    if not body:
        body = f'<tr><td colspan="{len(headers)}" class="empty">none yet</td></tr>'
    return f'<table class="{esc(cls)}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def entropy_value(value: float | None, units: str, ident: str = "") -> str:
    """An entropy for display: 4 decimals and the unit; the exact value in ``data-value``."""
    if value is None:
        return '<span class="undefined">undefined</span>'
    id_attr = f' id="{esc(ident)}"' if ident else ""
    return (
        f'<span class="entropy"{id_attr} data-value="{float(value)!r}" data-units="{esc(units)}">'
        f"{fmt_entropy(value)} {esc(units)}</span>"
    )


def progress_bar(fraction: float, status: str) -> str:
    pct = max(0.0, min(1.0, float(fraction))) * 100
    return (
        f'<div class="progress status-{esc(status)}" role="progressbar" aria-valuemin="0" '
        f'aria-valuemax="100" aria-valuenow="{pct:.0f}" data-progress="{float(fraction)!r}">'
        f'<div class="bar" style="width:{pct:.1f}%"></div></div>'
        f'<span class="pct">{pct:.0f}%</span>'
    )


def pretty_json(data) -> str:
    return f'<pre class="json">{esc(json.dumps(data, indent=2, sort_keys=True))}</pre>'


def page(title: str, body: str, crumbs: Sequence[tuple[str, str]] = (), logout: bool = True) -> str:
    """A whole page: header with breadcrumbs (and a "log out" button unless ``logout`` is False: the
    login page), the body, the shared style sheet and script."""
    out = '<button type="button" class="logout" data-action="logout">log out</button>' if logout else ""
    trail = " / ".join([link("/", "feetslam")] + [name_link(href, text) for href, text in crumbs])
    return (
        "<!doctype html>"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)} - feetslam</title>"
        f'<link rel="stylesheet" href="/static/web.css?v={STATIC_VERSION}">'
        f'<link rel="icon" href="/static/favicon.svg?v={STATIC_VERSION}" type="image/svg+xml">'
        f'<script src="/static/web.js?v={STATIC_VERSION}" defer></script>'
        "</head><body>"
        f'<header><nav class="crumbs">{trail}</nav>'
        f'<span class="links"><a href="/docs">API docs</a>{out}</span></header>'
        f'<main><h1>{esc(title)}</h1><div id="flash" role="alert" hidden></div>{body}</main>'
        "</body></html>"
    )
