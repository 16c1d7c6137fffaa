"""`grader serve` and `grader students ...`: the service's commands (added to grader.cli.main's app)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Annotated, Any

import typer

from grader.cli.errors import err_console, reports_errors

students_app = typer.Typer(no_args_is_help=True, help="Manage the service's students and their tokens, in the "
                                                       "database `grader serve` uses: the one in the data folder "
                                                       "(--data, GRADER_DATA_DIR, default ./data) or "
                                                       "GRADER_DATABASE_URL. Each command says which it used.")

DataOption = Annotated[Path | None, typer.Option(
    "--data", metavar="DIR", help="the service's data folder, as `grader serve` uses it (default: GRADER_DATA_DIR, "
                                  "else ./data of the working folder)")]
CreateOption = Annotated[bool, typer.Option(
    "--create", help="make a new, empty database if there is none (else a missing one is an error saying where "
                     "it was looked for)")]


def settings_with(data: Path | None = None, **more: Any):
    """The service's settings from the environment, with --data (and others) given on the command line."""
    from grader.service.config import load_settings

    overrides = {k: v for k, v in {"data_dir": data, **more}.items() if v is not None}
    return load_settings(**overrides)


def _database(data: Path | None = None, *, create: bool = False):
    """The service's database, at this release's schema revision, after saying on stderr which one it is. A
    missing or empty one is refused unless `create` (a student added to a database no server uses gets a token
    that server does not know); an older one is refused (DatabaseSchemaError, exit code 2) rather than
    upgraded: `grader serve` upgrades, at start, so the schema never changes under a running server of the
    previous release."""
    import os

    from sqlalchemy.engine import make_url

    from grader.core.errors import InputError
    from grader.service.migrate import EmptyDatabaseError, open_database

    settings = settings_with(data)
    url = make_url(settings.resolved_database_url)
    shown = url.render_as_string(hide_password=True)
    where = (f"the data folder {settings.resolved_data_dir} ("
             + ("--data" if data is not None else "GRADER_DATA_DIR" if os.environ.get("GRADER_DATA_DIR")
                else f"the default: ./data of the working folder {Path.cwd()}") + ")")
    hint = ("run the command where `grader serve` runs, give it the server's data folder (--data DIR or "
            "GRADER_DATA_DIR) or database (GRADER_DATABASE_URL), or pass --create to start a new database")
    if settings.database_url is None and not create:
        file = settings.resolved_data_dir / "grader.db"
        if not file.is_file():
            raise InputError(f"no grader database in {where}: looked for {file}; {hint}", field="--data")
    err_console.print(f"database: {shown}", highlight=False, soft_wrap=True, markup=False)
    try:
        return open_database(settings, upgrade_existing=False, create_empty=create, pool_size=1, max_overflow=0)
    except EmptyDatabaseError as err:
        raise InputError(f"{err}; {hint}", field="--data" if settings.database_url is None
                         else "GRADER_DATABASE_URL") from None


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
def add_student(name: Annotated[str, typer.Argument(help="the student's name (unique)")],
                data: DataOption = None, create: CreateOption = False) -> None:
    """Create a student and print their token (shown only this once)."""
    from grader.service import crud

    db = _database(data, create=create)
    try:
        with db.write() as session:
            student, token = crud.create_student(session, _valid_name(name))
            typer.echo(f"student '{student.name}' (id {student.id}) created; their token (shown only now):")
            typer.echo(token)
    finally:
        db.dispose()


@students_app.command("import")
@reports_errors
def import_roster(roster: Annotated[Path, typer.Argument(help="CSV file: a header (name, and optionally id, email), "
                                                            "then one student a line")],
                  tokens: Annotated[Path | None, typer.Option(
                      "--tokens", metavar="FILE", help="write the new students' tokens to this CSV file (mode 0600) "
                                                       "instead of printing them")] = None,
                  data: DataOption = None, create: CreateOption = False) -> None:
    """Add a roster's students (on the list already: skipped; invalid rows named by line); tokens shown once."""
    import os

    from grader.core.errors import InputError
    from grader.service import crud
    from grader.service.roster import TOKEN_COLUMNS, parse_roster, to_csv

    try:
        parsed = parse_roster(roster.read_bytes())
    except OSError as err:
        raise InputError(f"cannot read the roster: {err.strerror or err}", file=str(roster)) from None
    except InputError as err:
        raise InputError(err.detail, file=str(roster), line=err.line) from None
    db = _database(data, create=create)
    out = None
    try:
        if tokens is not None:  # made before the students are: a file of earlier tokens is never overwritten
            try:
                out = os.fdopen(os.open(tokens, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "w", newline="")
            except OSError as err:
                raise InputError(f"cannot write the tokens there: {err.strerror or err} (choose a new file)",
                                 file=str(tokens), field="--tokens") from None
        with db.write() as session:
            added, skipped = crud.import_roster(session, parsed)
            text = to_csv(TOKEN_COLUMNS, ([a.student.id, a.student.external_id, a.student.name, a.student.email,
                                           a.token] for a in added))
        if out is not None:
            out.write(text)
    except BaseException:
        if out is not None:
            out.close()
            os.unlink(tokens)  # type: ignore[arg-type]  # (out is set only with tokens)
        raise
    finally:
        db.dispose()
    if out is not None:
        out.close()
    for problem in parsed.invalid:
        err_console.print(f"{roster}:{problem.line}: {problem.field + ': ' if problem.field else ''}{problem.detail}",
                          highlight=False, soft_wrap=True, markup=False)
    for s in skipped:
        err_console.print(f"{roster}:{s.row.line}: skipped: {s.reason}", highlight=False, soft_wrap=True,
                          markup=False)
    err_console.print(f"{len(added)} added, {len(skipped)} skipped (on the list already), {len(parsed.invalid)} "
                      "invalid" + (": fix those rows and import the file again" if parsed.invalid else ""),
                      highlight=False, markup=False, soft_wrap=True)
    if tokens is None:
        typer.echo(text, nl=False)
    else:
        err_console.print(f"the {len(added)} new tokens are in {tokens} (shown only now)", highlight=False,
                          markup=False, soft_wrap=True)


@students_app.command("token")
@reports_errors
def replace_token(name: Annotated[str, typer.Argument(help="the student's name")], data: DataOption = None) -> None:
    """Give a student a new token (the old one stops working) and print it."""
    from grader.core.errors import InputError
    from grader.service import crud

    db = _database(data)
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
def list_students(data: DataOption = None) -> None:
    """List the students (ids, names, when created, and whether deactivated or their token revoked)."""
    from sqlalchemy import select

    from grader.service.models import Student

    db = _database(data)
    try:
        with db.session() as session:
            for s in session.scalars(select(Student).order_by(Student.name)):
                state = [word for word, on in (("deactivated", not s.active), ("token revoked", s.token_hash is None))
                         if on]
                typer.echo(f"{s.id}\t{s.name}\t{s.created_at:%Y-%m-%d %H:%M}" + (f"\t{', '.join(state)}" if state
                                                                                  else ""))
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


def serve(host: str | None = None, port: int | None = None, data: Path | None = None,
          course: Path | None = None) -> None:
    """Run the service with uvicorn until SIGINT/SIGTERM (settings: GRADER_* environment variables; `data`,
    `course`: the data and course folders, over GRADER_DATA_DIR and GRADER_COURSE_DIR)."""
    import logging.config
    import os
    import sys

    import uvicorn

    from grader.service.app import check_startup, create_app

    os.umask(0o077)  # what the server writes (database, images, token) is the instructor's only
    # The event loop, the request threads and the grading threads share the GIL: hand it over every 1 ms
    # (not 5) so that the loop (and /healthz) are not kept waiting by busy request threads.
    sys.setswitchinterval(0.001)
    settings = settings_with(data, course_dir=course)
    # start-up's messages (a schema upgrade) as the server's will be
    logging.config.dictConfig(log_config(settings.log_format))
    check_startup(settings)
    app = create_app(settings)
    uvicorn.run(app, host=host or settings.host, port=port or settings.port,
                log_config=log_config(settings.log_format),
                timeout_graceful_shutdown=10)
