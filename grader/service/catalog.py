"""What a submission may name: the service's assignments and interface profiles, never a path a client gives.

Assignments: the built-in ones (or, instead, the files of GRADER_ASSIGNMENTS_DIR), plus the course folder's
`assignments/*.toml`. Profiles: the built-in ones plus the course folder's `profiles/*.toml`. A course file
named like a built-in one replaces it (the log says so). Names are the files' stems. Every file is loaded and
checked once, at start (`use`): a bad one stops the server with an error naming the file and the field, so an
instructor learns at start, not from a student's failed submission.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

from grader.core.errors import InputError
from grader.interface.profiles import DEFAULT_PROFILE, Profile, builtin_profile_paths, load_profile_file
from grader.spec.assignments import Assignment, builtin_assignments, load_assignment

__all__ = ["DEFAULT_PROFILE", "assignment", "assignment_names", "profile", "profile_names", "source", "use"]

log = logging.getLogger("grader.service")

Source = Literal["built-in", "course"]


@dataclass(frozen=True)
class _Config:
    assignments_dir: Path | None = None
    course_dir: Path | None = None


_config = _Config()
_checked: _Config | None = None  # the configuration whose files `use` has loaded and checked


def _course_files(sub: str) -> dict[str, Path]:
    if _config.course_dir is None:
        return {}
    return {p.stem: p for p in sorted((_config.course_dir / sub).glob("*.toml")) if p.is_file()}


def _assignment_files() -> dict[str, Path]:
    base = builtin_assignments() if _config.assignments_dir is None else {
        p.stem: p for p in sorted(_config.assignments_dir.glob("*.toml"))}
    return {**base, **_course_files("assignments")}


def _profile_files() -> dict[str, Path]:
    return {**builtin_profile_paths(), **_course_files("profiles")}


def use(assignments_dir: Path | None = None, course_dir: Path | None = None) -> None:
    """Offer these folders' files (None, None: the built-in ones), each loaded and checked now: an InputError
    (AssignmentError, ProfileError, SceneError) naming the file and the field when one is bad."""
    global _config, _checked
    if course_dir is not None:
        course_dir = course_dir.expanduser().resolve()
        if not course_dir.is_dir():
            raise InputError("not a folder (the course folder holds assignments/*.toml and profiles/*.toml)",
                             file=str(course_dir), field="GRADER_COURSE_DIR (--course)")
        if not any((course_dir / sub).is_dir() for sub in ("assignments", "profiles")):
            raise InputError("not a course folder: it has neither an assignments/ nor a profiles/ folder of "
                             "*.toml files", file=str(course_dir), field="GRADER_COURSE_DIR (--course)")
    if _checked == _Config(assignments_dir, course_dir):
        return  # (the server's start-up after `grader serve`'s own check)
    _config = _Config(assignments_dir, course_dir)
    _assignment.cache_clear()
    _profile.cache_clear()
    builtin_names = set(builtin_assignments()) | set(builtin_profile_paths())
    for kind, files, load in (("profile", _course_files("profiles"), _profile),
                              ("assignment", _course_files("assignments"), _assignment)):
        for name, path in files.items():
            try:
                load(name)  # a bad file: its error names it and the field
            except InputError as err:
                if err.file != name:
                    raise
                raise type(err)(err.detail, file=str(path), field=err.field) from None  # its path, not its name
            log.info("course %s '%s' from %s%s", kind, name, path,
                     " (replaces the built-in one)" if name in builtin_names else "")
    for name in assignment_names():
        _assignment(name)
    _checked = _config


def source(kind: Literal["assignment", "profile"], name: str) -> Source:
    return "course" if name in _course_files("assignments" if kind == "assignment" else "profiles") else "built-in"


def assignment_names() -> list[str]:
    return list(_assignment_files())


def profile_names() -> list[str]:
    return list(_profile_files())


@lru_cache(maxsize=None)
def _assignment(name: str) -> Assignment:
    a = load_assignment(_assignment_files()[name])
    a.loaded_scenes  # noqa: B018 - load the scene files once
    return a


@lru_cache(maxsize=None)
def _profile(name: str) -> Profile:
    return load_profile_file(_profile_files()[name])


def assignment(name: str) -> Assignment | None:
    """The service's assignment of that name (loaded once), or None."""
    return _assignment(name) if name in _assignment_files() else None


def profile(name: str) -> Profile | None:
    """The service's profile of that name (loaded once), or None."""
    return _profile(name) if name in _profile_files() else None
