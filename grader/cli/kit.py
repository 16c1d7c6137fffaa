"""`grader kit gradescope|prairielearn`: an assignment packaged as a platform's autograder (docs/kits.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from grader.cli.errors import reports_errors

kit_app = typer.Typer(no_args_is_help=True, help="Package an assignment as a Gradescope or PrairieLearn "
                                                  "autograder (docs/kits.md).")
console = Console(soft_wrap=True, highlight=False)

ASSIGNMENT = typer.Option("--assignment", "-a", help="built-in name or .toml file")
PROFILE = typer.Option("--profile", "-p", help="built-in name or .toml file")
WHEEL = typer.Option("--wheel", metavar="FILE", help="the grader wheel to ship (shader_grader-*.whl; default: "
                                                     "built from this source checkout with pip wheel)")


@kit_app.command()
@reports_errors
def gradescope(
    assignment: Annotated[str, ASSIGNMENT],
    out: Annotated[Path, typer.Option("--out", "-o", help="the zip to write")] = Path("autograder.zip"),
    profile: Annotated[str, PROFILE] = "pv227",
    wheel: Annotated[Path | None, WHEEL] = None,
    timeout: Annotated[float, typer.Option(min=1.0, help="seconds one submission may take")] = 60.0,
) -> None:
    """Write a Gradescope autograder zip: setup.sh (Python, Mesa's EGL driver, the grader, a warm render cache)
    and run_autograder (per-scene tests, the assignment's visibility, images)."""
    from grader.classroom.kits import gradescope_kit

    gradescope_kit(assignment, out, profile_ref=profile, wheel=wheel, timeout_s=timeout)
    console.print(f"{out}: upload it as the autograder of a Gradescope programming assignment (docs/kits.md)")


@kit_app.command()
@reports_errors
def prairielearn(
    assignment: Annotated[str, ASSIGNMENT],
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for image/ and questions/")] = Path("prairielearn"),
    profile: Annotated[str, PROFILE] = "pv227",
    wheel: Annotated[Path | None, WHEEL] = None,
    image: Annotated[str, typer.Option(help="the Docker image name the question uses")] = "shader-grader-prairielearn",
    timeout: Annotated[float, typer.Option(min=1.0, help="seconds one submission may take (PrairieLearn "
                                                         "gives a job 30 s)")] = 20.0,
) -> None:
    """Write a PrairieLearn external-grader image recipe (OUT/image/) and an example question (OUT/questions/)."""
    from grader.classroom.kits import prairielearn_kit

    question = prairielearn_kit(assignment, out, profile_ref=profile, wheel=wheel, image=image, timeout_s=timeout)
    console.print(f"{out / 'image'}: docker build -t {image} {out / 'image'} (then push it; docs/kits.md)")
    console.print(f"{question}: copy it into your course's questions/ folder")
