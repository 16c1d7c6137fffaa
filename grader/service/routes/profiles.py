"""Interface profiles a submission may name."""

from __future__ import annotations

from fastapi import APIRouter

from grader.service import catalog
from grader.service.schemas import ProfileInfo

router = APIRouter(prefix="/api/profiles", tags=["profiles"])


@router.get("", response_model=list[ProfileInfo])
def list_profiles() -> list[ProfileInfo]:
    """List the service's interface profiles (built-in and the course folder's)."""
    out: list[ProfileInfo] = []
    for name in catalog.profile_names():
        p = catalog.profile(name)
        if p is None:  # cannot happen: the name is one of the service's
            raise RuntimeError(f"profile '{name}' is missing")
        out.append(ProfileInfo(name=name, source=catalog.source("profile", name), description=p.description,
                               glsl_version=p.glsl_version))
    return out
