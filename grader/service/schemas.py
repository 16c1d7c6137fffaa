"""Bodies of the API (what OpenAPI at /docs shows). The result object is grader.grading.result's (docs/results.md);
its models allow extra fields, so whatever the engine adds reaches clients unchanged."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from grader.grading.result import HiddenView, ResultObject
from grader.service.models import STATUSES

Status = Literal[STATUSES]  # type: ignore[valid-type]
ImageKind = Literal["reference", "student", "diff", "flip"]

#: One line of printable text (no control characters: PostgreSQL text cannot hold NUL, and names are shown).
Name = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=100,
                                        pattern=r"^[^\x00-\x1f\x7f]+$")]


# --- submissions ----------------------------------------------------------------------------------------

class SubmissionCreate(BaseModel):
    """A submission as JSON; a form with the same fields also works (multipart/form-data with the shaders as
    files or text, or application/x-www-form-urlencoded)."""

    model_config = ConfigDict(extra="forbid")

    assignment: str = Field(description="a built-in assignment (GET /api/assignments)", examples=["ambient"])
    profile: str = Field("pv227", description="interface profile (GET /api/profiles)", examples=["pv227"])
    vertex_shader: str = Field(description="GLSL source of the vertex shader")
    fragment_shader: str = Field(description="GLSL source of the fragment shader")


class SubmissionAccepted(BaseModel):
    id: str
    status: Status
    poll: str = Field(description="where to GET the submission's status and result")


class SubmissionSummary(BaseModel):
    id: str
    student: str | None = Field(description="the student's name; null for the instructor's own submissions")
    assignment: str
    profile: str
    status: Status
    score: float | None = Field(description="0-100 once graded (0 for anything but `graded`); for a student the "
                                            "student view's score (the visible scenes' unless the hidden scenes' "
                                            "scores are shown)")
    created_at: datetime
    finished_at: datetime | None


class SubmissionPage(BaseModel):
    items: list[SubmissionSummary]
    total: int
    limit: int
    offset: int


class SubmissionDetail(SubmissionSummary):
    claimed_at: datetime | None
    attempts: int = Field(description="times grading started (more than 1 after a server restart)")
    queue_position: int | None = Field(description="submissions ahead of this one while it is queued")
    vertex_shader: str
    fragment_shader: str
    vertex_name: str
    fragment_name: str
    result: ResultObject | None = Field(description="once graded (any final status)")


# --- assignments and profiles ---------------------------------------------------------------------------

class AssignmentSummary(BaseModel):
    name: str
    title: str
    description: str
    model: str = Field(description="the lighting model asked for, SHADING/SPECULAR")
    visible_scenes: int
    hidden_scenes: int
    hidden_view: HiddenView = Field(
        description="what a student sees of the hidden scenes: nothing, one pass/fail for all of them, or "
                    "each one's score")
    hidden_release: datetime | None = Field(description="before this time students see nothing of them")
    daily_submissions: int | None = Field(description="submissions a student may make per UTC day; null: no "
                                                      "daily budget")
    conventions: dict[str, str | bool] = Field(
        default_factory=dict, description="the lighting conventions that differ from the lecture's (e.g. "
                                          "specular_gating: none); empty: the lecture's formulas")


class AssignmentScene(BaseModel):
    name: str
    weight: float
    visibility: Literal["visible", "hidden"]
    description: str
    parameters: dict[str, Any] = Field(description="the scene file's data (camera, lights, objects, materials)")


class AssignmentDetail(AssignmentSummary):
    tolerances: dict[str, Any]
    scenes: list[AssignmentScene] = Field(description="visible scenes only, unless the instructor asks")


class ProfileInfo(BaseModel):
    name: str
    description: str
    glsl_version: int | str | None


# --- students -------------------------------------------------------------------------------------------

class StudentCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: Name


class StudentInfo(BaseModel):
    id: int
    name: str
    created_at: datetime


class StudentWithToken(StudentInfo):
    token: str = Field(description="the student's bearer token: shown once, stored only as a hash")


class Me(BaseModel):
    role: Literal["instructor", "student"]
    name: str | None
    student_id: int | None


# --- health -------------------------------------------------------------------------------------------

class Health(BaseModel):
    status: Literal["ok"]
    database: str
    workers: int
    queued: int
    running: int
