"""Liveness and queue depth."""

from __future__ import annotations

import anyio
from fastapi import APIRouter

from grader.service.deps import ServicesDep
from grader.service.schemas import Health

router = APIRouter(tags=["health"])

#: /healthz runs its query in threads of its own (and on the grading threads' engine), so a backlog of
#: requests waiting for the request threads does not delay it.
_health_threads = anyio.CapacityLimiter(2)


@router.get("/healthz", response_model=Health)
async def healthz(services: ServicesDep) -> Health:
    """Report that the service and its database answer, with the queue's depth."""
    counts = await anyio.to_thread.run_sync(services.queue.counts, limiter=_health_threads)  # the database answers
    return Health(status="ok", database=services.db.dialect, workers=services.settings.workers, **counts)
