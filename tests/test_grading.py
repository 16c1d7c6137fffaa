"""End-to-end grading of the student corpus in tests/students/ (issue 3, "Tests that must exist").

The corpus is written as students write: from the lecture's formulas, against the `pv227` (GLSL 4.30, std140
blocks, world space) and `uniforms` (GLSL 3.30, plain uniforms, eye space) profiles, not from the reference
shaders. Layout: `tests/students/<assignment>/<case>/{vertex,fragment}.glsl`, where <case> is
`correct-pv227`, `correct-uniforms`, a mistake id of grader/mistakes.py, or one of the broken programs
(`compile-error`, `infinite-loop`, `writes-nan`, `missing-output`, `missing-input`).

Everything grades in-process (pool=None) except what needs the sandbox: the infinite loop and the killed
worker, which go through one module-scoped `WorkerPool`.
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from grader.core.errors import InputError
from grader.grading.mistakes import MISTAKES_BY_ID
from grader.grading.pipeline import GradeOptions, GradeResult, flip_image, grade
from grader.grading.submissions import load_submission
from grader.imaging.images import png_bytes
from grader.interface.profiles import load_profile
from grader.spec.assignments import Assignment, builtin_assignments, load_assignment
from grader.spec.assignments import resolve_assignment as resolve_builtin

STUDENTS = Path(__file__).resolve().parent / "students"
#: Test-only assignments, one per lighting convention (grader/spec/conventions.py), and their corpus
#: (tests/students/<name>/): correct programs in that convention, and its mistakes.
CONVENTION_ASSIGNMENTS = Path(__file__).resolve().parent / "assignments"


def resolve_assignment(name: str) -> Assignment:
    """A built-in assignment, or one of CONVENTION_ASSIGNMENTS by name."""
    path = CONVENTION_ASSIGNMENTS / f"{name}.toml"
    return load_assignment(path) if path.is_file() else resolve_builtin(name)

ASSIGNMENTS = ("ambient", "diffuse", "flat", "ambient-diffuse", "specular-phong", "specular-blinn-phong",
               "phong-shading", "point-light", "spot-light", "normal-matrix", "multiple-lights")
PROFILES = ("pv227", "uniforms")

#: No PNGs, FLIP or model matching: they do not change scores or diagnoses and cost time.
FAST = GradeOptions(images=False, match_model=False, flip=False)

#: Each mistake as a student wrote it: (assignment, case folder = mistake id, profile, the scene that targets
#: it). The target is the assignment scene where the mistake shows most (lowest score, then most pixels over
#: the threshold) among those whose diagnosis names it, found by grading the whole assignment; the test grades
#: only the target scene (scenes are scored and diagnosed independently, and diagnosing the others would
#: double the file's runtime). Measured (Mesa llvmpipe 22.3): score on the target scene (a correct
#: submission scores 100 there) and whether the diagnosis names the mistake.
MISTAKE_CASES = [
    # assignment,          mistake id,                     profile,    target scene         score  diagnosis
    ("phong-shading",        "no-fragment-renormalize",      "pv227",    "coarse-sphere"),    # 0.00  ok
    ("diffuse",              "no-vertex-renormalize",        "pv227",    "diffuse-ellipsoids"),  # 0.00 ok
    ("normal-matrix",        "model-matrix-normals",         "pv227",    "normal-matrix-pawns"),  # 0.00 ok
    ("diffuse",              "model-matrix-normals",         "uniforms", "diffuse-ellipsoids"),  # 0.00 ok (model-view)
    ("specular-blinn-phong", "phong-instead-of-blinn-phong", "pv227",    "specular-torus"),   # 0.00  ok
    ("specular-phong",       "blinn-phong-instead-of-phong", "uniforms", "specular-torus"),   # 0.00  ok
    ("phong-shading",        "gouraud-instead-of-phong",     "uniforms", "coarse-sphere"),    # 0.00  ok
    ("ambient-diffuse",      "flat-instead-of-gouraud",      "uniforms", "ambient-diffuse-pawns"),  # 0.00 ok
    ("specular-phong",       "specular-not-gated",           "uniforms", "backlit-spheres"),  # 56.86 ok (hidden scene added)
    ("ambient-diffuse",      "no-clamp-diffuse",             "pv227",    "ambient-diffuse-spheres"),  # 43.22 ok
    ("specular-phong",       "no-clamp-specular",            "uniforms", "ads-pawns"),        # 0.00  ok
    ("point-light",          "light-in-eye-space",           "pv227",    "point-light-pawns"),  # 0.00 ok
    ("diffuse",              "light-direction-reversed",     "uniforms", "diffuse-spheres"),  # 0.00  ok
    ("specular-phong",       "reflect-wrong-sign",           "pv227",    "specular-spheres"),  # 54.59 ok
    ("specular-blinn-phong", "eye-vector-reversed",          "uniforms", "specular-torus"),   # 0.00  ok
    ("phong-shading",        "eye-at-origin",                "pv227",    "specular-torus"),   # 0.00  ok
    ("multiple-lights",      "directional-as-point",         "pv227",    "multiple-lights-spheres"),  # 0.00 ok
    ("spot-light",           "spot-angle-vs-cosine",         "pv227",    "spot-light-pawns"),  # 0.00 ok
    ("spot-light",           "spot-inverted",                "uniforms", "spot-light-pawns"),  # 0.00 ok
    ("spot-light",           "spot-on-ambient",              "pv227",    "spot-light-pawns"),  # 0.00 ok
    ("point-light",          "no-attenuation",               "uniforms", "attenuation"),      # 0.00  ok
    ("point-light",          "attenuation-linear-d",         "pv227",    "attenuation"),      # 0.00  ok
    ("specular-blinn-phong", "half-vector-not-normalized",   "uniforms", "specular-torus"),   # 0.00  ok
    ("specular-phong",       "shininess-ignored",            "pv227",    "specular-spheres"),  # 0.00 ok
    ("specular-blinn-phong", "specular-diffuse-colour",      "pv227",    "specular-torus"),   # 0.00  ok
    ("multiple-lights",      "global-ambient-missing",       "pv227",    "multiple-lights"),  # 0.00  ok
    ("multiple-lights",      "first-light-only",             "uniforms", "multiple-lights"),  # 0.00  ok
    # mistakes that exist under a lighting convention only (tests/assignments/)
    ("phong-shading-ungated", "specular-gated",              "pv227",    "backlit-spheres"),  # 38.74 ok
    ("spot-light-smooth",    "spot-hard-edge",               "uniforms", "spot-smooth-floor"),  # 0.00 ok
    ("normal-matrix-fragment", "vertex-renormalized",        "pv227",    "normal-matrix-coarse"),  # 37.07 ok
    ("two-sided",            "one-sided-lighting",           "pv227",    "two-sided-planes"),  # 0.00  ok
]

#: Correct programs written in each convention's style (the test assignments' corpus): (assignment, profile).
#: The smooth spot needs the inner cone, which the pv227 blocks do not carry; `uniforms` binds it.
CONVENTION_CORRECT = [("phong-shading-ungated", "pv227"), ("phong-shading-ungated", "uniforms"),
                      ("normal-matrix-fragment", "pv227"), ("normal-matrix-fragment", "uniforms"),
                      ("spot-light-smooth", "uniforms"), ("two-sided", "pv227"), ("two-sided", "uniforms")]

#: The same mistakes written again for the assignments whose scenes did not catch them before issue 10 (each
#: is that assignment's correct shader with the one mistake): the scene added for it is the target. Measured
#: like MISTAKE_CASES; the whole assignment's total in brackets (a correct submission scores 100).
HOLE_CASES = [
    # assignment,          mistake id,                 profile,    target scene            score  [total]  diagnosis
    ("phong-shading",        "specular-not-gated",       "uniforms", "backlit-spheres"),       # 38.74 [84.69] ok
    ("normal-matrix",        "specular-not-gated",       "pv227",    "backlit-spheres"),       # 38.74 [82.50] ok
    ("specular-blinn-phong", "specular-not-gated",       "uniforms", "backlit-spheres"),       # 35.97 [83.99] ok
    ("point-light",          "specular-not-gated",       "pv227",    "point-light-side"),      # 18.86 [79.72] ok
    ("spot-light",           "specular-not-gated",       "pv227",    "spot-light-side"),       # 22.64 [74.21] ok
    ("multiple-lights",      "specular-not-gated",       "uniforms", "multiple-lights-backlit"),  # 5.49 [68.50] ok
    ("point-light",          "no-fragment-renormalize",  "pv227",    "point-light-side"),      # 60.08 [87.93] ok
    ("spot-light",           "no-fragment-renormalize",  "uniforms", "spot-light-side"),       # 70.11 [82.62] ok
    ("multiple-lights",      "no-fragment-renormalize",  "pv227",    "multiple-lights-backlit"),  # 0.00 [63.55] ok
    ("diffuse",              "no-clamp-diffuse",         "pv227",    "diffuse-coarse"),        # 39.18 [83.03] ok
    ("point-light",          "no-clamp-diffuse",         "uniforms", "point-light-side"),      # 0.00  [69.86] ok
    ("spot-light",           "no-clamp-diffuse",         "pv227",    "spot-light-side"),       # 0.00  [65.63] ok
    # under renormalize = "fragment" a forgotten fragment normalize leaves the normal unnormalised everywhere
    ("normal-matrix-fragment", "no-fragment-renormalize", "pv227",   "normal-matrix"),         # 0.00  [22.22] ok
]

#: The broken programs: where the compile error is (fragment.glsl, this line) and what it names.
COMPILE_ERROR = ("phong-shading", "compile-error", "uniforms")
COMPILE_ERROR_LINE = 35
INFINITE_LOOP = ("phong-shading", "infinite-loop", "pv227")
WRITES_NAN = ("specular-phong", "writes-nan", "pv227")  # pow() of a negative cosine, colour left unclamped

#: The sandbox's wall-clock limit for the tests that go through it, seconds, and the slack allowed on top of
#: it for killing the worker and noticing (the pool polls; the parent measures).
SANDBOX_TIMEOUT_S = 5.0
SANDBOX_SLACK_S = 2.0


# --- helpers ---------------------------------------------------------------------------------------------------

def _grade(assignment: str | Assignment, case: str, profile: str, *, pool=None, options: GradeOptions = FAST,
           timeout_s: float | None = None) -> GradeResult:
    a = assignment if isinstance(assignment, Assignment) else resolve_assignment(assignment)
    return grade(load_submission(STUDENTS / a.name / case), a, load_profile(profile), pool=pool,
                 options=options, timeout_s=timeout_s)


def _only(assignment: str, scene: str) -> Assignment:
    """The built-in assignment reduced to one of its scenes (same model, tolerances, weight, visibility)."""
    full = resolve_assignment(assignment)
    entries = [entry.model_dump() for entry, s in full.loaded_scenes if s.name == scene]
    assert entries, f"{scene} is not a scene of {assignment}"
    return Assignment.model_validate({**full.model_dump(), "scenes": entries, "base_dir": full.base_dir})


def _scene(result: GradeResult, name: str) -> dict:
    by_name = {s["name"]: s for s in result.scenes}
    assert name in by_name, f"scene {name!r} is not graded; the assignment has {sorted(by_name)}"
    return by_name[name]


def _summary(result: GradeResult) -> str:
    lines = [f"{result.assignment} [{result.profile}]: {result.status} {result.score} {result.message[:400]}"]
    for s in result.scenes:
        d = s["diagnosis"]
        lines.append(f"  {s['name']}: {s['score']} (over threshold {s['metrics']['fraction_over_threshold']:.4f}, "
                     f"diagnosis {d and d['mistake_id']}, alternatives {d and d['alternatives']})")
    return "\n".join(lines)


@pytest.fixture(scope="module")
def pool():
    """One sandbox worker with a short wall-clock limit, shared by the tests that need the sandbox."""
    from grader.sandbox.pool import WorkerPool

    with WorkerPool(workers=1, timeout_s=SANDBOX_TIMEOUT_S) as p:
        yield p


# --- the corpus itself --------------------------------------------------------------------------------------

def test_the_corpus_covers_every_assignment_and_every_known_mistake():
    assert set(builtin_assignments()) == set(ASSIGNMENTS)
    for assignment in ASSIGNMENTS:
        for profile in PROFILES:
            folder = STUDENTS / assignment / f"correct-{profile}"
            assert (folder / "vertex.glsl").is_file() and (folder / "fragment.glsl").is_file(), folder
    assert {case for _, case, _, _ in MISTAKE_CASES} == set(MISTAKES_BY_ID)
    for assignment, case, _, scene in MISTAKE_CASES + HOLE_CASES:
        assert case in MISTAKES_BY_ID
        assert (STUDENTS / assignment / case / "fragment.glsl").is_file()
        names = [s.name for _, s in resolve_assignment(assignment).loaded_scenes]
        assert scene in names, f"{scene} is not a scene of {assignment}: {names}"


def test_the_correct_corpus_uses_directions_as_handed_over():
    """Like the lab framework's own shaders, the correct programs take spot directions and directional lights'
    directions as the unit vectors the grader hands over (`dot(-L, light.spot_direction)`), never normalize()
    them: what test_correct_implementation_scores_at_least_99 checks is that every profile hands units."""
    import re

    handed = re.compile(r"normalize\(\s*[\w\[\]]+\.(?:spot_direction|position\.xyz)\s*\)")
    directions = 0
    for folder in STUDENTS.glob("*/correct-*"):
        for path in folder.glob("*.glsl"):
            text = path.read_text()
            assert not handed.search(text), f"{path.relative_to(STUDENTS)} normalises a handed-over direction"
            directions += text.count("spot_direction") + text.count("position.xyz")
    assert directions > 20


def test_the_corpus_is_not_the_reference():
    """Students write their own code: nothing of the reference's helpers or hooks appears in the corpus."""
    for path in STUDENTS.rglob("*.glsl"):
        text = path.read_text()
        for marker in ("safe_normalize", "safe_pow", "MISTAKE_", "#include", "u_lights[LIGHT_COUNT]"):
            assert marker not in text, f"{path.relative_to(STUDENTS)} contains {marker!r}"


# --- correct implementations ----------------------------------------------------------------------------------

@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_correct_implementation_scores_at_least_99(assignment: str, profile: str):
    result = _grade(assignment, f"correct-{profile}", profile, options=GradeOptions(
        images=False, match_model=False, flip=False, terms="all"))
    assert result.status == "graded", _summary(result)
    assert result.profile == profile and result.assignment == assignment
    assert result.score >= 99.0, _summary(result)
    assert len(result.scenes) == len(resolve_assignment(assignment).scenes)
    # the lighting-term decomposition blames nothing in a correct submission (docs/terms.md)
    blamed = {s["name"]: s["terms"]["blamed"] for s in result.scenes if s.get("terms")}
    assert blamed and all(b == [] for b in blamed.values()), blamed


def test_every_convention_assignment_has_its_correct_corpus():
    names = {p.stem for p in CONVENTION_ASSIGNMENTS.glob("*.toml")}
    assert names == {a for a, _ in CONVENTION_CORRECT} and not names & set(builtin_assignments())
    for assignment, profile in CONVENTION_CORRECT:
        assert (STUDENTS / assignment / f"correct-{profile}" / "fragment.glsl").is_file()


@pytest.mark.parametrize("assignment, profile", CONVENTION_CORRECT, ids=[f"{a}-{p}" for a, p in CONVENTION_CORRECT])
def test_correct_implementation_in_a_convention_scores_at_least_99(assignment: str, profile: str):
    result = _grade(assignment, f"correct-{profile}", profile)
    assert result.status == "graded", _summary(result)
    assert result.score >= 99.0, _summary(result)


@pytest.mark.parametrize("assignment, written_for", [("phong-shading-ungated", "phong-shading"),
                                                     ("normal-matrix-fragment", "normal-matrix"),
                                                     ("two-sided", "point-light")])
def test_a_convention_changes_the_grade_of_the_lectures_correct_program(assignment: str, written_for: str):
    """The lecture's correct program is not correct under every convention (nor the other way round): the
    convention is an option that grades differently, never a silent change."""
    lecture = grade(load_submission(STUDENTS / written_for / "correct-pv227"), resolve_assignment(assignment),
                    load_profile("pv227"), pool=None, options=FAST)
    assert lecture.status == "graded" and lecture.score < 99.0, _summary(lecture)


# --- known mistakes ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("assignment, mistake, profile, target", MISTAKE_CASES + HOLE_CASES,
                         ids=[f"{a}/{m}" for a, m, _, _ in MISTAKE_CASES + HOLE_CASES])
def test_mistake_loses_points_and_is_diagnosed(assignment: str, mistake: str, profile: str, target: str):
    result = _grade(_only(assignment, target), mistake, profile,
                    options=GradeOptions(images=False, match_model=False, flip=False, diagnose=True))
    assert result.status == "graded", _summary(result)
    scene = _scene(result, target)
    assert 100.0 - scene["score"] >= 10.0, _summary(result)
    assert scene["diagnosis"] is not None, _summary(result)
    assert scene["diagnosis"]["mistake_id"] == mistake, _summary(result)
    assert scene["diagnosis"]["hint"], "the diagnosis must tell the student what to look at"


# --- broken programs ------------------------------------------------------------------------------------------

def test_compile_error_reports_the_line_and_its_source():
    assignment, case, profile = COMPILE_ERROR
    result = _grade(assignment, case, profile)
    assert result.status == "compile_error" and result.score == 0 and not result.compile_ok
    assert result.scenes == []
    source_line = (STUDENTS / assignment / case / "fragment.glsl").read_text().splitlines()[COMPILE_ERROR_LINE - 1]
    first = result.errors[0]
    assert first["stage"] == "fragment"
    assert first["line"] == COMPILE_ERROR_LINE
    assert first["source_line"] == source_line
    assert "eye_dir" in source_line and "eye_dir" in first["message"] and "undeclared" in first["message"]
    assert first["column"] == source_line.index("eye_dir") + 1
    as_json = result.to_dict()["compile"]
    assert as_json["ok"] is False and as_json["errors"][0]["line"] == COMPILE_ERROR_LINE
    assert f"fragment.glsl:{COMPILE_ERROR_LINE}:" in result.message
    assert all(e["severity"] == "error" for e in result.errors)
    assert all(w["severity"] == "warning" for w in result.warnings)


@pytest.mark.parametrize("assignment, case, profile, missing", [
    ("diffuse", "missing-output", "pv227", "final_color"),  # the output named out_color, at location 1
    ("diffuse", "missing-input", "uniforms", "normal"),     # the normal input named in_normal
])
def test_interface_error_names_what_is_missing(assignment: str, case: str, profile: str, missing: str):
    result = _grade(assignment, case, profile)
    assert result.status == "compile_error" and not result.compile_ok and result.score == 0
    assert result.scenes == []
    assert f"'{missing}'" in result.message, result.message
    assert f"does not match the course's interface (profile '{profile}')" in result.message, result.message
    assert result.errors and all(e["stage"] == "interface" for e in result.errors)
    assert any(f"'{missing}'" in e["message"] for e in result.errors)
    assert result.binds_with == [] and "binds with" not in result.message


def test_a_renamed_single_output_is_graded_with_a_note():
    result = _grade("diffuse", "output-renamed", "pv227")
    assert result.status == "graded" and result.score == 100, _summary(result)
    (note,) = [w for w in result.warnings if w["stage"] == "interface"]
    assert note["severity"] == "warning" and "'out_color'" in note["message"] and "location 0" in note["message"]
    assert result.errors == [] and result.to_dict()["compile"]["warnings"][-1] == note


@pytest.mark.parametrize("written_for, graded_with", [("uniforms", "pv227"), ("pv227", "uniforms")])
def test_a_program_for_the_other_profile_is_told_which_profile_it_binds_with(written_for: str, graded_with: str):
    result = _grade("diffuse", f"correct-{written_for}", graded_with)
    assert result.status == "compile_error" and result.errors
    assert all(e["stage"] == "interface" and e["severity"] == "error" for e in result.errors)
    assert result.binds_with == [written_for] and result.to_dict()["compile"]["binds_with"] == [written_for]
    assert f"It binds with profile '{written_for}' (--profile {written_for})." in result.message.splitlines()[1]


def test_nan_output_is_scored_not_fatal():
    assignment, case, profile = WRITES_NAN
    result = _grade(assignment, case, profile, options=GradeOptions(images=True, flip=True))
    assert result.status == "graded", _summary(result)
    assert math.isfinite(result.score) and 0.0 <= result.score < 99.0
    assert sum(s["metrics"]["nan_pixels"] for s in result.scenes) > 0
    for s in result.scenes:
        assert math.isfinite(s["score"])
        if s["metrics"]["nan_pixels"]:
            assert any("NaN" in note for note in s["notes"])
    json.dumps(result.to_dict(), allow_nan=False)  # the result object stays valid JSON
    assert set(result.images) == {s["name"] for s in result.scenes}


@pytest.mark.parametrize("case", [WRITES_NAN, ("phong-shading", "no-fragment-renormalize", "pv227"),
                                  ("phong-shading", "correct-pv227", "pv227")], ids=lambda c: c[1])
def test_flip_made_afterwards_from_the_pngs_matches_the_in_grade_flip(case):
    """What the service makes on demand (flip_image) is the in-grade FLIP of the images on screen."""
    result = _grade(*case, options=GradeOptions(images=True, flip=True))
    assert result.status == "graded", _summary(result)
    for s in result.scenes:
        pngs = result.images[s["name"]]
        png, mean = flip_image(pngs["reference"], pngs["student"])
        assert png.startswith(b"\x89PNG")
        if s["metrics"]["nan_pixels"]:  # magenta on screen vs the farthest colour in the grade: both large
            assert mean > 0.05 and s["metrics"]["flip_mean"] > 0.05
        else:
            assert mean == pytest.approx(s["metrics"]["flip_mean"], abs=1e-4), s["name"]  # measured: <= 3e-5
    assert default_options_leave_flip_out(result.scenes[0]["name"], case)


def default_options_leave_flip_out(scene: str, case) -> bool:
    result = _grade(*case, options=GradeOptions())
    s = next(s for s in result.scenes if s["name"] == scene)
    residual = {"residual"} if s["score"] < 100 and not s["diagnosis"] else set()  # the terms' fit (docs/terms.md)
    return s["metrics"]["flip_mean"] is None and set(result.images[scene]) == {"reference", "student", "diff"} | residual


def test_flip_image_names_a_bad_png():
    good = png_bytes(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match="student.png"):
        flip_image(good, b"not a png")
    with pytest.raises(InputError, match="4x4 px and the student image 5x4 px"):
        flip_image(good, png_bytes(np.zeros((4, 5, 3), np.uint8)))


# --- the sandbox --------------------------------------------------------------------------------------------

def test_infinite_loop_times_out_and_the_next_submission_grades(pool):
    warm = _grade(*COMPILE_ERROR, pool=pool)  # a started worker, and compile errors come back through the pool
    assert warm.status == "compile_error" and warm.errors[0]["line"] == COMPILE_ERROR_LINE
    started = time.perf_counter()
    result = _grade(*INFINITE_LOOP, pool=pool)
    elapsed = time.perf_counter() - started
    assert result.status == "timeout", _summary(result)
    assert f"{SANDBOX_TIMEOUT_S} s" in result.message, result.message  # the message states the limit
    assert SANDBOX_TIMEOUT_S <= result.duration_s <= SANDBOX_TIMEOUT_S + SANDBOX_SLACK_S, result.duration_s
    assert elapsed <= SANDBOX_TIMEOUT_S + SANDBOX_SLACK_S, f"took {elapsed:.1f} s"

    # the same pool, its replaced worker, the pool's own limit
    after = _grade("phong-shading", "correct-pv227", "pv227", pool=pool)
    assert after.status == "graded", _summary(after)
    assert after.score >= 99.0, _summary(after)


def test_worker_killed_mid_render_is_crashed_and_the_pool_carries_on(pool):
    warm = _grade(*COMPILE_ERROR, pool=pool)  # a started worker, and compile errors come back through the pool
    assert warm.status == "compile_error" and warm.errors[0]["line"] == COMPILE_ERROR_LINE
    (pid,) = pool.pids()
    killer = threading.Timer(1.0, os.kill, (pid, signal.SIGKILL))
    killer.start()
    try:
        result = _grade(*INFINITE_LOOP, pool=pool)
    finally:
        killer.cancel()
    assert result.status == "crashed", _summary(result)
    assert result.message

    after = _grade("ambient", "correct-uniforms", "uniforms", pool=pool)
    assert after.status == "graded" and after.score >= 99.0, _summary(after)


# --- which lighting model the images match: bounds, then exact errors only where needed ---------------------

def test_model_match_decides_like_the_exact_sums_and_computes_little():
    import random

    from grader.grading.matching import ModelMatch

    rng = random.Random(5)
    for trial in range(200):
        models = [f"m{k}" for k in range(rng.randint(1, 6))]
        exact = {m: [rng.choice([rng.uniform(0, 1), 0.25]) for _ in range(3)] for m in models}  # ties happen
        computed = []
        matcher = ModelMatch()
        for scene in range(3):
            for m in models:
                e = exact[m][scene]
                lo, hi = e - rng.uniform(0, 0.3), e + rng.uniform(0, 0.3)
                draw = rng.random()
                if draw < 0.2:
                    matcher.add(m, exact=e)
                elif draw < 0.6:
                    matcher.add(m, bounds=(lo, hi), compute=lambda e=e: computed.append(e) or e)
                else:  # the bounds too only when asked for
                    matcher.add(m, bound=lambda lo=lo, hi=hi: (lo, hi), compute=lambda e=e: computed.append(e) or e)
        sums = {m: sum(exact[m]) for m in models}
        assert matcher.best() == min(sums, key=sums.get), trial
    matcher = ModelMatch()
    matcher.add("a", bounds=(0.0, 0.1), compute=lambda: pytest.fail("no need to compute"))
    matcher.add("b", bounds=(0.5, 0.9), compute=lambda: pytest.fail("no need to compute"))
    assert matcher.best() == "a" and ModelMatch().best() is None
    matcher = ModelMatch()  # "b"'s first scene alone rules it out: its second scene's bounds are never asked for
    matcher.add("a", exact=0.1)
    matcher.add("a", exact=0.1)
    matcher.add("b", bound=lambda: (0.5, 0.9), compute=lambda: pytest.fail("no need to compute"))
    matcher.add("b", bound=lambda: pytest.fail("no need to bound"), compute=lambda: pytest.fail("no need to compute"))
    assert matcher.best() == "a"
    with pytest.raises(ValueError, match="compute"):
        matcher.add("c", bound=lambda: (0.0, 1.0))


def test_matched_model_equals_the_brute_force_argmin():
    from grader.engine.render import Frame
    from grader.grading.matching import ModelMatch, add_model_errors
    from grader.grading.references import WorkerCache, closest_reference, worker_cache
    from grader.imaging.compare import compare
    from grader.spec.scene import LightingModel, all_models

    a = resolve_assignment("specular-phong")
    cache = WorkerCache(worker_cache().renderer)  # the renderer grade() uses here: one GL context for this file
    for looks_like in ("gouraud/phong", "gouraud/blinn-phong", "phong/phong", "flat/phong"):
        matcher, sums = ModelMatch(), {}
        rng = np.random.default_rng(1)
        for _, scene in a.loaded_scenes:
            frame = cache.reference(scene, LightingModel.parse(looks_like))
            noise = rng.uniform(-2 / 255, 2 / 255, frame.colour.shape).astype(np.float32) * frame.coverage[..., None]
            stu = Frame(frame.colour + noise, frame.coverage)
            ref, cmp = closest_reference(cache, scene, a.lighting_model, stu, a.tolerances, with_flip=False)
            add_model_errors(matcher, cache, scene, stu, ref, cmp, a.tolerances)
            for m in all_models(scene.effects):
                r = cache.reference(scene, m)
                e = compare(r.rgb, r.coverage, stu.rgb, stu.coverage, with_flip=False).metrics.tolerant_mean_error
                sums[str(m)] = sums.get(str(m), 0.0) + e
        assert matcher.best() == min(sums, key=sums.get) == looks_like


def test_the_visible_block_is_computed_from_the_visible_scenes_alone():
    """A shader that is black only where the camera is high (the hidden ambient-pawns: eye y = 1.6, the
    visible ambient-spheres: y = 0) loses points on the hidden scene only; the visible block does not see it."""
    from grader.grading.pipeline import Submission

    folder = STUDENTS / "ambient" / "correct-pv227"
    line = "    vs_color = material.ambient * ambient_light;"
    vs = (folder / "vertex.glsl").read_text()
    assert line in vs
    probe = vs.replace(line, "    vs_color = camera.eye_position.y > 1.0 ? vec3(0.0) : "
                             "material.ambient * ambient_light;")
    a, profile = resolve_assignment("ambient"), load_profile("pv227")
    result = grade(Submission(probe, (folder / "fragment.glsl").read_text()), a, profile,
                   options=GradeOptions(images=False, diagnose=False))
    scores = {s["name"]: s["score"] for s in result.scenes}
    assert [s["name"] for s in result.scenes] == ["ambient-spheres", "ambient-pawns"]  # the assignment's order
    assert scores["ambient-spheres"] == 100.0 and scores["ambient-pawns"] < 50.0
    data = result.to_dict()
    assert data["score"] == round((100.0 + scores["ambient-pawns"]) / 2, 2)
    assert data["visible"]["score"] == 100.0 and data["visible"]["duration_s"] < data["duration_s"]
    # over the visible scene alone the correct solution's model is the best match, whatever the hidden one says
    correct = grade(Submission(vs, (folder / "fragment.glsl").read_text()), a, profile,
                    options=GradeOptions(images=False, diagnose=False))
    assert data["visible"]["matched_model"] == correct.to_dict()["visible"]["matched_model"] is not None
    # no hidden scene: the visible block is the whole result
    flat = GradeResult("compile_error", "ambient", "pv227", duration_s=0.25).to_dict()
    assert flat["visible"] == {"score": 0.0, "matched_model": None, "matched_shading": None,
                               "matched_specular": None, "duration_s": 0.25}


LOOPS_WHEN_HIGH = """#version 430 core

layout(std140, binding = 0) uniform CameraData {
    mat4 projection;
    mat4 projection_inv;
    mat4 view;
    mat4 view_inv;
    mat3 view_it;
    vec3 eye_position;
} camera;

in vec3 vs_color;

layout(location = 0) out vec4 final_color;

void main()
{
    vec3 color = vs_color;
    int i = 0;
    while (camera.eye_position.y > 1.0 && i < 8) {  // never ends where the camera is high: i stays 0
        // heavy enough per iteration that llvmpipe's cap (65535 iterations) still takes far longer than the
        // test's 5 s limit on an idle machine
        for (int k = 0; k < 8; ++k) {
            color += 1e-9 * vec3(sin(color.x + 1.0), cos(color.y), sin(color.z * 3.0));
            color += 1e-9 * vec3(pow(abs(color.y) + 1.0, 1.5), exp(-color.x), log(abs(color.z) + 2.0));
            color -= 1e-9 * vec3(sqrt(abs(color.z) + 1.0), tan(color.x * 0.1), atan(color.y, 2.0));
        }
    }
    final_color = vec4(color, 1.0);
}
"""


def test_a_program_that_loops_on_a_hidden_scene_only_is_graded_on_the_visible_ones(pool):
    """The status must not say what a hidden scene made the program do: the visible scenes' grade (sent by
    the worker before any hidden scene starts) stands, the hidden scene scores 0 with the instructor's note."""
    from grader.grading.pipeline import Submission
    from grader.grading.visibility import student_result

    folder = STUDENTS / "ambient" / "correct-pv227"
    a = resolve_assignment("ambient")
    started = time.perf_counter()
    result = grade(Submission((folder / "vertex.glsl").read_text(), LOOPS_WHEN_HIGH), a, load_profile("pv227"),
                   pool=pool, options=GradeOptions(images=True, diagnose=False))
    elapsed = time.perf_counter() - started
    assert result.status == "graded" and SANDBOX_TIMEOUT_S <= elapsed <= SANDBOX_TIMEOUT_S + SANDBOX_SLACK_S
    visible, hidden = result.scenes
    assert visible["name"] == "ambient-spheres" and visible["score"] == 100.0 and set(result.images) == {
        "ambient-spheres"}
    assert hidden["name"] == "ambient-pawns" and hidden["score"] == 0.0 and hidden["metrics"] is None
    assert "Not graded (timeout)" in hidden["notes"][0]
    data = result.to_dict()
    assert data["score"] == 50.0 and data["visible"]["score"] == 100.0 and data["message"] == ""
    assert data["visible"]["matched_model"] is not None and data["visible"]["duration_s"] < SANDBOX_TIMEOUT_S
    seen = student_result(data, a)
    assert seen["status"] == "graded" and seen["hidden"]["passed"] is False and "timeout" not in repr(seen)


# --- what the model report may claim ---------------------------------------------------------------------------

MATCHED = GradeOptions(images=False, match_model=True, flip=False)


def test_model_report_follows_the_diagnosis_of_a_per_fragment_mistake():
    # Forgetting to renormalise the interpolated normal darkens the highlights; against the correct references
    # alone that looked like gouraud/blinn-phong, a model in which the mistake cannot be made.
    result = _grade("phong-shading", "no-fragment-renormalize", "pv227", options=MATCHED)
    named = {s["diagnosis"]["mistake_id"] for s in result.scenes if s["diagnosis"]}
    assert named == {"no-fragment-renormalize"}, _summary(result)
    assert (result.matched_shading, result.matched_specular) == ("phong", "blinn-phong")  # the student's H
    assert result.to_dict()["matched_model"] == "phong/blinn-phong"


@pytest.mark.parametrize("assignment, profile", [("diffuse", "pv227"), ("ambient-diffuse", "uniforms")])
def test_a_diffuse_only_assignment_leaves_the_specular_model_undetermined(assignment: str, profile: str):
    result = _grade(assignment, f"correct-{profile}", profile, options=MATCHED)
    data = result.to_dict()
    assert result.score == 100 and (data["matched_shading"], data["matched_specular"]) == ("gouraud", "undetermined")
    assert data["matched_model"] == "gouraud/undetermined"


def test_model_report_never_names_a_model_the_diagnosis_rules_out():
    result = _grade("phong-shading", "gouraud-instead-of-phong", "uniforms", options=MATCHED)
    assert any(s["diagnosis"] and s["diagnosis"]["mistake_id"] == "gouraud-instead-of-phong" for s in result.scenes)
    assert result.matched_shading == "gouraud" and result.matched_model.startswith("gouraud/")


def test_report_model_says_undetermined_where_no_scene_tells_models_apart_or_diagnoses_disagree():
    from grader.grading.matching import UNDETERMINED, ModelMatch, report_model
    from grader.grading.references import WorkerCache, worker_cache

    a = resolve_assignment("ambient")  # no light direction reaches the image: shading cannot be told
    cache = WorkerCache(worker_cache().renderer)
    scenes = [s for _, s in a.loaded_scenes]
    matcher = ModelMatch()
    for m in ("flat", "gouraud", "phong"):
        for sp in ("phong", "blinn-phong"):
            matcher.add(f"{m}/{sp}", exact={"flat": 0.3, "gouraud": 0.1, "phong": 0.2}[m])
    assert report_model(matcher, cache, scenes, [], a.tolerances) == (UNDETERMINED, UNDETERMINED)
    b = resolve_assignment("phong-shading")
    scenes = [s for _, s in b.loaded_scenes]
    assert report_model(matcher, cache, scenes, [], b.tolerances) == ("gouraud", "phong")  # the first on a tie
    # the diagnoses disagree on the shading (one scene per-fragment, one Gouraud): shading is undetermined
    both = ["no-fragment-renormalize", "gouraud-instead-of-phong"]
    assert report_model(matcher, cache, scenes, both, b.tolerances)[0] == UNDETERMINED
    # a diagnosis that fixes the shading wins over a smaller error of a model it rules out
    assert report_model(matcher, cache, scenes, ["no-fragment-renormalize"], b.tolerances)[0] == "phong"


def test_a_grading_worker_has_its_context_and_the_grading_code_ready_before_its_first_job():
    """The grading pools' workers (grader.grading.worker.grading_pool) make the GL context and import the grading
    code before they report ready: a fresh worker's first grade does not pay for them. Two workers split
    llvmpipe's threads between them."""
    from _sandbox_jobs import grading_worker_facts

    from grader.grading.worker import grading_pool

    with grading_pool(2, timeout_s=60.0) as pool:
        outcomes = pool.map(grading_worker_facts, [None, None])
    for outcome in outcomes:
        assert outcome.ok, outcome.message
        assert outcome.value["type"] == "GradingWorkerState" and outcome.value["context_made"]
        assert {"grader.grading.pipeline", "grader.grading.diagnosis", "grader.grading.terms"} <= \
            set(outcome.value["imported"])
        assert outcome.value["lp_num_threads"] == str(max(1, (os.cpu_count() or 1) // 2))


def test_a_grading_pools_environment_sets_its_workers_driver_settings():
    """A grading worker's llvmpipe settings (driver_settings: part of the render cache's key) are the pool's
    `environment`, not the grader's defaults, and the others stay (`grader bench` measures floor 1 at llvmpipe's
    own JIT setting this way; test_sandbox: the environment is set before the worker's state makes its context)."""
    from _sandbox_jobs import grading_worker_facts

    from grader.engine.gl import GALLIVM_PERF
    from grader.grading.worker import grading_pool

    inherited = os.environ.get("GALLIVM_PERF", GALLIVM_PERF)
    other = "" if inherited else GALLIVM_PERF
    with grading_pool(1, timeout_s=60.0) as plain, \
            grading_pool(1, timeout_s=60.0, environment={"GALLIVM_PERF": other}) as changed:
        before, after = plain.run(grading_worker_facts).value, changed.run(grading_worker_facts).value
    assert before["driver"]["GALLIVM_PERF"] == inherited and after["driver"]["GALLIVM_PERF"] == other
    assert after["context_made"] and {k: v for k, v in after["driver"].items() if k != "GALLIVM_PERF"} == \
        {k: v for k, v in before["driver"].items() if k != "GALLIVM_PERF"}
