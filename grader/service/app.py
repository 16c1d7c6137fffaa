"""Builds the FastAPI app: settings, the services its lifespan starts (database, image store, grading queue),
middleware, error handlers and one router per resource."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from grader import __version__
from grader.service import catalog
from grader.service.config import Settings, instructor_token, load_settings
from grader.service.db import Database
from grader.service.deps import Services
from grader.service.errors import install_handlers
from grader.service.limits import BodySizeLimit, RateLimiter
from grader.service.migrate import prepare_database
from grader.service.queue import GradingQueue
from grader.service.routes import assignments, health, me, pages, profiles, students, submissions
from grader.service.storage import ImageStore

log = logging.getLogger("grader.service")

DESCRIPTION = """Grades GPU-lighting shader coursework. Post a vertex and a fragment shader for an assignment,
poll the submission, read its result object (docs/results.md) and per-scene images. Authenticate with
`Authorization: Bearer <token>`: the instructor token sees everything, a student's token their own
submissions (hidden scenes: the score only)."""


def start_services(settings: Settings) -> Services:
    """Open the database (creating or upgrading its schema: grader.service.migrate), resolve the instructor token,
    start the grading queue."""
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
    try:
        log.info("%s", prepare_database(db).describe())
    except Exception:
        db.dispose()
        raise
    store = ImageStore(data_dir)
    queue = GradingQueue(settings, db, store)
    queue.start()
    log.info("grading with %d sandboxed worker(s); database %s; data in %s", settings.workers,
             db.url.render_as_string(hide_password=True), data_dir)
    return Services(settings, db, store, queue, RateLimiter(settings.submissions_per_minute), token.value)


def stop_services(services: Services) -> None:
    services.queue.stop()
    services.db.dispose()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app; its services start with the server (lifespan) and stop with it."""
    settings = settings if settings is not None else load_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.services = await run_in_threadpool(start_services, settings)
        try:
            yield
        finally:
            await run_in_threadpool(stop_services, app.state.services)

    app = FastAPI(title="shader-grader", version=__version__, description=DESCRIPTION, lifespan=lifespan)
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
