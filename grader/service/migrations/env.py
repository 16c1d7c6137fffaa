"""Alembic's entry point for the service's database.

The service runs it through grader.service.migrate, which passes an open connection inside its own transaction
(`config.attributes["connection"]`). A maintainer runs it with the `alembic` command (configured in
pyproject.toml's [tool.alembic]); the database is `-x url=...`, else the one `grader serve` would use
(GRADER_DATABASE_URL, default <data>/grader.db). docs/service.md shows the commands.
"""

from __future__ import annotations

from typing import Any, Literal

from alembic import context
from alembic.autogenerate.api import AutogenContext
from sqlalchemy.engine import Connection
from sqlalchemy.types import TypeDecorator

from grader.service.models import Base

config = context.config

def _render_item(kind: str, obj: Any, autogen_context: AutogenContext) -> str | Literal[False]:
    """A model's own column type (UTCDateTime) is written as the SQLAlchemy type under it: a migration must not
    import the models, which change after it is written."""
    if kind == "type" and isinstance(obj, TypeDecorator):
        return f"sa.{obj.impl!r}"
    return False


def _configure(connection: Connection | None = None, url: str | None = None) -> None:
    """Batch operations: SQLite cannot ALTER most things, so autogenerate writes `with op.batch_alter_table()`
    blocks, which copy the table on SQLite and are plain ALTERs on PostgreSQL."""
    context.configure(connection=connection, url=url, literal_binds=url is not None,
                      target_metadata=Base.metadata, render_as_batch=True, compare_type=True,
                      render_item=_render_item)


def _url() -> str:
    url = context.get_x_argument(as_dictionary=True).get("url")
    if url:
        return url
    from grader.service.config import load_settings

    return load_settings().resolved_database_url


def run() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _configure(connection)
        with context.begin_transaction():
            context.run_migrations()
    elif context.is_offline_mode():
        _configure(url=_url())
        with context.begin_transaction():
            context.run_migrations()
    else:  # the `alembic` command: the same transaction as the service's (foreign keys off on SQLite)
        from grader.service.db import Database
        from grader.service.migrate import migration_transaction

        db = Database(_url())
        try:
            with migration_transaction(db) as connection:
                _configure(connection)
                with context.begin_transaction():
                    context.run_migrations()
        finally:
            db.dispose()


run()
