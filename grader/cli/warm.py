"""`grader warm`: fill the persistent render cache ahead of time; `--no-cache` of `grader grade` / `batch`."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from grader.cli.errors import err_console, reports_errors

console = Console(soft_wrap=True)
NO_CACHE_HELP = ("do not read or write the persistent render cache (GRADER_CACHE_DIR, default ~/.cache/grader; "
                 "`grader warm`)")


@contextmanager
def cache_setting(*, no_cache: bool = False, cache_dir: Path | None = None) -> Iterator[None]:
    """GRADER_CACHE_DIR for the sandboxed workers started inside the block (they read it when they start): `off`
    with `no_cache`, `cache_dir` when given, else as it is. Checks GRADER_CACHE_MAX_MB at the edge."""
    from grader.engine.framestore import ENV_DIR, OFF, max_bytes_setting

    max_bytes_setting()  # an InputError naming the variable, before any worker starts
    value = OFF if no_cache else str(cache_dir.expanduser().resolve()) if cache_dir is not None else None
    if value is None:
        yield
        return
    before = os.environ.get(ENV_DIR)
    os.environ[ENV_DIR] = value
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(ENV_DIR, None)
        else:
            os.environ[ENV_DIR] = before


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


@reports_errors
def warm(
    assignment: Annotated[list[str] | None, typer.Option(
        "--assignment", "-a", help="built-in name or .toml file (repeatable)")] = None,
    all_: Annotated[bool, typer.Option("--all", help="every built-in assignment")] = False,
    cache_dir: Annotated[Path | None, typer.Option(
        "--cache-dir", help="the cache folder (default: GRADER_CACHE_DIR, else ~/.cache/grader; a service's is "
                            "DATA/render-cache)")] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="worker processes (default: CPUs)")] = None,
) -> None:
    """Fill the render cache with every reference and mistake-variant image grading the assignments may need.

    A fresh process (`grader grade`, a Gradescope or PrairieLearn container, a restarted service) then compiles
    no reference program. Run it where grading runs: entries are keyed by the GL driver too.
    """
    import os as _os

    from grader.core.errors import InputError
    from grader.engine.framestore import FrameStore, cache_dir_setting, max_bytes_setting, user_cache_dir
    from grader.grading.warming import warm as warm_assignments
    from grader.grading.worker import grading_pool
    from grader.spec.assignments import builtin_assignments, resolve_assignment

    if bool(assignment) == all_:
        raise InputError("name the assignments to warm (--assignment NAME, repeatable) or pass --all")
    chosen = [resolve_assignment(n) for n in (builtin_assignments() if all_ else assignment or [])]
    with cache_setting(cache_dir=cache_dir):
        directory = cache_dir_setting(user_cache_dir())
        if directory is None:
            raise InputError("the render cache is off: there is nothing to warm", field="GRADER_CACHE_DIR")
        n = workers or _os.cpu_count() or 1
        with grading_pool(n, timeout_s=3600.0) as pool:
            report = warm_assignments(pool, chosen, progress=lambda m: err_console.print(f"warm: {m}",
                                                                                       highlight=False))
    folder = FrameStore(directory, environment=(), max_bytes=max_bytes_setting())
    console.print(f"{report.written} entries written ({_size(report.bytes_written)}), {report.present} already "
                  f"there, in {report.seconds:.1f} s; {directory} holds {folder.count()} entries, "
                  f"{_size(folder.size_bytes())} (bound {_size(folder.max_bytes)})", highlight=False)
