"""Liveness and queue depth."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import text

from ..deps import ServicesDep, SessionDep
from ..schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz(services: ServicesDep, session: SessionDep) -> Health:
    """Report that the service and its database answer, with the queue's depth."""
    session.execute(text("SELECT 1"))
    counts = services.queue.counts()
    return Health(status="ok", database=services.db.dialect, workers=services.settings.workers, **counts)
