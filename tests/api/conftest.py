"""Servers for the API tests: real `grader serve` processes on SQLite and on a throwaway PostgreSQL cluster.
Package-scoped: they stop when tests/api/ is done, so their workers never compete with the rest of the suite."""

from __future__ import annotations

import itertools

import pytest

from ._postgres import PostgresCluster
from ._server import Server

_names = itertools.count(1)


@pytest.fixture(scope="package")
def postgres():
    cluster = PostgresCluster().start()
    yield cluster
    cluster.stop()


#: The shared servers: limits out of the way (tests/api/test_limits.py has its own server for those).
_ROOMY = {"GRADER_MAX_PENDING_PER_STUDENT": "100", "GRADER_SUBMISSIONS_PER_MINUTE": "1000"}


@pytest.fixture(scope="package")
def server(tmp_path_factory):
    """A server on the embedded default database (SQLite in its data folder)."""
    with Server(tmp_path_factory.mktemp("sqlite") / "data", **_ROOMY) as s:
        yield s


@pytest.fixture(scope="package")
def pg_server(tmp_path_factory, postgres):
    """A server on PostgreSQL."""
    with Server(tmp_path_factory.mktemp("pg") / "data", database_url=postgres.url, **_ROOMY) as s:
        yield s


@pytest.fixture(params=["sqlite", "postgresql"])
def any_server(request):
    """Each test using this runs against both databases."""
    return request.getfixturevalue("server" if request.param == "sqlite" else "pg_server")


@pytest.fixture()
def unique():
    """A fresh name per call (students must be unique per server)."""
    return lambda prefix="student": f"{prefix}-{next(_names)}"
