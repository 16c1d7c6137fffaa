"""The database: one SQLAlchemy engine per service, sessions for reads and for writes.

SQLite (the embedded default) runs in WAL mode with a busy timeout, and write transactions start with
`BEGIN IMMEDIATE`: a deferred transaction that reads and then writes can fail at once with SQLITE_BUSY when
another connection committed in between (the busy timeout does not apply to that upgrade), which is exactly
what concurrent submissions do. PostgreSQL needs nothing special: writes that must not race are conditional
UPDATEs (compare-and-set on the status) plus unique constraints.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import create_engine, event
from sqlalchemy.engine import Connection, Engine, make_url
from sqlalchemy.engine.interfaces import DBAPIConnection
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import ConnectionPoolEntry

from grader.service.models import Base

SQLITE_BUSY_TIMEOUT_MS = 30_000
#: Seconds to wait for PostgreSQL to accept a connection (an unreachable server fails start-up, not hangs it).
CONNECT_TIMEOUT_S = 10
#: Threads that run the request handlers (the app sets anyio's default thread limiter to this). Sessions live
#: only inside a `with` block in one of these threads, never across awaiting or sending a response, so at most
#: this many request connections are ever checked out: the request engine's pool has that many and a few
#: more (the CLI's commands), and no request ever waits for a connection. The grading threads have an engine
#: of their own (`Database(url, pool_size=workers + 2)`), so requests cannot exhaust theirs, and back.
REQUEST_THREADS = 8
POOL_SIZE, POOL_OVERFLOW = REQUEST_THREADS + 4, 4
_WRITE = "grader_write"


class Database:
    """Engine and session factories for one database URL."""

    def __init__(self, url: str, *, pool_size: int = POOL_SIZE, max_overflow: int = POOL_OVERFLOW) -> None:
        self.url = make_url(url)
        self.dialect = self.url.get_backend_name()
        if self.dialect == "sqlite":
            if self.url.database and self.url.database != ":memory:":
                _private_file(Path(self.url.database))
            self.engine = create_engine(self.url, pool_size=pool_size, max_overflow=max_overflow,
                                        connect_args={"check_same_thread": False,
                                                      "timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})
            _sqlite_transactions(self.engine)
        else:
            connect_args = {"connect_timeout": CONNECT_TIMEOUT_S} if self.dialect == "postgresql" else {}
            self.engine = create_engine(self.url, pool_pre_ping=True, pool_size=pool_size,
                                        max_overflow=max_overflow, connect_args=connect_args)
        self._read = sessionmaker(self.engine, expire_on_commit=False)
        self._write = sessionmaker(self.engine.execution_options(**{_WRITE: True}), expire_on_commit=False)

    def create_all(self) -> None:
        Base.metadata.create_all(self.engine)

    def session(self) -> Session:
        """A session for reading (and for writes that are a single statement); use it as `with db.session()`
        and close it before the response is sent."""
        return self._read()

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A transaction that may read, then write: committed at the end, rolled back on an exception."""
        with self._write() as session, session.begin():
            yield session

    def dispose(self) -> None:
        self.engine.dispose()


def _private_file(path: Path) -> None:
    """Make the SQLite file 0600 (SQLite gives its -wal and -shm files the same mode). An existing file is
    never opened here: closing any descriptor of it would drop the POSIX locks this process's SQLite
    connections hold on it."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    try:
        os.close(os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600))
    except FileExistsError:
        if path.stat().st_uid == os.geteuid():
            os.chmod(path, 0o600)


def _sqlite_transactions(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection: DBAPIConnection, _record: ConnectionPoolEntry) -> None:
        dbapi_connection.isolation_level = None  # we emit BEGIN ourselves (below)
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get(_WRITE) else "BEGIN")
