"""Where the package's data lives: grader/data/ (scenes, assignments, profiles, shaders), inside the package.

Read through importlib.resources so a wheel install finds it wherever site-packages is; the package is always
installed as files (never zipped), so a real folder is returned and ordinary Path operations work.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from grader.core.errors import InputError


def data_dir(name: str) -> Path:
    """The folder grader/data/NAME as a filesystem path."""
    path = Path(str(files("grader.data") / name))
    if not path.is_dir():
        raise FileNotFoundError(f"package data folder missing: {path} (a broken install?)")
    return path


def builtin_or_file(name_or_path: str | Path, builtins: dict[str, Path], what: str,
                    error: type[InputError]) -> Path:
    """The file of a built-in NAME (scene, assignment, profile), else `name_or_path` as a file path when it is
    a .toml or exists; `error` naming the built-in ones otherwise."""
    key = str(name_or_path)
    if key in builtins:
        return builtins[key]
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return path
    raise error(f"unknown {what} '{key}': not a built-in {what} ({', '.join(builtins)}) nor a file")
