"""The `grader` command line. Library errors become one-line messages and exit code 2 here, nowhere else."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from .errors import GraderError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Grade GPU-lighting shader coursework against reference lighting models.")
console = Console(soft_wrap=True)
err_console = Console(stderr=True)


def _reports_errors(fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except GraderError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
    return wrapper


@app.command()
@_reports_errors
def scenes() -> None:
    """List the built-in scenes with the effects they call for."""
    from .scene import builtin_scene_paths, load_scene

    table = Table("scene", "default model", "effects", "description")
    for name, path in builtin_scene_paths().items():
        scene = load_scene(path)
        table.add_row(name, str(scene.default_model), ", ".join(sorted(e.value for e in scene.effects)),
                      scene.description)
    console.print(table)


@app.command()
@_reports_errors
def render(
    scene: Annotated[str, typer.Argument(help="built-in scene name (see `grader scenes`) or path to a .toml")],
    out: Annotated[Path, typer.Option("--out", "-o", help="PNG file to write")],
    model: Annotated[Optional[str], typer.Option(help="SHADING[/SPECULAR], e.g. gouraud/phong")] = None,
    samples: Annotated[int, typer.Option(help="MSAA samples (0 = off)")] = 0,
) -> None:
    """Render a scene with a reference lighting model to a PNG."""
    from .images import save_png, to_uint8
    from .render import Renderer
    from .scene import LightingModel, resolve_scene

    s = resolve_scene(scene)
    lighting = LightingModel.parse(model) if model else s.default_model
    with Renderer(samples=samples) as renderer:
        frame = renderer.render_reference(s, lighting)
    save_png(out, to_uint8(frame.rgb))
    console.print(f"{s.name} ({lighting}) -> {out}")


@app.command()
@_reports_errors
def gallery(
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for one PNG per scene and model")] = Path("out"),
    hard: Annotated[bool, typer.Option(help="include scenes/hard/")] = False,
) -> None:
    """Render every built-in scene with its default model (the lecture's figures) into a folder."""
    from .images import save_png, to_uint8
    from .render import Renderer
    from .scene import builtin_scene_paths, load_scene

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


def main() -> None:  # pragma: no cover - console entry point
    app()
