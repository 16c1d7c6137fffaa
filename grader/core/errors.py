"""Typed errors raised by the library. Only the CLI and the API turn them into messages and exit codes."""

from __future__ import annotations


class GraderError(Exception):
    """Base of every error the library raises on purpose."""


class GLUnavailableError(GraderError):
    """No OpenGL context could be created (missing EGL / Mesa driver)."""


class InputError(GraderError):
    """Bad input data: names the file, the field (or line) and what is wrong."""

    def __init__(self, message: str, *, file: str | None = None, field: str | None = None,
                 line: int | None = None) -> None:
        self.file = file
        self.field = field
        self.line = line
        self.detail = message
        where = ": ".join(p for p in (
            file if line is None else f"{file}:{line}" if file else f"line {line}",
            field,
        ) if p)
        super().__init__(f"{where}: {message}" if where else message)


class SceneError(InputError):
    """A scene file is missing, malformed or fails validation."""


class ShaderError(GraderError):
    """A GLSL program failed to compile or link; carries parsed diagnostics."""

    def __init__(self, message: str, diagnostics: list | None = None) -> None:
        self.diagnostics = list(diagnostics or [])
        super().__init__(message)


class DatabaseSchemaError(GraderError):
    """The service's database cannot be used by this release: newer, not a grader database, or not upgraded."""
