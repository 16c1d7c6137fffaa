"""Database operations shared by the routes and the CLI."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from grader.core.errors import InputError
from grader.service.models import Student
from grader.service.roster import ParsedRoster, RosterRow
from grader.service.security import hash_token, new_token


class DuplicateStudentError(InputError):
    """A student of that name (or roster id) exists already."""


def _existing(session: Session, name: str, external_id: str | None) -> Student | None:
    match = Student.name == name if external_id is None else or_(Student.name == name,
                                                                   Student.external_id == external_id)
    return session.scalars(select(Student).where(match)).first()


def _clash(student: Student, name: str, external_id: str | None) -> str:
    if student.name == name:
        return f"a student named '{name}' exists already (student {student.id})"
    return f"a student with id '{external_id}' exists already: '{student.name}' (student {student.id})"


def create_student(session: Session, name: str, external_id: str | None = None,
                   email: str | None = None) -> tuple[Student, str]:
    """A new student and their token (the only time the token is known; the database keeps its hash)."""
    existing = _existing(session, name, external_id)
    if existing is not None:
        raise DuplicateStudentError(_clash(existing, name, external_id),
                                    field="name" if existing.name == name else "external_id")
    token = new_token()
    student = Student(name=name, token_hash=hash_token(token), external_id=external_id, email=email, active=True)
    session.add(student)
    session.flush()
    return student, token


def new_student_token(session: Session, student: Student) -> str:
    """Replace a student's token (the old one stops working) and return the new one."""
    token = new_token()
    student.token_hash = hash_token(token)
    session.flush()
    return token


def revoke_token(session: Session, student: Student) -> None:
    """The student's token stops working; no token works until a new one is issued."""
    student.token_hash = None
    session.flush()


def student_by_name(session: Session, name: str) -> Student | None:
    return session.scalar(select(Student).where(Student.name == name))


@dataclass(frozen=True)
class Added:
    row: RosterRow
    student: Student
    token: str


@dataclass(frozen=True)
class Skipped:
    row: RosterRow
    reason: str


def import_roster(session: Session, roster: ParsedRoster) -> tuple[list[Added], list[Skipped]]:
    """Add the roster's valid rows; a row whose name or id is a student's already is skipped, saying whose
    (importing the same roster again adds nothing). One transaction: the caller's."""
    added: list[Added] = []
    skipped: list[Skipped] = []
    for row in roster.rows:
        existing = _existing(session, row.name, row.external_id)
        if existing is not None:
            skipped.append(Skipped(row, _clash(existing, row.name, row.external_id)))
            continue
        student, token = create_student(session, row.name, row.external_id, row.email)
        added.append(Added(row, student, token))
    return added, skipped
