"""Assignments: what a student may see of them (visible scenes only); the instructor sees every scene."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from grader.service import catalog
from grader.service.deps import OptionalPrincipalDep
from grader.service.errors import APIError
from grader.service.schemas import AssignmentDetail, AssignmentScene, AssignmentSummary
from grader.service.text import shown
from grader.spec.assignments import Assignment

router = APIRouter(prefix="/api/assignments", tags=["assignments"])


def _known(name: str) -> Assignment:
    a = catalog.assignment(name)
    if a is None:
        raise APIError(404, f"unknown assignment '{shown(name)}': built-in ones are "
                            f"{', '.join(catalog.assignment_names())}", field="name")
    return a


def _summary(name: str, a: Assignment) -> dict[str, Any]:
    visible = sum(1 for entry in a.scenes if entry.visibility == "visible")
    return {"name": name, "title": a.title, "description": a.description, "model": a.model,
            "visible_scenes": visible, "hidden_scenes": len(a.scenes) - visible, "hidden_view": a.hidden_view,
            "hidden_release": a.hidden_release, "daily_submissions": a.daily_submissions,
            "conventions": a.conventions.changes()}


@router.get("", response_model=list[AssignmentSummary])
def list_assignments() -> list[dict[str, Any]]:
    """List the built-in assignments."""
    return [_summary(name, _known(name)) for name in catalog.assignment_names()]


@router.get("/{name}", response_model=AssignmentDetail)
def get_assignment(name: str, principal: OptionalPrincipalDep) -> dict[str, Any]:
    """Describe an assignment with its scenes: the visible ones, or all of them for the instructor."""
    a = _known(name)
    everything = principal is not None and principal.is_instructor
    scenes = [AssignmentScene(name=scene.name, weight=entry.weight, visibility=entry.visibility,
                              description=scene.description, parameters=scene.model_dump(mode="json"))
              for entry, scene in a.loaded_scenes if everything or entry.visibility == "visible"]
    return {**_summary(name, a), "tolerances": a.tolerances.model_dump(mode="json"), "scenes": scenes}
