"""The gradebook: each student's score per assignment, from their best or their latest graded submission (the
instructor's choice), as rows for the page and as CSV.

What counts: a student's submissions with a final status (graded, compile_error, timeout, crashed, invalid;
anything but `graded` scores 0), never a queued or running one, and the whole score (every scene, hidden ones
included: the instructor's grade record, not what the student is shown). `best`: the highest score (ties: the
later submission); `latest`: the last one submitted. Students are listed by name, deactivated ones included
(`active` says so); the columns are the service's assignments in its order, then any other assignment that
has submissions (one no longer offered), by name: fixed while the server runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from grader.service.models import FINAL_STATUSES, Student, Submission
from grader.service.roster import to_csv

Choice = Literal["best", "latest"]
#: The CSV's first columns, before one column per assignment.
CSV_COLUMNS = ("student_id", "external_id", "name", "email", "active")


@dataclass(frozen=True)
class Cell:
    score: float
    submission_id: str
    status: str
    submitted_at: datetime
    submissions: int  # finished submissions of this student to this assignment


@dataclass(frozen=True)
class Row:
    student_id: int
    external_id: str | None
    name: str
    email: str | None
    active: bool
    cells: dict[str, Cell]


@dataclass(frozen=True)
class Gradebook:
    choice: Choice
    assignments: list[str]
    rows: list[Row]

    def csv(self) -> str:
        """One line per student: CSV_COLUMNS, then each assignment's score (empty: no finished submission)."""
        def line(r: Row) -> list[object]:
            cells = [r.cells[a].score if a in r.cells else None for a in self.assignments]
            return [r.student_id, r.external_id, r.name, r.email, "true" if r.active else "false", *cells]

        return to_csv([*CSV_COLUMNS, *self.assignments], (line(r) for r in self.rows))


def _better(choice: Choice, new: tuple[float, datetime, str], old: tuple[float, datetime, str]) -> bool:
    if choice == "latest":
        return (new[1], new[2]) > (old[1], old[2])
    return (new[0], new[1], new[2]) > (old[0], old[1], old[2])


def build(session: Session, choice: Choice, offered: list[str]) -> Gradebook:
    """The gradebook of every student over `offered` (the service's assignment names) and any other assignment
    with submissions."""
    students = session.execute(select(Student.id, Student.external_id, Student.name, Student.email,
                                      Student.active).order_by(Student.name)).all()
    finished = session.execute(
        select(Submission.student_id, Submission.assignment, Submission.id, Submission.status, Submission.score,
               Submission.created_at)
        .where(Submission.student_id.is_not(None), Submission.status.in_(FINAL_STATUSES))).all()
    chosen: dict[tuple[int, str], tuple[tuple[float, datetime, str], str]] = {}
    counts: dict[tuple[int, str], int] = {}
    for student_id, assignment, sid, status, score, created_at in finished:
        if student_id is None:  # (excluded by the query)
            continue
        key = (student_id, assignment)
        candidate = (float(score or 0.0), created_at, sid)
        counts[key] = counts.get(key, 0) + 1
        if key not in chosen or _better(choice, candidate, chosen[key][0]):
            chosen[key] = (candidate, status)
    others = sorted({a for _, a in chosen} - set(offered))
    by_student: dict[int, dict[str, Cell]] = {}
    for (student_id, a), (c, status) in chosen.items():
        by_student.setdefault(student_id, {})[a] = Cell(round(c[0], 2), c[2], status, c[1], counts[(student_id, a)])
    rows = [Row(s.id, s.external_id, s.name, s.email, bool(s.active), by_student.get(s.id, {})) for s in students]
    return Gradebook(choice, [*offered, *others], rows)
