"""The HTML pages of `grader batch` (Jinja2 templates, autoescaped): a student id, a shader source and a compile
message holding markup come out as text on every page -- class report, student page, instructor page."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from grader.classroom import exports, report
from grader.classroom.insights import StudentRow, class_insights, source_fingerprint
from grader.grading import visibility
from grader.grading.pipeline import GradeOptions, Submission, grade
from grader.interface.profiles import load_profile
from grader.spec.assignments import resolve_assignment

STUDENTS = Path(__file__).resolve().parent / "students" / "diffuse" / "correct-pv227"
SCRIPT = "<script>alert(1)</script>"
ATTRIBUTE = '"><img src=x onerror=alert(1)>'
EVIL = f"{SCRIPT}{ATTRIBUTE}"


def _pages() -> dict[str, str]:
    assignment = resolve_assignment("diffuse")
    profile = load_profile("pv227")
    vertex = (STUDENTS / "vertex.glsl").read_text()
    fragment = (STUDENTS / "fragment.glsl").read_text() + f"\n// {EVIL}\n"
    broken = fragment + f"{EVIL}\n"  # a compile error whose source line and message hold the markup
    specs = exports.scene_specs(assignment)
    options = GradeOptions(diagnose=False, match_model=False)
    pages, results, rows = {}, [], []
    for student, frag in ((f"ok{EVIL}", fragment), (f"broken{EVIL}", broken)):
        result = grade(Submission(vertex, frag, "vertex.glsl", f"{EVIL}.glsl"), assignment, profile,
                       options=options)
        data = result.to_dict()
        sources = {"vertex.glsl": vertex, f"{EVIL}.glsl": frag}
        pages[f"instructor {student}"] = report.student_page_html(
            student=student, result=data, specs=specs, images=result.images, sources=sources, instructor=True,
            hidden=visibility.hidden_block(data, assignment))
        view = visibility.student_result(data, assignment)
        own_specs = exports.student_specs(specs, view["hidden"]["view"] if view["hidden"] else "nothing")
        pages[f"student {student}"] = report.student_page_html(student=student, result=view, specs=own_specs,
                                                               images={}, sources=sources)
        results.append((student, data))
        rows.append(StudentRow(student, data, source=source_fingerprint(vertex, fragment)))
    assert [r["status"] for _, r in results] == ["graded", "compile_error"]
    insights = class_insights(rows)
    assert insights["identical_sources"]  # the ids appear in the clusters' links too
    pages["class report"] = report.class_report_html(
        assignment=assignment, profile=profile.name, specs=specs, results=results, insights=insights,
        generated=EVIL, version="test")
    return pages


@pytest.fixture(scope="module")
def pages() -> dict[str, str]:
    return _pages()


@pytest.mark.parametrize("page", ["class report", f"student ok{EVIL}", f"instructor ok{EVIL}",
                                  f"student broken{EVIL}", f"instructor broken{EVIL}"])
def test_user_data_comes_out_inert(pages, page):
    html = pages[page]
    # the only script is the report's own sorting script (class report); none comes from user data
    assert len(re.findall(r"<script", html, re.I)) == (1 if page == "class report" else 0)
    assert "alert(1)</script>" not in html
    assert "<img src=x" not in html and '"><img' not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html  # shown as text, escaped
    assert "&#34;&gt;&lt;img src=x onerror=alert(1)&gt;" in html


def test_links_to_a_students_page_are_quoted(pages):
    html = pages["class report"]
    href = report.student_page_href(f"ok{EVIL}")
    assert "<" not in href and '"' not in href
    assert f'href="{href}"' in html
