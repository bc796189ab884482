"""GET /healthz: the API answers and its database does."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import text

from app.api.deps import SessionDep
from app.api.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", operation_id="health")
def health(session: SessionDep) -> Health:
    session.execute(text("SELECT 1"))
    return Health(status="ok", database="ok")
