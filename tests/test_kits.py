"""The Gradescope and PrairieLearn kits (`grader kit`, docs/kits.md), run as the platforms run them: the kit unpacked
into a temporary root laid out like /autograder or /grade, its entry point started as a fresh process with this
venv's `grader` on PATH, against a correct and a broken submission; the results checked against the fields the
platforms document (the checkers below, each shown to reject what the platform would not take).

setup.sh and the Dockerfile's apt/pip steps are not run here (they change the machine); setup.sh and the entry
points are checked with `bash -n`, and with shellcheck where it is installed.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from grader import __version__

pytestmark = pytest.mark.slow  # builds the wheel once, then grades in fresh processes (~30 s)

ROOT = Path(__file__).resolve().parents[1]
STUDENTS = ROOT / "tests" / "students" / "diffuse"
BIN = Path(sys.executable).parent


# --- what the platforms document -------------------------------------------------------------------------------

# https://gradescope-autograders.readthedocs.io/en/latest/specs/ ("Output format", "Output String Formatting",
# "Controlling test case visibility", "Test case status")
GS_TOP = {"score", "execution_time", "output", "output_format", "test_output_format", "test_name_format",
          "visibility", "stdout_visibility", "extra_data", "tests", "leaderboard"}
GS_TEST = {"score", "max_score", "status", "name", "name_format", "number", "output", "output_format", "tags",
           "visibility", "extra_data"}
GS_VISIBILITY = {"hidden", "after_due_date", "after_published", "visible"}
GS_FORMATS = {"text", "html", "simple_format", "md", "ansi"}
GS_STATUS = {"passed", "failed"}


def gradescope_problems(data: object) -> list[str]:
    """What in `data` Gradescope's documented results.json format does not allow (empty: acceptable)."""
    if not isinstance(data, dict):
        return ["results.json is not a JSON object"]
    out = [f"unknown top-level field '{k}'" for k in data if k not in GS_TOP]
    tests = data.get("tests", [])
    if "score" not in data and not (tests and all("score" in t for t in tests if isinstance(t, dict))):
        out.append("a score is required at the top or on every test")
    for key in ("score", "execution_time"):
        if key in data and (isinstance(data[key], bool) or not isinstance(data[key], int | float)):
            out.append(f"'{key}' is not a number")
    for key in ("visibility", "stdout_visibility"):
        if key in data and data[key] not in GS_VISIBILITY:
            out.append(f"'{key}' is not one of {sorted(GS_VISIBILITY)}")
    for key in ("output_format", "test_output_format", "test_name_format"):
        if key in data and data[key] not in GS_FORMATS:
            out.append(f"'{key}' is not one of {sorted(GS_FORMATS)}")
    if "output" in data and not isinstance(data["output"], str):
        out.append("'output' is not a string")
    if not isinstance(tests, list):
        return [*out, "'tests' is not a list"]
    for i, t in enumerate(tests):
        if not isinstance(t, dict):
            out.append(f"tests[{i}] is not an object")
            continue
        out += [f"tests[{i}]: unknown field '{k}'" for k in t if k not in GS_TEST]
        for key in ("score", "max_score"):
            if key in t and (isinstance(t[key], bool) or not isinstance(t[key], int | float)):
                out.append(f"tests[{i}].{key} is not a number")
        for key in ("name", "output", "number"):
            if key in t and not isinstance(t[key], str):
                out.append(f"tests[{i}].{key} is not a string")
        if "status" in t and t["status"] not in GS_STATUS:
            out.append(f"tests[{i}].status is not passed/failed")
        if "visibility" in t and t["visibility"] not in GS_VISIBILITY:
            out.append(f"tests[{i}].visibility is not one of {sorted(GS_VISIBILITY)}")
        for key in ("output_format", "name_format"):
            if key in t and t[key] not in GS_FORMATS:
                out.append(f"tests[{i}].{key} is not one of {sorted(GS_FORMATS)}")
    return out


# https://prairielearn.readthedocs.io/en/latest/externalGrading/ ("Grading results")
PL_TOP = {"gradable", "score", "message", "output", "format_errors", "images", "tests", "partial_scores"}
PL_TEST = {"name", "description", "points", "max_points", "message", "output", "images"}


def prairielearn_problems(data: object) -> list[str]:
    """What in `data` PrairieLearn's documented external-grader results format does not allow."""
    if not isinstance(data, dict):
        return ["results.json is not a JSON object"]
    out = [f"unknown top-level field '{k}'" for k in data if k not in PL_TOP]
    if not isinstance(data.get("gradable"), bool):
        out.append("'gradable' is missing or not true/false")
    score = data.get("score")
    if data.get("gradable") is not False and (isinstance(score, bool) or not isinstance(score, int | float)
                                              or not 0 <= score <= 1):
        out.append("'score' is not a number in [0, 1]")
    if "message" in data and not isinstance(data["message"], str):
        out.append("'message' is not a string")
    if "format_errors" in data and not (isinstance(data["format_errors"], list)
                                        and all(isinstance(e, str) for e in data["format_errors"])):
        out.append("'format_errors' is not a list of strings")
    if len(json.dumps(data).encode()) > 1_000_000:
        out.append("over PrairieLearn's 1 MB limit")
    for i, t in enumerate(data.get("tests", [])):
        out += [f"tests[{i}]: unknown field '{k}'" for k in t if k not in PL_TEST]
        if not isinstance(t.get("name"), str):
            out.append(f"tests[{i}].name is missing")
        for key in ("points", "max_points"):
            if isinstance(t.get(key), bool) or not isinstance(t.get(key), int | float):
                out.append(f"tests[{i}].{key} is not a number")
        for j, image in enumerate(t.get("images", [])):
            if set(image) - {"label", "url"} or not str(image.get("url", "")).startswith("data:image/"):
                out.append(f"tests[{i}].images[{j}] is not {{label, url: data:image/...}}")
    return out


def test_the_checkers_reject_what_the_platforms_would_not_take():
    good_gs = {"score": 5.0, "tests": [{"name": "a", "score": 5.0, "max_score": 5.0, "visibility": "visible"}]}
    assert gradescope_problems(good_gs) == []
    for bad in ({"tests": [{"name": "a"}]}, {"score": "5"}, {"score": 1, "visibility": "later"},
                {"score": 1, "tests": [{"score": 1, "status": "ok"}]}, {"score": 1, "points": 3},
                {"score": 1, "tests": [{"score": 1, "output_format": "rtf"}]}):
        assert gradescope_problems(bad), bad
    good_pl = {"gradable": True, "score": 0.5, "message": "", "tests": [{"name": "a", "points": 1, "max_points": 2}]}
    assert prairielearn_problems(good_pl) == []
    for bad in ({"score": 0.5}, {"gradable": True, "score": 50}, {"gradable": True, "score": 1, "max_score": 1},
                {"gradable": False, "format_errors": "x"},
                {"gradable": True, "score": 1, "tests": [{"name": "a", "points": 1}]},
                {"gradable": True, "score": 1, "tests": [{"name": "a", "points": 1, "max_points": 1,
                                                          "images": [{"url": "scene.png"}]}]}):
        assert prairielearn_problems(bad), bad


# --- building and running the kits ----------------------------------------------------------------------------

def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("AUTOGRADER_ROOT", "GRADE_ROOT")}
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    return env


def _grader(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "grader"), *map(str, args)], cwd=cwd, env=_env(), capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def kits(tmp_path_factory) -> dict[str, Path]:
    """A Gradescope zip (the wheel built from this checkout, the default) and a PrairieLearn folder (that wheel
    passed with --wheel) for an assignment file with max_points = 10 (copied into the kits)."""
    base = tmp_path_factory.mktemp("kits")
    spec = base / "course"
    spec.mkdir()
    text = (ROOT / "grader" / "data" / "assignments" / "diffuse.toml").read_text()
    (spec / "lambert.toml").write_text("max_points = 10\n" + text)
    done = _grader("kit", "gradescope", "--assignment", spec / "lambert.toml", "--out", base / "autograder.zip",
                   cwd=base)
    assert done.returncode == 0, done.stderr
    with zipfile.ZipFile(base / "autograder.zip") as z:
        wheel = [n for n in z.namelist() if n.endswith(".whl")]
        assert wheel == [f"shader_grader-{__version__}-py3-none-any.whl"]
        z.extract(wheel[0], base)
    done = _grader("kit", "prairielearn", "--assignment", spec / "lambert.toml", "--out", base / "pl",
                   "--wheel", base / wheel[0], cwd=base)
    assert done.returncode == 0, done.stderr
    return {"zip": base / "autograder.zip", "pl": base / "pl"}


def _unzip(zip_path: Path, dest: Path) -> None:
    """Unpack as Gradescope's unzip does: files with their modes."""
    with zipfile.ZipFile(zip_path) as z:
        for info in z.infolist():
            z.extract(info, dest)
            mode = info.external_attr >> 16
            if mode:
                (dest / info.filename).chmod(stat.S_IMODE(mode))


def _broken(tmp: Path) -> Path:
    """The correct submission with the ';' at the end of one fragment-shader statement removed."""
    folder = tmp / "broken"
    shutil.copytree(STUDENTS / "correct-pv227", folder)
    lines = (folder / "fragment.glsl").read_text().splitlines()
    i = next(i for i, line in enumerate(lines) if line.rstrip().endswith(";") and "=" in line)
    lines[i] = lines[i].rstrip()[:-1]
    (folder / "fragment.glsl").write_text("\n".join(lines) + "\n")
    return folder


def _gradescope_root(kits: dict[str, Path], tmp: Path, submission: Path | None) -> Path:
    """/autograder as Gradescope lays it out: source/ (the zip), run_autograder copied beside it, submission/."""
    root = tmp / "autograder"
    _unzip(kits["zip"], root / "source")
    shutil.copy2(root / "source" / "run_autograder", root / "run_autograder")
    (root / "submission").mkdir()
    if submission is not None:
        shutil.copytree(submission, root / "submission", dirs_exist_ok=True)
    return root


def _run_gradescope(root: Path) -> tuple[dict, float]:
    started = time.perf_counter()
    done = subprocess.run([str(root / "run_autograder")], cwd=root, env={**_env(), "AUTOGRADER_ROOT": str(root)},
                          capture_output=True, text=True, timeout=300)
    seconds = time.perf_counter() - started
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads((root / "results" / "results.json").read_text()), seconds


def test_gradescope_zip_holds_the_documented_files_executable(kits):
    with zipfile.ZipFile(kits["zip"]) as z:
        names = set(z.namelist())
        assert {"setup.sh", "run_autograder", "kit.env", "assignment/lambert.toml"} <= names
        for name in ("setup.sh", "run_autograder"):
            assert (z.getinfo(name).external_attr >> 16) & 0o111, f"{name} is not executable"
        setup = z.read("setup.sh").decode()
    for needed in ("libegl1", "libgl1-mesa-dri", "libegl-mesa0", "deadsnakes", "shader_grader-*.whl",
                   "grader warm --assignment"):
        assert needed in setup


def test_kit_scripts_are_valid_bash(kits, tmp_path):
    _unzip(kits["zip"], tmp_path / "gs")
    scripts = [tmp_path / "gs" / n for n in ("setup.sh", "run_autograder", "common.sh")]
    scripts.append(kits["pl"] / "image" / "grade-shaders")
    for script in scripts:
        done = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
        assert done.returncode == 0, f"{script.name}: {done.stderr}"
    if shutil.which("shellcheck"):  # installed on the development machine; bash -n above runs everywhere
        for script in scripts:  # from the script's folder, where the common.sh it sources lies
            done = subprocess.run(["shellcheck", "-x", "-s", "bash", script.name], capture_output=True, text=True,
                                  cwd=script.parent)
            assert done.returncode == 0, done.stdout


def test_gradescope_correct_submission_gets_every_point_scaled_to_max_points(kits, tmp_path):
    root = _gradescope_root(kits, tmp_path, STUDENTS / "correct-pv227")
    data, seconds = _run_gradescope(root)
    assert gradescope_problems(data) == []
    assert data["score"] == pytest.approx(10.0, abs=0.1)  # max_points = 10
    scenes = [t for t in data["tests"] if t["max_score"] > 0]
    assert [t["max_score"] for t in scenes] == [2.5] * 4
    assert all(t["status"] == "passed" for t in data["tests"])
    assert [t["visibility"] for t in scenes] == ["visible", "visible", "after_published", "after_published"]
    assert scenes[2]["name"] == "hidden scene 1" and scenes[2]["output"] == ""  # nothing of a hidden scene leaks
    visible = scenes[:2]
    assert all(t["output_format"] == "html" and "<img src=\"data:image/png;base64," in t["output"] for t in visible)
    print(f"gradescope run_autograder, correct submission: {seconds:.1f} s")


def test_gradescope_broken_submission_scores_zero_and_says_where(kits, tmp_path):
    root = _gradescope_root(kits, tmp_path, _broken(tmp_path))
    data, _ = _run_gradescope(root)
    assert gradescope_problems(data) == []
    assert data["score"] == 0
    assert "fragment shader" in data["output"] and "line" in data["output"]
    assert all(t["status"] == "failed" for t in data["tests"])


def test_gradescope_finds_shaders_in_an_uploaded_folder_and_reports_a_missing_one(kits, tmp_path):
    nested = tmp_path / "upload"
    shutil.copytree(STUDENTS / "correct-pv227", nested / "my-shaders")
    data, _ = _run_gradescope(_gradescope_root(kits, tmp_path / "a", nested))
    assert data["score"] == pytest.approx(10.0, abs=0.1)
    empty = tmp_path / "only-vertex"
    empty.mkdir()
    shutil.copy2(STUDENTS / "correct-pv227" / "vertex.glsl", empty)
    data, _ = _run_gradescope(_gradescope_root(kits, tmp_path / "b", empty))
    assert gradescope_problems(data) == []
    assert data["score"] == 0 and "no fragment shader" in data["output"]


def _pl_root(kits: dict[str, Path], tmp: Path, submission: Path) -> Path:
    """/grade as PrairieLearn lays it out: tests/ (the question's), student/ (the editors' files)."""
    root = tmp / "grade"
    shutil.copytree(kits["pl"] / "questions" / "lambert" / "tests", root / "tests")
    (root / "student").mkdir()
    for name in ("vertex.glsl", "fragment.glsl"):  # the pl-file-editor file names of question.html
        shutil.copy2(submission / name, root / "student" / name)
    return root


def _run_pl(kits: dict[str, Path], root: Path) -> tuple[dict, float]:
    env = {**_env(), "GRADE_ROOT": str(root), "GRADER_KIT_COMMON": str(kits["pl"] / "image" / "common.sh")}
    started = time.perf_counter()
    done = subprocess.run([str(kits["pl"] / "image" / "grade-shaders")], cwd=root, env=env, capture_output=True,
                          text=True, timeout=300)
    seconds = time.perf_counter() - started
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads((root / "results" / "results.json").read_text()), seconds


def test_prairielearn_question_names_the_image_entrypoint_and_the_two_editors(kits):
    question = kits["pl"] / "questions" / "lambert"
    info = json.loads((question / "info.json").read_text())
    options = info["externalGradingOptions"]
    assert info["gradingMethod"] == "External" and options["enabled"] is True
    assert options["entrypoint"] == "/usr/local/bin/grade-shaders" and options["timeout"] == 30
    assert options["image"] == "shader-grader-prairielearn" and len(info["uuid"]) == 36
    html = (question / "question.html").read_text()
    assert 'pl-file-editor file-name="vertex.glsl"' in html and 'pl-file-editor file-name="fragment.glsl"' in html
    assert "<pl-external-grader-results>" in html
    dockerfile = (kits["pl"] / "image" / "Dockerfile").read_text()
    assert f"COPY shader_grader-{__version__}-py3-none-any.whl" in dockerfile
    assert "grader warm --assignment" in dockerfile and "/usr/local/bin/grade-shaders" in dockerfile
    assert (kits["pl"] / "image" / "kit" / "assignment" / "lambert.toml").is_file()


def test_prairielearn_correct_submission_scores_one_well_inside_the_job_timeout(kits, tmp_path):
    data, seconds = _run_pl(kits, _pl_root(kits, tmp_path, STUDENTS / "correct-pv227"))
    assert prairielearn_problems(data) == []
    assert data["gradable"] is True and data["score"] == pytest.approx(1.0, abs=0.01)
    assert [t["max_points"] for t in data["tests"][:2]] == [5.0, 5.0]  # the visible scenes of max_points = 10
    assert any(t.get("images") for t in data["tests"])
    # a cold process (no warm render cache: grader warm comes with the image), on a shared 2-core machine
    assert seconds < 20, f"{seconds:.1f} s: too close to PrairieLearn's 30 s"
    print(f"prairielearn grade-shaders, correct submission, cold: {seconds:.1f} s")


def test_prairielearn_broken_submission_is_not_gradable_with_the_line(kits, tmp_path):
    data, _ = _run_pl(kits, _pl_root(kits, tmp_path, _broken(tmp_path)))
    assert prairielearn_problems(data) == []
    assert data["gradable"] is False
    assert any("fragment shader" in e and "line" in e for e in data["format_errors"])


def test_an_assignment_file_travels_with_its_scene_files_and_an_outside_one_is_refused(tmp_path):
    from grader.classroom.kits import KitError, kit_files

    scene = (ROOT / "grader" / "data" / "scenes" / "diffuse-spheres.toml").read_text()
    (tmp_path / "course" / "scenes").mkdir(parents=True)
    (tmp_path / "course" / "scenes" / "mine.toml").write_text(scene)
    (tmp_path / "course" / "lab.toml").write_text(
        'title = "t"\nmodel = "gouraud"\n[[scenes]]\nscene = "scenes/mine.toml"\n[[scenes]]\nscene = "diffuse-pawns"\n')
    kit = kit_files(tmp_path / "course" / "lab.toml", "uniforms", timeout_s=20)
    assert set(kit.files) == {"assignment/lab.toml", "assignment/scenes/mine.toml"}
    assert "ASSIGNMENT=assignment/lab.toml" in kit.env and "PROFILE=uniforms" in kit.env
    (tmp_path / "outside.toml").write_text(scene)
    (tmp_path / "course" / "bad.toml").write_text('title = "t"\nmodel = "gouraud"\n[[scenes]]\n'
                                                  'scene = "../outside.toml"\n')
    with pytest.raises(KitError, match="outside the assignment's folder"):
        kit_files(tmp_path / "course" / "bad.toml", timeout_s=20)
