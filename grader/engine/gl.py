"""The one place that creates OpenGL contexts.

Headless by default: EGL (Mesa llvmpipe on machines without a GPU, the vendor driver where one exists).
A missing driver is an error that names what to install; it is never silently skipped.
"""

from __future__ import annotations

import os

import moderngl

from grader.core.errors import GLUnavailableError

REQUIRED_GL_VERSION = 430  # core profile; the pv227 interface needs GLSL 4.30
LLVMPIPE_VECTOR_WIDTH = 128  # bits; LP_NATIVE_VECTOR_WIDTH unless set (create_context)
GALLIVM_PERF = "nopt"  # llvmpipe's LLVM without its optimisation passes; GALLIVM_PERF unless set (create_context)
DRIVER_VARIABLES = ("LP_NATIVE_VECTOR_WIDTH", "GALLIVM_PERF", "LP_PERF")
"""The environment variables that change how llvmpipe compiles a program (driver_settings)."""

_INSTALL_HINT = (
    "install Mesa's EGL and software rasteriser (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 "
    "libgl1-mesa-dri) or a GPU driver that provides EGL"
)


def create_context(*, require: int = REQUIRED_GL_VERSION) -> moderngl.Context:
    """Create a standalone headless GL context.

    The backend is EGL unless GRADER_GL_BACKEND names another glcontext backend (e.g. "x11" for a display).
    """
    backend = os.environ.get("GRADER_GL_BACKEND", "egl")
    # Mesa's on-disk shader cache skips compiling sources it has seen, and with it their warnings: a grader
    # must report the same diagnostics every time. Set MESA_SHADER_CACHE_DISABLE=false to opt back in.
    _default_env("MESA_SHADER_CACHE_DISABLE", "true")
    # llvmpipe JIT-compiles every new program (each student's, each reference and mistake variant) at its first
    # draw, and on grading-sized images that compile costs more than the draws: 128-bit vectors (llvmpipe's
    # default is the CPU's widest) make it cheaper, with the same pixels (tests/test_gl.py; CHANGELOG has the
    # measurements). The width is part of GL_RENDERER, so of the render cache's key. Set
    # LP_NATIVE_VECTOR_WIDTH (before the first context) to choose another.
    _default_env("LP_NATIVE_VECTOR_WIDTH", str(LLVMPIPE_VECTOR_WIDTH))
    # For the same reason, without LLVM's optimisation passes ("nopt"): each compile takes about half the time,
    # the draws longer (up to about twice with the heaviest student shaders), the pixels the same
    # (tests/test_gl.py). It is not in GL_RENDERER: driver_settings() puts it in the render cache's key. Set
    # GALLIVM_PERF ("" for llvmpipe's default) to choose otherwise.
    _default_env("GALLIVM_PERF", GALLIVM_PERF)
    try:
        # moderngl's stub types each **setting as a dict; glcontext takes the backend's name
        ctx = moderngl.create_standalone_context(backend=backend, require=require)  # type: ignore[arg-type]
    except Exception as exc:  # glcontext raises plain Exceptions with driver text
        raise GLUnavailableError(
            f"cannot create an OpenGL {require // 100}.{require % 100 // 10} core context with the "
            f"'{backend}' backend ({exc}); {_INSTALL_HINT}"
        ) from exc
    return ctx


_defaulted: set[str] = set()


def _default_env(name: str, value: str) -> None:
    """Set the driver variable `name` to `value` unless the user has (the process's children inherit it)."""
    if name not in os.environ:
        os.environ[name] = value
        _defaulted.add(name)


def user_environment() -> dict[str, str]:
    """The process's environment without the driver variables create_context set: what another program (an
    older grader run by `grader bench --baseline`) would have been started with."""
    return {k: v for k, v in os.environ.items() if k not in _defaulted}


def driver_settings() -> tuple[tuple[str, str], ...]:
    """(name, value) of each of DRIVER_VARIABLES ("" when unset): what, besides the GL strings, decides the code
    llvmpipe runs (the render cache's key has it)."""
    return tuple((name, os.environ.get(name, "")) for name in DRIVER_VARIABLES)


_shared: moderngl.Context | None = None
_shared_pid: int | None = None


def shared_context() -> moderngl.Context:
    """The process's one GL context, made by `create_context` on first use and kept until the process ends.

    Everything in a process that renders uses it (renderers made without a context, sandbox workers, the
    tests' fixtures): moderngl issues each call on whichever standalone context is current, so a second
    context in the same process -- made, used and released by a CLI command run in-process, say -- leaves the
    first one's objects unusable (GL_INVALID_OPERATION, wrong images) in whatever runs next."""
    global _shared, _shared_pid
    if _shared is None or _shared_pid != os.getpid():
        _shared, _shared_pid = create_context(), os.getpid()
    return _shared


def describe(ctx: moderngl.Context) -> dict[str, str]:
    """Vendor, renderer and version strings of a context (for reports and cache keys)."""
    return {k: str(ctx.info.get(k, "")) for k in ("GL_VENDOR", "GL_RENDERER", "GL_VERSION")}
