"""`grader serve` and `grader students ...`: the service's commands (added to grader.cli.main's app)."""

from __future__ import annotations

import copy
from typing import Annotated

import typer

from grader.cli.errors import reports_errors

students_app = typer.Typer(no_args_is_help=True, help="Manage the service's students and their tokens "
                                                       "(in the database GRADER_DATABASE_URL names).")


def _database():
    """The service's database, at this release's schema revision. An empty one gets the tables; an older one is
    refused (DatabaseSchemaError, exit code 2) rather than upgraded: `grader serve` upgrades, at start, so the
    schema never changes under a running server of the previous release."""
    from grader.service.app import open_database
    from grader.service.config import load_settings

    return open_database(load_settings(), upgrade_existing=False, pool_size=1, max_overflow=0)


def _valid_name(name: str) -> str:
    from pydantic import ValidationError

    from grader.core.errors import InputError
    from grader.service.schemas import StudentCreate

    try:
        return StudentCreate(name=name).name
    except ValidationError as err:
        raise InputError(err.errors()[0]["msg"], field="NAME") from None


@students_app.command("add")
@reports_errors
def add_student(name: Annotated[str, typer.Argument(help="the student's name (unique)")]) -> None:
    """Create a student and print their token (shown only this once)."""
    from grader.service import crud

    db = _database()
    try:
        with db.write() as session:
            student, token = crud.create_student(session, _valid_name(name))
            typer.echo(f"student '{student.name}' (id {student.id}) created; their token (shown only now):")
            typer.echo(token)
    finally:
        db.dispose()


@students_app.command("token")
@reports_errors
def replace_token(name: Annotated[str, typer.Argument(help="the student's name")]) -> None:
    """Give a student a new token (the old one stops working) and print it."""
    from grader.core.errors import InputError
    from grader.service import crud

    db = _database()
    try:
        with db.write() as session:
            student = crud.student_by_name(session, name)
            if student is None:
                raise InputError(f"no student named '{name}'", field="NAME")
            token = crud.new_student_token(session, student)
            typer.echo(f"new token for '{student.name}' (shown only now):")
            typer.echo(token)
    finally:
        db.dispose()


@students_app.command("list")
@reports_errors
def list_students() -> None:
    """List the students (names, ids, when created)."""
    from sqlalchemy import select

    from grader.service.models import Student

    db = _database()
    try:
        with db.session() as session:
            for s in session.scalars(select(Student).order_by(Student.name)):
                typer.echo(f"{s.id}\t{s.name}\t{s.created_at:%Y-%m-%d %H:%M}")
    finally:
        db.dispose()


def log_config(log_format: str = "text") -> dict:
    """uvicorn's logging setup, with the service's own loggers (`grader.*`) on its default handler; `json`: every
    line a JSON object (grader.service.logs)."""
    from uvicorn.config import LOGGING_CONFIG

    config = copy.deepcopy(LOGGING_CONFIG)
    config["loggers"]["grader"] = {"handlers": ["default"], "level": "INFO", "propagate": False}
    if log_format == "json":
        for name in ("default", "access"):
            config["formatters"][name] = {"()": "grader.service.logs.JsonFormatter"}
    return config


def serve(host: str | None = None, port: int | None = None) -> None:
    """Run the service with uvicorn until SIGINT/SIGTERM (settings: GRADER_* environment variables)."""
    import logging.config
    import os
    import sys

    import uvicorn

    from grader.service.app import check_startup, create_app
    from grader.service.config import load_settings

    os.umask(0o077)  # what the server writes (database, images, token) is the instructor's only
    # The event loop, the request threads and the grading threads share the GIL: hand it over every 1 ms
    # (not 5) so that the loop (and /healthz) are not kept waiting by busy request threads.
    sys.setswitchinterval(0.001)
    settings = load_settings()
    # start-up's messages (a schema upgrade) as the server's will be
    logging.config.dictConfig(log_config(settings.log_format))
    check_startup(settings)
    app = create_app(settings)
    uvicorn.run(app, host=host or settings.host, port=port or settings.port,
                log_config=log_config(settings.log_format),
                timeout_graceful_shutdown=10)
