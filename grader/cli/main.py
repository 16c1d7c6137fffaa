"""The `grader` command line. Library errors become one-line messages and exit code 2 here, nowhere else."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Column, Table

from grader.cli.errors import err_console, reports_errors
from grader.cli.warm import NO_CACHE_HELP, cache_setting, warm

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Grade GPU-lighting shader coursework against reference lighting models.")
console = Console(soft_wrap=True)
TIMEOUT_HELP = ("seconds the student's program may take: its compile, link and draws on every scene (the grader's "
                "own work is not counted)")
GRADER_TIMEOUT_HELP = ("seconds the grader's own work may take per submission (references, diagnosis); at half of "
                       "it diagnosis stops, the scores are still given")
FLIP_HELP = "also compute each scene's FLIP perceptual error map (flip.png, metrics flip_mean): ~25 ms a scene"




@app.command()
@reports_errors
def scenes() -> None:
    """List the built-in scenes with the effects they call for."""
    from grader.spec.scene import builtin_scene_paths, load_scene

    table = Table("scene", "default model", "effects", "description")
    for name, path in builtin_scene_paths().items():
        scene = load_scene(path)
        table.add_row(name, str(scene.default_model), ", ".join(sorted(e.value for e in scene.effects)),
                      scene.description)
    console.print(table)


@app.command()
@reports_errors
def assignments(
    name: Annotated[Optional[str], typer.Argument(help="built-in assignment name or .toml file (default: all)")] = None,
    markdown: Annotated[bool, typer.Option("--markdown", help="print Markdown tables (docs/assignments.md)")] = False,
) -> None:
    """Each assignment's scenes (visibility, weight) and the known mistakes each scene catches.

    A cell is the points the mistake's reference variant loses on the scene: caught at >= 10 (bold), in brackets
    when not; blank where the mistake cannot show. Renders every applicable variant: a few seconds an assignment.
    """
    from grader.grading.coverage import CATCH_LOSS, assignment_coverage
    from grader.spec.assignments import builtin_assignments, resolve_assignment

    for a in [resolve_assignment(name)] if name else [resolve_assignment(n) for n in builtin_assignments()]:
        cov = assignment_coverage(a)
        rows = [[m] + ["" if m not in s.losses else f"{s.losses[m]:.0f}" if s.losses[m] >= CATCH_LOSS
                       else f"({s.losses[m]:.0f})" for s in cov.scenes] for m in cov.applicable]
        holes = cov.holes
        summary = (f"{len(cov.applicable) - len(holes)} of {len(cov.applicable)} applicable mistakes caught"
                   + (f"; not caught: {', '.join(holes)}" if holes else ""))
        title = f"{a.name} ({cov.model}): {a.title}"
        if markdown:
            heads = [f"{s.name} ({s.visibility}, ×{s.weight:g})" for s in cov.scenes]
            typer.echo(f"### {title}\n\n| mistake | " + " | ".join(heads) + " |\n" + "|---" * (len(heads) + 1) + "|")
            for row in rows:
                typer.echo("| " + " | ".join(row) + " |")
            typer.echo(f"\n{summary}\n")
            continue
        table = Table(Column("mistake", no_wrap=True), title=title, title_justify="left",
                      caption="points lost; (n): not caught, blank: cannot show there", caption_justify="left")
        for s in cov.scenes:
            table.add_column(f"{s.name}\n{s.visibility}, ×{s.weight:g}", justify="right", overflow="fold")
        for row in rows:
            table.add_row(row[0], *(f"[bold]{c}[/]" if c and not c.startswith("(") else c for c in row[1:]))
        console.print(table)
        console.print(summary, highlight=False)


@app.command()
@reports_errors
def render(
    scene: Annotated[str, typer.Argument(help="built-in scene name (see `grader scenes`) or path to a .toml")],
    out: Annotated[Path, typer.Option("--out", "-o", help="PNG file to write")],
    model: Annotated[Optional[str], typer.Option(help="SHADING or SHADING/SPECULAR, e.g. gouraud/phong")] = None,
    samples: Annotated[int, typer.Option(help="MSAA samples (0 = off)")] = 0,
    convention: Annotated[Optional[list[str]], typer.Option(
        help="a lighting convention NAME=VALUE, repeatable: specular_gating=none, spot_edge=smooth, "
             "renormalize=fragment, two_sided=true (docs/assignments.md)")] = None,
) -> None:
    """Render a scene with a reference lighting model to a PNG."""
    from grader.engine.render import Renderer
    from grader.imaging.images import save_png, to_uint8
    from grader.spec.conventions import parse_conventions
    from grader.spec.scene import LightingModel, resolve_scene

    s = resolve_scene(scene)
    lighting = (LightingModel.parse(model) if model else s.default_model).model_copy(
        update={"conventions": parse_conventions(convention or [])})
    with Renderer(samples=samples) as renderer:
        frame = renderer.render_reference(s, lighting)
    save_png(out, to_uint8(frame.rgb))
    console.print(f"{s.name} ({lighting}) -> {out}")


@app.command()
@reports_errors
def gallery(
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for one PNG per scene and model")] = Path("out"),
    hard: Annotated[bool, typer.Option(help="include scenes/hard/")] = False,
) -> None:
    """Render every built-in scene with its default model (the lecture's figures) into a folder."""
    from grader.engine.render import Renderer
    from grader.imaging.images import save_png, to_uint8
    from grader.spec.scene import builtin_scene_paths, load_scene

    out.mkdir(parents=True, exist_ok=True)
    with Renderer() as renderer:
        for name, path in builtin_scene_paths().items():
            if name.startswith("hard/") and not hard:
                continue
            scene = load_scene(path)
            frame = renderer.render_reference(scene)
            target = out / f"{name.replace('/', '_')}.png"
            save_png(target, to_uint8(frame.rgb))
            console.print(f"{name:28} {str(scene.default_model):20} -> {target}")


@app.command()
@reports_errors
def grade(
    path: Annotated[Path, typer.Argument(help="folder with a vertex and a fragment shader")],
    assignment: Annotated[str, typer.Option("--assignment", "-a", help="built-in name or .toml file")],
    profile: Annotated[str, typer.Option("--profile", "-p", help="built-in name or .toml file")] = "pv227",
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="folder for per-scene PNGs")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the result object as JSON")] = False,
    timeout: Annotated[float, typer.Option(min=0.1, help=TIMEOUT_HELP)] = 60.0,
    grader_timeout: Annotated[float, typer.Option(min=1.0, help=GRADER_TIMEOUT_HELP)] = 300.0,
    flip: Annotated[bool, typer.Option("--flip", help=FLIP_HELP)] = False,
    gradescope: Annotated[Optional[Path], typer.Option(
        "--gradescope", metavar="FILE", help="also write Gradescope's results.json (docs/batch.md)")] = None,
    prairielearn: Annotated[Optional[Path], typer.Option(
        "--prairielearn", metavar="FILE", help="also write PrairieLearn's results.json (docs/batch.md)")] = None,
    no_cache: Annotated[bool, typer.Option("--no-cache", help=NO_CACHE_HELP)] = False,
) -> None:
    """Grade one submission against an assignment (sandboxed), print a table or the JSON result.

    With --gradescope / --prairielearn, a submission without its shader files is written there as `invalid`
    (exit code 1) instead of being an argument error; points are scaled to the assignment's max_points.
    """
    import json

    from grader.grading.worker import grading_pool

    # The worker starts first: its interpreter imports the grading code and makes its GL context on the other
    # core while this process imports its own part and reads the inputs (a bad input kills it unused).
    with cache_setting(no_cache=no_cache), grading_pool(1, timeout_s=timeout,
                                                                  trusted_timeout_s=grader_timeout) as pool:
        from grader.cli.exports import invalid_result, write_exports
        from grader.core.errors import InputError
        from grader.grading.pipeline import GradeOptions
        from grader.grading.pipeline import grade as grade_submission
        from grader.grading.submissions import load_submission
        from grader.interface.profiles import load_profile
        from grader.spec.assignments import resolve_assignment

        a = resolve_assignment(assignment)
        prof = load_profile(profile)
        exporting = gradescope is not None or prairielearn is not None
        try:
            submission = load_submission(path)
        except InputError as err:
            if not exporting:
                raise
            write_exports(invalid_result(err, a, prof.name), a, gradescope=gradescope, prairielearn=prairielearn)
            err_console.print(f"[bold red]invalid:[/] {escape(str(err))}", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None
        result = grade_submission(submission, a, prof, pool=pool,
                                  options=GradeOptions(images=out is not None or exporting, flip=flip))
        # the result goes out while the worker writes the render cache's new entries (the pool's close waits)
        if exporting:
            write_exports(result, a, gradescope=gradescope, prairielearn=prairielearn)
        paths = {}
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            paths = result.write_images(out)
            (out / "result.json").write_text(json.dumps(result.to_dict(paths), indent=2))
            from grader.cli.result_view import write_out_guide
            write_out_guide(out, a, flip)
        if as_json:
            typer.echo(json.dumps(result.to_dict(paths), indent=2))
        else:
            from grader.cli.result_view import print_result
            print_result(result, console, assignment=a,
                         names={"vertex": submission.vertex_name, "fragment": submission.fragment_name})
    raise typer.Exit(0 if result.status == "graded" else 1)


@app.command()
@reports_errors
def batch(
    source: Annotated[Path, typer.Argument(help="folder with one folder per student (name = id), or a .zip")],
    assignment: Annotated[str, typer.Option("--assignment", "-a", help="built-in name or .toml file")],
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for results, exports and report.html")],
    profile: Annotated[str, typer.Option("--profile", "-p", help="built-in name or .toml file")] = "pv227",
    workers: Annotated[Optional[int], typer.Option(min=1, help="sandboxed workers (default: CPUs)")] = None,
    force: Annotated[bool, typer.Option(help="regrade submissions unchanged since the last run")] = False,
    timeout: Annotated[float, typer.Option(min=0.1, help=TIMEOUT_HELP)] = 60.0,
    grader_timeout: Annotated[float, typer.Option(min=1.0, help=GRADER_TIMEOUT_HELP)] = 300.0,
    flip: Annotated[bool, typer.Option("--flip", help=FLIP_HELP)] = False,
    no_cache: Annotated[bool, typer.Option("--no-cache", help=NO_CACHE_HELP)] = False,
) -> None:
    """Grade a class (resumable), write per-student results, exports and an HTML report (docs/batch.md)."""
    from grader.classroom.batch import run_batch
    from grader.cli.batch_ui import RichProgress, print_summary

    with cache_setting(no_cache=no_cache):
        summary = run_batch(source, assignment, out, profile_ref=profile, workers=workers, timeout_s=timeout,
                            grader_timeout_s=grader_timeout, force=force, flip=flip,
                            progress=RichProgress(err_console))
    print_summary(summary, console)


def _class_sizes(text: str) -> tuple[int, ...] | None:
    """--class-sizes "25,100,400" -> (25, 100, 400); "" -> None (the default)."""
    if not text.strip():
        return None
    try:
        sizes = tuple(int(part) for part in text.split(","))
    except ValueError:
        sizes = ()
    if not sizes or min(sizes) < 1:
        raise typer.BadParameter(f"expected positive whole numbers separated by commas, e.g. 25,100,400; got "
                                 f"{text!r}", param_hint="--class-sizes")
    return sizes


@app.command("compare")
@reports_errors
def compare_images(
    reference: Annotated[Path, typer.Argument(help="reference PNG")],
    student: Annotated[Path, typer.Argument(help="student PNG")],
    threshold: Annotated[float, typer.Option(help="per-pixel tolerance, display units 0..1")] = 4 / 255,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Per-pixel, edge-tolerant and FLIP metrics of two images (coverage from alpha)."""
    import json

    from grader.core.errors import InputError
    from grader.imaging.compare import compare, score_scene
    from grader.imaging.images import load_png

    ref_rgb, ref_cov = load_png(reference)
    stu_rgb, stu_cov = load_png(student)
    if ref_rgb.shape != stu_rgb.shape:
        raise InputError(f"image is {stu_rgb.shape[1]}x{stu_rgb.shape[0]} but the reference is "
                         f"{ref_rgb.shape[1]}x{ref_rgb.shape[0]}", file=str(student))
    metrics = compare(ref_rgb, ref_cov, stu_rgb, stu_cov, threshold=threshold).metrics
    score, values = score_scene(metrics), metrics.to_dict()
    if as_json:
        typer.echo(json.dumps({"score": score, "metrics": values}, indent=2))
        return
    table = Table("metric", "value")
    for k, v in values.items():
        table.add_row(k, f"{v:.6g}" if isinstance(v, float) else str(v))
    table.add_row("score", f"{score:.2f}")
    console.print(table)


@app.command()
@reports_errors
def serve(
    host: Annotated[Optional[str], typer.Option(help="interface to listen on (default: GRADER_HOST, 127.0.0.1)")] = None,
    port: Annotated[Optional[int], typer.Option(help="TCP port (default: GRADER_PORT, 8000)")] = None,
    data: Annotated[Optional[Path], typer.Option("--data", metavar="DIR", help="data folder: database, images, "
                                                 "instructor token (default: GRADER_DATA_DIR, else ./data)")] = None,
    course: Annotated[Optional[Path], typer.Option("--course", metavar="DIR", help="course folder: its "
                                                   "assignments/*.toml and profiles/*.toml are offered besides the "
                                                   "built-in ones (default: GRADER_COURSE_DIR)")] = None,
) -> None:
    """Run the HTTP grading service (settings: GRADER_* environment variables, docs/service.md)."""
    from grader.cli.service import serve as run_service

    run_service(host=host, port=port, data=data, course=course)


@app.command()
@reports_errors
def bench(
    quick: Annotated[bool, typer.Option(help="a small corpus and grid: a smoke run that checks every part runs")] = False,
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for bench.md, bench.png and bench.json")] = Path("docs"),
    corpus: Annotated[Path, typer.Option(help="the submissions graded: a folder laid out as tests/students of a "
                                              "source checkout (<assignment>/<case>/ shaders)")] = Path(
                                                  "tests/students"),
    floors_only: Annotated[Path | None, typer.Option(
        "--floors-only", metavar="FILE", help="measure only the speed floors and write them to this JSON file (how "
                                              "the package's bench/baseline.json was recorded)")] = None,
    scaling_only: Annotated[Path | None, typer.Option(
        "--scaling-only", metavar="FILE", help="measure only the grade/student-program ratio and the generated "
                                               "classes; write them to this JSON file (and FILE's .md)")] = None,
    class_sizes: Annotated[str, typer.Option(help="sizes of the generated classes, comma-separated "
                                                  "(default 25,100,400; --quick 2,4)")] = "",
    coldstart_only: Annotated[Path | None, typer.Option(
        "--coldstart-only", metavar="FILE", help="measure only the fresh-process grades (render cache off, cold, "
                                                 "warm) into this JSON file and print their table")] = None,
    baseline: Annotated[str | None, typer.Option(
        "--baseline", metavar="REV|DIR", help="the fresh-process grades also by another grader: a source checkout, "
                                              "or a git revision of this folder's repository (issue 12's cold "
                                              "floor: ea63553, the grader before the render cache)")] = None,
) -> None:
    """Accuracy vs time: sweep the grading settings over a fixed corpus, time it, check the speed floors."""
    from grader.bench.run import run as run_bench
    from grader.bench.run import run_floors_only

    if coldstart_only is not None:
        from grader.bench.coldstart import run_coldstart_only, section
        cold = run_coldstart_only(coldstart_only, corpus=corpus, quick=quick, baseline=baseline,
                                  progress=lambda m: err_console.print(f"bench: {m}", highlight=False))
        typer.echo("\n".join(section(cold)))
        return
    sizes = _class_sizes(class_sizes)
    if scaling_only is not None:
        from grader.bench.run import run_scaling_only
        run_scaling_only(scaling_only, corpus=corpus, quick=quick, class_sizes=sizes,
                         progress=lambda message: err_console.print(f"bench: {message}", highlight=False))
        console.print(f"{scaling_only}, {scaling_only.with_suffix('.md')}", highlight=False)
        return
    if floors_only is not None:
        run_floors_only(floors_only, corpus=corpus, quick=quick)
        console.print(str(floors_only), highlight=False)
        return
    data = run_bench(corpus=corpus, quick=quick, out=out, class_sizes=sizes, baseline=baseline,
                     progress=lambda message: err_console.print(f"bench: {message}", highlight=False))
    console.print(f"{out / 'bench.md'}, {out / 'bench.png'} ({data['seconds']:.0f} s)", highlight=False)


from grader.cli.service import students_app  # noqa: E402 - light: imports what it needs when a command runs
from grader.cli.worker import worker  # noqa: E402 - light, as above

app.add_typer(students_app, name="students")
from grader.cli.kit import kit_app  # noqa: E402

app.add_typer(kit_app, name="kit")
app.command(help=worker.__doc__)(worker)
from grader.cli.profile import profile_app  # noqa: E402 - light, like students_app

app.add_typer(profile_app, name="profile")
app.command()(warm)


def main() -> None:  # pragma: no cover - console entry point
    app()
