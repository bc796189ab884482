"""Maps: upload, metadata, the map file and the entropy figures of section 4 of the paper, delete.

Maps are immutable, so their map entropy (eq. 26) and step entropy rate (eq. 32) are computed once at
insert (both units) and parsed maps are kept in a small per-process LRU cache (:class:`MapCache`),
each with its site, so that a cached map is shown only to callers who may see its site. A deleted
map's entries are dropped from the caches of the process that deleted it (:meth:`MapCache.forget_maps`).
"""

from __future__ import annotations

import json
import math
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.stats
from sqlalchemy import select
from sqlalchemy.orm import Session, defer

from app.db.models import ACTIVE_STATUSES, Job, Map, SiteMapVersion
from app.engine import entropy, level_map, transition_map
from app.engine.level_map import LevelMap
from app.engine.transition_map import MapFormatError, MapMismatchError, TransitionMap
from app.services import cpu, scope, site_map
from app.services.common import get_or_404, paginate
from app.services.errors import ConflictError, ForbiddenError, InvalidInputError, NotFoundError
from app.services.sites import get_site
from app.services.usage import active_jobs_reading_maps

UNITS = entropy.UNITS


class MapCache:
    """Thread-safe LRU of parsed maps and computed figures, keyed by map id (maps never change)."""

    def __init__(self, size: int = 256):
        self.size = size
        self._items: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key):
        with self._lock:
            value = self._items.get(key)
            if value is not None:
                self._items.move_to_end(key)
            return value

    def put(self, key, value) -> None:
        if self.size <= 0:
            return
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def forget_maps(self, map_ids) -> None:
        """Drop every entry about these maps: keys are ``(what, map_id, ...)`` or, for a pair of maps,
        ``(what, map_id, other_id, ...)``."""
        ids = {int(i) for i in map_ids}
        with self._lock:
            stale = [k for k in self._items if any(type(v) is int and v in ids for v in k[1:3])]
            for k in stale:
                del self._items[k]


def _finite(values: dict, what: str, field: str | None = "file") -> dict:
    """``values`` unchanged if every number is finite, else a 422 (alpha or counts beyond float range)."""
    bad = [k for k, v in values.items() if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        raise InvalidInputError(
            f"{what}: {', '.join(bad)} is not a finite number; alpha or the counts are too large or too "
            "small for double precision",
            field=field,
        )
    return values


def _raw_figures(tmap: TransitionMap) -> dict | None:
    if tmap.n_hexes == 0:
        return None
    with np.errstate(all="ignore"):  # overflow shows as inf/nan, refused by _finite
        return {
            units: {
                "map_entropy": float(entropy.map_entropy(tmap, units)),
                "step_entropy_rate": float(entropy.step_entropy_rate(tmap, units)),
            }
            for units in UNITS
        }


def _checked(figures: dict | None) -> dict | None:
    if figures is None:
        return None
    for units in UNITS:
        _finite(figures[units], "the map's entropy")
    for lv in figures.get("levels", []):
        for units in UNITS:
            _finite(lv[units], f"level {lv['level']}'s entropy")
    return figures


def compute_figures(tmap: TransitionMap) -> dict | None:
    """Map entropy (eq. 26) and step entropy rate (eq. 32) in bits and nats; None for an empty map."""
    return _checked(_raw_figures(tmap))


def level_figures(lmap: LevelMap) -> dict:
    """The figures of a multi-level map: the building's (eqs. 26, 32 over every prism's eight faces,
    app/engine/level_map.py) in bits and nats, and under ``levels`` each level's, with its height and
    number of cells."""
    out: dict = {}
    with np.errstate(all="ignore"):
        for units in UNITS:
            out[units] = {
                "map_entropy": float(lmap.map_entropy(None, units)),
                "step_entropy_rate": float(lmap.step_entropy_rate(None, units)),
            }
        out["levels"] = [
            {
                "level": L,
                "height_m": lmap.heights_m.get(L),
                "cells": int(len(lmap.prisms(L)[0])),
                **{
                    units: {
                        "map_entropy": float(lmap.map_entropy(L, units)),
                        "step_entropy_rate": float(lmap.step_entropy_rate(L, units)),
                    }
                    for units in UNITS
                },
            }
            for L in sorted(lmap.levels)
        ]
    return out


@dataclass(frozen=True)
class Parsed:
    """An uploaded or made map ready to store: the 2-D map the 2-D operations read (a multi-level map
    folded onto one plane), its file text, figures and cell count (prisms of a multi-level map)."""

    tmap: TransitionMap
    text: str
    figures: dict | None
    cells: int


def measured(lmap: LevelMap) -> Parsed:
    """A map as stored: a 2-D map as a version-1 file with its six-face figures, exactly as before;
    a multi-level one as a version-2 file with the building's and each level's figures."""
    if lmap.is_2d:
        tmap = lmap.folded()
        return Parsed(tmap, transition_map.dumps(tmap), _raw_figures(tmap), tmap.n_hexes)
    return Parsed(lmap.folded(), level_map.dumps(lmap), level_figures(lmap), lmap.n_prisms())


def _parse_measured(data: bytes | str, max_hexes: int | None) -> Parsed:
    """Parse, re-serialise and measure a map file (version 1 or 2): the CPU-heavy part of an upload
    (run in cpu's pool)."""
    return measured(level_map.loads(data, max_hexes))


def read_stored(text: str) -> TransitionMap:
    """The 2-D map of a stored file: version 1 as it is, version 2 folded onto one plane."""
    return level_map.loads(text).folded()


def stored_levels(row: Map) -> LevelMap | None:
    """The levels of a stored multi-level map (None for a 2-D map)."""
    if not (row.figures or {}).get("levels"):
        return None
    return level_map.loads(row.map_file)


def parse_map(data: bytes | str, max_hexes: int | None = None) -> TransitionMap:
    """Parse a feetslam-hexmap document; a format problem becomes a 422 naming the hexagon."""
    try:
        return cpu.run(transition_map.loads, data, max_hexes)
    except MapFormatError as exc:
        raise InvalidInputError(f"invalid map file: {exc}", field="file") from None


def add_map(
    session: Session,
    tmap: TransitionMap,
    *,
    site_id: int | None = None,
    name: str = "",
    origin: str = "uploaded",
    job_id: int | None = None,
    role: str = "",
    map_file: str | None = None,
    figures: dict | None = None,
    cells: int | None = None,
) -> Map:
    """Stage a map row (file text and figures, computed unless given) in ``session`` and flush it to
    get its id; no commit. ``cells``: the prisms of a multi-level map (default: ``tmap``'s hexagons)."""
    row = Map(
        site_id=site_id,
        name=name,
        origin=origin,
        job_id=job_id,
        role=role,
        n_hexes=tmap.n_hexes if cells is None else cells,
        hex_radius_m=tmap.hex_radius_m,
        alpha=tmap.alpha,
        map_file=map_file if map_file is not None else transition_map.dumps(tmap),
        figures=_checked(figures) if map_file is not None else compute_figures(tmap),
    )
    session.add(row)
    session.flush()
    return row


def upload_map(
    session: Session, data: bytes | str, site_id: int | None, name: str = "", max_hexes: int | None = None
) -> Map:
    """Validate and store an uploaded map file (at most ``max_hexes`` hexagons), then commit; a site
    key's map goes to its site, and only a global key stores a map of no site. Parsing and measuring
    run in :mod:`cpu`'s pool. A site's map is a contribution to the site map, committed with it."""
    site_id = site_id if site_id is not None else scope.own_site()
    if site_id is not None:
        get_site(session, site_id, field="site_id")
    elif not scope.is_global():
        raise ForbiddenError("only a global key can store a map of no site; give a site_id")
    try:
        got = cpu.run(_parse_measured, data, max_hexes)
    except MapFormatError as exc:
        raise InvalidInputError(f"invalid map file: {exc}", field="file") from None
    row = add_map(
        session,
        got.tmap,
        site_id=site_id,
        name=name,
        origin="uploaded",
        map_file=got.text,
        figures=got.figures,
        cells=got.cells,
    )
    if site_id is not None:  # an accepted contribution to its site's map (app/services/site_map.py)
        site_map.contribute(session, site_id, "map", row.id)
    session.commit()
    return row


def get_map(session: Session, map_id: int, field: str | None = None) -> Map:
    return get_or_404(session, Map, map_id, "map", field)


def delete_map(session: Session, map_id: int) -> None:
    """Delete a map unless a queued, running or waiting job reads it, or made it and has not finished
    (a Turbo FeetSLAM job's round map: its result names it) (409); commits. Finished jobs that read or
    made it keep their inputs and result as they were, naming its id (which then answers 404)."""
    row = get_map(session, map_id)
    version = session.scalar(select(SiteMapVersion).where(SiteMapVersion.map_id == map_id).limit(1))
    if version is not None:
        raise ConflictError(
            f"map {map_id} is version {version.version} of site {version.site_id}'s map; a site map's "
            "versions stay (delete the site to remove them)"
        )
    maker = session.get(Job, row.job_id) if row.job_id is not None else None
    if maker is not None and maker.status in ACTIVE_STATUSES:
        raise ConflictError(
            f"map {map_id} was made by job {maker.id}, which is {maker.status}; "
            "cancel the job or wait for it to finish"
        )
    users = active_jobs_reading_maps(session, [map_id])
    if users:
        raise ConflictError(
            f"map {map_id} is read by queued or running job(s) {users}; "
            "cancel them or wait for them to finish"
        )
    session.delete(row)
    session.commit()


def list_maps(
    session: Session, limit: int, offset: int, site_id: int | None = None, job_id: int | None = None
) -> tuple[list[Map], int]:
    # the map file (up to the upload limit) is not listed: not loaded
    stmt = scope.restrict(select(Map).options(defer(Map.map_file)).order_by(Map.id), Map.site_id)
    if site_id is not None:
        stmt = stmt.where(Map.site_id == site_id)
    if job_id is not None:
        stmt = stmt.where(Map.job_id == job_id)
    return paginate(session, stmt, limit, offset)


def load_map(session: Session, map_id: int, cache: MapCache | None = None, field: str | None = None):
    """The parsed TransitionMap of a stored map (cached with its site, checked on every hit)."""
    key = ("map", map_id)
    hit = cache.get(key) if cache is not None else None
    if hit is None:
        row = get_map(session, map_id, field)
        hit = (row.site_id, cpu.run(read_stored, row.map_file))
        if cache is not None:
            cache.put(key, hit)
    site_id, tmap = hit
    if not scope.site_visible(site_id):
        raise NotFoundError("map", map_id, field=field)
    return tmap


def map_entropy_figures(session: Session, map_id: int, units: str) -> dict:
    """``{"hexes", "map_entropy", "step_entropy_rate", "units"}`` of one map, from the stored figures."""
    row = get_map(session, map_id)
    if row.figures is None:
        raise InvalidInputError(f"map {map_id} has no hexagons; its entropy is undefined (eq. 26)")
    fig = row.figures[units]
    out = {
        "map_id": map_id,
        "hexes": row.n_hexes,
        "map_entropy": fig["map_entropy"],
        "step_entropy_rate": fig["step_entropy_rate"],
        "units": units,
    }
    if row.figures.get("levels"):
        out["levels"] = [
            {
                "level": lv["level"],
                "height_m": lv["height_m"],
                "cells": lv["cells"],
                "map_entropy": lv[units]["map_entropy"],
                "step_entropy_rate": lv[units]["step_entropy_rate"],
            }
            for lv in row.figures["levels"]
        ]
    return out


def hex_entropies(
    session: Session,
    map_id: int,
    units: str,
    cache: MapCache | None = None,
    limit: int | None = None,
    offset: int = 0,
) -> bytes:
    """One page of ``limit`` hexagons from ``offset``, in (q, r) order, as encoded JSON: each one's map
    entropy (eq. 28) and step entropy (eq. 31 with the sum, erratum 4). Only the page is computed, and
    it is computed and encoded in the CPU pool (a 50,000-hexagon page held the API's GIL for 0.3 s)."""
    tmap = load_map(session, map_id, cache)
    stop = tmap.n_hexes if limit is None else min(tmap.n_hexes, offset + limit)
    head = {"map_id": map_id, "units": units, "total": tmap.n_hexes, "limit": limit, "offset": offset}
    page = (tmap.qr[offset:stop], tmap.counts[offset:stop], tmap.hex_radius_m, tmap.alpha)
    return cpu.run(_hex_page_json, head, *page)


def _hex_page_json(head: dict, qr: np.ndarray, counts: np.ndarray, radius_m: float, alpha: float) -> bytes:
    page = TransitionMap(qr, counts, radius_m, alpha)
    units = head["units"]
    h_map = entropy.hex_entropies(page, units) if page.n_hexes else np.zeros(0)
    h_step = scipy.stats.entropy(page.u(), axis=1, base=2.0 if units == "bits" else None)
    hexes = [
        {"q": q, "r": r, "map_entropy": hm, "step_entropy": hs}
        for (q, r), hm, hs in zip(
            page.qr.tolist(), h_map.tolist(), np.atleast_1d(h_step).tolist(), strict=True
        )
    ]
    return json.dumps({**head, "hexes": hexes}, separators=(",", ":"), allow_nan=False).encode()


def common_entropies(
    session: Session, map_ids: Sequence[int], units: str, cache: MapCache | None = None
) -> dict:
    """Each map's entropies over the union of all the maps' hexagons, each padded (paper 5.1.2)."""
    maps = [load_map(session, mid, cache, field="map_ids") for mid in map_ids]
    try:
        padded = transition_map.common_hexes(maps)
    except MapMismatchError as exc:
        raise InvalidInputError(str(exc), field="map_ids") from None
    n = padded[0].n_hexes if padded else 0
    if n == 0:
        raise InvalidInputError("these maps have no hexagons; their entropy is undefined", field="map_ids")
    return {
        "units": units,
        "hexes": n,
        "maps": [
            _finite(
                {
                    "map_id": mid,
                    "map_entropy": float(entropy.map_entropy(m, units)),
                    "step_entropy_rate": float(entropy.step_entropy_rate(m, units)),
                },
                f"map {mid} over the common hexagons",
                "map_ids",
            )
            for mid, m in zip(map_ids, padded, strict=True)
        ],
    }


def compare_maps(
    session: Session, map_id: int, other_id: int, units: str, cache: MapCache | None = None
) -> dict:
    """Relative map entropy (eqs. 35, 37 corrected) and relative step entropy rate (eq. 40) of p || q."""
    p = load_map(session, map_id, cache)
    q = load_map(session, other_id, cache)
    try:
        keys, _, _ = entropy.union_params(p, q)
        rel_map = entropy.relative_map_entropy(p, q, units)
        rel_step = entropy.relative_step_entropy_rate(p, q, units)
    except MapMismatchError as exc:
        raise InvalidInputError(str(exc), field="other_id") from None
    figures = {"relative_map_entropy": float(rel_map), "relative_step_entropy_rate": float(rel_step)}
    _finite(figures, f"map {map_id} against map {other_id}", "other_id")
    return {"map_id": map_id, "other_id": other_id, "hexes": int(len(keys)), **figures, "units": units}
