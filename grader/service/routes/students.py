"""Students and their tokens (the instructor's resource): one at a time or a CSV roster, tokens issued (shown
once), replaced and revoked, students deactivated and reactivated."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.formparsers import MultiPartException

from grader.service import crud
from grader.service.deps import InstructorDep, ServicesDep
from grader.service.errors import APIError
from grader.service.models import Student
from grader.service.roster import TOKEN_COLUMNS, RosterError, parse_roster, to_csv
from grader.service.schemas import RosterImport, StudentCreate, StudentInfo, StudentUpdate, StudentWithToken
from grader.service.text import shown

router = APIRouter(prefix="/api/students", tags=["students"])

_ERRORS: dict[int | str, dict[str, Any]] = {401: {"description": "missing or unknown token"},
                                            403: {"description": "not the instructor"}}
_NO_SUCH: dict[int | str, dict[str, Any]] = {404: {"description": "no such student"}}


def info(student: Student) -> dict[str, Any]:
    return {"id": student.id, "name": student.name, "external_id": student.external_id, "email": student.email,
            "active": student.active, "has_token": student.token_hash is not None, "created_at": student.created_at}


def _student(session: Session, student_id: int) -> Student:
    student = session.get(Student, student_id) if 0 < student_id < 2**31 else None
    if student is None:
        raise APIError(404, f"no student with id {student_id}", field="student_id")
    return student


@router.post("", status_code=201, response_model=StudentWithToken,
             responses={**_ERRORS, 409: {"description": "a student of that name or id exists"}})
def create_student(body: StudentCreate, _: InstructorDep, services: ServicesDep) -> dict[str, Any]:
    """Create a student and return their token (shown only this once)."""
    try:
        with services.db.write() as session:
            student, token = crud.create_student(session, body.name, body.external_id, body.email)
            return {**info(student), "token": token}
    except crud.DuplicateStudentError as err:
        raise APIError(409, err.detail, field=err.field) from None
    except IntegrityError:  # created concurrently
        raise APIError(409, "a student of that name or id exists already", field="name") from None


async def _roster_bytes(request: Request) -> bytes:
    media_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media_type in ("text/csv", "text/plain", "application/csv", "application/vnd.ms-excel"):
        return await request.body()
    if media_type == "multipart/form-data":
        try:
            form = await request.form(max_files=1, max_fields=4)
        except MultiPartException as exc:  # (the body limit's 413 and 408 pass through: HTTPExceptions)
            raise APIError(400, f"malformed form: {shown(exc, 200)}") from None
        part = form.get("roster")
        if isinstance(part, UploadFile):
            return await part.read()
        if isinstance(part, str):
            return part.encode("utf-8")
        raise APIError(422, "the form has no 'roster' field (the CSV file)", field="roster")
    raise APIError(415, f"unsupported content type '{shown(media_type)}': send the roster as text/csv, or as "
                        "the 'roster' file of a multipart/form-data form")


@router.post("/import", response_model=RosterImport,
             responses={**_ERRORS, 400: {"description": "malformed form"},
                        415: {"description": "neither text/csv nor a form"},
                        422: {"description": "not a roster: not UTF-8, not CSV, no header or no name column "
                                             "(the detail names the line)"}},
             openapi_extra={"requestBody": {"required": True, "content": {
                 "text/csv": {"schema": {"type": "string"}, "example": "id,name,email\n\"x123\",Jana,j@x.cz\n"},
                 "multipart/form-data": {"schema": {"type": "object", "required": ["roster"], "properties": {
                     "roster": {"type": "string", "format": "binary"}}}}}}})
async def import_roster(request: Request, _: InstructorDep, services: ServicesDep) -> dict[str, Any]:
    """Add the students of a CSV roster (header: name, optionally id and email); rows that exist are skipped,
    invalid rows reported by line and column; the added students' tokens are in this answer only."""
    data = await _roster_bytes(request)
    try:
        roster = parse_roster(data)
    except RosterError as err:
        raise APIError(422, f"line {err.line}: {err.detail}" if err.line else err.detail,
                       field=err.field) from None
    def write() -> dict[str, Any]:
        with services.db.write() as session:
            added, skipped = crud.import_roster(session, roster)
            return {
                "added": [{**info(a.student), "token": a.token, "line": a.row.line} for a in added],
                "skipped": [{"line": s.row.line, "name": s.row.name, "external_id": s.row.external_id,
                             "reason": s.reason} for s in skipped],
                "invalid": [{"line": p.line, "field": p.field, "detail": p.detail} for p in roster.invalid],
                "ignored_columns": roster.ignored_columns,
                "tokens_csv": to_csv(TOKEN_COLUMNS, ([a.student.id, a.student.external_id, a.student.name,
                                                      a.student.email, a.token] for a in added)),
            }

    try:
        return await run_in_threadpool(write)
    except IntegrityError:  # a student of a row's name or id was created meanwhile: nothing was added
        raise APIError(409, "a student of one of the roster's names or ids was created meanwhile: nothing was "
                            "added; import the roster again", field="roster") from None


@router.get("", response_model=list[StudentInfo], responses=_ERRORS)
def list_students(_: InstructorDep, services: ServicesDep) -> list[dict[str, Any]]:
    """List the students."""
    with services.db.session() as session:
        return [info(s) for s in session.scalars(select(Student).order_by(Student.name))]


@router.patch("/{student_id}", response_model=StudentInfo, responses={**_ERRORS, **_NO_SUCH})
def update_student(student_id: int, body: StudentUpdate, _: InstructorDep, services: ServicesDep) -> dict[str, Any]:
    """Deactivate a student (they can no longer submit; their submissions and results stay) or reactivate."""
    with services.db.write() as session:
        student = _student(session, student_id)
        student.active = body.active
        session.flush()
        return info(student)


@router.post("/{student_id}/token", response_model=StudentWithToken, responses={**_ERRORS, **_NO_SUCH})
def replace_token(student_id: int, _: InstructorDep, services: ServicesDep) -> dict[str, Any]:
    """Issue a student a new token (the old one, if any, stops working); shown only in this answer."""
    with services.db.write() as session:
        student = _student(session, student_id)
        token = crud.new_student_token(session, student)
        return {**info(student), "token": token}


@router.delete("/{student_id}/token", response_model=StudentInfo, responses={**_ERRORS, **_NO_SUCH})
def revoke_token(student_id: int, _: InstructorDep, services: ServicesDep) -> dict[str, Any]:
    """Revoke a student's token: it stops working at once, and no token works until a new one is issued."""
    with services.db.write() as session:
        student = _student(session, student_id)
        crud.revoke_token(session, student)
        return info(student)
