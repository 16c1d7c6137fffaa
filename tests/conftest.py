"""Shared fixtures. GL is always present on the machines this runs on: a missing context fails, never skips."""

from __future__ import annotations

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


API_TESTS = Path(__file__).resolve().parent / "api"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The service tests (tests/api/) are slow as a whole: real servers, a PostgreSQL cluster, a browser, a load
    check (docs/development.md); they are marked `slow` here rather than module by module."""
    for item in items:
        if item.path.is_relative_to(API_TESTS):
            item.add_marker(pytest.mark.slow)
