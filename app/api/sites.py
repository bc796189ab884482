"""/v1/sites: buildings or venues."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from app.api.auth import Admin, GlobalAdmin, Reader
from app.api.deps import IdPath, Limit, Offset, SessionDep, forget_maps, problems
from app.api.schemas import SiteCreate, SiteOut, SitePage
from app.services import sites as service

router = APIRouter(prefix="/v1/sites", tags=["sites"], dependencies=[Reader])


@router.post(
    "", status_code=201, operation_id="createSite", responses=problems(409, 422), dependencies=[GlobalAdmin]
)
def create_site(body: SiteCreate, session: SessionDep) -> SiteOut:
    """A new site (a global admin key only: site keys are made for sites that exist)."""
    return SiteOut.model_validate(service.create_site(session, body.name, body.description))


@router.get("", operation_id="listSites", responses=problems(422))
def list_sites(session: SessionDep, limit: Limit = 50, offset: Offset = 0) -> SitePage:
    """The sites the key may see: its own, or every site for a global key."""
    items, total = service.list_sites(session, limit, offset)
    return SitePage(items=[SiteOut.model_validate(s) for s in items], total=total, limit=limit, offset=offset)


@router.get("/{site_id}", operation_id="getSite", responses=problems(404, 422))
def get_site(session: SessionDep, site_id: IdPath) -> SiteOut:
    return SiteOut.model_validate(service.get_site(session, site_id))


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
