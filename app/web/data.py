"""What the pages read, on top of the service functions: a map's drawable layer and paths, a job's
artifacts and maps, per-site counts. Reads only; every function takes its session explicitly.

Job outputs the pages understand (by artifact name; missing ones are simply not shown):

- ``path`` (FootSLAM): the best particle's poses ``{"x_m", "y_m", "heading_rad"}`` in the walk frame,
  drawn over the job's ``accumulated`` and ``best`` maps and, cut at the snapshot's step, its snapshots.
- ``entropy_series`` (FootSLAM): ``{"units", "step", "map_entropy", "step_entropy_rate", "hexes"}``.
- ``ess`` (FootSLAM, optional): ``{"step": [...], "ess": [...], "n_particles": N, "resample_steps"}``.
- snapshot maps (FootSLAM, Fig. 11): maps of the job whose role is ``snapshot-<step>``.
- ``alignment`` (job kind ``align``): ``AlignmentResult.to_json_dict()`` of app/engine/alignment.py.
- ``paths`` (job kind ``turbo_feetslam``): ``{"<walk id>": {"x_m", "y_m", "heading_rad"}}`` in the
  common frame, drawn over the job's latest merged map (the result's ``maps.merged``: the ``merged``
  map of a finished job, the ``round-<r>`` map of its last finished round before) one colour per walk
  (in ``walk_ids`` order), and over each ``walk <id>`` map in that walk's colour. The rounds and
  transforms are in the job's result (``rounds``: round, map_entropy, step_entropy_rate,
  relative_map_entropy, map_id; ``transforms``), kept by a job cancelled after some rounds; optional
  artifact ``alignments``: ``[{"walk_id", "round", **AlignmentResult.to_json_dict()}, ...]``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import numpy as np
import scipy.stats
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.models import Job, JobArtifact, JobStatus, Map, Walk
from app.engine import entropy
from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap
from app.services import jobs as job_service
from app.services import maps as map_service
from app.services import scope
from app.services.errors import InvalidInputError
from app.services.maps import MapCache
from app.services.usage import MAP_INPUT_KEYS
from app.web import colours
from app.web.svg_map import HexLayer, MapPath

SNAPSHOT_ROLE = re.compile(r"^snapshot-(\d+)$")


def web_cache(state) -> MapCache:
    """The pages' own small LRU of drawn maps, per app (maps and finished jobs never change)."""
    cache = getattr(state, "web_cache", None)
    if cache is None:
        cache = MapCache(24)
        state.web_cache = cache
    return cache


def stored_map(session: Session, map_id: int) -> TransitionMap:
    """A stored map read from its file text without validating it again (it was validated when it was
    stored): 3-4x faster than ``transition_map.loads`` at 20,000 hexagons. Other format versions go
    through the full reader."""
    text = map_service.get_map(session, map_id).map_file
    doc = json.loads(text)
    if (doc.get("format"), doc.get("version")) != (tm.FORMAT_NAME, tm.FORMAT_VERSION):
        return map_service.read_stored(text)
    hexes = doc["hexes"]
    qr = np.array([(h["q"], h["r"]) for h in hexes], np.int64).reshape(-1, 2)
    counts = np.array([h["counts"] for h in hexes], np.float64).reshape(-1, 6)
    return TransitionMap.from_arrays(qr, counts, doc["hex_radius_m"], doc["alpha"])


def map_layer(session: Session, map_id: int, units: str) -> HexLayer:
    """The drawable layer of a stored map: its hexagons and counts, and per-hexagon entropies in
    ``units``: eq. 28 and eq. 31 (with its sum, erratum 4), the values of
    ``GET /v1/maps/{id}/hex-entropies`` computed as arrays (no per-hexagon dicts: 10x faster at 20k)."""
    return layer_of(stored_map(session, map_id), units)


def level_layer(session: Session, row: Map, level: int, units: str) -> HexLayer:
    """The drawable layer of one level of a stored multi-level map (its horizontal hexagons)."""
    lmap = map_service.stored_levels(row)
    if lmap is None or level not in lmap.levels:
        have = ", ".join(str(L) for L in sorted(lmap.levels)) if lmap is not None else "none (a 2-D map)"
        raise InvalidInputError(f"map {row.id} has no level {level}; its levels: {have}", field="level")
    return layer_of(lmap.levels[level], units)


def layer_of(tmap: TransitionMap, units: str) -> HexLayer:
    """A map's hexagons and counts with their entropies eq. 28 and eq. 31 in ``units``."""
    return HexLayer(
        qr=tmap.qr,
        counts=tmap.counts,
        map_entropy=entropy.hex_entropies(tmap, units),
        step_entropy=np.atleast_1d(
            scipy.stats.entropy(tmap.u(), axis=1, base=2.0 if units == "bits" else None)
        ),
        units=units,
        hex_radius_m=tmap.hex_radius_m,
    )


def job_artifacts(session: Session, job_id: int) -> dict:
    """Every stored artifact of a job, by name (empty until it has succeeded)."""
    rows = session.execute(select(JobArtifact.name, JobArtifact.data).where(JobArtifact.job_id == job_id))
    return dict(rows.all())


def job_maps(session: Session, job_id: int) -> list[Map]:
    items, _ = map_service.list_maps(session, 500, 0, job_id=job_id)
    return items


def snapshot_step(role: str) -> int | None:
    m = SNAPSHOT_ROLE.match(role or "")
    return int(m.group(1)) if m else None


@dataclass(frozen=True)
class MapOverlay:
    """What is drawn over a map: paths and an optional current position (Fig. 11)."""

    paths: tuple[MapPath, ...] = ()
    here_m: tuple[float, float] | None = None


def _xy(doc: dict) -> np.ndarray:
    return np.column_stack([np.asarray(doc["x_m"], np.float64), np.asarray(doc["y_m"], np.float64)])


def map_overlay(session: Session, row: Map) -> MapOverlay:
    """The paths of the job that made this map, in the map's frame (nothing for uploaded maps)."""
    if row.job_id is None:
        return MapOverlay()
    job = session.get(Job, row.job_id)
    if job is None:
        return MapOverlay()
    arts = job_artifacts(session, row.job_id)
    if isinstance(arts.get("paths"), dict):  # Turbo FeetSLAM: the paths of its latest merged map
        walk_paths = turbo_paths(job, arts["paths"])
        if row.id == ((job.result or {}).get("maps") or {}).get("merged"):
            return MapOverlay(tuple(walk_paths))
        if job.status != JobStatus.SUCCEEDED:
            return MapOverlay()
        return MapOverlay(tuple(p for p in walk_paths if p.label == row.role))
    if job.status != JobStatus.SUCCEEDED:
        return MapOverlay()
    path = arts.get("path")
    if not isinstance(path, dict):
        return MapOverlay()
    xy = _xy(path)
    if row.role in ("accumulated", "best"):
        return MapOverlay((MapPath("best particle's path", xy, colours.BEST_PATH),))
    step = snapshot_step(row.role)
    if step is not None and step < len(xy):
        here = (float(xy[step, 0]), float(xy[step, 1]))
        return MapOverlay((MapPath(f"best path to step {step}", xy[: step + 1], colours.BEST_PATH),), here)
    return MapOverlay()


def level_overlay(session: Session, row: Map, overlay: MapOverlay, level: int) -> MapOverlay:
    """The overlay of one level: each path's runs of poses on that level (the path artifact's
    ``level``), the current position only if it is there."""
    path = job_artifacts(session, row.job_id).get("path") if row.job_id is not None else None
    pose_levels = np.asarray((path or {}).get("level") or [], np.int64)
    runs = []
    for p in overlay.paths:
        on = pose_levels[: len(p.xy_m)] == level if len(pose_levels) >= len(p.xy_m) else np.zeros(0, bool)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
        runs += [
            MapPath(p.label, p.xy_m[a:b], p.colour)
            for a, b in zip(edges[::2], edges[1::2], strict=True)
            if b - a > 1
        ]
    here = overlay.here_m
    if here is not None and overlay.paths:
        step = len(overlay.paths[0].xy_m) - 1
        here = here if step < len(pose_levels) and pose_levels[step] == level else None
    return MapOverlay(tuple(runs), here)


def turbo_walk_ids(job: Job, paths: dict | None = None) -> list[str]:
    """The walks of a Turbo FeetSLAM job in the order they were posted (their colours follow it)."""
    ids = [str(w) for w in (job.inputs or {}).get("walk_ids", [])]
    return ids or sorted(paths or {}, key=lambda k: (len(k), k))


def turbo_paths(job: Job, paths: dict) -> list[MapPath]:
    """Each walk's best path in the common frame, labelled ``walk <id>`` like its map's role."""
    return [
        MapPath(f"walk {wid}", _xy(paths[wid]), colours.path_colour(i))
        for i, wid in enumerate(turbo_walk_ids(job, paths))
        if wid in paths
    ]


def deleted_inputs(session: Session, job: Job) -> frozenset[tuple[str, int]]:
    """The maps and walks a job's inputs name that have been deleted since, as ("map", id) and
    ("walk", id): the job page names them without a link."""
    inputs = job.inputs or {}
    map_ids = {v for k, v in inputs.items() if k in (*MAP_INPUT_KEYS, "other_id") and isinstance(v, int)}
    walk_ids = {v for v in [inputs.get("walk_id"), *(inputs.get("walk_ids") or [])] if isinstance(v, int)}
    have_maps = set(session.scalars(select(Map.id).where(Map.id.in_(map_ids)))) if map_ids else set()
    have_walks = set(session.scalars(select(Walk.id).where(Walk.id.in_(walk_ids)))) if walk_ids else set()
    return frozenset([("map", m) for m in map_ids - have_maps] + [("walk", w) for w in walk_ids - have_walks])


def child_jobs(session: Session, job_id: int, limit: int = 500) -> list[Job]:
    """A job's child jobs (a Turbo FeetSLAM job's FootSLAM runs, round by round), by id."""
    items, _ = job_service.list_jobs(session, limit, 0, parent_id=job_id)
    return items


def site_counts(session: Session, site_ids: list[int]) -> dict[int, dict[str, int]]:
    """Number of walks, maps and jobs of each site."""
    out = {sid: {"walks": 0, "maps": 0, "jobs": 0} for sid in site_ids}
    for name, model in (("walks", Walk), ("maps", Map), ("jobs", Job)):
        stmt = select(model.site_id, func.count()).where(model.site_id.in_(site_ids)).group_by(model.site_id)
        if model is Job:  # nor the site map's join jobs (listed with the site map's contributions)
            stmt = stmt.where(Job.parent_id.is_(None), Job.kind != job_service.JOIN_KIND)
        for sid, n in session.execute(stmt):
            out[sid][name] = int(n)
    return out


def site_jobs(session: Session, site_id: int | None, limit: int = 200) -> tuple[list[Job], int]:
    """A site's jobs the caller may see, newest first (``None``: every site), without the child jobs of
    a Turbo FeetSLAM job (kind ``turbo_footslam_run``: internal steps, shown through their parent) and
    the site map's join jobs (one per contribution)."""
    own = select(Job).where(Job.parent_id.is_(None), Job.kind != job_service.JOIN_KIND)
    stmt = scope.restrict(own.order_by(Job.id.desc()), Job.site_id)
    if site_id is not None:
        stmt = stmt.where(Job.site_id == site_id)
    total = session.scalar(select(func.count()).select_from(stmt.order_by(None).subquery()))
    return list(session.scalars(stmt.limit(limit))), int(total or 0)


def unsited_maps(session: Session, limit: int = 200) -> list[Map]:
    """Maps uploaded without a site (none for a site key: they are global keys' rows)."""
    stmt = scope.restrict(select(Map).where(Map.site_id.is_(None)).order_by(Map.id), Map.site_id)
    return list(session.scalars(stmt.limit(limit)))


def get_job(session: Session, job_id: int) -> Job:
    return job_service.get_job(session, job_id)
