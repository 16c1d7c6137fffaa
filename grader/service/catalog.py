"""What a submission may name: the built-in assignments and interface profiles (never a server-side path)."""

from __future__ import annotations

from functools import lru_cache

from grader.interface.profiles import DEFAULT_PROFILE, Profile, builtin_profile_paths, load_profile
from grader.spec.assignments import Assignment, builtin_assignments, resolve_assignment

__all__ = ["DEFAULT_PROFILE", "assignment", "assignment_names", "profile", "profile_names"]


def assignment_names() -> list[str]:
    return list(builtin_assignments())


def profile_names() -> list[str]:
    return list(builtin_profile_paths())


@lru_cache(maxsize=None)
def _assignment(name: str) -> Assignment:
    a = resolve_assignment(name)
    a.loaded_scenes  # noqa: B018 - load the scene files once
    return a


@lru_cache(maxsize=None)
def _profile(name: str) -> Profile:
    return load_profile(name)


def assignment(name: str) -> Assignment | None:
    """The built-in assignment of that name (loaded once), or None."""
    return _assignment(name) if name in builtin_assignments() else None


def profile(name: str) -> Profile | None:
    """The built-in profile of that name (loaded once), or None."""
    return _profile(name) if name in builtin_profile_paths() else None
