"""The gradebook (the instructor's): each student's best or latest score per assignment, as JSON or CSV."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import Response

from grader.service import catalog, gradebook
from grader.service.deps import InstructorDep, ServicesDep
from grader.service.schemas import GradebookPage

router = APIRouter(prefix="/api", tags=["gradebook"])

_ERRORS: dict[int | str, dict[str, Any]] = {401: {"description": "missing or unknown token"},
                                            403: {"description": "not the instructor"}}
ChoiceQuery = Annotated[gradebook.Choice, Query(description="each student's best submission per assignment, or "
                                                            "their latest")]


def _build(services: ServicesDep, choice: gradebook.Choice) -> gradebook.Gradebook:
    with services.db.session() as session:  # closed before the answer is sent (see deps.py)
        return gradebook.build(session, choice, catalog.assignment_names())


@router.get("/gradebook", response_model=GradebookPage, responses=_ERRORS)
def get_gradebook(_: InstructorDep, services: ServicesDep, choice: ChoiceQuery = "best") -> dict[str, Any]:
    """Each student's score per assignment: from their best or their latest finished submission."""
    book = _build(services, choice)
    return {"choice": book.choice, "assignments": book.assignments,
            "rows": [{"student_id": r.student_id, "external_id": r.external_id, "name": r.name, "email": r.email,
                      "active": r.active,
                      "scores": {a: {"score": c.score, "submission_id": c.submission_id, "status": c.status,
                                     "submitted_at": c.submitted_at, "submissions": c.submissions}
                                 for a, c in r.cells.items()}} for r in book.rows]}


@router.get("/gradebook.csv", response_class=Response, responses={
    **_ERRORS, 200: {"content": {"text/csv": {}}, "description": "student_id, external_id, name, email, active, "
                                                                 "then one column per assignment"}})
def get_gradebook_csv(_: InstructorDep, services: ServicesDep, choice: ChoiceQuery = "best") -> Response:
    """The gradebook as CSV (a spreadsheet opens it; no cell is run as a formula)."""
    book = _build(services, choice)
    name = f"gradebook-{choice}-{datetime.now(UTC):%Y%m%d}.csv"
    return Response(book.csv(), media_type="text/csv; charset=utf-8",
                    headers={"Content-Disposition": f'attachment; filename="{name}"', "Cache-Control": "no-store"})
