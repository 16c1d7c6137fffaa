"""The one context factory: headless EGL works here; a missing driver is an error naming what to install."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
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


# Scenes that between them use every lighting effect, texture, attenuation and a hard numeric case.
_DRIVER_SCENES = ("specular-spheres", "spot-smooth-pawns", "multiple-lights", "textured-checker", "attenuation",
                 "flat-pawns", "hard/shininess-10000")
_RENDER_REFERENCES = """
import sys
import numpy as np
from grader.engine.render import Renderer
from grader.spec.scene import resolve_scene
with Renderer() as r:
    frames = {name.replace("/", "_"): r.render_reference(resolve_scene(name)).rgb for name in sys.argv[2:]}
    print(r.ctx.info["GL_RENDERER"])
np.savez(sys.argv[1], **frames)
"""


def _references_in_a_new_process(tmp_path, env: dict[str, str]) -> tuple[str, dict]:
    """(GL_RENDERER, scene -> reference RGB) of _DRIVER_SCENES, rendered by a new process with `env`."""
    out = tmp_path / f"frames-{len(list(tmp_path.iterdir()))}.npz"
    done = subprocess.run([sys.executable, "-c", _RENDER_REFERENCES, str(out), *_DRIVER_SCENES], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    with np.load(out) as frames:
        return done.stdout.strip(), {k: frames[k] for k in frames.files}


def test_llvmpipe_uses_128_bit_vectors_unless_told_otherwise_and_the_pixels_are_the_same(tmp_path, ctx):
    from grader.engine.gl import LLVMPIPE_VECTOR_WIDTH

    assert "llvmpipe" in describe(ctx)["GL_RENDERER"]  # these machines render with Mesa's llvmpipe
    assert f"{os.environ['LP_NATIVE_VECTOR_WIDTH']} bits" in describe(ctx)["GL_RENDERER"]  # it reached the driver
    env = {k: v for k, v in os.environ.items() if k != "LP_NATIVE_VECTOR_WIDTH"}
    default, narrow = _references_in_a_new_process(tmp_path, env)
    assert f"{LLVMPIPE_VECTOR_WIDTH} bits" in default
    wide_name, wide = _references_in_a_new_process(tmp_path, {**env, "LP_NATIVE_VECTOR_WIDTH": "256"})
    assert "256 bits" in wide_name  # the user's setting wins, and it names another renderer (cache key)
    _assert_same_pixels(narrow, wide)


def _assert_same_pixels(a: dict, b: dict) -> None:
    assert a.keys() == b.keys() and len(a) == len(_DRIVER_SCENES)
    for name, frame in a.items():
        assert frame.shape == b[name].shape and np.array_equal(frame, b[name], equal_nan=True), name


_OPTIMISE_CHECK = """
import json, os
from grader.engine.gl import driver_settings, shared_context
shared_context()
print(json.dumps([os.environ["GALLIVM_PERF"], dict(driver_settings())["GALLIVM_PERF"]]))
"""


def _gallivm_perf_in_a_new_process(env: dict[str, str]) -> list[str]:
    """[GALLIVM_PERF once the process has its context, the value the render cache's key holds]."""
    told = subprocess.run([sys.executable, "-c", _OPTIMISE_CHECK], env=env, capture_output=True, text=True,
                          timeout=60)
    assert told.returncode == 0, told.stderr
    return json.loads(told.stdout)


def test_llvmpipe_compiles_without_llvm_passes_unless_told_otherwise_and_the_pixels_are_the_same(tmp_path):
    from grader.engine.gl import GALLIVM_PERF

    env = {k: v for k, v in os.environ.items() if k != "GALLIVM_PERF"}
    assert _gallivm_perf_in_a_new_process(env) == [GALLIVM_PERF, GALLIVM_PERF]  # for the driver and the cache key
    assert _gallivm_perf_in_a_new_process({**env, "GALLIVM_PERF": ""}) == ["", ""]  # the user's setting wins
    _, unoptimised = _references_in_a_new_process(tmp_path, env)
    _, optimised = _references_in_a_new_process(tmp_path, {**env, "GALLIVM_PERF": ""})
    _assert_same_pixels(unoptimised, optimised)
