"""The wheel on its own: built from the sources, installed with its declared dependencies into a fresh venv (no
system site-packages, not this checkout), and used from a folder outside the checkout. Catches package data left
out of the wheel, a dependency missing from pyproject.toml, and code that reads files beside the checkout.

Slow (about a minute; most of it pip installing the dependencies from its cache, see docs/development.md).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import typer

from grader import __version__
from grader.cli.main import app

ROOT = Path(__file__).resolve().parent.parent
# what the build needs from the checkout (the rest, and anything generated, stays out)
SOURCES = ("pyproject.toml", "README.md", "grader")
GENERATED = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")

pytestmark = pytest.mark.slow


def _run(cmd: list[str | Path], cwd: Path, env: dict[str, str], timeout: float = 300) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd} exited {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc


def _command_paths() -> list[list[str]]:
    """Every command and subcommand of the CLI, as argument lists (e.g. ['students', 'add'])."""
    paths: list[list[str]] = []

    def walk(command, prefix: list[str]) -> None:
        paths.append(prefix)
        for name, sub in sorted(getattr(command, "commands", {}).items()):
            walk(sub, [*prefix, name])

    walk(typer.main.get_command(app), [])
    return paths


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path, dict[str, str]]:
    """(fresh venv's bin folder, a folder outside the checkout, environment) with the wheel installed."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    for name in SOURCES:  # a clean copy: setuptools' build/ folder keeps stale files that would hide omissions
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=GENERATED)
        else:
            shutil.copy2(path, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["COLUMNS"] = "200"  # rich tables wide enough that scene names are not cut
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    pip = [sys.executable, "-m", "pip"]
    _run([*pip, "wheel", "--no-deps", "-q", "-w", base / "dist", src], cwd=base, env=env)
    wheels = list((base / "dist").glob("*.whl"))
    assert [w.name for w in wheels] == [f"shader_grader-{__version__}-py3-none-any.whl"]
    # a real venv without pip of its own (ensurepip costs ~10 s); this venv's pip installs into it
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=base, env=env)
    _run([*pip, "--python", venv / "bin" / "python", "install", "-q", wheels[0]], cwd=base, env=env, timeout=600)
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    return venv / "bin", elsewhere, env


def test_installed_package_is_the_wheel_not_this_checkout(installed):
    bin_dir, elsewhere, env = installed
    out = _run([bin_dir / "python", "-c", "import grader; print(grader.__file__, grader.__version__)"],
               cwd=elsewhere, env=env).stdout.split()
    assert Path(out[0]).is_relative_to(bin_dir.parent) and not Path(out[0]).is_relative_to(ROOT)
    assert out[1] == __version__


def test_scenes_lists_the_built_in_scenes(installed):
    bin_dir, elsewhere, env = installed
    out = _run([bin_dir / "grader", "scenes"], cwd=elsewhere, env=env).stdout
    expected = sorted(p.stem for p in (ROOT / "grader" / "data" / "scenes").glob("*.toml"))
    assert len(expected) > 20
    listed = [name for name in expected if f" {name} " in out]
    assert listed == expected


def test_grades_an_example_from_another_folder(installed):
    bin_dir, elsewhere, env = installed
    shutil.copytree(ROOT / "examples" / "diffuse-class" / "carol", elsewhere / "carol")
    proc = subprocess.run([str(bin_dir / "grader"), "grade", "carol", "--assignment", "diffuse", "--json"],
                          cwd=elsewhere, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    # examples/README.md: carol forgot to renormalise after the normal matrix (2 of 4 scenes right)
    assert result["status"] == "graded" and result["assignment"] == "diffuse"
    assert result["score"] == pytest.approx(50.0, abs=0.01)
    diagnosed = {s["diagnosis"]["mistake_id"] for s in result["scenes"] if s["diagnosis"]}
    assert diagnosed == {"no-vertex-renormalize"}


def test_help_of_every_command(installed):
    bin_dir, elsewhere, env = installed
    top = _run([bin_dir / "grader", "--help"], cwd=elsewhere, env=env).stdout
    paths = _command_paths()
    for path in paths:
        if len(path) == 1:
            assert path[0] in top
    # the subcommands' help through the installed app in one process (a process per command costs ~1 s each)
    script = textwrap.dedent(f"""
        import json
        import typer.main
        from typer.testing import CliRunner
        from grader.cli.main import app
        runner = CliRunner()
        out = {{}}
        for path in {paths!r}:
            r = runner.invoke(app, [*path, "--help"], env={{"COLUMNS": "200"}})
            out[" ".join(path)] = [r.exit_code, r.output]
        print(json.dumps(out))
    """)
    helps = json.loads(_run([bin_dir / "python", "-c", script], cwd=elsewhere, env=env).stdout)
    assert sorted(helps) == sorted(" ".join(p) for p in paths) and len(paths) > 10
    for name, (code, output) in helps.items():
        assert code == 0, f"grader {name} --help exited {code}:\n{output}"
        assert "Usage:" in output, f"grader {name} --help:\n{output}"
