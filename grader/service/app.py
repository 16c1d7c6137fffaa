"""Builds the FastAPI app: settings, the services its lifespan starts (database, image store, grading queue),
middleware, error handlers and one router per resource."""

from __future__ import annotations

import logging
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import anyio.to_thread
from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from grader import __version__
from grader.core.errors import InputError
from grader.service import catalog
from grader.service.config import Settings, instructor_token, load_settings
from grader.service.db import REQUEST_THREADS
from grader.service.deps import Services
from grader.service.errors import install_handlers
from grader.service.limits import BodySizeLimit, RateLimiter, ReadConcurrencyLimit
from grader.service.metrics import ServiceMetrics
from grader.service.migrate import open_database
from grader.service.queue import GradingQueue
from grader.service.routes import assignments, gradebook, health, me, pages, probe, profiles, students, submissions
from grader.service.storage import ImageStore

log = logging.getLogger("grader.service")

DESCRIPTION = """Grades GPU-lighting shader coursework. Post a vertex and a fragment shader for an assignment,
poll the submission, read its result object (docs/results.md) and per-scene images. Authenticate with
`Authorization: Bearer <token>`: the instructor token sees everything, a student's token their own
submissions (hidden scenes: as each assignment chooses -- nothing, one pass/fail for all of them, or
their scores)."""


def prepare_data_dir(settings: Settings) -> Path:
    """The data folder, made if missing and private (0700: the database, images and token file inside are
    the instructor's only); an InputError naming GRADER_DATA_DIR if it cannot be used."""
    data_dir = settings.resolved_data_dir
    try:
        data_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
        if data_dir.stat().st_uid == os.geteuid():
            os.chmod(data_dir, 0o700)
        probe = data_dir / f".write-check.{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise InputError(f"cannot use the data folder {data_dir}: {err.strerror or err}",
                         field="GRADER_DATA_DIR") from None
    return data_dir


def prepare_catalog(settings: Settings) -> None:
    """Load and check every assignment and profile the service offers (built-in, GRADER_ASSIGNMENTS_DIR,
    GRADER_COURSE_DIR) once: a bad file is an InputError naming the file and the field."""
    if settings.assignments_dir is not None and not settings.assignments_dir.is_dir():
        raise InputError("not a folder of assignment files", file=str(settings.assignments_dir),
                         field="GRADER_ASSIGNMENTS_DIR")
    catalog.use(settings.assignments_dir.resolve() if settings.assignments_dir else None, settings.course_dir)


def check_startup(settings: Settings) -> None:
    """What `grader serve` checks before it starts the server, upgrading the database's schema on the way: a
    bad data folder or database is a clear message (an InputError or DatabaseSchemaError: exit code 2), not a
    traceback from the server's start-up."""
    prepare_data_dir(settings)
    prepare_catalog(settings)
    open_database(settings, pool_size=1, max_overflow=0).dispose()


def start_services(settings: Settings) -> Services:
    """Open the database (creating or upgrading its schema: grader.service.migrate), resolve the instructor token,
    start the grading queue."""
    data_dir = prepare_data_dir(settings)
    token = instructor_token(settings)
    if token.generated:
        log.warning("instructor token generated and stored in %s (read it from there)", token.source)
    else:
        log.info("instructor token: from %s", token.source)
    prepare_catalog(settings)
    db = open_database(settings)
    store = ImageStore(data_dir, settings.image_store)
    # The grading threads (and /healthz, see routes/health.py) have their own engine: requests cannot take
    # the connections grading needs.
    grading_db = open_database(settings, pool_size=settings.workers + 2, max_overflow=2)
    queue: GradingQueue
    if settings.scale_out:
        from grader.service.scaleout import ScaleOutQueue  # Celery is imported only in this mode

        queue = ScaleOutQueue(settings, grading_db, store)
    else:
        queue = GradingQueue(settings, grading_db, store)
        os.environ.update(settings.render_cache_env())  # the workers' render cache (inherited when they start)
    queue.start()
    if settings.scale_out:
        log.info("scale-out mode: submissions go to the broker, `grader worker` processes grade; database %s; "
                 "images in %s", db.url.render_as_string(hide_password=True),
                 "the database" if settings.image_store == "database" else data_dir / "images")
    else:
        log.info("grading with %d sandboxed worker(s); database %s; data in %s", settings.workers,
                 db.url.render_as_string(hide_password=True), data_dir)
    log.info("render cache: %s", settings.render_cache_dir or "off")
    return Services(settings, db, store, queue, RateLimiter(settings.submissions_per_minute), token.value,
                    ServiceMetrics(queue))


def stop_services(services: Services) -> None:
    services.queue.stop()
    services.queue.db.dispose()
    services.db.dispose()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app; its services start with the server (lifespan) and stop with it."""
    settings = settings if settings is not None else load_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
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
    app.add_middleware(BodySizeLimit, max_bytes=submissions.body_limit(settings.max_source_bytes),
                       stall_timeout_s=settings.body_timeout_s)
    app.add_middleware(ReadConcurrencyLimit, limit=REQUEST_THREADS)
    install_handlers(app)
    for module in (submissions, probe, assignments, profiles, students, gradebook, me, health, pages):
        app.include_router(module.router)
    _name_choices_in_schema(app)
    return app


def _name_choices_in_schema(app: FastAPI) -> None:
    """OpenAPI lists the assignments and profiles a submission may name (they are fixed while it runs)."""
    default_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = default_openapi()
            body = schema["paths"]["/api/submissions"]["post"]["requestBody"]["content"]
            for content in body.values():
                properties = content["schema"]["properties"]
                properties["assignment"]["enum"] = catalog.assignment_names()
                properties["profile"]["enum"] = catalog.profile_names()
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented way to extend the schema
