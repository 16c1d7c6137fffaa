"""Who the token belongs to."""

from __future__ import annotations

from fastapi import APIRouter

from grader.service.deps import PrincipalDep
from grader.service.schemas import Me

router = APIRouter(prefix="/api/me", tags=["me"])


@router.get("", response_model=Me)
def me(principal: PrincipalDep) -> Me:
    """Tell whose token this is (instructor or which student)."""
    return Me(role=principal.role, name=principal.name, student_id=principal.student_id, active=principal.active)
