"""The student view of a grade record (grader.grading.visibility) without GL: the three choices, the release time,
records stored before the `visible` block existed, and an assignment that no longer exists."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from grader.grading.visibility import hidden_block, student_result, student_score
from grader.spec.assignments import load_assignment

RELEASE = datetime(2027, 1, 15, tzinfo=UTC)


def _assignment(tmp_path, extra: str = ""):
    path = tmp_path / "a.toml"
    path.write_text(f'title = "t"\nmodel = "gouraud"\n{extra}\n[[scenes]]\nscene = "ambient-spheres"\n'
                    f'[[scenes]]\nscene = "ambient-pawns"\nvisibility = "hidden"\nweight = 3.0\n')
    return load_assignment(path)


def _record(hidden_score: float = 90.0, *, visible_block: bool = True) -> dict:
    scenes = [{"name": "ambient-spheres", "score": 100.0, "weight": 1.0, "visibility": "visible",
               "metrics": {"fraction_over_threshold": 0.0}, "diagnosis": None, "notes": [], "images": {}},
              {"name": "ambient-pawns", "score": hidden_score, "weight": 3.0, "visibility": "hidden",
               "metrics": {"fraction_over_threshold": 0.1}, "diagnosis": {"hint": "secret"},
               "notes": ["secret note"], "images": {"student": "ambient-pawns/student.png"}}]
    record = {"status": "graded", "assignment": "a", "profile": "pv227",
              "score": round((100.0 + 3 * hidden_score) / 4, 2), "message": "",
              "compile": {"ok": True, "errors": [], "warnings": []}, "scenes": scenes,
              "matched_model": "phong/phong", "grader_version": "x", "duration_s": 2.0}
    if visible_block:
        record["visible"] = {"score": 100.0, "matched_model": "gouraud/phong", "duration_s": 0.5}
    return record


@pytest.mark.parametrize("extra, view, passed, names, score", [
    ("", "pass_fail", False, ["ambient-spheres"], 100.0),
    ("hidden_pass_score = 90", "pass_fail", True, ["ambient-spheres"], 100.0),
    ('hidden_view = "nothing"', "nothing", None, ["ambient-spheres"], 100.0),
    ('hidden_view = "scores"', "scores", None, ["ambient-spheres", "hidden-1"], 92.5),
])
def test_each_choice_shows_what_it_says(tmp_path, extra, view, passed, names, score):
    a = _assignment(tmp_path, extra)
    view_ = student_result(_record(), a)
    assert [s["name"] for s in view_["scenes"]] == names and view_["score"] == score == student_score(_record(), a)
    assert view_["hidden"]["view"] == view and view_["hidden"]["passed"] is passed
    assert view_["matched_model"] == "gouraud/phong" and view_["duration_s"] == 0.5 and "visible" not in view_
    text = repr(view_)
    assert "ambient-pawns" not in text and "secret" not in text


def test_before_the_release_time_nothing_is_shown(tmp_path):
    a = _assignment(tmp_path, 'hidden_view = "scores"\nhidden_release = 2027-01-15T00:00:00Z')
    before = student_result(_record(), a, RELEASE - timedelta(seconds=1))
    after = student_result(_record(), a, RELEASE)
    assert before["hidden"]["view"] == "nothing" and before["score"] == 100.0 and len(before["scenes"]) == 1
    assert after["hidden"]["view"] == "scores" and after["score"] == 92.5 and len(after["scenes"]) == 2
    assert before["hidden"]["release_at"] == "2027-01-15T00:00:00+00:00"


def test_a_record_without_the_visible_block_is_still_filtered(tmp_path):
    view = student_result(_record(visible_block=False), _assignment(tmp_path))
    assert view["score"] == 100.0 and view["matched_model"] is None  # over all scenes: not shown


def test_a_gone_assignment_shows_nothing_of_hidden_scenes():
    view = student_result(_record(), None)
    assert view["hidden"]["view"] == "nothing" and [s["name"] for s in view["scenes"]] == ["ambient-spheres"]
    assert hidden_block({**_record(), "scenes": []}, None) is None
