"""Time limits measure the student's program (issue 12): its compile, link and draws count, the grader's own work
(references, mistake variants, diagnosis, images) does not and has its own bound, whose end leaves the scores and
drops the diagnosis. Real sandbox workers, real GL; each test its own cold pool, so the grader's work is real work."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from grader.grading.pipeline import GradeOptions, GradeResult, grade, result_of
from grader.grading.submissions import load_submission
from grader.interface.profiles import load_profile
from grader.sandbox.pool import Outcome, WorkerPool
from grader.spec.assignments import resolve_assignment

STUDENTS = Path(__file__).resolve().parent / "students"
RECORDED = json.loads((Path(__file__).resolve().parent / "recorded" / "corpus_grades.json").read_text())["cases"]
WRONG = ("diffuse", "light-direction-reversed", "uniforms")  # every scene diagnosed; ~40 variant renders cold
KILL_SLACK_S = 3.0  # noticing a deadline and replacing the worker on a loaded machine


@pytest.fixture(autouse=True)
def no_render_cache(monkeypatch):
    """These tests need the grader's own work to be real work: no persistent render cache (the sandbox workers
    read the setting when they start)."""
    monkeypatch.setenv("GRADER_CACHE_DIR", "off")


def _grade(pool, assignment: str, case: str, profile: str, **kw) -> GradeResult:
    return grade(load_submission(STUDENTS / assignment / case), resolve_assignment(assignment), load_profile(profile),
                 pool=pool, options=GradeOptions(images=False), **kw)


def _recorded_scores(assignment: str, case: str) -> list[float]:
    return [s["score"] for s in RECORDED[f"{assignment}/{case}"]["scenes"]]


def test_a_wrong_submission_whose_grading_outlasts_the_limit_is_graded_not_timeout():
    # cold workers: the references and ~40 variants are compiled and drawn for the first time, while the student's
    # own compile and four draws take a fraction of that. A first grade measures both on this machine now; the
    # second, in a new cold worker, gets a limit between the two: 2/3 of the grader's time, so at least twice the
    # student's (the geometric mean left the student's draws too little room on a machine busy with other tests)
    with WorkerPool(1, timeout_s=60.0) as pool:
        probe = _grade(pool, *WRONG).to_dict()["timing"]
    assert probe["grader_s"] > 3 * probe["student_s"], probe
    limit = probe["grader_s"] / 1.5
    with WorkerPool(1, timeout_s=limit) as pool:
        result = _grade(pool, *WRONG)
    data = result.to_dict()
    assert result.status == "graded", (result.status, result.message, limit)
    assert [s["score"] for s in result.scenes] == _recorded_scores(*WRONG[:2])
    timing = data["timing"]
    assert [s["diagnosis"] and s["diagnosis"]["mistake_id"] for s in result.scenes] == \
        ["light-direction-reversed"] * 4, (timing, data["message"])
    assert timing["student_s"] < limit < timing["grader_s"], (timing, limit)  # the grader's work alone exceeded it
    assert timing["grader_bound_hit"] is False and data["message"] == ""
    assert data["duration_s"] >= timing["student_s"] + timing["grader_s"] - 0.05


def test_an_infinite_loop_still_ends_timeout_near_its_limit():
    limit = 3.0
    with WorkerPool(1, timeout_s=limit) as pool:
        assert _grade(pool, "phong-shading", "compile-error", "uniforms").status == "compile_error"  # started
        started = time.monotonic()
        result = _grade(pool, "phong-shading", "infinite-loop", "pv227")
        elapsed = time.monotonic() - started
    data = result.to_dict()
    assert result.status == "timeout", (result.status, result.message)
    assert f"time limit of {limit:.1f} s" in result.message and "compile, link and draws" in result.message
    assert limit <= data["timing"]["student_s"] < limit + 1.0, data["timing"]
    assert elapsed < limit + data["timing"]["grader_s"] + KILL_SLACK_S


def test_the_graders_bound_leaves_the_scores_and_drops_the_diagnosis():
    def warm_pool_grade(bound: float | None) -> GradeResult:
        with WorkerPool(1, timeout_s=30.0, trusted_timeout_s=60.0) as pool:
            warm = _grade(pool, "diffuse", "correct-uniforms", "uniforms")  # the references, cached in the worker
            assert warm.status == "graded" and warm.score == 100.0
            return _grade(pool, *WRONG, **({} if bound is None else {"grader_timeout_s": bound}))

    # the variants are still cold: how long their diagnosis takes on this machine now, then a bound half of that
    # (diagnosis starts only in its first half: the last scene's is never started)
    full = warm_pool_grade(None).to_dict()["timing"]["grader_s"]
    result = warm_pool_grade(full / 2)
    data = result.to_dict()
    assert result.status == "graded", (result.status, result.message)
    assert [s["score"] for s in result.scenes] == _recorded_scores(*WRONG[:2])  # every score, as graded in full
    assert data["timing"]["grader_bound_hit"] is True
    assert "time bound" in data["message"] and "diagnosis and model matching were left out" in data["message"]
    assert result.scenes[-1]["diagnosis"] is None and data["matched_model"] is None  # cut before the end


def test_an_outcome_stopped_in_the_graders_phase_is_never_timeout():
    assignment, profile = resolve_assignment("ambient"), load_profile("pv227")
    scenes = [{"name": s.name, "score": 80.0, "weight": e.weight, "visibility": e.visibility, "metrics": None,
               "diagnosis": None, "notes": []} for e, s in assignment.loaded_scenes]
    complete = GradeResult("graded", assignment.name, profile.name, score=80.0, compile_ok=True, scenes=scenes)
    stopped = dict(status="timeout", message="bound reached", phase="trusted", untrusted_s=0.2, trusted_s=9.0,
                   limit_s=9.0)
    kept = result_of(Outcome(**stopped, checkpoint=complete), assignment, profile)  # type: ignore[arg-type]
    assert kept.status == "graded" and kept.score == 80.0 and kept.grader_bound_hit
    assert kept.to_dict()["timing"] == {"student_s": 0.2, "grader_s": 9.0, "grader_bound_hit": True}
    crashed = result_of(Outcome("crashed", message="the worker process died (signal 9: SIGKILL) while rendering",
                                checkpoint=complete, phase="trusted"), assignment, profile)
    assert crashed.status == "graded" and crashed.score == 80.0 and "after every scene was scored" in crashed.message
    partial = GradeResult("graded", assignment.name, profile.name, compile_ok=True, scenes=scenes[:1])
    for checkpoint in (None, partial):  # not every scene scored: no grade, and not the student's fault
        lost = result_of(Outcome(**stopped, checkpoint=checkpoint), assignment, profile)  # type: ignore[arg-type]
        assert lost.status == "crashed" and "not your program" in lost.message


def test_a_timeout_of_the_students_program_keeps_its_meaning():
    assignment, profile = resolve_assignment("ambient"), load_profile("pv227")
    out = result_of(Outcome("timeout", message="x", phase="untrusted", untrusted_s=5.0, trusted_s=1.0, limit_s=5.0),
                    assignment, profile)
    assert out.status == "timeout" and "time limit of 5.0 s" in out.message
