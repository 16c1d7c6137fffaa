"""Where the package's data lives: grader/data/ (scenes, assignments, profiles, shaders), inside the package.

Read through importlib.resources so a wheel install finds it wherever site-packages is; the package is always
installed as files (never zipped), so a real folder is returned and ordinary Path operations work.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def data_dir(name: str) -> Path:
    """The folder grader/data/NAME as a filesystem path."""
    path = Path(str(files("grader.data") / name))
    if not path.is_dir():
        raise FileNotFoundError(f"package data folder missing: {path} (a broken install?)")
    return path
