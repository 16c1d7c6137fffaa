"""Reading the project's TOML data files (scenes, assignments, profiles) with errors that name file and line."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from grader.core.errors import InputError


def read_toml(path: str | Path, error: type[InputError], what: str) -> dict:
    """The decoded table of a TOML file; a missing file, non-UTF-8 text or bad TOML raises `error`."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise error(f"no such {what} file", file=str(path)) from None
    except IsADirectoryError:
        raise error(f"is a directory, not a {what} file", file=str(path)) from None
    except UnicodeDecodeError as err:
        raise error(f"not UTF-8 text (byte {err.start})", file=str(path)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        m = re.search(r"\(at line (\d+), column \d+\)", str(err))
        raise error(f"invalid TOML: {err}", file=str(path), line=int(m.group(1)) if m else None) from None
