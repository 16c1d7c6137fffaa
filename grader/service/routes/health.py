"""Liveness and queue depth; in scale-out mode the broker and the workers too."""

from __future__ import annotations

import anyio
from fastapi import APIRouter, Response
from prometheus_client import CONTENT_TYPE_LATEST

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
    state = services.queue.status()  # scale-out: the broker's and workers' state, refreshed in the background
    degraded = services.queue.mode == "scale-out" and (state.get("broker") != "ok" or not state.get("workers"))
    return Health.model_validate({"status": "degraded" if degraded else "ok", "database": services.db.dialect,
                                  "mode": services.queue.mode, **state, **counts})


@router.get("/metrics", response_class=Response,
            responses={200: {"content": {CONTENT_TYPE_LATEST.split(";")[0]: {}}, "description": "the metrics"}})
async def metrics(services: ServicesDep) -> Response:
    """Prometheus metrics: queue depth, results by status, workers, grading latency (grader.service.metrics)."""
    if services.metrics is None:
        raise RuntimeError("the service's metrics were not set up")
    body = await anyio.to_thread.run_sync(services.metrics.render, limiter=_health_threads)
    return Response(body, media_type=CONTENT_TYPE_LATEST)
