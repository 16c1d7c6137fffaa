"""`grader worker`: a Celery worker of the scale-out mode (docs/scaling.md), on any machine that reaches the broker
(GRADER_BROKER_URL), the database (GRADER_DATABASE_URL) and the image store (GRADER_IMAGE_STORE)."""

from __future__ import annotations

from typing import Annotated

import typer

from grader.cli.errors import reports_errors


@reports_errors
def worker(
    concurrency: Annotated[int | None, typer.Option(
        "--concurrency", "-c", min=1, max=64,
        help="submissions graded at once, each in a sandboxed process of its own (default: GRADER_WORKERS)")] = None,
    name: Annotated[str | None, typer.Option(help="the worker's node name (default: grader-PID@HOST)")] = None,
) -> None:
    """Grade submissions from the broker (scale-out mode) until SIGTERM or Ctrl-C, which let the grades in progress
    finish. Needs GRADER_BROKER_URL and the API's GRADER_DATABASE_URL; with no shared disk,
    GRADER_IMAGE_STORE=database."""
    import logging
    import logging.config
    import os
    import sys

    from grader.cli.service import log_config
    from grader.core.errors import InputError
    from grader.service import catalog
    from grader.service.app import prepare_catalog, prepare_data_dir
    from grader.service.config import load_settings
    from grader.service.migrate import open_database
    from grader.service.scaleout import run_worker
    from grader.service.storage import ImageStore

    os.umask(0o077)
    overrides = {"workers": concurrency} if concurrency is not None else {}
    settings = load_settings(**overrides)
    logging.config.dictConfig(log_config(settings.log_format))
    if not settings.broker_url:
        raise InputError("`grader worker` takes submissions from a broker: set GRADER_BROKER_URL (e.g. "
                         "redis://localhost:6379/0), the same as the API's", field="GRADER_BROKER_URL")
    if settings.database_url is None or settings.database_url.startswith("sqlite"):
        logging.getLogger("grader.service").warning(
            "GRADER_DATABASE_URL is %s: only processes on this machine can share it (use PostgreSQL to grade "
            "on several machines)", "unset (SQLite in the data folder)" if settings.database_url is None else "SQLite")
    if settings.image_store == "local":
        logging.getLogger("grader.service").warning(
            "GRADER_IMAGE_STORE=local: images go to %s, which the API serves only if it shares that folder "
            "(set GRADER_IMAGE_STORE=database otherwise)", settings.images_dir)
    data_dir = prepare_data_dir(settings)
    prepare_catalog(settings)  # the same assignments and profiles as the API (built-in, course folder)
    for assignment in catalog.assignment_names():  # load every assignment and its scenes once, at start
        catalog.assignment(assignment)
    # The worker reads and writes rows only: the schema is the API's `grader serve` to upgrade.
    db = open_database(settings, upgrade_existing=False, pool_size=settings.workers + 3, max_overflow=2)
    os.environ.update(settings.render_cache_env())  # the sandbox workers' render cache, as the API's
    sys.setswitchinterval(0.001)
    try:
        code = run_worker(settings, db, ImageStore(data_dir, settings.image_store), hostname=name)
    finally:
        db.dispose()
    raise typer.Exit(code)
