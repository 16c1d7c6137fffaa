"""`grader bench --quick` runs and writes a well-formed report; the benchmark's helpers. Never timings."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from grader.bench.run import DEFAULT, FULL_GRID, QUICK_GRID, PointResult, Settings, errors, pareto_front, scene_at
from grader.spec.scene import resolve_scene


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """The command as a user runs it, in its own process (its GL context stays out of this one's)."""
    out = tmp_path_factory.mktemp("bench")
    result = subprocess.run([str(Path(sys.executable).parent / "grader"), "bench", "--quick", "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "bench: speed floors" in result.stderr  # progress goes to stderr
    return out


def _main_table(markdown: str) -> list[list[str]]:
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| axis | value |"))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows


@pytest.mark.slow
def test_quick_run_writes_a_well_formed_report(quick_run):
    out = quick_run
    markdown = (out / "bench.md").read_text()
    data = json.loads((out / "bench.json").read_text())
    table = _main_table(markdown)
    header, rule, body = table[0], table[1], table[2:]
    assert header[:3] == ["axis", "value", "ms / submission"] and len(rule) == len(header)
    assert all(re.fullmatch(r":?-+:?", cell) for cell in rule)
    assert len(body) == len(QUICK_GRID.points()) == len(data["points"])
    assert body[0][:2] == ["default", "defaults"]
    assert {row[0] for row in body} == {"default", "size", "samples", "tessellation", "precision", "comparator"}
    for row in body:
        assert len(row) == len(header)
        assert float(row[2]) > 0 and float(row[4]) > 0  # time, time relative to the defaults
        worst, mean = (float(x) for x in row[5].split(" / "))
        assert 0 <= mean <= worst <= 100
        changed, pairs = (int(x) for x in row[6].split(" / "))
        assert 0 <= changed <= pairs == data["scene_gradings"]
    assert any(row[-1] == "yes" for row in body), "some point is on the Pareto front"
    assert data["engine_agreement"] == [], "the sweep grades like grade_job at the defaults"
    for section in ("## The float64 oracle against the GPU reference",
                    "## Effect-specialised against all-effects reference programs",
                    "## Where a grading run's time goes", "## Speed floors", "### The defaults and why they sit there"):
        assert section in markdown
    with Image.open(out / "bench.png") as png:
        assert png.format == "PNG" and png.size[0] > 300
    assert "](bench.png)" in markdown


@pytest.mark.slow
def test_quick_run_measures_the_floors_and_stages(quick_run):
    out = quick_run
    data = json.loads((out / "bench.json").read_text())
    floors = data["floors"]
    for label in ("default", "scoring", "flip"):
        assert floors["single"][label]["max_ratio"] > 0
        for row in floors["single"][label]["rows"]:  # the verdict's fastest runs are among the medians' runs
            assert row["grade_min_ms"] <= row["grade_ms"] and row["raw_min_ms"] <= row["raw_ms"]
            assert row["ratio_min"] == pytest.approx(row["grade_min_ms"] / row["raw_min_ms"])
        assert all(r["status"] == "graded" for r in floors["single"][label]["rows"])
        assert floors["throughput"][label]["per_s"] > 0
    assert floors["comparator"]["ratio"] > 0
    stages = {label: data["stages"][label]["stages_s"] for label in ("default", "scoring", "flip")}
    for name in ("compile", "render", "readback", "compare", "diagnosis", "png"):
        assert name in stages["default"], name
    assert "flip" not in stages["default"] and "png" not in stages["scoring"] and stages["flip"]["flip"] > 0
    on_demand = data["flip_on_demand"]
    assert on_demand["scenes"] > 0 and 0 < on_demand["median_ms"] <= on_demand["max_ms"]
    assert all(o["max_diff"] < 0.01 for o in data["oracle"]), "the oracle and the GPU reference agree"
    assert all(s["max_diff"] < 1e-4 for s in data["specialisation"]), "specialisation does not change the image"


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
