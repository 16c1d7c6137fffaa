"""Database operations shared by the routes and the CLI."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from grader.core.errors import InputError
from grader.service.models import Student
from grader.service.security import hash_token, new_token


class DuplicateStudentError(InputError):
    """A student of that name exists already."""


def create_student(session: Session, name: str) -> tuple[Student, str]:
    """A new student and their token (the only time the token is known; the database keeps its hash)."""
    if session.scalar(select(Student.id).where(Student.name == name)) is not None:
        raise DuplicateStudentError(f"a student named '{name}' exists already", field="name")
    token = new_token()
    student = Student(name=name, token_hash=hash_token(token))
    session.add(student)
    session.flush()
    return student, token


def new_student_token(session: Session, student: Student) -> str:
    """Replace a student's token (the old one stops working) and return the new one."""
    token = new_token()
    student.token_hash = hash_token(token)
    session.flush()
    return token


def student_by_name(session: Session, name: str) -> Student | None:
    return session.scalar(select(Student).where(Student.name == name))
