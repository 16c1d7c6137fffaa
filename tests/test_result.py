"""The typed result model (grader.grading.result): docs/results.md's field table is generated from it, stored
records of older releases still validate, and dumping gives back the same JSON."""

from __future__ import annotations

import json
import re
from pathlib import Path

from grader.grading.result import FINAL_STATUSES, GradeRecord, ResultObject, StudentResult, results_table
from grader.service.models import FINAL_STATUSES as SERVICE_FINAL

DOCS = Path(__file__).resolve().parent.parent / "docs" / "results.md"


def test_docs_field_table_is_generated_from_the_model():
    text = DOCS.read_text(encoding="utf-8")
    match = re.search(r"^\| field \| meaning \|\n(?:\|.*\n)+", text, re.M)
    assert match, "docs/results.md has no field table"
    assert match.group(0) == results_table(), (
        "docs/results.md's field table drifted from grader/grading/result.py: "
        "regenerate it with `python -m grader.grading.result`")
    for name in GradeRecord.model_fields:
        assert f"| `{name}` |" in text


def test_one_status_list():
    assert SERVICE_FINAL == FINAL_STATUSES == ("graded", "compile_error", "timeout", "crashed", "invalid")


def test_a_record_of_an_older_release_validates_with_defaults():
    legacy = {"status": "graded", "assignment": "diffuse", "profile": "pv227", "score": 50, "message": "",
              "compile": {"ok": True, "errors": [], "warnings": []},
              "scenes": [{"name": "s", "score": 50.0, "weight": 1.0, "metrics": {"x": 1}, "diagnosis": None,
                          "notes": [], "extra_key": 3}],
              "matched_model": "phong/phong", "duration_s": 1.5}
    record = ResultObject.model_validate(legacy)
    assert record.compile.binds_with == [] and record.matched_shading is None and record.visible is None
    assert record.scenes[0].visibility == "visible" and record.scenes[0].images == {}
    assert record.scenes[0].model_extra == {"extra_key": 3}  # extra fields are kept, not dropped


def test_dump_gives_back_the_same_json():
    record = {"status": "invalid", "assignment": "diffuse", "profile": "pv227", "score": 0.0, "message": "bad",
              "compile": {"ok": False, "errors": [{"stage": "source", "file": "f.glsl", "line": 2, "column": None,
                                                   "message": "NUL", "source_line": None}],
                          "warnings": [{"stage": "interface", "line": None, "column": None, "severity": "warning",
                                        "message": "renamed", "source_line": None}], "binds_with": []},
              "scenes": [], "matched_model": None, "matched_shading": None, "matched_specular": None,
              "grader_version": "0.1.0", "duration_s": 0.0, "timing": None,
              "visible": {"score": 0.0, "matched_model": None, "matched_shading": None, "matched_specular": None,
                          "duration_s": 0.0}}
    assert json.dumps(GradeRecord.model_validate(record).model_dump(mode="json")) == json.dumps(record)
    student = {k: v for k, v in record.items() if k != "visible"} | {
        "hidden": {"view": "pass_fail", "chosen": "pass_fail", "release_at": "2026-01-01T00:00:00Z", "scenes": 2,
                   "pass_score": 100.0, "passed": None}}
    assert StudentResult.model_validate(student).model_dump(mode="json") == student


def test_the_schema_describes_every_field_of_the_entries():
    """OpenAPI shows response bodies in serialization mode: the entries that write back only their given keys
    still describe their fields there."""
    defs = ResultObject.model_json_schema(mode="serialization")["$defs"]
    assert {"stage", "line", "column", "severity", "message", "source_line"} <= set(
        defs["CompileDiagnostic"]["properties"])
    assert {"mistake_id", "title", "hint", "alternatives"} <= set(defs["SceneDiagnosis"]["properties"])
    assert defs["SceneResult"]["properties"]["score"]["description"] == "0-100"


def test_a_real_grade_round_trips_through_the_models():
    """What the engine writes validates as a record and as the service's result and dumps back unchanged
    (a graded one with a diagnosis, a compile error, a source-limit violation)."""
    from grader.grading.pipeline import GradeOptions, Submission, grade
    from grader.interface.profiles import load_profile
    from grader.spec.assignments import resolve_assignment

    folder = Path(__file__).resolve().parent / "students" / "diffuse"
    vertex = (folder / "no-vertex-renormalize" / "vertex.glsl").read_text()
    fragment = (folder / "no-vertex-renormalize" / "fragment.glsl").read_text()
    assignment, profile = resolve_assignment("diffuse"), load_profile("pv227")
    statuses = []
    for frag in (fragment, fragment + "\nnot glsl\n", "\x00"):
        result = grade(Submission(vertex, frag, "vertex.glsl", "fragment.glsl"), assignment, profile,
                       options=GradeOptions(match_model=False))
        data = json.loads(json.dumps(result.to_dict()))
        assert json.dumps(GradeRecord.model_validate(data).model_dump(mode="json")) == json.dumps(data)
        # the service's answer: the same, plus `hidden` (null here: the service fills it in)
        served = ResultObject.model_validate(data).model_dump(mode="json")
        assert served.pop("hidden") is None and json.dumps(served) == json.dumps(data)
        statuses.append(result.status)
        if result.status == "graded":
            assert any(s["diagnosis"] for s in data["scenes"])
    assert statuses == ["graded", "compile_error", "invalid"]
