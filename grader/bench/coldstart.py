"""Fresh-process grades: the cost a student meets with `grader grade`, in a Gradescope or PrairieLearn container
or after a service restart, where no worker is warm. Each grade is a new ``python -m grader grade ... --json``
process, under three render-cache conditions (grader.engine.framestore), interleaved per assignment so that
all three see the same machine:

- ``off``: ``GRADER_CACHE_DIR=off``, every reference and variant rendered in the process (the grader before the
  persistent cache: its in-process caches only);
- ``cold``: an empty cache folder per grade (rendered, and written);
- ``warm``: a folder `grader warm --assignment A` filled beforehand (what a Docker image built with
  `grader warm --all` has). The quick run skips `grader warm` (tens of seconds an assignment) and uses the
  folder its cold grades filled, which holds what those grades render.

Per grade: the worker's time (the result's ``duration_s``), the process's wall time, and the student's own
program's time (compile, link, draws) when the result reports it (`STUDENT_TIME_FIELD`); per assignment and
condition, the ratio wrong / correct of the worker times. The floors (issue 12): warm, a wrong
`multiple-lights` submission's worker time <= 1.5x a correct one's; cold no slower than off.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from grader.bench.corpus import Spec, cases_of, check_corpus, load_sources
from grader.bench.verdict import shown, word

#: assignment -> (a correct submission, a wrong one) of the corpus; an assignment without a mistake case has the
#: correct one only.
COLDSTART_CORPUS: Spec = {
    "ambient": ("correct-pv227",),
    "ambient-diffuse": ("correct-pv227", "flat-instead-of-gouraud"),
    "diffuse": ("correct-pv227", "light-direction-reversed"),
    "flat": ("correct-pv227",),
    "multiple-lights": ("correct-pv227", "directional-as-point", "global-ambient-missing"),
    "normal-matrix": ("correct-pv227", "model-matrix-normals"),
    "phong-shading": ("correct-pv227", "no-fragment-renormalize"),
    "point-light": ("correct-pv227", "no-attenuation"),
    "specular-blinn-phong": ("correct-pv227", "phong-instead-of-blinn-phong"),
    "specular-phong": ("correct-pv227", "shininess-ignored"),
    "spot-light": ("correct-pv227", "spot-inverted"),
}
QUICK_COLDSTART_CORPUS: Spec = {"diffuse": ("correct-pv227", "light-direction-reversed")}
CONDITIONS = ("off", "cold", "warm")
#: The result field with the student's own program's time (compile, link, draws), seconds (docs/results.md).
STUDENT_TIME_FIELD = "timing.student_s"
WRONG_OVER_CORRECT_FLOOR = 1.5
WORKER_OVER_STUDENT_FLOOR = 3.0
FLOOR_ASSIGNMENT = "multiple-lights"
PAIR_REPS = 3
"""Fresh-process grades of each case with the cache off and cold (alternating), the fastest of which count."""


def _grade(folder: Path, assignment: str, profile: str, cache: str, reps: int = 1) -> dict:
    """The fastest of `reps` fresh-process grades (noise from other work on the machine only adds time): {worker_s,
    wall_s, student_s, status, score}; a `cold` cache folder is emptied before each."""
    runs = []
    for _ in range(reps):
        if cache.endswith("-cold"):
            shutil.rmtree(cache, ignore_errors=True)
        runs.append(_grade_once(folder, assignment, profile, cache))
    return min(runs, key=lambda r: r["worker_s"])


def _off_and_cold(folder: Path, assignment: str, profile: str, cold: str, reps: int) -> tuple[dict, dict]:
    """The fastest of `reps` grades with the cache off and of `reps` with an emptied `cold` folder, the two
    alternating (off, cold, cold, off, ...) so that a drift of the machine's speed favours neither."""
    runs: dict[str, list[dict]] = {"off": [], "cold": []}
    for rep in range(reps):
        for condition in (("off", "cold") if rep % 2 == 0 else ("cold", "off")):
            runs[condition].append(_grade(folder, assignment, profile, "off" if condition == "off" else cold))
    return min(runs["off"], key=lambda r: r["worker_s"]), min(runs["cold"], key=lambda r: r["worker_s"])


def _grade_once(folder: Path, assignment: str, profile: str, cache: str) -> dict:
    env = {**os.environ, "GRADER_CACHE_DIR": cache}
    started = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "grader", "grade", str(folder), "--assignment", assignment,
                          "--profile", profile, "--json", "--timeout", "600"], capture_output=True, text=True,
                         env=env, timeout=900)
    wall = time.perf_counter() - started
    try:
        result = json.loads(run.stdout)
    except json.JSONDecodeError:
        raise RuntimeError(f"grader grade {folder} failed (exit {run.returncode}): {run.stderr[-2000:]}") from None
    student = (result.get("timing") or {}).get("student_s")
    return {"worker_s": result["duration_s"], "wall_s": wall, "status": result["status"], "score": result["score"],
            "student_s": student if isinstance(student, (int, float)) else None}


def _warm(assignment: str, cache: Path) -> dict:
    started = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "grader", "warm", "--assignment", assignment, "--cache-dir",
                          str(cache)], capture_output=True, text=True, timeout=3600)
    if run.returncode != 0:
        raise RuntimeError(f"grader warm --assignment {assignment} failed: {run.stdout[-1000:]}{run.stderr[-2000:]}")
    entries = list(cache.glob("*.frame"))
    return {"wall_s": time.perf_counter() - started, "entries": len(entries),
            "bytes": sum(p.stat().st_size for p in entries)}


def coldstart(corpus: Path, *, quick: bool = False, progress: Callable[[str], None] = lambda m: None,
              assignments: list[str] | None = None) -> dict:
    """Fresh-process grades of the corpus's coldstart cases under each cache condition (module docstring), of
    `assignments` only when given; each the fastest of `PAIR_REPS` (off and cold: the cold / off floor compares
    two nearly equal times) or of 2 (warm); quick: of 1."""
    spec = QUICK_COLDSTART_CORPUS if quick else COLDSTART_CORPUS
    if assignments:
        unknown = [a for a in assignments if a not in COLDSTART_CORPUS]
        if unknown:
            raise ValueError(f"no coldstart cases for {', '.join(unknown)} (known: {', '.join(COLDSTART_CORPUS)})")
        spec = {a: COLDSTART_CORPUS[a] for a in assignments}
    reps, pair_reps = (1, 1) if quick else (2, PAIR_REPS)
    check_corpus(corpus, spec)
    sources = load_sources(cases_of(corpus, spec))
    rows: list[dict] = []
    warm_runs: dict[str, dict] = {}
    root = Path(tempfile.mkdtemp(prefix="grader-coldstart-"))
    try:
        for assignment in spec:
            mine = [s for s in sources if s.case.assignment == assignment]
            filled = root / f"{assignment}-filled"
            for s in mine:
                progress(f"fresh-process grades: {s.case.label} off, cold")
                empty = root / f"{assignment}-{s.case.case}-cold"
                off, cold = _off_and_cold(s.case.folder, assignment, s.profile.name, str(empty), pair_reps)
                rows.append({"case": s.case.label, "assignment": assignment, "condition": "off", **off})
                rows.append({"case": s.case.label, "assignment": assignment, "condition": "cold", **cold})
                if quick:  # the cold grades' folders together: what they render, stored
                    for entry in empty.glob("*.frame"):
                        filled.mkdir(exist_ok=True)
                        shutil.copy2(entry, filled / entry.name)
            if not quick:
                progress(f"grader warm --assignment {assignment}")
                warm_runs[assignment] = _warm(assignment, filled)
            for s in mine:
                progress(f"fresh-process grades: {s.case.label} warm")
                rows.append({"case": s.case.label, "assignment": assignment, "condition": "warm",
                             **_grade(s.case.folder, assignment, s.profile.name, str(filled), reps)})
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return {"rows": rows, "warm": warm_runs, "ratios": ratios(rows), "warm_source": "cold grades" if quick else
            "grader warm", "student_time_field": STUDENT_TIME_FIELD, "reps": reps, "pair_reps": pair_reps}


def ratios(rows: list[dict]) -> list[dict]:
    """Per assignment, wrong case and condition: its worker time / the correct submission's."""
    correct = {(r["assignment"], r["condition"]): r["worker_s"] for r in rows if r["case"].endswith("/correct-pv227")}
    out = []
    for r in rows:
        base = correct.get((r["assignment"], r["condition"]))
        if r["case"].endswith("/correct-pv227") or not base:
            continue
        out.append({"case": r["case"], "assignment": r["assignment"], "condition": r["condition"],
                    "ratio": r["worker_s"] / base})
    return out


def floors(data: dict) -> dict:
    """The two floors of issue 12 this section measures: (value, met) each; None where not measured."""
    warm = [r["ratio"] for r in data["ratios"] if r["assignment"] == FLOOR_ASSIGNMENT and r["condition"] == "warm"]
    by = {(r["case"], r["condition"]): r["worker_s"] for r in data["rows"]}
    slower = [by[(case, "cold")] / by[(case, "off")] for case, condition in by if condition == "off"
              and (case, "cold") in by and by[(case, "off")] > 0]
    pairs = [(by[(c, "cold")], by[(c, "off")]) for c, k in by if k == "off" and (c, "cold") in by]
    total = sum(c for c, _ in pairs) / sum(o for _, o in pairs) if pairs and sum(o for _, o in pairs) > 0 else None
    own = [r["worker_s"] / r["student_s"] for r in data["rows"] if r["condition"] == "warm" and r.get("student_s")]
    return {"warm_wrong_over_correct": (max(warm), max(warm) <= WRONG_OVER_CORRECT_FLOOR) if warm else None,
            "warm_worker_over_student": (max(own), max(own) <= WORKER_OVER_STUDENT_FLOOR) if own else None,
            "cold_over_off": (total, total <= 1.0) if total is not None else None,
            "cold_over_off_worst": max(slower) if slower else None}


def section(data: dict) -> list[str]:
    """bench.md's section (markdown lines)."""
    rows = data["rows"]
    cases = list(dict.fromkeys(r["case"] for r in rows))
    by = {(r["case"], r["condition"]): r for r in rows}
    ratio = {(r["case"], r["condition"]): r["ratio"] for r in data["ratios"]}
    f = floors(data)
    filled_by = "the cold grades (quick run)" if data["warm_source"] == "cold grades" else \
        "`grader warm --assignment A`"
    lines = ["", "## Fresh-process grades: cold and warm render cache", "",
             "Each grade a new `grader grade CASE --assignment A --json` process (`grader/bench/coldstart.py` says "
             "how): `off` = `GRADER_CACHE_DIR=off` (every reference and mistake variant rendered in the "
             "process, as before the persistent cache), `cold` = an empty cache folder, `warm` = a folder filled by "
             f"{filled_by}. Worker = the result's `duration_s` (the sandboxed worker's grade); wall = the whole "
             "process (interpreter, imports, GL context, worker start, and the cache writes a cold grade makes "
             "after its result). Seconds; ratio = the worker time over the correct submission's in the same "
             f"condition; each grade the fastest of {data.get('pair_reps', data.get('reps', 1))} (off and cold, "
             f"alternating) or of {data.get('reps', 1)} (warm).", "",
             "| submission | off: worker / wall | cold: worker / wall | warm: worker / wall | ratio off / cold / warm "
             f"| student program (warm; `{data['student_time_field']}`) |", "|---|---:|---:|---:|---:|---:|"]
    for case in cases:
        cells = []
        for c in CONDITIONS:
            r = by.get((case, c))
            cells.append(f"{r['worker_s']:.2f} / {r['wall_s']:.2f}" if r else "")
        rs = " / ".join(f"{ratio[(case, c)]:.2f}" if (case, c) in ratio else "-" for c in CONDITIONS)
        warm = by.get((case, "warm"))
        student = warm.get("student_s") if warm else None
        lines.append(f"| {case} | " + " | ".join(cells) + f" | {rs} | "
                     f"{'n/a' if student is None else f'{student:.2f}'} |")
    if data["warm"]:
        lines += ["", "`grader warm --assignment A` (entries, MiB, wall seconds): " + "; ".join(
            f"{a} {w['entries']}, {w['bytes'] / 2**20:.0f}, {w['wall_s']:.0f}" for a, w in data["warm"].items()) + "."]
    ww, co = f["warm_wrong_over_correct"], f["cold_over_off"]

    def cell(pair: tuple[float, bool], target: float) -> str:  # "| now | target | verdict |"
        return f"{shown(pair[0], at_most=True, digits=2)} | <= {target:g} | {word(pair[1])} |"

    lines += ["", "| floor | now | target | |", "|---|---:|---:|---|"]
    if ww is not None:
        lines.append(f"| warm cache: a wrong `{FLOOR_ASSIGNMENT}` submission's worker time / a correct one's (worst) | "
                     + cell(ww, WRONG_OVER_CORRECT_FLOOR))
    wo = f.get("warm_worker_over_student")
    if wo is not None:
        lines.append("| warm cache: a submission's worker time / its own compile, link and draws (worst) | "
                     + cell(wo, WORKER_OVER_STUDENT_FLOOR))
    if co is not None:
        lines.append(f"| cold cache / off: the worker times of all submissions together (worst submission "
                     f"{f['cold_over_off_worst']:.2f}) | " + cell(co, 1.0))
    return lines


def run_coldstart_only(out: Path, *, corpus: Path, quick: bool = False, assignments: list[str] | None = None,
                       progress: Callable[[str], None] = lambda m: None) -> dict:
    """Just this section, written to the JSON file `out` (`grader bench --coldstart-only FILE`)."""
    data = coldstart(corpus, quick=quick, assignments=assignments, progress=progress)
    data["load"] = os.getloadavg()
    data["date"] = time.strftime("%Y-%m-%d %H:%M")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1))
    return data


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - `python -m grader.bench.coldstart`
    """`python -m grader.bench.coldstart [--quick] [--corpus DIR] [--assignment NAME ...] OUT.json`: this section
    alone (bench.md's section is printed)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m grader.bench.coldstart", description=main.__doc__)
    parser.add_argument("out", type=Path)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--corpus", type=Path, default=Path("tests/students"))
    parser.add_argument("--assignment", action="append", help="only these assignments (repeatable)")
    args = parser.parse_args(argv)
    data = run_coldstart_only(args.out, corpus=args.corpus, quick=args.quick, assignments=args.assignment,
                              progress=lambda m: print(f"coldstart: {m}", file=sys.stderr))
    print("\n".join(section(data)))


if __name__ == "__main__":  # pragma: no cover
    main()
