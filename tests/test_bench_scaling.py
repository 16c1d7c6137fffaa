"""grader.bench.scaling's generated classes, without grading them (the quick bench run grades two)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from grader.bench.scaling import class_members, write_class
from grader.grading.submissions import load_submission

STUDENTS = Path(__file__).resolve().parent / "students"
GRADER = str(Path(sys.executable).parent / "grader")


def test_a_generated_class_cycles_correct_and_mistaken_submissions_each_unique(tmp_path):
    members = class_members(STUDENTS, "diffuse")
    names = [m.case.case for m in members]
    assert "correct-pv227" in names and any(not n.startswith("correct-") for n in names)
    assert all(m.profile.name == "pv227" for m in members) and "infinite-loop" not in names
    made = write_class(tmp_path, members, 2 * len(members) + 1)
    assert sum(made.values()) == 2 * len(members) + 1 and made["correct-pv227"] >= 2
    folders = sorted(tmp_path.iterdir())
    assert [f.name for f in folders[:2]] == ["student-001", "student-002"]
    sources = {load_submission(f).digest() for f in folders}
    assert len(sources) == len(folders)  # new to the driver, like real students' programs


def test_class_sizes_must_be_positive_whole_numbers(tmp_path):
    result = subprocess.run([GRADER, "bench", "--scaling-only", str(tmp_path / "s.json"), "--class-sizes", "25,x"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--class-sizes" in result.stderr and not (tmp_path / "s.json").exists()
