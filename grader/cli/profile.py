"""`grader profile draft`: a profile drafted from a course's own working program (grader.interface.draft)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Annotated

import typer

from grader.cli.errors import err_console, reports_errors

profile_app = typer.Typer(no_args_is_help=True, help="Interface profiles: draft one from a course's own shaders.")


@profile_app.command()
@reports_errors
def draft(
    folder: Annotated[Path, typer.Argument(help="folder with a working vertex and fragment shader (the course's "
                                                "template or a correct solution)")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="write the profile here (default: print)")] = None,
    name: Annotated[str | None, typer.Option(help="the profile's name (default: the folder's name)")] = None,
) -> None:
    """Draft a profile: every active input, output, uniform and block of the program mapped to its most likely
    quantity, `# unsure: ...` where the guess needs checking. Edit those lines, then grade a correct submission."""
    from grader.engine.compiler import compile_program
    from grader.engine.gl import shared_context
    from grader.grading.submissions import find_shaders
    from grader.interface.draft import draft_profile
    from grader.interface.profiles import parse_profile

    vertex, fragment = find_shaders(folder)
    vs, fs = vertex.read_text(encoding="utf-8"), fragment.read_text(encoding="utf-8")
    version = re.search(r"^\s*#\s*version\s+(\d+)", vs, re.M)
    ctx = shared_context()
    program, _ = compile_program(ctx, vs, fs, vertex_name=vertex.name, fragment_name=fragment.name)
    try:
        result = draft_profile(ctx, program, name=name or folder.resolve().name,
                               source=f"{folder.name}/ ({vertex.name}, {fragment.name})",
                               glsl_version=int(version.group(1)) if version else None, sources=(vs, fs))
        profile = parse_profile(tomllib.loads(result.text), source=str(out or "draft"))
        problems = profile.check(ctx, program, vertex_source=vs, fragment_source=fs)
    finally:
        program.release()
    if out is None:
        typer.echo(result.text, nl=False)
    else:
        out.write_text(result.text, encoding="utf-8")
    where = f"{out}: " if out else ""
    err_console.print(f"{where}{result.unsure} line(s) marked unsure; the draft "
                      + ("binds the program." if not problems else "does not bind the program yet:\n  - "
                         + "\n  - ".join(problems)), highlight=False, soft_wrap=True)
