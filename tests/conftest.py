"""Shared fixtures. GL is always present on the machines this runs on: a missing context fails, never skips."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import moderngl
import pytest

from grader.engine.gl import shared_context
from grader.engine.render import Renderer


@pytest.fixture(scope="session")
def ctx() -> moderngl.Context:
    """The session's GL context: the process's one context (grader.engine.gl.shared_context, made by
    create_context, the only place contexts are made), which in-process grading and CLI commands use too."""
    return shared_context()


@pytest.fixture()
def gl(ctx: moderngl.Context) -> moderngl.Context:
    """The session context, checked for GL errors before and after the test."""
    assert ctx.error == "GL_NO_ERROR", "a previous test left a GL error"
    yield ctx
    assert ctx.error == "GL_NO_ERROR"


@pytest.fixture(scope="session")
def renderer(ctx: moderngl.Context) -> Renderer:
    """A renderer on the session context; its programs and buffers are cached across tests."""
    r = Renderer(ctx)
    yield r
    r.release()


def pytest_configure(config: pytest.Config) -> None:
    """The persistent render cache (grader.engine.framestore) of this run: a fresh folder, so that no test reads
    or fills the user's ~/.cache/grader and every run starts cold. Subprocesses (CLI, servers) inherit it."""
    folder = tempfile.mkdtemp(prefix="grader-test-cache-")
    config.stash[_CACHE_KEY] = folder
    os.environ["GRADER_CACHE_DIR"] = folder


def pytest_unconfigure(config: pytest.Config) -> None:
    folder = config.stash.get(_CACHE_KEY, None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)


_CACHE_KEY = pytest.StashKey[str]()
API_TESTS = Path(__file__).resolve().parent / "api"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The service tests (tests/api/) are slow as a whole: real servers, a PostgreSQL cluster, a browser, a load
    check (docs/development.md); they are marked `slow` here rather than module by module."""
    for item in items:
        if item.path.is_relative_to(API_TESTS):
            item.add_marker(pytest.mark.slow)
