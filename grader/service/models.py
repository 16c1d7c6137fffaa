"""Tables: students (tokens stored hashed; a roster's id and e-mail; active or deactivated), submissions (the
queue), results (one per submission), image files (one row per PNG: a file in the data folder, or with
GRADER_IMAGE_STORE=database its bytes in image_blobs)."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
    true,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

from grader.grading.result import FINAL_STATUSES as RESULT_STATUSES

#: Submission statuses: waiting and being graded, then the engine's result statuses.
PENDING_STATUSES = ("queued", "running")
FINAL_STATUSES: tuple[str, ...] = RESULT_STATUSES  # grader.grading.result.Status
STATUSES = PENDING_STATUSES + FINAL_STATUSES


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class UTCDateTime(TypeDecorator[datetime]):
    """Aware UTC datetimes in, aware UTC datetimes out, on every backend (SQLite keeps no time zone)."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime given to a UTC column")
        return value.astimezone(timezone.utc).replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        return None if value is None else value.replace(tzinfo=timezone.utc)


class Base(DeclarativeBase):
    pass


class Student(Base):
    """A student of the class. `token_hash` None: the token was revoked (a new one can be issued); `active`
    false: deactivated (cannot submit; their submissions and results stay)."""

    __tablename__ = "students"
    __table_args__ = (UniqueConstraint("external_id", name="uq_students_external_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    token_hash: Mapped[str | None] = mapped_column(String(64), unique=True)  # sha256 hex of the bearer token
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    external_id: Mapped[str | None] = mapped_column(String(100))  # the course's own id (a roster's `id` column)
    email: Mapped[str | None] = mapped_column(String(200))
    active: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())


class Submission(Base):
    """A student's two shaders and where they are in the queue (`status`)."""

    __tablename__ = "submissions"
    __table_args__ = (
        Index("ix_submissions_queue", "status", "created_at"),
        Index("ix_submissions_student", "student_id", "status"),
        Index("ix_submissions_finished", "finished_at"),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True)  # uuid4 hex
    student_id: Mapped[int | None] = mapped_column(ForeignKey("students.id"))  # None: the instructor's own
    assignment: Mapped[str] = mapped_column(String(100), index=True)
    profile: Mapped[str] = mapped_column(String(100))
    vertex_source: Mapped[str] = mapped_column(Text)
    fragment_source: Mapped[str] = mapped_column(Text)
    vertex_name: Mapped[str] = mapped_column(String(200))
    fragment_name: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(20), default="queued")
    score: Mapped[float | None] = mapped_column(Float)
    attempts: Mapped[int] = mapped_column(Integer, default=0)  # times a grading thread claimed it
    claimed_by: Mapped[str | None] = mapped_column(String(100))  # which server process and thread
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    claimed_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    #: Until when the current claim holds: set by the claim, renewed by the grading process while it grades;
    #: a `running` submission whose lease has run out is queued again (grader.service.scaleout's sweeper).
    lease_until: Mapped[datetime | None] = mapped_column(UTCDateTime)
    #: When the submission was last handed to the broker (scale-out mode; None: not yet, or not since it was
    #: queued again): a queued one still None a while after it was committed is published by the sweeper.
    published_at: Mapped[datetime | None] = mapped_column(UTCDateTime)

    student: Mapped[Student | None] = relationship(lazy="joined")
    result: Mapped[Result | None] = relationship(back_populates="submission", uselist=False, lazy="select")


class Result(Base):
    """The engine's result object (docs/results.md) for one submission; exactly one per submission."""

    __tablename__ = "results"
    __table_args__ = (UniqueConstraint("submission_id", name="uq_results_submission"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    submission_id: Mapped[str] = mapped_column(ForeignKey("submissions.id"))
    attempt: Mapped[int] = mapped_column(Integer)  # the claim (Submission.attempts) that produced it
    data: Mapped[dict[str, Any]] = mapped_column(JSON)  # scenes[].images hold paths relative to images/<id>/
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    submission: Mapped[Submission] = relationship(back_populates="result")


class ImageFile(Base):
    """One PNG of a graded scene: a file under the data folder, or a row of image_blobs with the same path."""

    __tablename__ = "image_files"
    __table_args__ = (UniqueConstraint("submission_id", "scene", "kind", name="uq_image_files_scene_kind"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    submission_id: Mapped[str] = mapped_column(ForeignKey("submissions.id"), index=True)
    scene: Mapped[str] = mapped_column(String(100))
    kind: Mapped[str] = mapped_column(String(20))  # reference | student | diff | flip
    path: Mapped[str] = mapped_column(String(400))  # relative to the data folder
    size_bytes: Mapped[int] = mapped_column(Integer)


class ImageBlob(Base):
    """The bytes of one PNG when images are kept in the database (GRADER_IMAGE_STORE=database): written in the
    transaction that adds its image_files row, so no machine needs a shared disk."""

    __tablename__ = "image_blobs"

    path: Mapped[str] = mapped_column(String(400), primary_key=True)  # image_files.path
    data: Mapped[bytes] = mapped_column(LargeBinary)
