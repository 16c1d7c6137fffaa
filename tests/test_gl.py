"""The one context factory: headless EGL works here; a missing driver is an error naming what to install."""

from __future__ import annotations

import pytest

from grader.core.errors import GLUnavailableError
from grader.engine.gl import create_context, describe


def test_headless_context_is_core_430_or_newer(ctx):
    assert ctx.version_code >= 430
    info = describe(ctx)
    assert info["GL_RENDERER"] and info["GL_VERSION"]


def test_missing_backend_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("GRADER_GL_BACKEND", "no-such-backend")
    with pytest.raises(GLUnavailableError) as err:
        create_context()
    message = str(err.value)
    assert "no-such-backend" in message and "libegl-mesa0" in message and "libgl1-mesa-dri" in message


def test_renderers_share_the_process_context_and_releasing_one_keeps_it_usable(gl):
    from grader.engine.render import Renderer

    renderer = Renderer()
    assert renderer.ctx is gl  # one context per process: a second one would break the first one's objects
    renderer.release()
    buffer = gl.buffer(b"four")
    assert buffer.read() == b"four"
    buffer.release()
