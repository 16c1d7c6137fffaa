"""Liveness and queue depth."""

from __future__ import annotations

from fastapi import APIRouter

from grader.service.deps import ServicesDep
from grader.service.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz(services: ServicesDep) -> Health:
    """Report that the service and its database answer, with the queue's depth."""
    counts = services.queue.counts()  # a query: the database answers
    return Health(status="ok", database=services.db.dialect, workers=services.settings.workers, **counts)
