"""The course kits (examples/courses/: LearnOpenGL, the OpenGL 4 Shading Language Cookbook, lighthouse3d), each
with its profile in grader/data/profiles/examples/: every correct submission (written in the tutorial's style,
one per lighting model) scores >= 99, every mistake loses points and is named, and `grader profile draft` of
each correct submission binds it and grades it >= 99 with at most its unsure lines edited."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest

from grader.engine.gl import shared_context
from grader.grading.pipeline import GradeOptions, grade
from grader.grading.submissions import find_shaders, load_submission
from grader.interface.draft import draft_profile
from grader.interface.profiles import builtin_profile_paths, load_profile, parse_profile
from grader.spec.assignments import load_assignment

ROOT = Path(__file__).resolve().parent.parent
KITS = ROOT / "examples" / "courses"

# (course, assignment, submission) -> the mistake its diagnosis names (None: correct)
CASES: dict[tuple[str, str, str], str | None] = {
    ("learnopengl", "basic-lighting", "correct"): None,
    ("learnopengl", "basic-lighting", "light-reversed"): "light-direction-reversed",
    ("learnopengl", "gouraud", "correct"): None,
    ("learnopengl", "blinn-phong", "correct"): None,
    ("learnopengl", "blinn-phong", "phong-reflection"): "phong-instead-of-blinn-phong",
    ("learnopengl", "multiple-lights", "correct"): None,
    ("learnopengl", "multiple-lights", "no-attenuation"): "no-attenuation",
    ("cookbook", "ads-per-vertex", "correct"): None,
    ("cookbook", "ads-per-vertex", "reflect-sign"): "reflect-wrong-sign",
    ("cookbook", "ads-per-fragment-texture", "correct"): None,
    ("cookbook", "spotlight", "correct"): None,
    ("cookbook", "spotlight", "spot-scales-ambient"): "spot-on-ambient",
    ("cookbook", "flat", "correct"): None,
    ("cookbook", "two-sided", "correct"): None,
    ("cookbook", "two-sided", "one-sided"): "one-sided-lighting",
    ("lighthouse3d", "directional-per-vertex", "correct"): None,
    ("lighthouse3d", "directional-per-pixel", "correct"): None,
    ("lighthouse3d", "directional-per-pixel", "light-reversed"): "light-direction-reversed",
}
CORRECT = [k for k, v in CASES.items() if v is None]
MISTAKES = [k for k, v in CASES.items() if v is not None]
OPTIONS = GradeOptions(images=False, match_model=False)


def _grade(course: str, assignment: str, case: str, profile=None):
    return grade(load_submission(KITS / course / "submissions" / assignment / case),
                 load_assignment(KITS / course / f"{assignment}.toml"),
                 profile or load_profile(f"examples/{course}"), options=OPTIONS)


def test_every_kit_submission_is_a_case_and_every_kit_has_its_profile():
    found = {(p.parts[-4], p.parts[-2], p.parts[-1]) for p in KITS.glob("*/submissions/*/*") if p.is_dir()}
    assert found == set(CASES)
    for course in {c for c, _, _ in CASES}:
        assert f"examples/{course}" in builtin_profile_paths()


def test_each_kit_has_a_correct_submission_per_lighting_model():
    models: dict[str, set[str]] = {}
    for course, assignment, _ in CORRECT:
        models.setdefault(course, set()).add(load_assignment(KITS / course / f"{assignment}.toml").model)
    assert models == {"learnopengl": {"phong/phong", "gouraud/phong", "phong/blinn-phong"},
                      "cookbook": {"gouraud/phong", "phong/phong", "phong/blinn-phong", "flat/phong"},
                      "lighthouse3d": {"gouraud/blinn-phong", "phong/blinn-phong"}}


@pytest.mark.parametrize("course, assignment, case", CORRECT, ids=["/".join(c) for c in CORRECT])
def test_correct_kit_submissions_score_at_least_99(course, assignment, case):
    result = _grade(course, assignment, case)
    assert result.status == "graded", (result.message, result.errors)
    assert result.score >= 99, [(s["name"], s["score"]) for s in result.scenes]


@pytest.mark.parametrize("course, assignment, case", MISTAKES, ids=["/".join(c) for c in MISTAKES])
def test_kit_mistakes_lose_points_and_are_named(course, assignment, case):
    result = _grade(course, assignment, case)
    assert result.status == "graded", (result.message, result.errors)
    assert result.score <= 90
    named = {s["diagnosis"]["mistake_id"] for s in result.scenes if s["diagnosis"]}
    assert named == {CASES[course, assignment, case]}, named


# --------------------------------------------------------------------------- drafts


def _toml(value: object) -> str:
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    return str(value).lower() if isinstance(value, bool) else json.dumps(value)


def _kit_entries(course: str) -> tuple[dict[str, object], dict[str, str]]:
    """The kit profile's uniforms and constants by GLSL name, and its block members' quantities by name."""
    raw = tomllib.loads(builtin_profile_paths()[f"examples/{course}"].read_text())
    names = {**raw.get("uniforms", {}), **raw.get("constants", {})}
    members = {m["name"]: m["quantity"] for b in raw.get("blocks", []) for m in b["members"] if "quantity" in m}
    return names, members


def _edit_unsure_lines(text: str, course: str) -> tuple[str, int]:
    """The draft with each line marked unsure given the kit profile's mapping of that name: what an instructor
    does with a draft. Returns the text and how many lines were edited."""
    names, members = _kit_entries(course)
    out, edited = [], 0
    for line in text.splitlines():
        if "# unsure:" not in line or line.startswith("#"):
            out.append(line)
            continue
        member = re.match(r'(\s*)\{ type = "([^"]+)", name = "(\w+)"', line)
        if member and member.group(3) in members:
            indent, glsl_type, name = member.groups()
            line = f'{indent}{{ type = "{glsl_type}", name = "{name}", quantity = {_toml(members[name])} }},'
        elif not member:
            key_text = line.split(" = ", 1)[0]
            key = json.loads(key_text) if key_text.startswith('"') else key_text
            if key in names:
                line = f"{key_text} = {_toml(names[key])}"
        edited += 1
        out.append(line)
    return "\n".join(out) + "\n", edited


@pytest.mark.parametrize("course, assignment, case", CORRECT, ids=["/".join(c) for c in CORRECT])
def test_drafts_of_kit_submissions_bind_and_grade_with_only_unsure_lines_edited(course, assignment, case):
    folder = KITS / course / "submissions" / assignment / case
    vertex, fragment = find_shaders(folder)
    vs, fs = vertex.read_text(), fragment.read_text()
    ctx = shared_context()
    from grader.engine.compiler import compile_program

    program, _ = compile_program(ctx, vs, fs)
    try:
        draft = draft_profile(ctx, program, name=f"{course}-draft", source=str(folder), sources=(vs, fs))
        text, edited = _edit_unsure_lines(draft.text, course)
        assert edited == draft.unsure <= 5, draft.text
        profile = parse_profile(tomllib.loads(text), source="edited draft")
        assert profile.check(ctx, program, vertex_source=vs, fragment_source=fs) == [], text
    finally:
        program.release()
    result = _grade(course, assignment, case, profile=profile)
    assert result.status == "graded" and result.score >= 99, (result.message, text)
