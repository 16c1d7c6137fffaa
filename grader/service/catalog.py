"""What a submission may name: the service's assignments (the built-in ones, or the files of
GRADER_ASSIGNMENTS_DIR) and the built-in interface profiles (never a path a client gives)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from grader.interface.profiles import DEFAULT_PROFILE, Profile, builtin_profile_paths, load_profile
from grader.spec.assignments import Assignment, builtin_assignments, load_assignment

__all__ = ["DEFAULT_PROFILE", "assignment", "assignment_names", "profile", "profile_names", "use_assignments_dir"]

_assignments_dir: Path | None = None


def use_assignments_dir(folder: Path | None) -> None:
    """Offer the assignment files of `folder` (None: the built-in ones); loaded again when next asked for."""
    global _assignments_dir
    _assignments_dir = folder
    _assignment.cache_clear()


def _assignment_files() -> dict[str, Path]:
    if _assignments_dir is None:
        return builtin_assignments()
    return {p.stem: p for p in sorted(_assignments_dir.glob("*.toml"))}


def assignment_names() -> list[str]:
    return list(_assignment_files())


def profile_names() -> list[str]:
    return list(builtin_profile_paths())


@lru_cache(maxsize=None)
def _assignment(name: str) -> Assignment:
    a = load_assignment(_assignment_files()[name])
    a.loaded_scenes  # noqa: B018 - load the scene files once
    return a


@lru_cache(maxsize=None)
def _profile(name: str) -> Profile:
    return load_profile(name)


def assignment(name: str) -> Assignment | None:
    """The service's assignment of that name (loaded once), or None."""
    return _assignment(name) if name in _assignment_files() else None


def profile(name: str) -> Profile | None:
    """The built-in profile of that name (loaded once), or None."""
    return _profile(name) if name in builtin_profile_paths() else None
