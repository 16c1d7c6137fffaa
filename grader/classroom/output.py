"""What `grader batch` writes into OUT: each student's folders as soon as the student is graded, then the class files.

OUT::

    manifest.json                  what was graded with what (the resumption record)
    summary.csv                    student, status, total, one column per scene
    junit.xml                      one <testsuite> per student, one <testcase> per scene
    insights.json                  mistake frequencies, identical sources and renders
    report.html                    class table (sortable), histogram, insights; links the instructor's pages
    instructor/<id>/result.json    the grade record, as `grader grade --json` prints it (every scene)
    instructor/<id>/instructor.html  the instructor's page of the student (every scene, images inline)
    instructor/<id>/<scene>/*.png  reference, student, diff (and flip with --flip) of every scene
    instructor/<id>/gradescope/results.json  (every scene's points; Gradescope hides them per `visibility`)
    students/<id>/report.html      the student's page: what the student may see (grader.grading.visibility)
    students/<id>/result.json      the student view
    students/<id>/<scene>/*.png    the visible scenes' images only
    students/<id>/prairielearn/results.json  (the student view: PrairieLearn shows everything at once)

Only students/<id>/ is meant for the student; what it shows of hidden scenes is the assignment's choice in
effect at the time of the run (a run after the assignment's `hidden_release` regrades everyone).
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
from pathlib import Path

from grader import __version__
from grader.classroom import exports, report
from grader.classroom.intake import Student
from grader.grading import visibility
from grader.grading.pipeline import GradeResult, Submission
from grader.spec.assignments import Assignment


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write `path` whole or not at all (through a temporary file beside it)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


def _sources(submission: Submission | None) -> dict[str, str]:
    if submission is None:
        return {}
    decode = (lambda s: s.decode("utf-8", "replace") if isinstance(s, bytes) else s)
    return {submission.vertex_name: decode(submission.vertex_source),
            submission.fragment_name: decode(submission.fragment_source)}


def _replace_folder(final: Path, tmp: Path) -> None:
    if final.exists():
        old = final.with_name(f".{final.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(final)


def write_student(out: Path, student: Student, result: GradeResult, assignment: Assignment,
                   specs: list[exports.SceneSpec], now: datetime.datetime) -> dict:
    """Every per-student file: the instructor's folder (the grade record, every scene) and the student's folder
    (the student view at `now`), each written to a temporary folder that then replaces the old one."""
    folders = {}
    for kind in ("instructor", "students"):
        parent = out / kind
        parent.mkdir(parents=True, exist_ok=True)
        tmp = parent / f".{student.id}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        folders[kind] = tmp
    staff, own = folders["instructor"], folders["students"]
    sources = _sources(student.submission)

    data = result.to_dict(result.write_images(staff))
    (staff / "result.json").write_text(json.dumps(data, indent=2))
    (staff / "gradescope").mkdir()
    (staff / "gradescope" / "results.json").write_text(
        json.dumps(exports.gradescope_results(data, specs, assignment), indent=2))
    hidden = visibility.hidden_block(data, assignment, now)
    (staff / "instructor.html").write_text(report.student_page_html(
        student=student.id, result=data, specs=specs, images=result.images, sources=sources, instructor=True,
        hidden=hidden))

    visible_names = {s.name for s in specs if s.visibility == "visible"}
    images = {name: kinds for name, kinds in result.images.items() if name in visible_names}
    view = visibility.student_result(result.to_dict(result.write_images(own, visible_names)), assignment, now)
    own_specs = exports.student_specs(specs, view["hidden"]["view"] if view["hidden"] else "nothing")
    (own / "result.json").write_text(json.dumps(view, indent=2))
    (own / "prairielearn").mkdir()
    (own / "prairielearn" / "results.json").write_text(
        json.dumps(exports.prairielearn_results(view, own_specs, images,
                                                max_points=exports.assignment_max_points(assignment))))
    (own / "report.html").write_text(report.student_page_html(
        student=student.id, result=view, specs=own_specs, images=images, sources=sources))

    _replace_folder(out / "instructor" / student.id, staff)
    _replace_folder(out / "students" / student.id, own)
    return data


def student_pngs(folder: Path, result: dict) -> dict[str, bytes]:
    """The student's rendered PNG of each scene of `result` (a grade record written in `folder`)."""
    out = {}
    for scene in result.get("scenes", []):
        rel = scene.get("images", {}).get("student")
        if rel and (folder / rel).is_file():
            out[scene["name"]] = (folder / rel).read_bytes()
    return out


def write_class_outputs(out: Path, *, assignment: Assignment, profile: str, specs: list[exports.SceneSpec],
                        results: list[tuple[str, dict]], insights: dict) -> None:
    """The class files: summary.csv, junit.xml, insights.json, report.html (`results` in class order)."""
    write_atomic(out / "summary.csv", exports.summary_csv(results, specs))
    write_atomic(out / "junit.xml", exports.junit_xml(results, specs, name=f"grader batch: {assignment.name}"))
    write_atomic(out / "insights.json", json.dumps(insights, indent=2))
    generated = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    write_atomic(out / "report.html", report.class_report_html(
        assignment=assignment, profile=profile, specs=specs, results=results, insights=insights,
        generated=generated, version=__version__))
