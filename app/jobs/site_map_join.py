"""Job kinds that write a site's map: ``site_map_join`` (internal: one contribution joins the site map)
and ``merge_maps`` (posted: finished maps merged the FeetSLAM way, paper 5.2.2, into the site map when
the list holds the site map's current map, else into a new map).

Both merge with :func:`app.engine.merge.merge_maps`: ordered by map entropy (eq. 26), each aligned to
the merged-so-far map by the KL grid search (eq. 35/37), summed; a map that shares no area is left out
with its reason (the limit on its score follows the merged contributions' stored scores). The queue
runs them one at a time per site, in order (app/services/queue.py), and the writer stages the new
version, its map and every contribution's outcome in the job's success transaction, after checking
that the version merged into is still the current one: a worker dying mid-join leaves the job to
another, never half a version.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Job, Map, SiteMapContribution
from app.engine import alignment_params as ap
from app.engine import entropy
from app.engine import merge as engine_merge
from app.engine import transition_map as tm
from app.engine.footslam import FootSlamParams
from app.engine.localize import LocalizeParams, localising_run
from app.engine.merge import Contribution, MergeParams
from app.engine.transition_map import MapMismatchError, TransitionMap
from app.engine.turbo.model import Transform
from app.jobs.base import (
    DbId,
    JobFailed,
    JobInterrupted,
    JobKind,
    JobLimits,
    JobSnapshot,
    Prepared,
    check_estimate,
    params_field,
    parse_params,
)
from app.services import maps as map_service
from app.services import site_map as site_maps
from app.services import walks as walk_service
from app.services.artifacts import add_artifact, artifact_data
from app.services.errors import InvalidInputError, NotFoundError
from app.services.site_map import Outcome

#: most maps in one merge_maps job
MAX_MERGE_MAPS = 50


@dataclass(frozen=True)
class _Item:
    """One map to join: its contribution (None: a map that has none yet), map id, map and path."""

    contribution_id: int | None
    map_id: int
    tmap: TransitionMap
    path_xy_m: np.ndarray | None
    #: why it cannot join at all (deleted, already in the site map), decided before the merge
    skip_reason: str | None = None


def _path_of(session: Session, source_job_id: int | None) -> np.ndarray | None:
    """The best path (n, 3) x_m, y_m, heading_rad of the FootSLAM job that made a walk's map, in the
    map's frame."""
    if source_job_id is None:
        return None
    data = artifact_data(session, source_job_id, "path")
    if not data:
        return None
    poses = np.stack([np.asarray(data[k], np.float64) for k in ("x_m", "y_m", "heading_rad")], 1)
    return poses if len(poses) >= 2 else None


@dataclass(frozen=True)
class _Located:
    """A walk localised on the site map before it joins: its run's map and best path (site frame)."""

    tmap: TransitionMap
    path: np.ndarray
    particle: int
    log_evidence_per_step_nats: float
    end_spread_m: float


#: one contribution joining the site map: a walk is localised from its alignment right after, and one
#: coarse pre-shift per rotation placed every joining walk as 2 x 2 did, at a third of the time; a
#: rebuild or merge_maps over many walks keeps MergeParams' 2 x 2 (bench/RESULTS.md, site_map_joins.py)
JOIN_PARAMS = MergeParams(path_coarse_sub_cells=1)


def _locate(
    walk, fs_params: dict, seed: int, base: TransitionMap, own_path, joined, is_cancelled
) -> _Located:
    """FootSLAM of a walk with the site map as prior (eq. 18), from the start its own path's alignment
    gives, with the spread that alignment leaves (issue 21 item 2; app/engine/localize.py step 3):
    the one FootSLAM run a walk's join adds to the walk's own."""
    t = joined.transform
    (pose,) = t.apply_poses(own_path[:1])
    params = LocalizeParams(footslam=FootSlamParams.from_dict(fs_params))
    sigma_deg = (
        joined.heading_sigma_deg if joined.heading_sigma_deg is not None else params.start_heading_sigma_deg
    )
    res, spread = localising_run(
        walk,
        base,
        (float(pose[0]), float(pose[1]), float(pose[2])),
        math.radians(sigma_deg),
        params,
        seed,
        cancelled=is_cancelled,
    )
    return _Located(
        res.accumulated_map,
        res.best_path,
        int(res.best_particle),
        res.log_evidence_nats / max(res.steps_done, 1),
        spread,
    )


def _figures(tmap: TransitionMap, previous: TransitionMap | None) -> dict:
    """The version's figures, bits: eq. 26, eq. 32 and d_KL(this || previous) (eq. 35/37)."""
    return {
        "map_entropy_bits": float(entropy.map_entropy(tmap)),
        "step_entropy_rate_bits": float(entropy.step_entropy_rate(tmap)),
        "relative_map_entropy_bits": None
        if previous is None
        else float(entropy.relative_map_entropy(tmap, previous)),
    }


def _merge(
    items: list[_Item],
    base: TransitionMap | None,
    n_base: int,
    params: MergeParams,
    is_cancelled,
    base_scores: Sequence[float] = (),
) -> tuple[TransitionMap | None, list[tuple[_Item, engine_merge.Joined]], list[int]]:
    """The engine's merge of the items that can join: the merged map, each item's outcome (skipped
    ones not merged) and the map ids in the order they joined."""
    usable = [it for it in items if it.skip_reason is None]
    outcomes: dict[int, engine_merge.Joined] = {}
    merged = base
    order: list[int] = []
    if usable:
        try:
            res = engine_merge.merge_maps(
                [Contribution(it.tmap, it.path_xy_m) for it in usable],
                params,
                base=base,
                base_contributions=max(n_base, 1),
                cancelled=is_cancelled,
                base_scores=base_scores,
            )
        except MapMismatchError as exc:
            res = engine_merge.MapMerge(
                base, [engine_merge.Joined(None, reason=f"{exc}; it cannot join this map")] * len(usable), []
            )
        merged = res.merged
        outcomes = {id(it): o for it, o in zip(usable, res.outcomes, strict=True)}
        order = [usable[k].map_id for k in res.order]
    out = []
    for it in items:
        got = outcomes.get(id(it)) or engine_merge.Joined(None, reason=it.skip_reason)
        out.append((it, got))
    return merged, out, order


def _outcome(contribution_id: int, joined: engine_merge.Joined) -> Outcome:
    t = joined.transform
    return Outcome(
        contribution_id,
        t is not None,
        *((t.rotation_rad, t.tx_m, t.ty_m) if t is not None else (None, None, None)),
        shared_hexes=joined.shared_hexes,
        reason=joined.reason,
        alignment_bits_per_hex=joined.per_shared_hex_bits,
    )


def _transform_dict(joined: engine_merge.Joined) -> dict | None:
    return None if joined.transform is None else joined.transform.as_dict()


# -- site_map_join -------------------------------------------------------------------------------------
def join_handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    """Join contribution ``inputs.contribution_id`` into its site's current map (or start the map)."""
    cid = int(job.inputs["contribution_id"])
    with session_factory() as session:
        c = session.get(SiteMapContribution, cid)
        if c is None:
            raise JobFailed(f"contribution {cid} no longer exists (its site was deleted)")
        site_id, status = c.site_id, c.status
        current = site_maps.current_version(session, site_id)
        expected = current.version if current is not None else 0
        base_map_id = current.map_id if current is not None else None
        base = map_service.load_map(session, base_map_id) if base_map_id is not None else None
        n_base = site_maps.merged_count(session, site_id)
        scores = site_maps.merged_scores(session, site_id)
        skip = None
        tmap, path, map_id = TransitionMap.empty(), None, c.map_id
        if map_id is None or session.get(Map, map_id) is None:
            skip = "its map was deleted before it joined"
        else:
            tmap = map_service.load_map(session, map_id)
            path = _path_of(session, c.source_job_id) if c.kind == "walk" else None
        source = session.get(Job, c.source_job_id) if c.source_job_id is not None else None
        c_walk_id = c.walk_id
        walk = None
        if c.kind == "walk" and c.walk_id is not None and source is not None and base is not None:
            try:
                walk = walk_service.load_walk(session, c.walk_id)
            except NotFoundError:  # deleted since its FootSLAM run: joins with its own map as it is
                walk = None
    if status in ("merged", "not_merged"):  # joined already (by a merge_maps job): nothing to do

        def unchanged(session: Session) -> dict:
            return {"contribution_id": cid, "status": status, "version": None, "message": "joined before"}

        return unchanged
    if is_cancelled():
        raise JobInterrupted()
    item = _Item(cid, map_id or 0, tmap, path, skip)
    new_map: TransitionMap | None = None
    located: _Located | None = None
    if base is None:
        if skip is None and tmap.n_hexes == 0:
            skip = "the map has no hexagons"
        joined = (
            engine_merge.Joined(None, reason=skip)
            if skip
            else engine_merge.Joined(Transform(), int(tmap.n_hexes))
        )
    else:
        report_progress(0.1, f"aligning contribution {cid} to version {expected} of the site map")
        merged, ((_, joined),), _ = _merge([item], base, n_base, JOIN_PARAMS, is_cancelled, scores)
        new_map = merged if joined.merged else None
        if joined.merged and walk is not None and path is not None and source is not None:
            report_progress(0.2, f"localising walk {c_walk_id} on the site map (FootSLAM, eq. 18)")
            located = _locate(
                walk, source.params, int(source.inputs.get("seed", 0)) + 1, base, path, joined, is_cancelled
            )
            new_map = tm.sum_maps([base, located.tmap])
    figures = None
    if joined.merged:
        figures = _figures(new_map if new_map is not None else tmap, base)
    report_progress(0.95, "storing the new version")

    def write(session: Session) -> dict:
        new_version = None
        if joined.merged:
            version_map_id = map_id
            if new_map is not None:
                version_map_id = map_service.add_map(
                    session,
                    new_map,
                    site_id=site_id,
                    name=f"site {site_id} map, version {expected + 1}",
                    origin="job",
                    job_id=job.id,
                    role="site_map",
                ).id
            new_version = {"map_id": version_map_id, "change": "contribution_added", "job_id": job.id}
            new_version |= figures or {}
        row = site_maps.record(session, site_id, expected, [_outcome(cid, joined)], new_version)
        located_map_id = None
        if located is not None:  # the walk's map and path in the site frame, as the localising run found them
            located_map_id = map_service.add_map(
                session,
                located.tmap,
                site_id=site_id,
                name=f"walk {c_walk_id} localised on site {site_id}'s map, version {expected}",
                origin="job",
                job_id=job.id,
                role="localized",
            ).id
            p = located.path
            add_artifact(
                session,
                job.id,
                "path",
                {
                    "particle": located.particle,
                    "x_m": p[:, 0].tolist(),
                    "y_m": p[:, 1].tolist(),
                    "heading_rad": p[:, 2].tolist(),
                },
            )
        return {
            "contribution_id": cid,
            "status": "merged" if joined.merged else "not_merged",
            "reason": joined.reason,
            "version": row.version if row is not None else None,
            "map_id": row.map_id if row is not None else None,
            "transform": _transform_dict(joined),
            "shared_hexes": joined.shared_hexes,
            "localized": None
            if located is None
            else {
                "map_id": located_map_id,
                "log_evidence_per_step_nats": located.log_evidence_per_step_nats,
                "end_spread_m": located.end_spread_m,
            },
            **(figures or {}),
        }

    return write


JOIN_KIND = JobKind(site_maps.JOIN_KIND, None, None, join_handler)


# -- merge_maps ----------------------------------------------------------------------------------------
class MergeMapsRequest(BaseModel):
    """Merge finished maps ``map_ids`` of one site; with the site map's current map among them, into
    the site map (a new version), else into a new map."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["merge_maps"]
    map_ids: list[DbId] = Field(min_length=2, max_length=MAX_MERGE_MAPS)
    params: params_field(MergeParams) = Field(  # type: ignore[valid-type]
        default_factory=dict, description="the merge's parameters (app/engine/merge.py)"
    )


def merge_prepare(session: Session, req: MergeMapsRequest, limits: JobLimits) -> Prepared:
    if len(set(req.map_ids)) != len(req.map_ids):
        dup = sorted({m for m in req.map_ids if req.map_ids.count(m) > 1})
        raise InvalidInputError(
            f"map(s) {dup} are listed more than once; list each map once", field="map_ids"
        )
    params = parse_params(MergeParams, req.params)
    rows = [map_service.get_map(session, m, field="map_ids") for m in req.map_ids]
    sites = {r.site_id for r in rows}
    if None in sites:
        lone = [r.id for r in rows if r.site_id is None]
        raise InvalidInputError(f"map(s) {lone} belong to no site; merge maps of one site", field="map_ids")
    if len(sites) > 1:
        by_site = ", ".join(f"map {r.id} of site {r.site_id}" for r in rows)
        raise InvalidInputError(
            f"the maps belong to different sites ({by_site}); merge maps of one site", field="map_ids"
        )
    radii = {r.hex_radius_m for r in rows}
    if len(radii) > 1:
        by_radius = ", ".join(f"map {r.id} {r.hex_radius_m:g} m" for r in rows)
        raise InvalidInputError(
            f"the maps' hexagon radii differ ({by_radius}); they must match", field="map_ids"
        )
    for r in rows:
        if r.n_hexes == 0:
            raise InvalidInputError(f"map {r.id} has no hexagons; it cannot be merged", field="map_ids")
    site_id = rows[0].site_id
    current = site_maps.current_version(session, site_id)
    if current is not None and current.map_id in req.map_ids:
        already = session.execute(
            select(SiteMapContribution.id, SiteMapContribution.map_id).where(
                SiteMapContribution.site_id == site_id,
                SiteMapContribution.status == "merged",
                SiteMapContribution.map_id.in_([m for m in req.map_ids if m != current.map_id]),
            )
        ).all()
        if already:
            listed = ", ".join(f"map {m} (contribution {c})" for c, m in already)
            raise InvalidInputError(
                f"{listed} is already in site {site_id}'s map (version {current.version}, map "
                f"{current.map_id}); leave it out",
                field="map_ids",
            )
    total = sum(r.n_hexes for r in rows)
    shift = params.max_shift_m or 200.0
    align = ap.AlignParams(
        rotation_step_deg=params.rotation_step_deg,
        max_shift_m=min(shift, 200.0),
        sub_cells=params.map_sub_cells,
    )
    estimate = None
    for r in rows[1:]:
        one = ap.estimate(align, r.hex_radius_m, r.n_hexes, total)
        estimate = one if estimate is None else estimate + one
    if estimate is not None:
        check_estimate(estimate, limits, f"merging {len(rows)} maps ({total:,} hexagons)")
    return Prepared(site_id=site_id, inputs={"map_ids": list(req.map_ids)}, params=params.to_dict())


def merge_handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    """Merge the listed maps: into the site map (a new version) when its current map is listed; as the
    site map's first version when the site has no map yet; else into a new map of the site."""
    params = MergeParams.from_dict(job.params)
    map_ids = [int(m) for m in job.inputs["map_ids"]]
    site_id = job.site_id
    with session_factory() as session:
        current = site_maps.current_version(session, site_id) if site_id is not None else None
        into_site = site_id is not None and (current is None or current.map_id in map_ids)
        expected = current.version if current is not None else 0
        site_map_id = current.map_id if into_site and current is not None else None
        base = map_service.load_map(session, current.map_id) if into_site and current is not None else None
        n_base = site_maps.merged_count(session, site_id) if into_site and site_id is not None else 0
        scores = site_maps.merged_scores(session, site_id) if into_site and site_id is not None else []
        contributions = {}
        if site_id is not None:
            contributions = {
                row.map_id: row
                for row in session.scalars(
                    select(SiteMapContribution)
                    .where(SiteMapContribution.site_id == site_id, SiteMapContribution.map_id.in_(map_ids))
                    .order_by(SiteMapContribution.id)
                )
            }
        items = []
        for m in map_ids:
            if m == site_map_id:
                continue
            if session.get(Map, m) is None:
                raise JobFailed(f"map {m} was deleted before the merge ran")
            c = contributions.get(m)
            skip = None
            if into_site and c is not None and c.status == "merged":
                skip = f"already in the site map (contribution {c.id}, version {c.version})"
            path = _path_of(session, c.source_job_id) if c is not None and c.kind == "walk" else None
            items.append(
                _Item(c.id if c is not None else None, m, map_service.load_map(session, m), path, skip)
            )
    report_progress(0.05, f"merging {len(map_ids)} maps")
    merged, outcomes, order = _merge(items, base, n_base, params, is_cancelled, scores)
    if is_cancelled():
        raise JobInterrupted()
    any_merged = any(joined.merged for _, joined in outcomes)
    if not any_merged:
        merged = None  # nothing joined: no new map (the site map, if listed, stays as it is)
    figures = _figures(merged, base) if merged is not None else None
    report_progress(0.95, "storing the merged map")

    def write(session: Session) -> dict:
        made = None
        if merged is not None:
            made = map_service.add_map(
                session,
                merged,
                site_id=site_id,
                name=f"site {site_id} map, version {expected + 1}"
                if into_site
                else f"maps {', '.join(map(str, map_ids))} merged",
                origin="job",
                job_id=job.id,
                role="site_map" if into_site else "merged",
            )
        version = None
        if into_site and site_id is not None:
            recorded = []
            for it, joined in outcomes:
                cid = it.contribution_id
                if cid is None:  # a map of the site that was never a contribution (a job's map)
                    row = SiteMapContribution(site_id=site_id, kind="map", map_id=it.map_id, status="pending")
                    session.add(row)
                    session.flush()
                    cid = row.id
                row_c = session.get_one(SiteMapContribution, cid)
                if row_c.status == "merged":
                    continue  # already in: left as it is
                row_c.join_job_id = job.id
                recorded.append(_outcome(cid, joined))
            new_version = None
            if made is not None and figures is not None:
                new_version = {"map_id": made.id, "change": "maps_merged", "job_id": job.id, **figures}
            row_v = site_maps.record(session, site_id, expected, recorded, new_version)
            version = row_v.version if row_v is not None else None
        return {
            "maps": {"merged": made.id} if made is not None else {},
            "site_map_version": version,
            "order": order,
            "frame_map_id": site_map_id if into_site else (order[0] if order else None),
            "contributions": [
                {
                    "map_id": it.map_id,
                    "merged": joined.merged,
                    "not_merged_reason": joined.reason,
                    "transform": _transform_dict(joined),
                    "shared_hexes": joined.shared_hexes,
                }
                for it, joined in outcomes
            ],
            **({"figures": figures} if figures is not None else {}),
        }

    return write


MERGE_KIND = JobKind("merge_maps", MergeMapsRequest, merge_prepare, merge_handler)


# -- site_map_rebuild ----------------------------------------------------------------------------------
def rebuild_handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    """Merge every contribution the site's map was offered (merged or not, not the held or pending
    ones) afresh, the FeetSLAM way, and make the result a version: the contributions' order of arrival
    no longer matters (a first map of another building no longer keeps the others out). The site frame
    stays the first contribution's if it is merged again, else it becomes the new founder's."""
    params = MergeParams.from_dict(job.params)
    site_id = job.site_id
    if site_id is None:
        raise JobFailed("a rebuild needs its site")
    with session_factory() as session:
        current = site_maps.current_version(session, site_id)
        if current is None:
            raise JobFailed(f"site {site_id} has no map yet; there is nothing to rebuild")
        expected, previous = current.version, map_service.load_map(session, current.map_id)
        rows = list(
            session.scalars(
                select(SiteMapContribution)
                .where(
                    SiteMapContribution.site_id == site_id,
                    SiteMapContribution.status.in_(("merged", "not_merged")),
                    SiteMapContribution.map_id.is_not(None),
                )
                .order_by(SiteMapContribution.id)
            )
        )
        # the contribution whose frame is the site frame: the merged one with the identity transform
        # (the first contribution, or a rebuild's founder), else the earliest merged
        merged_rows = sorted((r for r in rows if r.status == "merged"), key=lambda r: (r.version or 0, r.id))
        identity = [r for r in merged_rows if (r.rotation_rad, r.tx_m, r.ty_m) == (0.0, 0.0, 0.0)]
        anchor_id = (identity or merged_rows or [None])[0]
        anchor_id = anchor_id.id if anchor_id is not None else None
        items = [
            _Item(
                r.id,
                int(r.map_id),  # type: ignore[arg-type]
                map_service.load_map(session, int(r.map_id)),  # type: ignore[arg-type]
                _path_of(session, r.source_job_id) if r.kind == "walk" else None,
            )
            for r in rows
        ]
    report_progress(0.05, f"merging the site's {len(items)} contributions afresh")
    contributions = [Contribution(it.tmap, it.path_xy_m) for it in items]
    try:
        res = engine_merge.merge_maps(contributions, params, cancelled=is_cancelled)
    except MapMismatchError as exc:
        raise JobFailed(f"the site's contributions cannot be merged: {exc}") from None
    anchor = next((k for k, it in enumerate(items) if it.contribution_id == anchor_id), None)
    kept_frame = anchor is not None and res.outcomes[anchor].merged
    if kept_frame and anchor is not None:
        res = engine_merge.reframe(contributions, res, anchor)
    if res.merged is None or not res.order:
        raise JobFailed("no contribution of the site could be merged")
    merged_map = res.merged
    figures = _figures(merged_map, previous)
    report_progress(0.95, "storing the rebuilt version")

    def write(session: Session) -> dict:
        made = map_service.add_map(
            session,
            merged_map,
            site_id=site_id,
            name=f"site {site_id} map, version {expected + 1} (rebuilt)",
            origin="job",
            job_id=job.id,
            role="site_map",
        )
        outcomes = [
            _outcome(int(it.contribution_id or 0), o) for it, o in zip(items, res.outcomes, strict=True)
        ]
        new_version = {"map_id": made.id, "change": "rebuild", "job_id": job.id, **figures}
        row = site_maps.record(session, site_id, expected, outcomes, new_version)
        return {
            "maps": {"merged": made.id},
            "site_map_version": row.version if row is not None else None,
            "frame": "kept (the first contribution's)" if kept_frame else "the new founder's",
            "order": [items[k].map_id for k in res.order],
            "contributions": [
                {
                    "contribution_id": it.contribution_id,
                    "map_id": it.map_id,
                    "merged": o.merged,
                    "not_merged_reason": o.reason,
                    "transform": _transform_dict(o),
                }
                for it, o in zip(items, res.outcomes, strict=True)
            ],
            "figures": figures,
        }

    return write


REBUILD_KIND = JobKind("site_map_rebuild", None, None, rebuild_handler)
