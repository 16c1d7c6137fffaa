"""`grader batch` (issue 5): a generated class graded in one run, every output checked against the per-student
result JSON, resumption, --force, zip input, and the exports' formats.

The class (31 students) is built in a temporary folder from tests/students/diffuse/correct-pv227 and the
corpus: correct copies (byte-identical, re-commented, differently named files), known mistakes (from the
corpus and as small edits of the correct shader), a program that does not match the profile, a syntax error,
a shader writing NaN, two infinite loops, an ambiguous folder and one with a shader missing. `diffuse` is a
cheap assignment (three small scenes) and SANDBOX_TIMEOUT_S is short, so the loops cost little.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import shutil
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import markupsafe
import pytest
from PIL import Image
from typer.testing import CliRunner

from grader.classroom import batch, exports, intake, manifest
from grader.classroom.insights import normalise_glsl, source_fingerprint
from grader.cli.main import app
from grader.core.errors import InputError
from grader.engine.shaders import REFERENCE_DIR
from grader.interface.profiles import load_profile
from grader.spec.assignments import builtin_assignments, load_assignment, resolve_assignment

STUDENTS = Path(__file__).resolve().parent / "students"
CORRECT = STUDENTS / "diffuse" / "correct-pv227"
ASSIGNMENT = "diffuse"
SANDBOX_TIMEOUT_S = 6.0  # a diffuse submission takes ~1 s on a cold worker (llvmpipe, 2 CPUs)

#: Mistakes written as small edits of the correct shader (vertex.glsl): (old, new).
EDITS = {
    "light-direction-reversed": ("vec3 L = lights[0].position.xyz;", "vec3 L = -lights[0].position.xyz;"),
    "model-matrix-normals": ("normalize(u_model.model_it * normal)", "normalize(mat3(u_model.model) * normal)"),
    "no-clamp-diffuse": ("max(dot(N, L), 0.0)", "dot(N, L)"),
    "syntax-error": ("float NdotL = max(dot(N, L), 0.0);", "float NdotL = max(dot(N, L), 0.0)"),
}
SYNTAX_ERROR_LINE = 61  # the line after the missing semicolon, where Mesa reports it

#: The fields Gradescope documents (https://gradescope-autograders.readthedocs.io/en/latest/specs/).
GRADESCOPE_TOP = {"score", "execution_time", "output", "visibility", "stdout_visibility", "extra_data", "tests",
                  "leaderboard"}
GRADESCOPE_TEST = {"score", "max_score", "status", "name", "name_format", "number", "output", "output_format", "tags",
                   "visibility", "extra_data"}

runner = CliRunner()


def _put(folder: Path, vertex: str, fragment: str, names=("vertex.glsl", "fragment.glsl")) -> None:
    folder.mkdir(parents=True)
    (folder / names[0]).write_text(vertex)
    (folder / names[1]).write_text(fragment)


def _copy(case: Path, folder: Path) -> None:
    shutil.copytree(case, folder)


def build_class(root: Path) -> dict[str, str]:
    """Write the class below `root`; returns student id -> what the student handed in."""
    vs, fs = (CORRECT / "vertex.glsl").read_text(), (CORRECT / "fragment.glsl").read_text()
    kinds: dict[str, str] = {}
    for i in range(10):
        student = f"correct-{i:02d}"
        kinds[student] = "correct"
        if i < 4:  # byte-identical
            _put(root / student, vs, fs)
        elif i < 7:  # re-indented and re-commented: the same source once normalised
            _put(root / student, vs.replace("\n", f"\n// student {i} wrote this\n", 1).replace("    ", "\t"),
                 fs + "\n\n/* the end */\n")
        else:  # other naming conventions
            _put(root / student, vs, fs, names=("lab.vert", "lab.frag") if i < 9 else
                 ("lab_vertex.glsl", "lab_fragment.glsl"))
    for i in range(4):
        _copy(STUDENTS / "diffuse" / "no-vertex-renormalize", root / f"renorm-{i}")
        kinds[f"renorm-{i}"] = "no-vertex-renormalize"
    for mistake, count in (("light-direction-reversed", 3), ("model-matrix-normals", 3), ("no-clamp-diffuse", 2),
                           ("syntax-error", 2)):
        old, new = EDITS[mistake]
        assert old in vs, mistake
        for i in range(count):
            _put(root / f"{mistake}-{i}", vs.replace(old, new), fs)
            kinds[f"{mistake}-{i}"] = mistake
    _copy(STUDENTS / "specular-phong" / "writes-nan", root / "nan-0")
    kinds["nan-0"] = "writes-nan"
    for i in range(2):
        _copy(STUDENTS / "diffuse" / "missing-output", root / f"missing-output-{i}")
        kinds[f"missing-output-{i}"] = "missing-output"
        _copy(STUDENTS / "phong-shading" / "infinite-loop", root / f"loop-{i}")
        kinds[f"loop-{i}"] = "infinite-loop"
    _put(root / "ambiguous-0", vs, fs)
    (root / "ambiguous-0" / "old.vert").write_text(vs)
    kinds["ambiguous-0"] = "ambiguous"
    (root / "missing-0").mkdir()
    (root / "missing-0" / "vertex.glsl").write_text(vs)
    kinds["missing-0"] = "missing"
    return kinds


def _run(*args: str):
    started = time.perf_counter()
    result = runner.invoke(app, ["batch", *args, "--assignment", ASSIGNMENT, "--workers", "2",
                                 "--timeout", str(SANDBOX_TIMEOUT_S)])
    return result, time.perf_counter() - started


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    """The class, graded once: (class folder, OUT, kinds, CLI result, seconds)."""
    root = tmp_path_factory.mktemp("class")
    kinds = build_class(root)
    assert len(kinds) >= 30
    out = tmp_path_factory.mktemp("out")
    result, seconds = _run(str(root), "--out", str(out))
    assert result.exit_code == 0, result.output
    print(f"\n[test_batch] {len(kinds)} students graded in {seconds:.1f} s")
    return root, out, kinds, result, seconds


def _result(out: Path, student: str) -> dict:
    """The grade record (the instructor's)."""
    return json.loads((out / "instructor" / student / "result.json").read_text())


def unexplained(scene: dict) -> bool:
    """A scene the lighting terms explain (GradeOptions.terms "unexplained"): under 100, no known mistake named."""
    return scene["score"] < 100 and not scene["diagnosis"]


def _view(out: Path, student: str) -> dict:
    """The student view in the student's folder."""
    return json.loads((out / "students" / student / "result.json").read_text())


def _specs():
    return exports.scene_specs(resolve_assignment(ASSIGNMENT))


# --- one run: everything present and consistent -----------------------------------------------------------

EXPECTED_STATUS = {"correct": "graded", "no-vertex-renormalize": "graded", "light-direction-reversed": "graded",
                   "model-matrix-normals": "graded", "no-clamp-diffuse": "graded", "writes-nan": "graded",
                   "syntax-error": "compile_error", "missing-output": "compile_error", "infinite-loop": "timeout",
                   "ambiguous": "invalid", "missing": "invalid"}


@pytest.mark.slow
def test_every_student_gets_the_status_their_submission_deserves(graded):
    _, out, kinds, _, _ = graded
    for student, kind in kinds.items():
        r = _result(out, student)
        assert r["status"] == EXPECTED_STATUS[kind], (student, r["status"], r["message"])
        assert r["assignment"] == ASSIGNMENT and r["profile"] == "pv227"
        if kind == "correct":
            assert r["score"] == 100.0, student
        elif r["status"] == "graded":
            assert r["score"] < 100.0, student
        if kind in ("no-vertex-renormalize", "light-direction-reversed", "model-matrix-normals"):
            assert kind in {s["diagnosis"]["mistake_id"] for s in r["scenes"] if s["diagnosis"]}, student
        if kind == "syntax-error":
            assert r["compile"]["errors"][0]["line"] == SYNTAX_ERROR_LINE
        if kind == "infinite-loop":
            assert "did not finish" in r["message"]


@pytest.mark.slow
def test_a_broken_folder_is_reported_for_that_student_only(graded):
    _, out, kinds, cli, _ = graded
    ambiguous, missing = _result(out, "ambiguous-0"), _result(out, "missing-0")
    assert "ambiguous vertex shader" in ambiguous["message"] and "old.vert" in ambiguous["message"]
    assert ambiguous["message"].startswith("ambiguous-0: ")  # names the folder, not a temporary path
    assert "no fragment shader" in missing["message"]
    assert ambiguous["compile"]["errors"][0]["stage"] == "source"
    gs = json.loads((out / "instructor" / "ambiguous-0" / "gradescope" / "results.json").read_text())
    assert gs["score"] == 0 and "ambiguous vertex shader" in gs["output"]
    # the students next to it graded normally
    assert _result(out, "correct-00")["score"] == 100.0


@pytest.mark.slow
def test_per_student_files_follow_the_grade_json_schema(graded):
    _, out, kinds, _, _ = graded
    keys = {"status", "assignment", "profile", "score", "message", "compile", "scenes", "matched_model",
            "matched_shading", "matched_specular",
            "grader_version", "duration_s", "timing", "visible"}
    for student in kinds:
        folder = out / "instructor" / student
        r = _result(out, student)
        assert set(r) == keys
        for scene in r["scenes"]:
            residual = {"residual"} if unexplained(scene) else set()  # the lighting terms' fit (docs/terms.md)
            assert set(scene["images"]) == {"reference", "student", "diff"} | residual  # flip with --flip
            assert scene["metrics"]["flip_mean"] is None
            for rel in scene["images"].values():
                with Image.open(folder / rel) as png:
                    assert png.format == "PNG"
        for name in ("instructor.html", "gradescope/results.json"):
            assert (folder / name).stat().st_size > 0, (student, name)
        for name in ("report.html", "result.json", "prairielearn/results.json"):
            assert (out / "students" / student / name).stat().st_size > 0, (student, name)


@pytest.mark.slow
def test_summary_csv_matches_the_results(graded):
    _, out, kinds, _, _ = graded
    rows = list(csv.reader(io.StringIO((out / "summary.csv").read_text())))
    scenes = [s.name for s in _specs()]
    assert rows[0] == ["student", "status", "total", *scenes]
    assert sorted(r[0] for r in rows[1:]) == sorted(kinds)
    for student, status, total, *per_scene in rows[1:]:
        r = _result(out, student)
        assert status == r["status"] and float(total) == pytest.approx(r["score"], abs=0.005)
        by_name = {s["name"]: s["score"] for s in r["scenes"]}
        for name, cell in zip(scenes, per_scene):
            assert (cell == "") if name not in by_name else float(cell) == pytest.approx(by_name[name], abs=0.005)


@pytest.mark.slow
def test_gradescope_results_carry_exactly_the_documented_fields(graded):
    _, out, kinds, _, _ = graded
    specs = _specs()
    for student in kinds:
        r = _result(out, student)
        gs = json.loads((out / "instructor" / student / "gradescope" / "results.json").read_text())
        assert set(gs) == {"score", "execution_time", "output", "tests"} and set(gs) <= GRADESCOPE_TOP
        assert gs["score"] == r["score"]
        assert isinstance(gs["execution_time"], (int, float)) and isinstance(gs["output"], str)
        # the default choice (pass_fail): hidden scenes anonymous, after_published, and one 0-point bit
        hidden_names = iter(f"hidden scene {i}" for i in range(1, len(specs) + 1))
        assert [t["name"] for t in gs["tests"]] == [s.name if s.visibility == "visible" else next(hidden_names)
                                                    for s in specs] + [exports.HIDDEN_TEST_NAME]
        for test, spec in zip(gs["tests"], specs):
            assert set(test) == {"name", "score", "max_score", "status", "output", "visibility"}
            assert set(test) <= GRADESCOPE_TEST
            scene = next((s for s in r["scenes"] if s["name"] == spec.name), None)
            assert test["status"] == ("passed" if scene is not None and scene["score"] >= 100 else "failed")
            assert test["visibility"] == {"visible": "visible", "hidden": "after_published"}[spec.visibility]
            assert 0 <= test["score"] <= test["max_score"] and isinstance(test["output"], str)
            if spec.visibility == "hidden":
                assert test["output"] == ""
        bit = gs["tests"][-1]
        assert bit["max_score"] == 0 and bit["visibility"] == "visible"
        hidden_passed = r["status"] == "graded" and all(s["score"] >= 100 for s in r["scenes"]
                                                        if s["visibility"] == "hidden")
        assert bit["output"].startswith("Passed" if hidden_passed else "Not passed")
        assert sum(t["max_score"] for t in gs["tests"]) == pytest.approx(100, abs=0.01)
        assert sum(t["score"] for t in gs["tests"]) == pytest.approx(r["score"], abs=0.01)
        for test, scene in zip(gs["tests"], r["scenes"]):
            if scene["diagnosis"]:  # a hidden scene's diagnosis is the instructor's alone
                assert (scene["diagnosis"]["hint"] in test["output"]) is (scene["visibility"] == "visible")


@pytest.mark.slow
def test_prairielearn_results_are_well_formed_and_under_1_mb(graded):
    _, out, kinds, _, _ = graded
    for student in kinds:
        path = out / "students" / student / "prairielearn" / "results.json"
        assert path.stat().st_size <= exports.PRAIRIELEARN_MAX_BYTES
        r, pl = _result(out, student), json.loads(path.read_text())
        assert pl["gradable"] is (r["status"] not in ("compile_error", "invalid"))
        assert pl["score"] == pytest.approx(r["visible"]["score"] / 100)  # what the student may see
        assert pl["score"] == pytest.approx(_view(out, student)["score"] / 100)
        hidden = next(s for s in _specs() if s.visibility == "hidden")
        assert hidden.name not in path.read_text()
        assert isinstance(pl["message"], str)
        if not pl["gradable"]:
            assert pl["format_errors"]
        for test in pl["tests"]:
            assert {"name", "points", "max_points", "message"} <= set(test) <= {"name", "points", "max_points",
                                                                                   "message", "images"}
            for image in test.get("images", []):
                assert image["url"].startswith("data:image/png;base64,")
                Image.open(io.BytesIO(base64.b64decode(image["url"].split(",", 1)[1]))).verify()
    failing = json.loads((out / "students" / "renorm-0" / "prairielearn" / "results.json").read_text())
    assert any(i["label"].startswith("difference") for t in failing["tests"] for i in t.get("images", []))
    assert not any(t.get("images") for t in failing["tests"] if "hidden" in t["name"])


@pytest.mark.slow
def test_junit_has_a_suite_per_student_and_a_case_per_scene(graded):
    _, out, kinds, _, _ = graded
    root = ET.parse(out / "junit.xml").getroot()
    suites = {s.get("name"): s for s in root.iter("testsuite")}
    assert set(suites) == set(kinds)
    n_scenes = len(_specs())
    assert int(root.get("tests")) == n_scenes * len(kinds)
    for student, suite in suites.items():
        r = _result(out, student)
        cases = suite.findall("testcase")
        assert len(cases) == n_scenes == int(suite.get("tests"))
        if r["status"] != "graded":
            assert int(suite.get("errors")) == n_scenes
            assert all(c.find("error").get("type") == r["status"] for c in cases)
        else:
            assert int(suite.get("failures")) == sum(s["score"] < 100 for s in r["scenes"])


@pytest.mark.slow
def test_report_html_is_one_offline_page_with_every_student(graded):
    _, out, kinds, _, _ = graded
    page = (out / "report.html").read_text()
    assert "<svg" in page and "sortable" in page
    for student in kinds:
        assert f'href="instructor/{student}/instructor.html"' in page
        assert 'href="students/' not in page  # the class page links the instructor's pages
        student_page = (out / "students" / student / "report.html").read_text()
        staff_page = (out / "instructor" / student / "instructor.html").read_text()
        for forbidden in ('src="http', "src='http", "<link", 'href="http', "url(http"):
            assert forbidden not in page and forbidden not in student_page and forbidden not in staff_page
        assert 'id="instructor-banner"' in staff_page and 'id="instructor-banner"' not in student_page
    specs = _specs()
    visible = [s for s in specs if s.visibility == "visible"]
    hidden = [s for s in specs if s.visibility == "hidden"]
    renorm = (out / "students" / "renorm-0" / "report.html").read_text()
    unexplained_scenes = {s["name"] for s in _result(out, "renorm-0")["scenes"] if unexplained(s)}
    failing = [s for s in specs if s.name in unexplained_scenes]  # those have the lighting terms' residual too
    # reference, student, difference (and residual)
    assert renorm.count("data:image/png;base64,") == 3 * len(visible) + len([s for s in failing if s in visible])
    assert "normalize the normal" in renorm  # the diagnosis sentence
    assert all(s.name not in renorm for s in hidden) and "hidden scene" in renorm  # the pass/fail sentence
    staff = (out / "instructor" / "renorm-0" / "instructor.html").read_text()
    assert staff.count("data:image/png;base64,") == 3 * len(specs) + len(failing)
    assert all(s.name in staff for s in hidden)
    # the student's folder holds no image of a hidden scene
    for student in kinds:
        assert not any((out / "students" / student / s.name).exists() for s in hidden)
        assert not any(s.name in p.read_text() for s in hidden
                       for p in (out / "students" / student).rglob("*.json"))


@pytest.mark.slow
def test_insights_count_mistakes_and_find_identical_work(graded):
    _, out, kinds, _, _ = graded
    ins = json.loads((out / "insights.json").read_text())
    counted: dict[str, set] = {}
    for student in kinds:
        for scene in _result(out, student)["scenes"]:
            if scene["diagnosis"]:
                counted.setdefault(scene["diagnosis"]["mistake_id"], set()).add(student)
    assert {m["mistake_id"]: set(m["students"]) for m in ins["mistakes"]} == counted
    assert counted["no-vertex-renormalize"] == {f"renorm-{i}" for i in range(4)}
    # an unclamped N.L shows (and is named) under Gouraud where a negative vertex colour is interpolated
    assert counted["no-clamp-diffuse"] == {"no-clamp-diffuse-0", "no-clamp-diffuse-1"}
    assert "nan-0" in ins["lost_points_undiagnosed"]  # another assignment's shader: points lost, nothing named
    assert not {"no-clamp-diffuse-0", "no-clamp-diffuse-1"} & set(ins["lost_points_undiagnosed"])

    sources = {tuple(c["students"]): c for c in ins["identical_sources"]}
    correct = tuple(sorted(s for s, k in kinds.items() if k == "correct") + ["ambiguous-0"])
    assert correct not in sources  # the ambiguous folder has no submission to compare
    correct = tuple(sorted(s for s, k in kinds.items() if k == "correct"))
    assert correct in sources and not sources[correct]["byte_identical"]  # re-commented copies are found
    renorm = tuple(f"renorm-{i}" for i in range(4))
    assert sources[renorm]["byte_identical"]

    renders = {tuple(c["students"]): c for c in ins["identical_renders"]}
    assert renders[correct]["matches_reference"] and renders[correct]["distinct_sources"] == 1
    assert not renders[renorm]["matches_reference"]


@pytest.mark.slow
def test_the_summary_table_and_progress_are_printed(graded):
    _, _, kinds, cli, _ = graded
    assert "graded" in cli.stdout and "timeout" in cli.stdout and "invalid" in cli.stdout
    assert f"graded {len(kinds)}, unchanged 0" in cli.stdout
    assert f"{len(kinds)}/{len(kinds)}" in cli.stderr  # the progress bar: done/total, rate, ETA, per status
    assert "/min" in cli.stderr and "ETA" in cli.stderr and "2 timeout" in cli.stderr


# --- resumption --------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_a_second_run_skips_everything_and_a_changed_submission_regrades_alone(graded):
    root, out, kinds, _, _ = graded
    manifest = json.loads((out / "manifest.json").read_text())
    mtimes = {s: (out / "instructor" / s / "result.json").stat().st_mtime_ns for s in kinds}

    again, _ = _run(str(root), "--out", str(out))
    assert again.exit_code == 0, again.output
    assert f"graded 0, unchanged {len(kinds)}" in again.stdout
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert {s: (out / "instructor" / s / "result.json").stat().st_mtime_ns for s in kinds} == mtimes

    with (root / "correct-05" / "fragment.glsl").open("a") as f:
        f.write("// one more comment\n")
    third, _ = _run(str(root), "--out", str(out))
    assert third.exit_code == 0, third.output
    assert f"graded 1, unchanged {len(kinds) - 1}" in third.stdout
    assert _result(out, "correct-05")["score"] == 100.0


@pytest.mark.slow
def test_flip_option_adds_flip_maps_and_regrades_a_class_graded_without(tmp_path):
    root, out = tmp_path / "class", tmp_path / "out"
    _copy(CORRECT, root / "correct")
    _copy(STUDENTS / "diffuse" / "no-vertex-renormalize", root / "renorm")
    first, _ = _run(str(root), "--out", str(out))
    assert first.exit_code == 0, first.output
    assert not list(out.glob("*/*/*/flip.png"))
    second, _ = _run(str(root), "--out", str(out), "--flip")
    assert second.exit_code == 0, second.output
    assert "graded 2, unchanged 0" in second.stdout
    means = {}
    for student in ("correct", "renorm"):
        for scene in _result(out, student)["scenes"]:
            residual = {"residual"} if unexplained(scene) else set()  # the lighting terms' fit (docs/terms.md)
            assert set(scene["images"]) == {"reference", "student", "diff", "flip"} | residual
            with Image.open(out / "instructor" / student / scene["images"]["flip"]) as png:
                assert float(png.text["FLIP mean"]) == pytest.approx(scene["metrics"]["flip_mean"], rel=1e-5)
            means[student, scene["name"]] = scene["metrics"]["flip_mean"]
    assert max(v for (student, _), v in means.items() if student == "correct") < 0.01
    assert max(v for (student, _), v in means.items() if student == "renorm") > 0.01


def test_resumption_keys_follow_assignment_profile_version_and_reference(tmp_path, monkeypatch):
    a, p = resolve_assignment(ASSIGNMENT), load_profile("pv227")
    base = manifest.context_digests(ASSIGNMENT, a, p)
    assert manifest.context_digests(ASSIGNMENT, a, p) == base

    copy = tmp_path / "diffuse.toml"
    text = (Path(builtin_assignments()[ASSIGNMENT])).read_text()
    copy.write_text(text)
    assert manifest.context_digests(copy, resolve_assignment(copy), p)["assignment"] == base["assignment"]
    copy.write_text(text + "\n[tolerances]\npass_fraction = 0.01\n")
    assert manifest.context_digests(copy, resolve_assignment(copy), p)["assignment"] != base["assignment"]

    assert manifest.context_digests(ASSIGNMENT, a, load_profile("uniforms"))["profile"] != base["profile"]
    monkeypatch.setattr(manifest, "__version__", "99.0")
    assert manifest.context_digests(ASSIGNMENT, a, p)["grader_version"] != base["grader_version"]
    reference = tmp_path / "reference_shaders"
    shutil.copytree(REFERENCE_DIR, reference)
    monkeypatch.setattr(manifest, "REFERENCE_DIR", reference)
    unchanged = manifest.context_digests(ASSIGNMENT, a, p)["reference_shaders"]
    assert unchanged == base["reference_shaders"]
    with (reference / "lighting.glsl").open("a") as f:
        f.write("\n// changed\n")
    assert manifest.context_digests(ASSIGNMENT, a, p)["reference_shaders"] != unchanged


def test_a_timeout_is_kept_only_while_the_limit_is_not_raised(tmp_path):
    (tmp_path / "result.json").write_text("{}")
    entry = {"key": "k", "status": "timeout", "timeout_s": 5.0}
    assert manifest.is_fresh(entry, "k", 5.0, tmp_path)
    assert not manifest.is_fresh(entry, "k", 10.0, tmp_path)
    assert not manifest.is_fresh(entry, "other", 5.0, tmp_path)
    assert manifest.is_fresh({**entry, "status": "graded"}, "k", 10.0, tmp_path)
    assert not manifest.is_fresh({**entry, "status": "graded"}, "k", 10.0, tmp_path / "missing")


# --- zip input ---------------------------------------------------------------------------------------------

def _zip(path: Path, files: dict[str, bytes | str]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return path


def _zip_bytes(files: dict[str, bytes | str]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buffer.getvalue()


@pytest.mark.slow
def test_students_own_zips_and_lone_subfolders_are_looked_into(tmp_path):
    """What an LMS download gives: a folder per student holding the zip they uploaded, or one folder."""
    vs, fs = (CORRECT / "vertex.glsl").read_text(), (CORRECT / "fragment.glsl").read_text()
    old, new = EDITS["light-direction-reversed"]
    root = tmp_path / "class"
    for student, files in {
        "anna": {"lab3.zip": _zip_bytes({"lab3/lab.vert": vs, "lab3/lab.frag": fs, "lab3/shot.png": b"\x89PNG",
                                         "__MACOSX/lab3/._lab.vert": b"junk"})},
        "ben": {"handin/project/vertex.glsl": vs.replace(old, new), "handin/project/fragment.glsl": fs},
        "cleo": {"a.zip": _zip_bytes({"vertex.glsl": vs, "fragment.glsl": fs}), "b.zip": _zip_bytes({})},
        "dan": {"lab3.zip": b"this is not a zip"},
        "eva": {"lab3.zip": _zip_bytes({"vertex.glsl": vs})},
        "fred": {"outer.zip": _zip_bytes({"inner.zip": _zip_bytes({"vertex.glsl": vs, "fragment.glsl": fs})})},
    }.items():
        for name, data in files.items():
            (root / student / name).parent.mkdir(parents=True, exist_ok=True)
            (root / student / name).write_bytes(data.encode() if isinstance(data, str) else data)
    out = tmp_path / "out"
    result, _ = _run(str(root), "--out", str(out))
    assert result.exit_code == 0, result.output
    assert _result(out, "anna")["score"] == 100.0
    assert _result(out, "ben")["scenes"][0]["diagnosis"]["mistake_id"] == "light-direction-reversed"
    messages = {s: _result(out, s)["message"] for s in ("cleo", "dan", "eva", "fred")}
    assert all(_result(out, s)["status"] == "invalid" for s in messages)
    assert messages["cleo"] == "cleo: no shaders, and several zips (a.zip, b.zip): hand in one"
    assert messages["dan"].startswith("dan: lab3.zip: not a readable zip archive")
    assert messages["eva"].startswith("eva: in lab3.zip: no fragment shader")
    assert messages["fred"].startswith("fred: in outer.zip: no vertex shader")  # one level of zip only

    # the same class as one zip of the folders (the students' zips inside it) grades the same
    archive = _zip(tmp_path / "class.zip", {str(p.relative_to(tmp_path)): p.read_bytes()
                                            for p in sorted(root.rglob("*")) if p.is_file()})
    zipped, _ = _run(str(archive), "--out", str(tmp_path / "out-zip"))
    assert zipped.exit_code == 0, zipped.output
    for student in ("anna", "ben", "cleo", "dan", "eva", "fred"):
        a, b = _result(out, student), _result(tmp_path / "out-zip", student)
        assert (a["status"], a["score"], a["message"]) == (b["status"], b["score"], b["message"]), student


@pytest.mark.slow
def test_a_zip_of_student_folders_grades_and_force_regrades(tmp_path):
    vs, fs = (CORRECT / "vertex.glsl").read_text(), (CORRECT / "fragment.glsl").read_text()
    old, new = EDITS["light-direction-reversed"]
    archive = _zip(tmp_path / "class.zip", {
        "class/anna/vertex.glsl": vs, "class/anna/fragment.glsl": fs, "class/anna/screenshot.png": b"\x89PNG...",
        "class/ben/ben.vert": vs.replace(old, new), "class/ben/ben.frag": fs,
        "class/cleo/a.vert": vs, "class/cleo/b.vert": vs, "class/cleo/fragment.glsl": fs,
        "__MACOSX/class/anna/._vertex.glsl": b"junk", "class/.DS_Store": b"junk",
    })
    out = tmp_path / "out"
    first, _ = _run(str(archive), "--out", str(out))
    assert first.exit_code == 0, first.output
    assert "graded 3, unchanged 0" in first.stdout
    assert sorted(p.name for p in (out / "students").iterdir()) == ["anna", "ben", "cleo"]
    assert _result(out, "anna")["score"] == 100.0
    assert _result(out, "ben")["scenes"][0]["diagnosis"]["mistake_id"] == "light-direction-reversed"
    cleo = _result(out, "cleo")
    assert cleo["status"] == "invalid" and cleo["message"].startswith("cleo: ambiguous vertex shader")

    second, _ = _run(str(archive), "--out", str(out))
    assert "graded 0, unchanged 3" in second.stdout
    before = json.loads((out / "manifest.json").read_text())["students"]["anna"]["graded_at"]
    forced, _ = _run(str(archive), "--out", str(out), "--force")
    assert forced.exit_code == 0, forced.output
    assert "graded 3, unchanged 0" in forced.stdout
    assert _result(out, "anna")["score"] == 100.0
    assert json.loads((out / "manifest.json").read_text())["students"]["anna"]["graded_at"] >= before


@pytest.mark.parametrize("member", ["../evil.vert", "class/../../evil.vert", "/tmp/evil.vert", "C:/evil.vert",
                                    "class\\..\\..\\evil.vert"])
def test_a_zip_that_points_outside_is_refused_whole(tmp_path, member):
    archive = _zip(tmp_path / "class.zip", {"class/anna/vertex.glsl": "x", member: "x"})
    result = runner.invoke(app, ["batch", str(archive), "--assignment", ASSIGNMENT, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    assert "unsafe archive" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "evil.vert").exists() and not (tmp_path / "o" / "students" / "anna").exists()


def test_an_oversized_shader_in_a_zip_is_left_out_and_reported_for_its_student(tmp_path):
    vs, fs = (CORRECT / "vertex.glsl").read_text(), (CORRECT / "fragment.glsl").read_text()
    huge = vs + "//" + " " * (intake.MAX_SHADER_FILE_BYTES + 10) + "\n"
    archive = _zip(tmp_path / "class.zip", {"anna/vertex.glsl": vs, "anna/fragment.glsl": fs,
                                            "bob/vertex.glsl": huge, "bob/fragment.glsl": fs})
    assert archive.stat().st_size < 100_000  # compresses well: the declared size is what is checked
    with intake.open_class(archive) as students:
        by_id = {s.id: s for s in students}
        assert by_id["anna"].submission is not None
        assert by_id["bob"].submission is None
        assert "over the 1048576-byte limit" in str(by_id["bob"].problem)
        assert not any(p.stat().st_size > intake.MAX_SHADER_FILE_BYTES for p in by_id["bob"].folder.iterdir())


@pytest.mark.parametrize("wrapper", ["", "class/"])
def test_a_zipped_student_whose_folder_holds_no_shader_is_invalid_as_in_a_folder(tmp_path, wrapper):
    vs, fs = (CORRECT / "vertex.glsl").read_text(), (CORRECT / "fragment.glsl").read_text()
    archive = _zip(tmp_path / "class.zip", {f"{wrapper}anna/vertex.glsl": vs, f"{wrapper}anna/fragment.glsl": fs,
                                            f"{wrapper}carol/README.txt": "forgot", f"{wrapper}dave/": ""})
    with intake.open_class(archive) as zipped:
        from_zip = {s.id: str(s.problem) if s.problem else None for s in zipped}
    for folder in ("anna", "carol", "dave"):
        (tmp_path / "folder" / folder).mkdir(parents=True)
    (tmp_path / "folder" / "anna" / "vertex.glsl").write_text(vs)
    (tmp_path / "folder" / "anna" / "fragment.glsl").write_text(fs)
    (tmp_path / "folder" / "carol" / "README.txt").write_text("forgot")
    with intake.open_class(tmp_path / "folder") as listed:
        from_folder = {s.id: str(s.problem) if s.problem else None for s in listed}
    assert list(from_zip) == ["anna", "carol", "dave"] and from_zip["anna"] is None
    assert "no vertex shader" in from_zip["carol"] and "no vertex shader" in from_zip["dave"]
    assert from_zip == from_folder


def test_a_zip_too_large_in_total_is_refused(tmp_path):
    archive = _zip(tmp_path / "class.zip", {f"s{i}/vertex.glsl": " " * 1000 for i in range(5)})
    with pytest.raises(intake.BatchError, match="add up to 5000 bytes"):
        intake.safe_extract(archive, tmp_path / "x", max_total_bytes=4000)


def test_a_folder_without_student_folders_is_an_error(tmp_path):
    (tmp_path / "vertex.glsl").write_text("x")
    result = runner.invoke(app, ["batch", str(tmp_path), "--assignment", ASSIGNMENT, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "no student folders" in result.output


# --- exports and insights without GL -----------------------------------------------------------------------

def _noise_png(width: int, height: int, seed: int) -> bytes:
    import numpy as np

    rng = np.random.default_rng(seed)
    buffer = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, (height, width, 3), dtype=np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def _fake_result(names: list[str], score: float) -> dict:
    metrics = {"fraction_over_threshold": 0.5}
    return {"status": "graded", "assignment": "x", "profile": "pv227", "score": score, "message": "",
            "compile": {"ok": True, "errors": [], "warnings": []}, "matched_model": None, "duration_s": 1.0,
            "scenes": [{"name": n, "score": score, "weight": 1.0, "visibility": "visible", "metrics": metrics,
                        "diagnosis": None, "notes": [], "images": {}} for n in names]}


def test_prairielearn_images_are_downscaled_or_dropped_to_fit_the_limit():
    names = ["a", "b", "c"]
    specs = [exports.SceneSpec(n, 1.0, "visible") for n in names]
    # incompressible 400x400 images: ~480 KB each, ~5.8 MB for all nine
    images = {n: {k: _noise_png(400, 400, i * 3 + j) for j, k in enumerate(("reference", "student", "diff"))}
              for i, n in enumerate(names)}
    result = _fake_result(names, 50.0)
    data = exports.prairielearn_results(result, specs, images)
    size = len(json.dumps(data).encode())
    assert size <= exports.PRAIRIELEARN_MAX_BYTES
    shown = [i for t in data["tests"] for i in t.get("images", [])]
    assert shown and "1 MB limit" in data["message"]
    assert all(t["images"][0]["label"].startswith("difference") for t in data["tests"])  # most useful first
    assert any("1/" in i["label"] for i in shown)  # some downscaled...
    widths = [Image.open(io.BytesIO(base64.b64decode(i["url"].split(",", 1)[1]))).width for i in shown]
    assert min(widths) >= exports.MIN_IMAGE_WIDTH_PX
    # ...and with a tiny budget, images go but the file stays valid and under it
    text_only = len(json.dumps(exports.prairielearn_results(result, specs, {})).encode())
    small = exports.prairielearn_results(result, specs, images, max_bytes=text_only + 300)
    assert len(json.dumps(small).encode()) <= text_only + 300
    assert not any(t.get("images") for t in small["tests"]) and "1 MB limit" in small["message"]
    # nothing to reduce: no note
    tiny = {n: {"diff": _noise_png(8, 8, 0)} for n in names}
    assert "1 MB" not in exports.prairielearn_results(result, specs, tiny)["message"]


def _assignment(tmp_path: Path, extra: str = ""):
    """A two-scene assignment (one visible, one hidden of weight 3) with `extra` lines at its top."""
    from grader.spec.assignments import load_assignment

    path = tmp_path / "a.toml"
    path.write_text(f'title = "t"\nmodel = "gouraud"\n{extra}\n[[scenes]]\nscene = "diffuse-spheres"\n'
                    f'[[scenes]]\nscene = "diffuse-ellipsoids"\nvisibility = "hidden"\nweight = 3.0\n')
    return load_assignment(path)


@pytest.mark.parametrize("extra, hidden_visibility, bit", [
    ("", "after_published", "visible"),
    ('hidden_view = "nothing"', "after_published", None),
    ('hidden_view = "scores"', "visible", None),
    ('hidden_view = "scores"\nhidden_release = 2027-01-15T00:00:00Z', "after_due_date", None),
    ('hidden_release = 2027-01-15T00:00:00+01:00', "after_published", "after_due_date"),
])
def test_gradescope_visibility_follows_the_hidden_scene_choice(tmp_path, extra, hidden_visibility, bit):
    a = _assignment(tmp_path, extra)
    specs = exports.scene_specs(a)
    result = {**_fake_result(["diffuse-spheres", "diffuse-ellipsoids"], 50.0), "score": 50.0}
    result["scenes"][1]["visibility"] = "hidden"
    result["scenes"][1]["diagnosis"] = {"title": "Secret", "hint": "secret hint", "mistake_id": "m"}
    result["visible"] = {"score": 50.0, "matched_model": None, "duration_s": 0.5}
    gs = exports.gradescope_results(result, specs, a)
    assert [t["visibility"] for t in gs["tests"][:2]] == ["visible", hidden_visibility]
    assert [t["max_score"] for t in gs["tests"][:2]] == [25.0, 75.0] and gs["score"] == 50.0
    assert gs["tests"][1]["name"] == "hidden scene 1" and gs["tests"][1]["output"] == ""
    assert "diffuse-ellipsoids" not in json.dumps(gs) and "secret" not in json.dumps(gs)
    assert gs["execution_time"] == 0.5  # the visible scenes' time
    if bit is None:
        assert len(gs["tests"]) == 2
    else:
        assert gs["tests"][2] == {"name": exports.HIDDEN_TEST_NAME, "score": 0.0, "max_score": 0.0, "status": "failed",
                                  "output": "Not passed: each hidden scene must score at least 100.",
                                  "visibility": bit}


def test_gradescope_gives_ungraded_results_zero():
    specs = [exports.SceneSpec("a", 1.0, "visible"), exports.SceneSpec("b", 3.0, "hidden")]
    result = {**_fake_result([], 0.0), "status": "timeout", "message": "the render did not finish", "scenes": []}
    gs = exports.gradescope_results(result, specs)
    assert [t["visibility"] for t in gs["tests"]] == ["visible", "after_published", "visible"]
    assert [t["max_score"] for t in gs["tests"]] == [25.0, 75.0, 0.0]
    assert all(t["score"] == 0 for t in gs["tests"]) and "did not finish" in gs["output"]


def test_exports_scale_points_to_the_assignments_max_points(tmp_path):
    specs = [exports.SceneSpec("a", 1.0, "visible"), exports.SceneSpec("b", 3.0, "visible")]
    result = _fake_result(["a", "b"], 50.0)
    assert exports.gradescope_results(result, specs)["score"] == 50.0  # no max_points: out of 100
    text = (Path(__file__).resolve().parent.parent / "grader" / "data" / "assignments" / "diffuse.toml").read_text()
    (tmp_path / "a.toml").write_text("max_points = 8\n" + text)
    assignment = load_assignment(tmp_path / "a.toml")
    gs = exports.gradescope_results(result, specs, assignment)
    assert gs["score"] == 4.0 and [t["max_score"] for t in gs["tests"][:2]] == [2.0, 6.0]
    assert [t["score"] for t in gs["tests"][:2]] == [1.0, 3.0]
    pl = exports.prairielearn_results(result, specs, max_points=8)
    assert pl["score"] == 0.5 and [(t["points"], t["max_points"]) for t in pl["tests"]] == [(1.0, 2.0), (3.0, 6.0)]
    (tmp_path / "b.toml").write_text("max_points = 0\n" + text)
    with pytest.raises(InputError, match="max_points"):
        load_assignment(tmp_path / "b.toml")


def test_normalised_sources_ignore_comments_and_whitespace_only():
    a = "#version 430 core\nvoid main() {\n    gl_Position = vec4(0.0); // origin\n}\n"
    b = "#version 430 core\n/* mine */\nvoid main(){\n\tgl_Position=vec4( 0.0 );\n}"
    c = a.replace("0.0", "1.0")
    assert normalise_glsl(a) == normalise_glsl(b) != normalise_glsl(c)
    assert source_fingerprint(a, "x") == source_fingerprint(b, "x") != source_fingerprint(c, "x")
    assert normalise_glsl("vec3 a;int b;") != normalise_glsl("vec3a;intb;")


def test_the_examples_class_is_what_the_readme_shows():
    examples = Path(__file__).resolve().parent.parent / "examples" / "diffuse-class"
    with intake.open_class(examples) as students:
        by_id = {s.id: s for s in students}
    assert list(by_id) == ["alice", "bob", "carol", "dave", "erin", "frank", "grace", "heidi"]
    assert "ambiguous vertex shader" in str(by_id["heidi"].problem)
    assert all(s.submission is not None for k, s in by_id.items() if k != "heidi")
    alice, bob = by_id["alice"].submission, by_id["bob"].submission
    assert alice.digest() != bob.digest()
    assert source_fingerprint(alice.vertex_source, alice.fragment_source) == \
        source_fingerprint(bob.vertex_source, bob.fragment_source)


@pytest.mark.parametrize("extra, shown", [
    ('hidden_view = "scores"', "scores"),
    ('hidden_view = "nothing"', "nothing"),
    ('hidden_view = "scores"\nhidden_release = 2999-01-01T00:00:00Z', "nothing"),  # not released yet
])
def test_the_students_folder_shows_hidden_scenes_as_the_assignment_chooses(tmp_path, extra, shown):
    _assignment(tmp_path, extra)
    root, out = tmp_path / "class", tmp_path / "out"
    _copy(STUDENTS / "diffuse" / "no-vertex-renormalize", root / "renorm")
    report = batch.run_batch(root, tmp_path / "a.toml", out, workers=1, timeout_s=SANDBOX_TIMEOUT_S)
    record = _result(out, "renorm")
    hidden = next(s for s in record["scenes"] if s["visibility"] == "hidden")
    assert hidden["name"] == "diffuse-ellipsoids" and hidden["diagnosis"] and hidden["score"] < 100
    own = out / "students" / "renorm"
    files = {p.relative_to(own).as_posix() for p in own.rglob("*") if p.is_file()}
    assert files == {"report.html", "result.json", "prairielearn/results.json",
                     *(f"diffuse-spheres/{k}.png" for k in ("reference", "student", "diff"))}
    text = "".join((own / f).read_text() for f in files if not f.endswith(".png"))
    assert "diffuse-ellipsoids" not in text
    hint = hidden["diagnosis"]["hint"]
    assert hint not in text and html.escape(hint) not in text and str(markupsafe.escape(hint)) not in text
    view, pl = _view(out, "renorm"), json.loads((own / "prairielearn" / "results.json").read_text())
    page = (own / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 3  # the visible scene's images only
    if shown == "scores":
        assert [s["name"] for s in view["scenes"]] == ["diffuse-spheres", "hidden-1"]
        assert view["scenes"][1] == {"name": "hidden-1", "score": hidden["score"], "weight": 3.0,
                                     "visibility": "hidden", "metrics": None, "diagnosis": None, "notes": [],
                                     "images": {}}
        assert view["score"] == record["score"] and pl["score"] == pytest.approx(record["score"] / 100)
        assert [t["name"] for t in pl["tests"]] == ["diffuse-spheres", "hidden-1 (hidden scene)"]
        assert "hidden-1" in page and f"{hidden['score']:.2f}" in page
    else:
        assert [s["name"] for s in view["scenes"]] == ["diffuse-spheres"]
        assert view["score"] == record["visible"]["score"] != record["score"]
        assert [t["name"] for t in pl["tests"]] == ["diffuse-spheres"]
        assert pl["score"] == pytest.approx(record["visible"]["score"] / 100)
        assert "hidden-1" not in page and "not shown" in page
    assert view["hidden"]["view"] == shown and view["matched_model"] == record["visible"]["matched_model"]
    staff = (out / "instructor" / "renorm" / "instructor.html").read_text()
    assert "diffuse-ellipsoids" in staff and str(markupsafe.escape(hint)) in staff  # the templates' escaping
    assert "Instructor's page" in staff
    assert report.results[0][1] == record
