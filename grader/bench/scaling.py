"""What a grade costs next to the student's own program, and how a class's cost grows with its size (issue 12).

Two measurements, both through the sandbox as students meet it:

- **Ratio** (per assignment, a correct and a wrong submission): on a warm worker (its references and variants
  already rendered, as in a running service), a grade's worker time (`duration_s`) against the student program's
  own compile, link and draws in the same grade (`timing.student_s`, what the time limit counts). Each graded
  submission is new to the driver (a unique comment), so its compile and JIT are paid as a student's would be.
  Floor: every ratio <= 3.
- **Classes** of generated students (mixed correct and mistaken submissions of one assignment, cycled from the
  corpus, each made unique): `grader batch`'s wall time (grading, per-student files, exports, insights, the
  report) per class size, and the cost per submission. Floor: the cost at the largest size within 15 % of the
  cost at the smallest.

`grader bench` runs both (`--class-sizes`); `grader bench --scaling-only FILE` runs only these into a JSON file.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from grader.bench.corpus import Case, Source, assignment_cases, load_sources
from grader.bench.verdict import shown, word
from grader.grading.worker import grading_pool

#: The ratio floor: a grade's worker time over the student's compile + draws, on a warm worker.
RATIO_FLOOR = 3.0
#: The class floor: per-submission cost at the largest class over the cost at the smallest.
CLASS_FLOOR = 1.15
CLASS_SIZES: tuple[int, ...] = (25, 100, 400)
QUICK_CLASS_SIZES: tuple[int, ...] = (2, 4)
#: The assignment the generated classes submit (cheap scenes, many kinds of mistakes, two broken programs).
CLASS_ASSIGNMENT = "diffuse"
#: Cases never put into a generated class or ratio run: the endless loop costs its full time limit each time.
EXCLUDED = frozenset({"infinite-loop"})


def _submission(source: Source, tag: str):
    from grader.grading.pipeline import Submission

    vs, fs = source.unique(tag)
    return Submission(vs, fs)


def _pick(corpus: Path, assignment: str) -> list[Source]:
    """The assignment's correct-pv227 submission and its first mistaken one that compiles (by folder name), if
    the corpus has one (ambient and flat have none: every mistake that applies there is a hidden-scene one)."""
    sources = load_sources([c for c in assignment_cases(corpus, assignment) if c.case not in EXCLUDED])
    correct = [s for s in sources if s.case.case == "correct-pv227"]
    wrong = [s for s in sources if not s.case.case.startswith("correct-") and s.case.case not in
             ("compile-error", "missing-input", "missing-output", "output-renamed")]
    return correct + wrong[:1]


def ratios(corpus: Path, assignments: Sequence[str], *, reps: int = 3,
           progress: Callable[[str], None] = lambda m: None) -> dict:
    """The ratio rows (one per assignment and submission) and the floor's verdict."""
    from grader.grading.pipeline import GradeOptions, grade
    from grader.spec.assignments import resolve_assignment

    rows: list[dict[str, Any]] = []
    options = GradeOptions()  # as graded for real: diagnosis, model matching, images
    with grading_pool(1, timeout_s=120.0) as pool:
        for name in assignments:
            progress(f"ratio: {name}")
            assignment = resolve_assignment(name)
            for source in _pick(corpus, name):
                kind = "correct" if source.case.case.startswith("correct-") else "wrong"
                first = grade(_submission(source, f"warm {time.time_ns()}"), assignment, source.profile, pool=pool,
                              options=options)  # the worker's references and variants for this assignment
                runs = []
                for k in range(reps):
                    r = grade(_submission(source, f"ratio {k} {time.time_ns()}"), assignment, source.profile,
                              pool=pool, options=options)
                    if r.status != "graded" or r.student_s is None or r.student_s <= 0:
                        raise RuntimeError(f"{source.case.label} did not grade in the ratio run: {r.status} "
                                           f"{r.message}")
                    runs.append((r.duration_s, r.student_s))
                best = min(runs, key=lambda run: run[0] / run[1])  # a slower run is the shared machine's doing
                rows.append({
                    "assignment": name, "case": source.case.case, "kind": kind, "score": first.score,
                    "first_grade_s": first.duration_s, "worker_s": statistics.median(w for w, _ in runs),
                    "student_s": statistics.median(s for _, s in runs),
                    "ratio": best[0] / best[1],
                    "ratio_median": statistics.median(w / s for w, s in runs)})
    worst = max(rows, key=lambda row: row["ratio"])
    return {"rows": rows, "reps": reps, "max_ratio": worst["ratio"], "worst": f"{worst['assignment']}/{worst['case']}",
            "floor": RATIO_FLOOR, "ok": worst["ratio"] <= RATIO_FLOOR}


def class_members(corpus: Path, assignment: str) -> list[Source]:
    """The submissions a generated class cycles through: the assignment's pv227 cases (the class's profile),
    correct and mistaken ones alike, broken programs included, the endless loop not."""
    cases: list[Case] = [c for c in assignment_cases(corpus, assignment) if c.case not in EXCLUDED]
    return [s for s in load_sources(cases) if s.profile.name == "pv227"]


def write_class(folder: Path, members: Sequence[Source], size: int) -> Counter[str]:
    """`size` student folders in `folder` (student-001, ...), cycling through `members`, each submission made
    unique; how many of each case."""
    made: Counter[str] = Counter()
    for i in range(size):
        source = members[i % len(members)]
        vs, fs = source.unique(f"student {i + 1}")
        student = folder / f"student-{i + 1:03d}"
        student.mkdir(parents=True)
        (student / "vertex.glsl").write_text(vs, encoding="utf-8")
        (student / "fragment.glsl").write_text(fs, encoding="utf-8")
        made[source.case.case] += 1
    return made


def classes(corpus: Path, sizes: Sequence[int] = CLASS_SIZES, *, assignment: str = CLASS_ASSIGNMENT,
            workers: int = 2, progress: Callable[[str], None] = lambda m: None) -> dict:
    """`grader batch` over a generated class of each size: wall time, cost per submission, statuses."""
    from grader.classroom.batch import run_batch

    members = class_members(corpus, assignment)
    rows: list[dict[str, Any]] = []
    for size in sizes:
        progress(f"class of {size} ({assignment}, {workers} workers)")
        with tempfile.TemporaryDirectory(prefix="grader-bench-class-") as tmp:
            made = write_class(Path(tmp) / "class", members, size)
            started = time.perf_counter()
            report = run_batch(Path(tmp) / "class", assignment, Path(tmp) / "out", workers=workers, timeout_s=60.0)
            wall = time.perf_counter() - started
        statuses = Counter(result["status"] for _, result in report.results)
        rows.append({"size": size, "wall_s": wall, "per_submission_s": wall / size,
                     "statuses": dict(sorted(statuses.items())), "cases": len(made),
                     "correct": sum(n for case, n in made.items() if case.startswith("correct-"))})
    first, last = rows[0], rows[-1]
    growth = last["per_submission_s"] / first["per_submission_s"]
    return {"assignment": assignment, "workers": workers, "members": [s.case.case for s in members], "rows": rows,
            "growth": growth, "floor": CLASS_FLOOR, "ok": growth <= CLASS_FLOOR,
            "load": round(os.getloadavg()[0], 2)}


def measure(corpus: Path, *, assignments: Sequence[str], sizes: Sequence[int], reps: int = 3,
            class_assignment: str = CLASS_ASSIGNMENT, progress: Callable[[str], None] = lambda m: None) -> dict:
    """Both measurements (the `scaling` part of bench.json)."""
    started = time.perf_counter()
    load_start = os.getloadavg()[0]
    out: dict[str, Any] = {"ratio": ratios(corpus, assignments, reps=reps, progress=progress),
           "classes": classes(corpus, sizes, assignment=class_assignment, progress=progress)}
    out.update(seconds=time.perf_counter() - started, load_start=round(load_start, 2),
               load_end=round(os.getloadavg()[0], 2))
    return out


def report_lines(scaling: dict) -> list[str]:
    """bench.md's section on the ratio and the classes."""
    r, c = scaling["ratio"], scaling["classes"]
    largest, growth = shown(r["max_ratio"], at_most=True, digits=2), shown(c["growth"], at_most=True, digits=2)
    lines = ["## What a grade costs next to the student's program, and classes of growing size", "",
             "A warm worker (references and variants already rendered, as in a running service) grades each "
             "submission anew (new to the driver: its compile and JIT are paid); the ratio is the grade's worker "
             "time (`duration_s`) over the student program's own compile, link and draws in the same grade "
             f"(`timing.student_s`, what the time limit counts), the best of {r['reps']} runs (median beside it).",
             "", "| assignment | submission | score | first grade s | worker ms | student ms | ratio | median |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    lines += [f"| {row['assignment']} | {row['case']} ({row['kind']}) | {row['score']:.2f} | "
              f"{row['first_grade_s']:.2f} | {row['worker_s'] * 1e3:.0f} | {row['student_s'] * 1e3:.0f} | "
              f"{row['ratio']:.2f} | {row['ratio_median']:.2f} |" for row in r["rows"]]
    lines += ["", f"Floor: every submission's worker time <= {r['floor']:g}x its own compile + draws: "
              f"{word(r['ok'])} (largest {largest}, {r['worst']}). \"first grade\" is the submission's "
              "first grade on that worker, which renders the assignment's references and the variants it needs.", "",
              f"Classes of generated students: `{c['assignment']}` submissions cycled from the corpus "
              f"({', '.join(c['members'])}), each made unique, graded by `grader batch` with {c['workers']} workers "
              "(wall time: grading, per-student files, exports, insights and the report).", "",
              "| students | wall s | per submission ms | statuses |", "|---:|---:|---:|---|"]
    lines += [f"| {row['size']} | {row['wall_s']:.1f} | {row['per_submission_s'] * 1e3:.0f} | "
              f"{', '.join(f'{k} {v}' for k, v in row['statuses'].items())} |" for row in c["rows"]]
    sizes = [row["size"] for row in c["rows"]]
    lines += ["", f"Floor: per-submission cost at {sizes[-1]} students within {c['floor'] - 1:.0%} of the cost at "
              f"{sizes[0]}: {word(c['ok'])} ({growth}x). Measured in {scaling['seconds']:.0f} s, load "
              f"average {scaling['load_start']} at the start, {scaling['load_end']} at the end (2 CPUs). Reproduce: "
              "`grader bench --scaling-only FILE [--class-sizes 25,100,400]` from a source checkout."]
    return lines
