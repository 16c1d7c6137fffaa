"""Builds the FastAPI app: settings, the services its lifespan starts (database, image store, grading queue),
middleware, error handlers and one router per resource."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

import anyio.to_thread
from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from .. import __version__
from . import catalog
from .config import Settings, instructor_token, load_settings
from .db import REQUEST_THREADS, Database
from .deps import Services
from .errors import install_handlers
from .limits import BodySizeLimit, RateLimiter
from .queue import GradingQueue
from .routes import assignments, health, me, pages, profiles, students, submissions
from .storage import ImageStore

log = logging.getLogger("grader.service")

DESCRIPTION = """Grades GPU-lighting shader coursework. Post a vertex and a fragment shader for an assignment,
poll the submission, read its result object (docs/results.md) and per-scene images. Authenticate with
`Authorization: Bearer <token>`: the instructor token sees everything, a student's token their own
submissions (hidden scenes: the score only)."""


def start_services(settings: Settings) -> Services:
    """Open the database (creating the tables), resolve the instructor token, start the grading queue."""
    data_dir = settings.resolved_data_dir
    data_dir.mkdir(parents=True, exist_ok=True)
    token = instructor_token(settings)
    if token.generated:
        log.warning("instructor token generated and stored in %s (read it from there)", token.source)
    else:
        log.info("instructor token: from %s", token.source)
    for name in catalog.assignment_names():  # load every assignment and its scenes once, at start
        catalog.assignment(name)
    db = Database(settings.resolved_database_url)
    db.create_all()
    store = ImageStore(data_dir)
    # The grading threads (and /healthz, see routes/health.py) have their own engine: requests cannot take
    # the connections grading needs.
    queue = GradingQueue(settings, Database(settings.resolved_database_url, pool_size=settings.workers + 2,
                                            max_overflow=2), store)
    queue.start()
    log.info("grading with %d sandboxed worker(s); database %s; data in %s", settings.workers,
             db.url.render_as_string(hide_password=True), data_dir)
    return Services(settings, db, store, queue, RateLimiter(settings.submissions_per_minute), token.value)


def stop_services(services: Services) -> None:
    services.queue.stop()
    services.queue.db.dispose()
    services.db.dispose()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app; its services start with the server (lifespan) and stop with it."""
    settings = settings if settings is not None else load_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        anyio.to_thread.current_default_thread_limiter().total_tokens = REQUEST_THREADS  # see db.POOL_SIZE
        app.state.services = await run_in_threadpool(start_services, settings)
        try:
            yield
        finally:
            await run_in_threadpool(stop_services, app.state.services)

    # No /docs or /redoc: FastAPI's pages load unpinned scripts from a CDN, on the origin whose page keeps the
    # tokens in localStorage. The schema is at /openapi.json (open it in any OpenAPI viewer).
    app = FastAPI(title="shader-grader", version=__version__, description=DESCRIPTION, lifespan=lifespan,
                  docs_url=None, redoc_url=None)
    app.add_middleware(BodySizeLimit, max_bytes=submissions.body_limit(settings.max_source_bytes))
    install_handlers(app)
    for module in (submissions, assignments, profiles, students, me, health, pages):
        app.include_router(module.router)
    _name_choices_in_schema(app)
    return app


def _name_choices_in_schema(app: FastAPI) -> None:
    """OpenAPI lists the assignments and profiles a submission may name (they are fixed while it runs)."""
    default_openapi = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = default_openapi()
            body = schema["paths"]["/api/submissions"]["post"]["requestBody"]["content"]
            for content in body.values():
                properties = content["schema"]["properties"]
                properties["assignment"]["enum"] = catalog.assignment_names()
                properties["profile"]["enum"] = catalog.profile_names()
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi
