"""`--help` of every command and subcommand prints (rich reads help texts as markup: `[/SPECULAR]` once ended
`grader render --help` in a MarkupError), and no help text holds anything rich would take as markup and eat."""

from __future__ import annotations

import click
import pytest
import typer
from rich.text import Text
from typer.testing import CliRunner

from grader.cli.main import app

runner = CliRunner()


def _commands() -> list[tuple[list[str], click.Command]]:
    out: list[tuple[list[str], click.Command]] = []

    def walk(command: click.Command, prefix: list[str]) -> None:
        out.append((prefix, command))
        for name, sub in sorted(getattr(command, "commands", {}).items()):
            walk(sub, [*prefix, name])

    walk(typer.main.get_command(app), [])
    return out


COMMANDS = _commands()


def test_the_walk_finds_the_subcommands():
    paths = {" ".join(p) for p, _ in COMMANDS}
    assert {"", "grade", "render", "batch", "students add", "kit gradescope", "kit prairielearn"} <= paths


@pytest.mark.parametrize("path", [p for p, _ in COMMANDS], ids=lambda p: " ".join(p) or "grader")
def test_help_of_every_command_prints(path):
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage:" in result.output and "Traceback" not in result.output


@pytest.mark.parametrize("path, command", COMMANDS, ids=lambda x: " ".join(x) if isinstance(x, list) else "")
def test_help_texts_hold_no_markup_rich_would_eat(path, command):
    texts = [command.help or "", command.short_help or ""]
    texts += [getattr(p, "help", None) or "" for p in command.params]
    for text in texts:
        assert Text.from_markup(text).plain == text, f"{' '.join(path)}: rich would print {text!r} differently"
