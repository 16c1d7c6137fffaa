"""What every command-line entry point shares: library errors become one-line messages and exit code 2."""

from __future__ import annotations

import functools

import typer
from rich.console import Console
from rich.markup import escape

from grader.core.errors import GraderError

err_console = Console(stderr=True)


def reports_errors(fn):
    """Decorate a typer command so a GraderError prints `error: ...` on stderr and exits with 2."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except GraderError as exc:
            # the message is text, not markup: "SHADING[/SPECULAR]" or a student's "[x]" must print as written
            err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
    return wrapper
