"""Diagnoses and scores of the student corpus stay what they were before the grader's speed work (issue 12).

tests/recorded/corpus_grades.json was written by the code before that work (`python -m tests.test_diagnoses_recorded
--record`, from the repository root, at the commit that added it): for every case of tests/students (but the
infinite loop, which needs the sandbox) its status, score, matched model and, per scene, score, fraction of pixels
over the threshold and diagnosis (mistake id, alternatives, the evidence numbers). Grading now must give the same:
ids, statuses, scores and models exactly, the evidence to 1e-9 relative (float64 sums of the same pixels).

One assignment is quick (`multiple-lights`, the one the speed work profiled); the whole corpus is slow.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from grader.grading.pipeline import GradeOptions, GradeResult, grade
from grader.grading.submissions import load_submission
from grader.interface.profiles import load_profile
from grader.spec.assignments import resolve_assignment

ROOT = Path(__file__).resolve().parent
STUDENTS = ROOT / "students"
RECORDED = ROOT / "recorded" / "corpus_grades.json"
SKIPPED = {"phong-shading/infinite-loop"}  # needs the sandbox's time limit (tests/test_grading.py grades it)
OPTIONS = GradeOptions(images=False, flip=False)  # diagnosis and model matching on, as graded for real
QUICK = "multiple-lights"


def cases() -> list[str]:
    return sorted(f"{a.name}/{c.name}" for a in STUDENTS.iterdir() if a.is_dir() for c in a.iterdir()
                  if c.is_dir() and f"{a.name}/{c.name}" not in SKIPPED)


def _profile(case: str) -> str:
    return "uniforms" if case.endswith("correct-uniforms") else "pv227"


def summarise(result: GradeResult) -> dict:
    """What must not change: status, score, model, per scene score, failing fraction, diagnosis."""
    scenes = []
    for s in result.scenes:
        d = s.get("diagnosis")
        scenes.append({
            "name": s["name"], "score": s["score"],
            "fraction_over_threshold": (s.get("metrics") or {}).get("fraction_over_threshold"),
            "diagnosis": None if d is None else {
                "mistake_id": d["mistake_id"], "alternatives": list(d["alternatives"]),
                **{k: d[k] for k in ("error_vs_reference", "error_vs_variant", "fraction_over_threshold_vs_reference",
                                     "fraction_over_threshold_vs_variant")}},
        })
    return {"status": result.status, "score": result.score, "matched_model": result.matched_model,
            "scenes": scenes}


def grade_case(case: str) -> dict:
    """The summary of one case graded in-process; a case written for the `uniforms` profile (an interface
    mismatch under `pv227` that binds with `uniforms`) is graded with it."""
    assignment_name = case.split("/")[0]
    assignment = resolve_assignment(assignment_name)
    submission = load_submission(STUDENTS / case)
    result = grade(submission, assignment, load_profile(_profile(case)), options=OPTIONS)
    if result.status == "compile_error" and "uniforms" in result.binds_with:
        result = grade(submission, assignment, load_profile("uniforms"), options=OPTIONS)
    return {"profile": result.profile, **summarise(result)}


def _close(a, b, path: str) -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{path}: {a} != {b}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, (int, float)) and not path.endswith(".score"):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), f"{path}: recorded {a}, now {b}"
    else:
        assert a == b, f"{path}: recorded {a!r}, now {b!r}"


def _recorded() -> dict:
    return json.loads(RECORDED.read_text())


def recorded_cases() -> list[str]:
    """The cases the record holds (cases added to the corpus later have tests of their own)."""
    return sorted(_recorded()["cases"])


def test_every_recorded_case_is_still_in_the_corpus():
    assert set(recorded_cases()) <= set(cases())


@pytest.mark.parametrize("case", [c for c in recorded_cases() if c.startswith(QUICK + "/")])
def test_quick_assignment_grades_as_recorded(case):
    _close(_recorded()["cases"][case], grade_case(case), case)


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in recorded_cases() if not c.startswith(QUICK + "/")])
def test_corpus_grades_as_recorded(case):
    _close(_recorded()["cases"][case], grade_case(case), case)


if __name__ == "__main__":  # python -m tests.test_diagnoses_recorded --record
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python -m tests.test_diagnoses_recorded --record")
    import subprocess

    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    data = {"recorded_at_commit": commit, "options": "images=False, flip=False (diagnose, match_model on)",
            "cases": {case: grade_case(case) for case in cases()}}
    RECORDED.parent.mkdir(exist_ok=True)
    RECORDED.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"{len(data['cases'])} cases -> {RECORDED}")
