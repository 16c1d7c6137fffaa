"""`grader grade --gradescope FILE --prairielearn FILE`: one submission's results in the platforms' formats, the
same mappings as `grader batch` (grader.classroom.exports, docs/batch.md).

A submission whose files cannot be found (no shader, two candidates) is a result here, not an argument error: the
exports record it as `invalid` (PrairieLearn: not gradable, with the reason in `format_errors`), so an autograder
always has a results.json to hand back.
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path

from grader.classroom import exports
from grader.core.errors import InputError
from grader.grading import visibility
from grader.grading.pipeline import GradeResult
from grader.spec.assignments import Assignment


def invalid_result(err: InputError, assignment: Assignment, profile_name: str) -> GradeResult:
    """The result of a submission whose shader files could not be read (as grader batch records it)."""
    return GradeResult("invalid", assignment.name, profile_name, message=str(err),
                       errors=[{"stage": "source", "file": err.file, "line": None, "column": None,
                                "message": err.detail, "source_line": None}])


def write_exports(result: GradeResult, assignment: Assignment, *, gradescope: Path | None = None,
                  prairielearn: Path | None = None, images: bool = True) -> None:
    """Write Gradescope's results.json (the grade record: every scene, hidden ones per the assignment's choice)
    and PrairieLearn's (the student view at this moment) where asked; `images`: show the visible scenes' PNGs."""
    specs = exports.scene_specs(assignment)
    data = result.to_dict()
    visible_names = {s.name for s in specs if s.visibility == "visible"}
    shown = {name: kinds for name, kinds in result.images.items() if name in visible_names} if images else {}
    if gradescope is not None:
        _write(gradescope, exports.gradescope_results(data, specs, assignment, images=shown))
    if prairielearn is not None:
        view = visibility.student_result(data, assignment, datetime.datetime.now(datetime.UTC))
        own_specs = exports.student_specs(specs, view["hidden"]["view"] if view["hidden"] else "nothing")
        _write(prairielearn, exports.prairielearn_results(view, own_specs, shown,
                                                          max_points=exports.assignment_max_points(assignment)))


def _write(path: Path, data: dict) -> None:
    if path.parent != Path():
        path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
