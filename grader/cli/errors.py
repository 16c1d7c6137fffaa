"""What every command-line entry point shares: library errors become one-line messages and exit code 2."""

from __future__ import annotations

import functools

import typer
from rich.console import Console

from grader.core.errors import GraderError

err_console = Console(stderr=True)


def reports_errors(fn):
    """Decorate a typer command so a GraderError prints `error: ...` on stderr and exits with 2."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except GraderError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
    return wrapper
