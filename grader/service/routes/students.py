"""Students and their tokens (the instructor's resource)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from grader.service import crud
from grader.service.deps import InstructorDep, ServicesDep
from grader.service.errors import APIError
from grader.service.models import Student
from grader.service.schemas import StudentCreate, StudentInfo, StudentWithToken

router = APIRouter(prefix="/api/students", tags=["students"])

_ERRORS: dict[int | str, dict[str, Any]] = {401: {"description": "missing or unknown token"},
                                            403: {"description": "not the instructor"}}


@router.post("", status_code=201, response_model=StudentWithToken,
             responses={**_ERRORS, 409: {"description": "a student of that name exists"}})
def create_student(body: StudentCreate, _: InstructorDep, services: ServicesDep) -> dict[str, Any]:
    """Create a student and return their token (shown only this once)."""
    try:
        with services.db.write() as session:
            student, token = crud.create_student(session, body.name)
            return {"id": student.id, "name": student.name, "created_at": student.created_at, "token": token}
    except crud.DuplicateStudentError as err:
        raise APIError(409, err.detail, field="name") from None
    except IntegrityError:  # created concurrently
        raise APIError(409, "a student of that name exists already", field="name") from None


@router.get("", response_model=list[StudentInfo], responses=_ERRORS)
def list_students(_: InstructorDep, services: ServicesDep) -> list[dict[str, Any]]:
    """List the students."""
    with services.db.session() as session:
        return [{"id": s.id, "name": s.name, "created_at": s.created_at}
                for s in session.scalars(select(Student).order_by(Student.name))]


@router.post("/{student_id}/token", response_model=StudentWithToken,
             responses={**_ERRORS, 404: {"description": "no such student"}})
def replace_token(student_id: int, _: InstructorDep, services: ServicesDep) -> dict[str, Any]:
    """Give a student a new token (the old one stops working)."""
    with services.db.write() as session:
        student = session.get(Student, student_id) if 0 < student_id < 2**31 else None
        if student is None:
            raise APIError(404, f"no student with id {student_id}", field="student_id")
        token = crud.new_student_token(session, student)
        return {"id": student.id, "name": student.name, "created_at": student.created_at, "token": token}
