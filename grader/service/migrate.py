"""The database's schema revision: bring it to this release's head (Alembic, grader/service/migrations/), or
refuse with a DatabaseSchemaError saying why and what to do.

`grader serve` calls `prepare_database` before it listens (and the app's start-up again, a no-op check by
then); a command that only reads and writes rows (`grader students ...`, later `grader worker`) calls it with
`upgrade_existing=False`: it may create the tables in an empty database but leaves upgrading an existing one to
`grader serve`, so the schema changes at one known moment and never under a server of the previous release
that is still running.

The check and the migrations run in one transaction (migration_transaction): `BEGIN IMMEDIATE` on SQLite, a
transaction advisory lock on PostgreSQL, so servers starting together upgrade once and the others wait, then
find the head. DDL is transactional on both, so a failed migration leaves the database as it was.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, event, inspect, text
from sqlalchemy.engine import Connection
from sqlalchemy.exc import ArgumentError, NoSuchModuleError, OperationalError, SQLAlchemyError
from sqlalchemy.pool import NullPool

from grader import __version__
from grader.core.errors import DatabaseSchemaError, InputError
from grader.service.db import POOL_OVERFLOW, POOL_SIZE, SQLITE_BUSY_TIMEOUT_MS, Database

if TYPE_CHECKING:
    from grader.service.config import Settings

log = logging.getLogger("grader.service")

MIGRATIONS = Path(__file__).with_name("migrations")
#: The first revision: the schema release 0.1.0 made with create_all (versions/0001_baseline.py).
BASELINE = "0001"
#: The tables and columns of BASELINE: a database without an alembic_version table that has exactly these is
#: one made by release 0.1.0 and is stamped BASELINE (tests/api/test_migrations.py checks them against it).
LEGACY_COLUMNS: dict[str, frozenset[str]] = {
    "students": frozenset({"id", "name", "token_hash", "created_at"}),
    "submissions": frozenset({"id", "student_id", "assignment", "profile", "vertex_source", "fragment_source",
                              "vertex_name", "fragment_name", "status", "score", "attempts", "claimed_by",
                              "created_at", "claimed_at", "finished_at"}),
    "results": frozenset({"id", "submission_id", "attempt", "data", "created_at"}),
    "image_files": frozenset({"id", "submission_id", "scene", "kind", "path", "size_bytes"}),
}
VERSION_TABLE = "alembic_version"
#: pg_advisory_xact_lock key held while checking and migrating ("grader" in ASCII).
_PG_LOCK_KEY = 0x677261646572


def alembic_config(connection: Connection | None = None, migrations: Path = MIGRATIONS) -> Config:
    """Alembic's configuration, built in code (no alembic.ini); `connection`: the one the migrations use."""
    config = Config()
    config.set_main_option("script_location", str(migrations))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def head_revision(script: ScriptDirectory | None = None) -> str:
    """The newest revision this release knows."""
    head = (script or ScriptDirectory.from_config(alembic_config())).get_current_head()
    if head is None:
        raise DatabaseSchemaError(f"no migrations in {MIGRATIONS}: the installation is broken")
    return head


@dataclass(frozen=True)
class SchemaState:
    """What prepare_database found (`before`: None for an empty database) and did."""

    before: str | None
    after: str
    action: str  # "created" | "stamped" | "upgraded" | "current"

    def describe(self) -> str:
        if self.action == "current":
            return f"database schema at revision {self.after} (current)"
        if self.action == "created":
            return f"database schema created at revision {self.after}"
        if self.action == "stamped" and self.after == BASELINE:
            return f"database of release 0.1.0 recognised as schema revision {BASELINE} (nothing changed)"
        start = "release 0.1.0's schema" if self.action == "stamped" else f"revision {self.before}"
        return f"database schema upgraded from {start} to revision {self.after}"


class EmptyDatabaseError(DatabaseSchemaError):
    """The database holds no tables and the caller may not create them (`create_empty=False`)."""


def prepare_database(db: Database, *, upgrade_existing: bool = True, create_empty: bool = True,
                     migrations: Path = MIGRATIONS) -> SchemaState:
    """Bring `db` to the head revision, or raise DatabaseSchemaError (nothing changed) when it cannot or may not.

    An empty database is created at the head. A database of release 0.1.0 (its tables, no alembic_version) is
    stamped BASELINE, then upgraded. With `upgrade_existing=False` an existing database below the head is
    refused instead of upgraded; with `create_empty=False` an empty one is refused (EmptyDatabaseError) instead
    of created. `migrations`: another migrations folder (tests add a revision to a copy).
    A database that cannot be reached or opened is a DatabaseSchemaError too.
    """
    try:
        return _prepare(db, upgrade_existing, create_empty, migrations)
    except OperationalError as err:
        reason = str(err.orig or err).strip().splitlines()[0]
        raise DatabaseSchemaError(f"cannot open the database {db.url.render_as_string(hide_password=True)}: "
                                  f"{reason}") from err


def _prepare(db: Database, upgrade_existing: bool, create_empty: bool, migrations: Path) -> SchemaState:
    config = alembic_config(migrations=migrations)
    script = ScriptDirectory.from_config(config)
    head = head_revision(script)
    known = {s.revision for s in script.walk_revisions()}
    where = db.url.render_as_string(hide_password=True)
    with migration_transaction(db) as connection:
        config.attributes["connection"] = connection
        tables = set(inspect(connection).get_table_names())
        revisions = MigrationContext.configure(connection).get_current_heads() if VERSION_TABLE in tables else ()
        if revisions:
            unknown = [r for r in revisions if r not in known]
            if unknown:
                raise DatabaseSchemaError(
                    f"the database {where} is at schema revision {', '.join(unknown)}, which this release "
                    f"(grader {__version__}, newest revision {head}) does not know: a newer grader has upgraded "
                    "it. Run that newer release, or restore a backup taken before the upgrade")
            before = revisions[0] if len(revisions) == 1 else ", ".join(revisions)
            if revisions == (head,):
                return SchemaState(before, head, "current")
            if not upgrade_existing:
                raise _needs_serve(where, f"at schema revision {before}", head)
            command.upgrade(config, "head")
            return SchemaState(before, head, "upgraded")
        ours = tables & LEGACY_COLUMNS.keys()
        if not ours:
            others = sorted(tables - {VERSION_TABLE})
            if others:
                raise DatabaseSchemaError(
                    f"the database {where} is not a grader database: it holds other tables "
                    f"({', '.join(others[:8])}{', ...' if len(others) > 8 else ''}) and none of grader's. Point "
                    "GRADER_DATABASE_URL at an empty database or at grader's own")
            if not create_empty:
                raise EmptyDatabaseError(f"the database {where} is empty: it has no grader tables yet")
            command.upgrade(config, "head")
            return SchemaState(None, head, "created")
        _check_legacy(connection, tables, where)
        if not upgrade_existing and head != BASELINE:
            raise _needs_serve(where, "made by release 0.1.0", head)
        command.stamp(config, BASELINE)
        if head != BASELINE:
            command.upgrade(config, "head")
        return SchemaState(BASELINE, head, "stamped")


@contextmanager
def migration_transaction(db: Database) -> Iterator[Connection]:
    """A connection in the one transaction the check and the migrations run in, committed at the end.

    SQLite: a connection of its own with foreign keys off (batch migrations copy a table, drop the old one and
    rename the copy; with them on, dropping a table others refer to fails or deletes), `BEGIN IMMEDIATE`, and
    `PRAGMA foreign_key_check` before the commit. PostgreSQL: an advisory lock for the transaction.
    """
    if db.dialect != "sqlite":
        with db.engine.begin() as connection:
            if db.dialect == "postgresql":
                connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _PG_LOCK_KEY})
            yield connection
        return
    engine = create_engine(db.url, poolclass=NullPool, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})

    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # no implicit transactions: BEGIN below
        dbapi_connection.execute("PRAGMA foreign_keys=OFF")  # (a no-op inside a transaction)

    @event.listens_for(engine, "begin")
    def _begin(connection: Connection) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    try:
        with engine.begin() as connection:
            yield connection
            broken = connection.exec_driver_sql("PRAGMA foreign_key_check").all()
            if broken:
                raise DatabaseSchemaError(
                    f"a migration left rows whose foreign keys point nowhere ({broken[:3]}): nothing was changed; "
                    "report this as a bug of grader")
    finally:
        engine.dispose()


def _check_legacy(connection: Connection, tables: set[str], where: str) -> None:
    """Refuse a database without alembic_version whose grader tables are not exactly release 0.1.0's."""
    problems = []
    for table, expected in LEGACY_COLUMNS.items():
        if table not in tables:
            problems.append(f"table {table} is missing")
            continue
        found = {c["name"] for c in inspect(connection).get_columns(table)}
        if found != expected:
            extra, missing = sorted(found - expected), sorted(expected - found)
            problems.append(f"table {table} has " + " and ".join(
                part for part in (f"unknown columns {', '.join(extra)}" if extra else "",
                                  f"no columns {', '.join(missing)}" if missing else "") if part))
    if problems:
        raise DatabaseSchemaError(
            f"the database {where} has no schema revision (no {VERSION_TABLE} table) and its tables are not "
            f"those of a grader database: {'; '.join(problems)}. Point GRADER_DATABASE_URL at an empty database "
            "or at grader's own")


def _needs_serve(where: str, state: str, head: str) -> DatabaseSchemaError:
    return DatabaseSchemaError(
        f"the database {where} is {state}, older than this release's revision {head}: start `grader serve` "
        "once (it upgrades the database at start), then run this command again")


def open_database(settings: Settings, *, upgrade_existing: bool = True, create_empty: bool = True,
                  pool_size: int = POOL_SIZE, max_overflow: int = POOL_OVERFLOW) -> Database:
    """The database at this release's schema revision (prepare_database: an empty one gets the tables unless
    `create_empty` is false, an older one is upgraded unless `upgrade_existing` is false); an InputError naming
    GRADER_DATABASE_URL (with the password hidden) if the URL is malformed, its driver unknown or the database
    unreachable, a DatabaseSchemaError if its schema is not one this release can use."""
    try:
        db = Database(settings.resolved_database_url, pool_size=pool_size, max_overflow=max_overflow)
    except (ArgumentError, NoSuchModuleError, ImportError, ValueError, OSError) as err:
        raise InputError(f"not a usable database URL: {err}", field="GRADER_DATABASE_URL") from None
    try:
        state = prepare_database(db, upgrade_existing=upgrade_existing, create_empty=create_empty)
    except (SQLAlchemyError, OSError) as err:
        db.dispose()
        reason = str(getattr(err, "orig", None) or err).strip().splitlines()[0]
        raise InputError(f"cannot open the database {db.url.render_as_string(hide_password=True)}: {reason}",
                         field="GRADER_DATABASE_URL") from None
    except DatabaseSchemaError as err:
        db.dispose()
        if isinstance(err.__cause__, OperationalError):  # unreachable: the variable is what to look at
            raise InputError(str(err), field="GRADER_DATABASE_URL") from None
        raise
    except BaseException:
        db.dispose()
        raise
    if state.action != "current":
        log.info("%s", state.describe())
    return db
