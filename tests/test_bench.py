"""`grader bench --quick` writes a report consistent with its own raw numbers; the benchmark's helpers; a corpus
folder that is not there. Never timings: every number is checked against the others it is computed from."""

from __future__ import annotations

import json
import os
import re
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from grader.bench.corpus import QUICK_CORPUS, THROUGHPUT_CORPUS, cases_of, load_sources
from grader.bench.report import report
from grader.bench.settings import DEFAULT, FULL_GRID, QUICK_GRID, Settings, scene_at
from grader.bench.sweep import PointResult, errors, pareto_front
from grader.bench.verdict import shown, verdict
from grader.engine.gl import GALLIVM_PERF
from grader.grading.submissions import find_shaders
from grader.spec.assignments import resolve_assignment
from grader.spec.scene import resolve_scene

REPO = Path(__file__).resolve().parents[1]
GRADER = str(Path(sys.executable).parent / "grader")


def _grader(*args: str, cwd: Path, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([GRADER, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """The command as a user runs it from a checkout (the default corpus, tests/students of the current folder),
    in its own process (its GL context stays out of this one's). Returns (out folder, bench.json's data)."""
    out = tmp_path_factory.mktemp("bench")
    result = _grader("bench", "--quick", "--out", str(out), cwd=REPO, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "bench: speed floors" in result.stderr  # progress goes to stderr
    return out, json.loads((out / "bench.json").read_text())


def _table(markdown: str, header_start: str) -> list[list[str]]:
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header_start))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip().removeprefix("|").removesuffix("|").split("|")])
    return rows


def _pair(cell: str) -> tuple[float, float]:
    a, b = cell.split(" / ")
    return float(a), float(b)


def _scene_count(labels: list[str]) -> int:
    return sum(len(resolve_assignment(label.split("/")[0]).loaded_scenes) for label in labels)


@pytest.mark.slow
def test_the_report_is_the_rendering_of_the_raw_numbers(quick_run):
    out, data = quick_run
    markdown = (out / "bench.md").read_text()
    assert markdown == report(data, plot_name="bench.png"), "bench.md says what bench.json holds, nothing else"
    assert data["corpus_dir"] == "tests/students" and "from `tests/students`" in markdown
    assert data["corpus"] == [c.label for c in cases_of(Path("x"), QUICK_CORPUS)]
    assert data["submissions"] == len(data["corpus"])
    assert data["scene_gradings"] == _scene_count(data["corpus"])
    assert "grader bench --floors-only FILE" in markdown and "python -m" not in markdown
    with Image.open(out / "bench.png") as png:
        assert png.format == "PNG" and png.size[0] > 300
    assert "](bench.png)" in markdown


@pytest.mark.slow
def test_the_main_table_has_a_row_per_grid_value_recomputed_from_the_runs(quick_run):
    out, data = quick_run
    table = _table((out / "bench.md").read_text(), "| axis | value |")
    header, rule, body = table[0], table[1], table[2:]
    assert header[:3] == ["axis", "value", "ms / submission"] and len(rule) == len(header)
    assert all(re.fullmatch(r":?-+:?", cell) for cell in rule)
    expected = [("default", "defaults")] + [(axis, s.value(axis)) for axis, s in QUICK_GRID.points()[1:]]
    assert [(row[0], row[1]) for row in body] == expected  # each value of each axis, in the grid's order
    points, n = data["points"], data["submissions"]
    default = points[0]
    for row, point in zip(body, points, strict=True):
        assert len(row) == len(header)
        assert point["runs"] == QUICK_GRID.runs and point["min_s"] <= point["median_s"] <= point["max_s"]
        assert float(row[2]) == pytest.approx(point["median_s"] / n * 1e3, abs=0.051)
        assert float(row[4]) == pytest.approx(point["median_s"] / default["median_s"], abs=0.0051)
        assert _pair(row[3].replace("-", " / ")) == pytest.approx((point["min_s"] / n * 1e3, point["max_s"] / n * 1e3),
                                                                  abs=0.051)
    assert body[0][4] == "1.00"
    front = pareto_front([(p["median_s"], p["error"]["max_error"]) for p in points])
    assert [i for i, row in enumerate(body) if row[-1] == "yes"] == sorted(front)


@pytest.mark.slow
def test_the_errors_are_recomputed_from_the_raw_scores(quick_run):
    out, data = quick_run
    table = _table((out / "bench.md").read_text(), "| axis | value |")[2:]
    scores = data["scores"]
    truths = {name: PointResult(name, DEFAULT, 0.0, [0.0], scores[name]) for name in ("ground_truth_mesh",
                                                                                      "ground_truth")}
    for row, point in zip(table, data["points"], strict=True):
        key = "default" if point["axis"] == "default" else f"{point['axis']} {point['value']}"
        result = PointResult(point["axis"], DEFAULT, 0.0, [0.0], scores[key])
        for truth, field, cell in (("ground_truth_mesh", "error", row[5]), ("ground_truth", "error_smooth", row[8])):
            e = errors(result, truths[truth])
            assert e.pairs == data["scene_gradings"]
            assert (e.max_error, e.mean_error, e.verdicts_changed, e.diagnoses_changed) == pytest.approx(
                tuple(point[field][k] for k in ("max_error", "mean_error", "verdicts_changed", "diagnoses_changed")))
            assert _pair(cell) == pytest.approx((e.max_error, e.mean_error), abs=0.0051)
        e = point["error"]
        pairs = e["pairs"]
        assert (row[6], row[7]) == (f"{e['verdicts_changed']} / {pairs}", f"{e['diagnoses_changed']} / {pairs}")


@pytest.mark.slow
def test_the_sweep_grades_like_the_engine_and_knows_a_mistake_from_a_correct_submission(quick_run):
    _, data = quick_run
    assert data["engine_agreement"] == [], "the sweep grades like grade_job at the defaults"
    default = data["scores"]["default"]
    correct = default["specular-phong/correct-uniforms"]
    mistake = default["phong-shading/no-fragment-renormalize"]
    assert all(score == 100.0 and diagnosis is None for score, diagnosis in correct.values())
    assert min(score for score, _ in mistake.values()) < 100.0
    assert {diagnosis for score, diagnosis in mistake.values() if score < 100} == {"no-fragment-renormalize"}
    assert data["flip_threshold"] > 0.0


@pytest.mark.parametrize(("value", "target", "at_most"), [
    (4.97, 5.0, False), (5.0, 5.0, False), (5.04, 5.0, False), (2.004, 2.0, True), (2.0, 2.0, True),
    (1.996, 2.0, True), (0.9999, 1.0, True), (3.0001, 3.0, True)])
def test_a_floor_cell_never_contradicts_its_verdict(value, target, at_most):
    """A rate of 4.97 against ">= 5" was shown "5.0" next to "missed" (stop 20's CI): the shown number is
    rounded towards the verdict, so reading the number gives the verdict."""
    for digits in (1, 2):
        cell = float(shown(value, at_most=at_most, digits=digits))
        assert abs(cell - value) < 10 ** -digits
        assert verdict(value, target, at_most=at_most) == verdict(cell, target, at_most=at_most)


@pytest.mark.slow
def test_the_floors_and_their_verdicts_follow_from_their_runs(quick_run):
    out, data = quick_run
    floors = data["floors"]
    assert floors["largest_assignment"] == "specular-phong"  # the floor's assignment (FLOOR_ONE_ASSIGNMENT)
    for label in ("default", "scoring", "flip"):
        single = floors["single"][label]
        rows = single["rows"]
        assert [r["case"] for r in rows] == ["specular-phong/shininess-ignored"]  # the quick run's submission
        assert all(r["status"] == "graded" for r in rows)
        for r in rows:  # the verdict's fastest runs are among the medians' runs
            assert r["grade_min_ms"] <= r["grade_ms"] and r["raw_min_ms"] <= r["raw_ms"]
            assert r["ratio_min"] == pytest.approx(r["grade_min_ms"] / r["raw_min_ms"])
            assert r["ratio"] == pytest.approx(r["grade_ms"] / r["raw_ms"])
        assert single["max_ratio"] == max(r["ratio_min"] for r in rows)
        assert single["median_ratio"] == statistics.median(r["ratio_min"] for r in rows)
        assert single["max_ratio_of_medians"] == max(r["ratio"] for r in rows)
        tp = floors["throughput"][label]
        assert tp["submissions"] == 2  # the quick run: two of the throughput cases, one batch
        assert tp["per_s"] == pytest.approx(tp["submissions"] / tp["wall_s"])
        assert tp["cpu_bound_per_s"] == pytest.approx(2 / tp["cpu_per_submission_s"])
    assert floors["throughput_assignment"] == "ten-scenes"
    cmp = floors["comparator"]
    assert cmp["pairs"] == 3 and cmp["ratio"] == pytest.approx(cmp["tolerant_ms"] / cmp["naive_ms"])
    assert cmp["compare_ratio"] == pytest.approx(cmp["compare_ms"] / cmp["naive_ms"])
    # floor 1 again at llvmpipe's own JIT setting, beside this run's (the grader's "nopt" unless set): not judged
    setting = os.environ.get("GALLIVM_PERF", GALLIVM_PERF)
    assert floors["jit_setting"] == setting
    llvm = floors["single_llvm_default"]
    if not setting:
        assert llvm is None
    else:
        assert [(r["case"], r["status"]) for r in llvm["rows"]] == [("specular-phong/shininess-ignored", "graded")]
        assert llvm["max_ratio"] == max(r["ratio_min"] for r in llvm["rows"])
    markdown = (out / "bench.md").read_text()
    table = _table(markdown, "| floor | options |")[2:]
    judged = [row for row in table if row[4]]
    for row in judged:  # | floor | options | before | now | target | verdict |
        now, target = float(row[3].split()[0]), row[4]  # throughput: "CPU rate (wall rate)"
        met = now <= float(target[3:]) if target.startswith("<=") else now >= float(target[3:])
        assert row[5] == ("met" if met else "**missed**"), row
    assert [row[1] for row in judged] == ["default", "scoring", "flip"] * 2 + [""]
    assert [float(row[3]) for row in judged[:3]] == pytest.approx(
        [floors["single"][label]["max_ratio"] for label in ("default", "scoring", "flip")], abs=0.0101)
    beside = [row for row in table if not row[4]]
    if setting:
        assert len(beside) == 1 and beside[0][5] == "" and "not judged" in beside[0][0]
        assert float(beside[0][3]) == pytest.approx(llvm["max_ratio"], abs=0.0051)
        per = _table(markdown, "| submission | options |")[2:]
        assert [row[1] for row in per][-1] == 'default, `GALLIVM_PERF=""`'
        assert f"its worst ratio is {floors['single']['default']['max_ratio']:.2f} with `{setting}` and " \
            f"{llvm['max_ratio']:.2f} with llvmpipe's setting" in markdown
    else:
        assert not beside


@pytest.mark.slow
def test_the_stage_shares_add_up_and_the_extras_cover_the_corpus(quick_run):
    out, data = quick_run
    stages = {label: data["stages"][label] for label in ("default", "scoring", "flip")}
    for label, v in stages.items():  # "other" is the rest of the total, never negative
        total, named = sum(v["stages_s"].values()), sum(t for k, t in v["stages_s"].items() if k != "other")
        assert total == pytest.approx(max(v["per_submission_s"], named)), label
    for name in ("compile", "render", "readback", "compare", "diagnosis"):
        assert name in stages["default"]["stages_s"], name
    # the PNGs are encoded beside the grade (grader.core.background): counted apart, and only where asked for
    assert stages["default"]["beside_s"]["png"] > 0 and "png" not in stages["scoring"]["beside_s"]
    assert "flip" not in stages["default"]["stages_s"] and "png" not in stages["scoring"]["stages_s"]
    assert "Beside the grade" in (out / "bench.md").read_text()
    assert "flip" in stages["flip"]["stages_s"]
    table = _table((out / "bench.md").read_text(), "| stage |")[2:]
    assert {row[0] for row in table[:-1]} == {k for v in stages.values() for k in v["stages_s"]}
    on_demand = data["flip_on_demand"]
    assert on_demand["scenes"] == data["scene_gradings"]  # one FLIP map per scene graded
    assert on_demand["median_ms"] <= on_demand["max_ms"]
    corpus_scenes = [(a, scene.name) for a in dict.fromkeys(c.split("/")[0] for c in data["corpus"])
                     for _, scene in resolve_assignment(a).loaded_scenes]
    assert [(o["assignment"], o["scene"]) for o in data["oracle"]] == corpus_scenes  # every scene, once
    assert all(o["max_diff"] < 0.01 for o in data["oracle"]), "the oracle and the GPU reference agree"
    assert all(s["max_diff"] < 1e-4 for s in data["specialisation"]), "specialisation does not change the image"


# --- the corpus is passed in ---------------------------------------------------------------------------------------

def test_a_missing_corpus_is_a_clear_error(tmp_path):
    result = _grader("bench", "--quick", "--out", str(tmp_path / "out"), cwd=tmp_path)  # no tests/students here
    assert result.returncode == 2
    message = " ".join(result.stderr.split())
    assert f"--corpus tests/students ({tmp_path / 'tests' / 'students'}): no such folder" in message
    assert "Traceback" not in result.stderr and not (tmp_path / "out").exists()
    other = tmp_path / "other"
    shutil.copytree(REPO / "tests" / "students" / "phong-shading", other / "phong-shading")
    for args in (["bench", "--quick", "--corpus", str(other)], ["bench", "--floors-only", "f.json", "--corpus",
                                                                 str(other)]):
        result = _grader(*args, cwd=tmp_path)
        message = " ".join(result.stderr.split())
        assert result.returncode == 2, args
        assert f"--corpus {other}: not the benchmark's corpus" in message and "multiple-lights/" in message, args
    assert not (tmp_path / "f.json").exists()


def test_the_cases_are_read_from_the_corpus_they_name(tmp_path):
    case = next(iter(THROUGHPUT_CORPUS["multiple-lights"]))
    source = REPO / "tests" / "students" / "multiple-lights" / case
    shutil.copytree(source, tmp_path / "multiple-lights" / case)
    vertex, _ = find_shaders(tmp_path / "multiple-lights" / case)
    vertex.write_text(vertex.read_text() + "\n// this copy\n")
    (loaded,) = load_sources(cases_of(tmp_path, {"multiple-lights": (case,)}))
    assert loaded.case.folder == tmp_path / "multiple-lights" / case
    assert loaded.vertex.endswith("// this copy\n")


# --- helpers -----------------------------------------------------------------------------------------------------

def test_scene_at_scales_the_image_and_the_meshes():
    scene = resolve_scene("per-pixel-pawns")  # 320 x 240, pawns
    big = scene_at(scene, Settings(size_px=1024, tessellation=2.0))
    assert (big.image.width, big.image.height) == (1024, 768)
    assert [o.mesh.tessellation for o in big.objects] == [2 * o.mesh.tessellation for o in scene.objects]
    coarse = scene_at(resolve_scene("coarse-sphere"), Settings(tessellation=0.25))
    assert (coarse.objects[0].mesh.stacks, coarse.objects[0].mesh.slices) == (2, 3)  # clamped to valid meshes
    assert scene_at(scene, DEFAULT) == scene


def test_grid_points_vary_one_axis_at_a_time():
    points = FULL_GRID.points()
    assert points[0] == ("default", DEFAULT)
    assert len({s for _, s in points}) == len(points)
    fields = ("size_px", "samples", "tessellation", "precision", "comparator")
    for axis, s in points[1:]:
        differing = [f for f in fields if getattr(s, f) != getattr(DEFAULT, f)]
        assert len(differing) == 1, (axis, s)


def test_pareto_front_keeps_the_undominated_points():
    points = [(1.0, 5.0), (2.0, 3.0), (3.0, 3.0), (4.0, 0.0), (0.5, 9.0), (2.5, 4.0)]
    assert pareto_front(points) == [4, 0, 1, 3]


def test_errors_count_score_verdict_and_diagnosis_changes():
    truth = PointResult("gt", DEFAULT, 0.0, [1.0], {"a/x": {"s1": (100.0, None), "s2": (40.0, "m")}})
    other = PointResult("p", DEFAULT, 0.0, [1.0], {"a/x": {"s1": (97.5, "m"), "s2": (40.0, "m")}})
    e = errors(other, truth)
    assert (e.max_error, e.mean_error, e.verdicts_changed, e.diagnoses_changed, e.pairs) == (2.5, 1.25, 1, 1, 2)


@pytest.mark.slow
def test_the_scaling_section_is_computed_from_its_runs(quick_run):
    """grader.bench.scaling in the quick run: a correct and a wrong diffuse submission, classes of 2 and 4."""
    from grader.bench.scaling import QUICK_CLASS_SIZES, report_lines

    out, data = quick_run
    scaling = data["scaling"]
    ratio, classes = scaling["ratio"], scaling["classes"]
    assert [(row["case"], row["kind"]) for row in ratio["rows"]] == [("correct-pv227", "correct"),
                                                                      ("light-direction-reversed", "wrong")]
    for row in ratio["rows"]:
        assert 0 < row["student_s"] <= row["worker_s"] and row["ratio"] >= 1.0
        assert row["ratio"] <= row["ratio_median"] + 1e-9  # the best run's ratio
    assert ratio["max_ratio"] == max(row["ratio"] for row in ratio["rows"])
    assert ratio["ok"] == (ratio["max_ratio"] <= ratio["floor"])
    assert [row["size"] for row in classes["rows"]] == list(QUICK_CLASS_SIZES)
    for row in classes["rows"]:
        assert row["per_submission_s"] == pytest.approx(row["wall_s"] / row["size"])
        assert sum(row["statuses"].values()) == row["size"] and row["correct"] >= 1
    assert classes["growth"] == pytest.approx(classes["rows"][-1]["per_submission_s"]
                                              / classes["rows"][0]["per_submission_s"])
    assert "\n".join(report_lines(scaling)) in (out / "bench.md").read_text()


def test_fresh_process_ratios_and_floors_are_computed_from_the_rows():
    from grader.bench.coldstart import floors, ratios, section

    def row(case, condition, worker):
        return {"case": case, "assignment": case.split("/")[0], "condition": condition, "worker_s": worker,
                "wall_s": worker + 1, "student_s": None, "status": "graded", "score": 100.0}

    rows = [row("multiple-lights/correct-pv227", "off", 2.0), row("multiple-lights/correct-pv227", "cold", 2.2),
            row("multiple-lights/directional-as-point", "off", 8.0),
            row("multiple-lights/directional-as-point", "cold", 7.0),
            row("multiple-lights/correct-pv227", "warm", 1.0), row("multiple-lights/directional-as-point", "warm", 1.6)]
    data = {"rows": rows, "ratios": ratios(rows), "warm": {}, "warm_source": "grader warm",
            "student_time_field": "timing.student_s", "reps": 2, "baseline": None}
    assert [(r["condition"], r["ratio"]) for r in data["ratios"]] == [("off", 4.0), ("cold", 7.0 / 2.2),
                                                                      ("warm", 1.6)]
    f = floors(data)
    assert f["warm_wrong_over_correct"] == (1.6, False)
    assert f["cold_over_before"] is None
    assert f["cold_over_off"] == 9.2 / 10.0 and f["cold_over_off_worst"] == 1.1
    markdown = "\n".join(section(data))
    assert ("| multiple-lights/directional-as-point | 8.00 / 9.00 | 7.00 / 8.00 | 1.60 / 2.60 | 4.00 / 3.18 / 1.60 "
            "| n/a |") in markdown
    assert "| 1.60 | <= 1.5 | **missed** |" in markdown
    assert "| cold cache / before the cache | not measured (`grader bench --baseline ea63553`" in markdown
    assert "worst submission 1.10) | 0.92 | | |" in markdown

    # with the grader before the cache graded too: the floor is cold / before, over the worker times together
    rows += [row("multiple-lights/correct-pv227", "before", 1.8), row("multiple-lights/directional-as-point", "before",
                                                                     11.0)]
    data = {**data, "rows": rows, "ratios": ratios(rows), "baseline": "ea63553"}
    f = floors(data)
    assert f["cold_over_before"] == (9.2 / 12.8, True) and f["cold_over_before_worst"] == pytest.approx(2.2 / 1.8)
    assert f["cold_over_before_wall"] == pytest.approx(11.2 / 14.8)
    assert f["cold_over_before_wall_worst"] == pytest.approx(3.2 / 2.8)
    markdown = "\n".join(section(data))
    assert ("| multiple-lights/directional-as-point | 11.00 / 12.00 | 8.00 / 9.00 | 7.00 / 8.00 | 1.60 / 2.60 "
            "| 6.11 / 4.00 / 3.18 / 1.60 | n/a |") in markdown
    assert ("| cold cache / before the cache (`ea63553`): the worker times of all submissions together, and their "
            "wall times (worst submission 1.22, wall 1.14) | 0.72, wall 0.76 | <= 1 | met |") in markdown
    # no slower in worker time is not enough: the wall times together must not be slower either
    rows[-1] = {**rows[-1], "wall_s": 8.0}  # before: 10.8 s of wall time together, cold 11.2
    assert floors({**data, "rows": rows})["cold_over_before"] == (9.2 / 12.8, False)


def test_a_baseline_grader_is_a_source_tree_or_a_git_revision(tmp_path, monkeypatch):
    from grader.bench.coldstart import baseline_tree
    from grader.core.errors import InputError

    with pytest.raises(InputError, match=r"--baseline .*has no grader/__main__.py"):
        with baseline_tree(tmp_path):
            pass
    with pytest.raises(InputError, match="neither a folder nor a git revision"):
        with baseline_tree("no-such-revision-anywhere"):
            pass
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=REPO,
                          check=True).stdout.strip()
    monkeypatch.chdir(REPO)  # a revision is of the current folder's repository
    with baseline_tree("HEAD") as (tree, name):
        assert name == head and (tree / "grader" / "__main__.py").is_file()
        assert (tree / "grader" / "data" / "assignments" / "diffuse.toml").is_file()
    assert not tree.exists()
    with baseline_tree(REPO) as (folder, _):
        assert folder == REPO


def test_a_baseline_grade_runs_the_baseline_trees_grader(tmp_path, ctx):
    """The `before` condition's process imports `grader` from the baseline tree, not this package: a stand-in
    tree whose `grader grade` prints a fixed result is what the bench reads. It is started with the user's
    environment, without the driver settings this grader's create_context added (the ctx fixture made one)."""
    from grader.bench.coldstart import _grade_once
    from grader.engine import gl

    (tmp_path / "grader").mkdir()
    (tmp_path / "grader" / "__init__.py").write_text("")
    (tmp_path / "grader" / "__main__.py").write_text(
        'import json, os\nprint(json.dumps({"duration_s": 0.125, "score": 42.0, "timing": {"student_s": 0.0625}, '
        '"status": os.environ.get("LP_NATIVE_VECTOR_WIDTH", "unset")}))\n')
    folder = REPO / "tests" / "students" / "diffuse" / "correct-pv227"
    run = _grade_once(folder, "diffuse", "pv227", "off", tree=tmp_path)
    users = "unset" if "LP_NATIVE_VECTOR_WIDTH" in gl._defaulted else os.environ["LP_NATIVE_VECTOR_WIDTH"]
    assert (run["worker_s"], run["score"], run["student_s"], run["status"]) == (0.125, 42.0, 0.0625, users)
    (tmp_path / "grader" / "__main__.py").write_text("raise SystemExit('no grade here')\n")
    with pytest.raises(RuntimeError, match=r"by the baseline .* failed \(exit 1\): no grade here"):
        _grade_once(folder, "diffuse", "pv227", "off", tree=tmp_path)


@pytest.mark.slow
def test_the_quick_run_grades_fresh_processes_with_the_cache_off_cold_and_warm(quick_run):
    from grader.bench.coldstart import QUICK_COLDSTART_CORPUS, ratios, section

    out, data = quick_run
    cold = data["coldstart"]
    cases = [f"{a}/{c}" for a, names in QUICK_COLDSTART_CORPUS.items() for c in names]
    assert [(r["case"], r["condition"]) for r in cold["rows"]] == [
        (case, condition) for case in cases for condition in ("off", "cold")] + [(case, "warm") for case in cases]
    assert all(r["status"] == "graded" and r["wall_s"] > r["worker_s"] > 0 for r in cold["rows"])
    scores = {(r["case"], r["condition"]): r["score"] for r in cold["rows"]}
    assert all(scores[(case, c)] == scores[(case, "off")] for case in cases for c in ("cold", "warm"))
    assert cold["baseline"] is None  # no --baseline: no `before` grades
    assert cold["ratios"] == ratios(cold["rows"])
    assert "\n".join(section(cold)) in (out / "bench.md").read_text()


def test_floor_two_counts_its_round_with_the_least_cpu_time():
    """floor_throughput times `rounds` batches per option set and reports the one with the least CPU time per
    submission, with every round's beside it."""
    from grader.bench.floors import TEN_SCENES, floor_throughput, option_sets
    from grader.spec.assignments import load_assignment

    sources = load_sources(cases_of(REPO / "tests" / "students", THROUGHPUT_CORPUS)[:2])
    out = floor_throughput(sources, load_assignment(TEN_SCENES), {"scoring": option_sets()["scoring"]}, batches=1,
                           rounds=2)
    tp = out["scoring"]
    rounds = tp["rounds_cpu_per_submission_s"]
    assert len(rounds) == 2 and all(c > 0 for c in rounds)
    assert tp["cpu_per_submission_s"] == min(rounds) and tp["submissions"] == 2
    assert tp["cpu_bound_per_s"] == pytest.approx(2 / min(rounds))
