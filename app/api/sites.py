"""/v1/sites: buildings or venues."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Body, Query, Request, Response

from app.api.auth import Admin, Contributor, GlobalAdmin, Reader
from app.api.deps import IdPath, Limit, MapCacheDep, Offset, SessionDep, SettingsDep, forget_maps, problems
from app.api.schemas import (
    JobOut,
    JoinQueued,
    RebuildRequest,
    SiteCreate,
    SiteMapContributionPage,
    SiteMapOut,
    SiteMapSuggestions,
    SiteMapVersionPage,
    SiteOut,
    SitePage,
    SiteUpdate,
)
from app.engine import suggestions
from app.engine.merge import MergeParams
from app.jobs.base import parse_params
from app.services import site_map
from app.services import sites as service

router = APIRouter(prefix="/v1/sites", tags=["sites"], dependencies=[Reader])


@router.post(
    "", status_code=201, operation_id="createSite", responses=problems(409, 422), dependencies=[GlobalAdmin]
)
def create_site(body: SiteCreate, session: SessionDep) -> SiteOut:
    """A new site (a global admin key only: site keys are made for sites that exist)."""
    return SiteOut.model_validate(service.create_site(session, body.name, body.description, body.map_joining))


@router.get("", operation_id="listSites", responses=problems(422))
def list_sites(session: SessionDep, limit: Limit = 50, offset: Offset = 0) -> SitePage:
    """The sites the key may see: its own, or every site for a global key."""
    items, total = service.list_sites(session, limit, offset)
    return SitePage(items=[SiteOut.model_validate(s) for s in items], total=total, limit=limit, offset=offset)


@router.get("/{site_id}", operation_id="getSite", responses=problems(404, 422))
def get_site(session: SessionDep, site_id: IdPath) -> SiteOut:
    return SiteOut.model_validate(service.get_site(session, site_id))


@router.patch("/{site_id}", operation_id="updateSite", responses=problems(404, 422), dependencies=[Admin])
def update_site(body: SiteUpdate, session: SessionDep, site_id: IdPath) -> SiteOut:
    """Change how the site's contributions join its map (automatic or manual); contributions held
    meanwhile stay held until POST /v1/sites/{id}/map/join."""
    return SiteOut.model_validate(site_map.set_joining(session, site_id, body.map_joining))


@router.get("/{site_id}/map", operation_id="getSiteMap", responses=problems(404, 422))
def get_site_map(session: SessionDep, site_id: IdPath) -> SiteMapOut:
    """The site map's current version: its map, map entropy (eq. 26) and step entropy rate (eq. 32),
    bits, and the contributions in it with each one's transform into the site frame (the first
    contribution's frame). 404 for a site with no map yet, saying so."""
    return SiteMapOut.model_validate(site_map.get_site_map(session, site_id))


@router.get("/{site_id}/map/suggestions", operation_id="getSiteMapSuggestions", responses=problems(404, 422))
def get_site_map_suggestions(
    session: SessionDep,
    cache: MapCacheDep,
    site_id: IdPath,
    limit: Annotated[int, Query(ge=1, le=100, description="most areas listed")] = 10,
    crossings: Annotated[
        int,
        Query(ge=1, le=100, description="k: more edge crossings per hexagon the expected gains are for"),
    ] = suggestions.DEFAULT_CROSSINGS,
    frontier_min_exit_prob: Annotated[
        float,
        Query(
            ge=0,
            le=1,
            description="a visited hexagon next to unmapped ones is frontier when its eq. 18 probability "
            "of stepping into them is at least this",
        ),
    ] = suggestions.DEFAULT_FRONTIER_MIN_EXIT_PROB,
    thin_max_count: Annotated[
        float, Query(ge=0, le=1e6, description="other hexagons are thin up to this total count C_i")
    ] = suggestions.DEFAULT_THIN_MAX_COUNT,
    area_radius_hexes: Annotated[
        int, Query(ge=0, le=5, description="an area: a seed hexagon and the candidates this close to it")
    ] = suggestions.DEFAULT_AREA_RADIUS_HEXES,
) -> SiteMapSuggestions:
    """Where to walk next (drawn on the map page): the current site map's per-hexagon entropy layer
    (eq. 28, bits, with each hexagon's total count) and a ranked list of areas (frontier and thinly
    walked hexagons) where more walks would lower the map entropy (eq. 26) most, each with its centre
    in the site frame and its expected gain: the expected drop of eq. 26 if each of its hexagons saw
    `crossings` more crossings drawn from its posterior predictive (Dirichlet-multinomial), computed
    exactly. 404 for an unknown site and for a site with no map yet."""
    body = site_map.map_suggestions(
        session, site_id, limit, crossings, frontier_min_exit_prob, thin_max_count, area_radius_hexes, cache
    )
    return SiteMapSuggestions.model_validate(body)


@router.get("/{site_id}/map/versions", operation_id="listSiteMapVersions", responses=problems(404, 422))
def list_site_map_versions(
    session: SessionDep, site_id: IdPath, limit: Limit = 50, offset: Offset = 0
) -> SiteMapVersionPage:
    """Every version of the site map, oldest first: its figures (eq. 26, 32), its relative map entropy
    to the previous version (eq. 35/37), bits, and what changed (the contributions it added, those
    left out while it was current, with their reasons)."""
    items, total = site_map.list_versions(session, site_id, limit, offset)
    page = {"items": items, "total": total, "limit": limit, "offset": offset}
    return SiteMapVersionPage.model_validate(page)


ContributionStatus = Literal["pending", "held", "merged", "not_merged", "failed"]


@router.get(
    "/{site_id}/map/contributions", operation_id="listSiteMapContributions", responses=problems(404, 422)
)
def list_site_map_contributions(
    session: SessionDep,
    site_id: IdPath,
    limit: Limit = 50,
    offset: Offset = 0,
    status: Annotated[ContributionStatus | None, Query(description="only contributions in this state")] = (
        None
    ),
) -> SiteMapContributionPage:
    """Every contribution offered to the site map, oldest first, with its outcome."""
    items, total = site_map.list_contributions(session, site_id, limit, offset, status)
    return SiteMapContributionPage.model_validate(
        {"items": items, "total": total, "limit": limit, "offset": offset}
    )


@router.post(
    "/{site_id}/map/join",
    operation_id="joinHeldContributions",
    responses=problems(404, 422),
    dependencies=[Contributor],
)
def join_held_contributions(session: SessionDep, site_id: IdPath) -> JoinQueued:
    """Queue a join job for every held contribution of the site (manual joining), and again for every
    one whose join job failed or was cancelled, oldest first."""
    return JoinQueued(site_id=site_id, contribution_ids=site_map.join_held(session, site_id))


@router.post(
    "/{site_id}/map/rebuild",
    status_code=202,
    operation_id="rebuildSiteMap",
    responses=problems(404, 422),
    dependencies=[Contributor],
)
def rebuild_site_map(
    session: SessionDep,
    settings: SettingsDep,
    site_id: IdPath,
    response: Response,
    body: Annotated[RebuildRequest | None, Body()] = None,
) -> JobOut:
    """Queue a rebuild of the site map (job kind site_map_rebuild, after the joins queued before it):
    every contribution offered to it, merged or not, merged afresh the FeetSLAM way (ordered by map
    entropy, eq. 26, each aligned to the merge so far by eq. 35/37), so that the order they came in no
    longer matters; the result is a new version (change "rebuild"), in the site frame when the first
    contribution is merged again. 404 for a site with no map yet."""
    params = parse_params(MergeParams, body.params if body is not None else None)
    job = site_map.queue_rebuild(session, site_id, params.to_dict(), settings.max_attempts)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    return JobOut.model_validate(job)


@router.delete(
    "/{site_id}",
    status_code=204,
    operation_id="deleteSite",
    responses=problems(404, 409, 422),
    dependencies=[Admin],
    description="Delete a site with everything of it: its walks, maps, jobs (with their artifacts) and "
    "access keys (an admin key of that site, which is deleted with it, or a global admin). 409 while a "
    "job of the site is queued, running or waiting, or a job of another site reads one of its walks or "
    "maps: cancel them or let them finish. Finished jobs of other sites that read its walks or maps keep "
    "those ids in their inputs; the ids then answer 404.",
)
def delete_site(request: Request, session: SessionDep, site_id: IdPath) -> Response:
    deleted = service.delete_site(session, site_id)
    forget_maps(request, deleted.map_ids)
    for key_id in deleted.key_ids:
        request.app.state.key_cache.forget(key_id)
    return Response(status_code=204)
