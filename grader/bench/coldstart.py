"""Fresh-process grades: the cost a student meets with `grader grade`, in a Gradescope or PrairieLearn container
or after a service restart, where no worker is warm. Each grade is a new ``python -m grader grade ... --json``
process, under three render-cache conditions (grader.engine.framestore), interleaved per assignment so that
all three see the same machine:

- ``off``: ``GRADER_CACHE_DIR=off``, every reference and variant rendered in the process (the grader before the
  persistent cache: its in-process caches only);
- ``cold``: an empty cache folder per grade (rendered, and written);
- ``warm``: a folder `grader warm --assignment A` filled beforehand (what a Docker image built with
  `grader warm --all` has). The quick run skips `grader warm` (tens of seconds an assignment) and uses the
  folder its cold grades filled, which holds what those grades render;
- ``before`` (only with a baseline: `grader bench --baseline REV|DIR`): the same grade by another grader's
  source tree -- a folder, or a git revision of the current folder's repository (``git archive REV grader``) --
  run by this interpreter with the tree first on ``PYTHONPATH``. Issue 12's cold floor is against the grader
  as it was when the issue was filed (`ISSUE_12_BASELINE`), the grader before the persistent cache.

Per grade: the worker's time (the result's ``duration_s``), the process's wall time, and the student's own
program's time (compile, link, draws) when the result reports it (`STUDENT_TIME_FIELD`); per assignment and
condition, the ratio wrong / correct of the worker times. The floors (issue 12): warm, a wrong
`multiple-lights` submission's worker time <= 1.5x a correct one's, and every one <= 3x its own program's
time; cold no slower than before the cache (the worker times of all cases together, cold / before, and their
wall times: what a worker counts moved between versions, the whole process did not). Cold / off
is shown beside it: what the cache's own bookkeeping costs a grade that finds nothing in it (no floor: the two
do the same work until the result is sent, so it reads 1.00 within this machine's noise).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from grader.bench.corpus import Spec, cases_of, check_corpus, load_sources
from grader.bench.verdict import shown, word
from grader.core.errors import InputError
from grader.engine.gl import user_environment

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
CONDITIONS = ("before", "off", "cold", "warm")
ISSUE_12_BASELINE = "ea63553"
"""The commit of main when issue 12 was filed: the grader before the persistent render cache ("today" in the
issue's floor "Fresh process, cache cold: no slower than today"). `grader bench --baseline ea63553`."""
#: The result field with the student's own program's time (compile, link, draws), seconds (docs/results.md).
STUDENT_TIME_FIELD = "timing.student_s"
WRONG_OVER_CORRECT_FLOOR = 1.5
WORKER_OVER_STUDENT_FLOOR = 3.0
FLOOR_ASSIGNMENT = "multiple-lights"
REPS = 3
"""Fresh-process grades of each case and condition (before, off and cold interleaved; warm), the fastest of which
counts."""


def _grade(folder: Path, assignment: str, profile: str, cache: str, reps: int = 1,
           tree: Path | None = None) -> dict:
    """The fastest of `reps` fresh-process grades (noise from other work on the machine only adds time): {worker_s,
    wall_s, student_s, status, score}; a `cold` cache folder is emptied before each; `tree`: another grader's
    source tree grades instead of this package."""
    runs = []
    for _ in range(reps):
        if cache.endswith("-cold"):
            shutil.rmtree(cache, ignore_errors=True)
        runs.append(_grade_once(folder, assignment, profile, cache, tree))
    return min(runs, key=lambda r: r["worker_s"])


def _interleaved(folder: Path, assignment: str, profile: str, cold: str, reps: int,
                 baseline: Path | None) -> dict[str, dict]:
    """Condition -> the fastest of `reps` grades with the cache off, with an emptied `cold` folder and (with a
    `baseline` tree) by the baseline, in an order that turns by one each rep (off, cold, before; cold, before,
    off; ...) so that a drift of the machine's speed favours none of them."""
    order = ["off", "cold"] + (["before"] if baseline is not None else [])
    runs: dict[str, list[dict]] = {c: [] for c in order}
    for rep in range(reps):
        for condition in order[rep % len(order):] + order[:rep % len(order)]:
            cache = cold if condition == "cold" else "off"
            runs[condition].append(_grade(folder, assignment, profile, cache,
                                          tree=baseline if condition == "before" else None))
    return {c: min(r, key=lambda run: run["worker_s"]) for c, r in runs.items()}


def _grade_once(folder: Path, assignment: str, profile: str, cache: str, tree: Path | None = None) -> dict:
    # the baseline gets the environment the user started the bench with, not this grader's driver settings
    env = {**(os.environ if tree is None else user_environment()), "GRADER_CACHE_DIR": cache}
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [os.environ.get("PYTHONPATH")])])
    started = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "grader", "grade", str(folder.resolve()), "--assignment",
                          assignment, "--profile", profile, "--json", "--timeout", "600"], capture_output=True,
                         text=True, env=env, timeout=900, cwd=tree)
    wall = time.perf_counter() - started
    try:
        result = json.loads(run.stdout)
    except json.JSONDecodeError:
        who = f" by the baseline {tree}" if tree is not None else ""
        raise RuntimeError(f"grader grade {folder}{who} failed (exit {run.returncode}): "
                           f"{run.stderr[-2000:]}") from None
    student = (result.get("timing") or {}).get("student_s")
    return {"worker_s": result["duration_s"], "wall_s": wall, "status": result["status"], "score": result["score"],
            "student_s": student if isinstance(student, (int, float)) else None}


@contextlib.contextmanager
def baseline_tree(baseline: str | Path | None) -> Iterator[tuple[Path, str] | None]:
    """A grader source tree to run as the ``before`` condition, with what to call it (None for None):
    `baseline` is a folder holding a ``grader`` package (a checkout or worktree), or a git revision of the
    current folder's repository, whose ``grader`` folder is extracted into a temporary folder for as long as
    the context lasts. InputError if it is neither."""
    if baseline is None:
        yield None
        return
    folder = Path(baseline)
    if folder.is_dir():
        if not (folder / "grader" / "__main__.py").is_file():
            raise InputError(f"--baseline {baseline}: {folder} has no grader/__main__.py (give a source checkout of "
                             f"the grader, or a git revision such as {ISSUE_12_BASELINE})")
        yield folder.resolve(), _short_commit("HEAD", folder) or str(folder)
        return
    try:
        run = subprocess.run(["git", "archive", "--format=tar", str(baseline), "grader"], capture_output=True,
                             timeout=120)
    except OSError as exc:
        raise InputError(f"--baseline {baseline}: not a folder, and git cannot run here ({exc})") from None
    if run.returncode != 0:
        raise InputError(f"--baseline {baseline}: neither a folder nor a git revision with a grader folder here "
                         f"({run.stderr.decode(errors='replace').strip()[:300]})")
    described = _short_commit(str(baseline)) or str(baseline)
    with tempfile.TemporaryDirectory(prefix="grader-baseline-") as tmp:
        with tarfile.open(fileobj=io.BytesIO(run.stdout)) as archive:
            archive.extractall(tmp, filter="data")
        yield Path(tmp), described


def _short_commit(revision: str, cwd: Path | None = None) -> str | None:
    """The short hash git gives `revision` in the repository at `cwd` (the current folder), or None."""
    try:
        run = subprocess.run(["git", "rev-parse", "--short", f"{revision}^{{commit}}"], capture_output=True,
                             text=True, timeout=60, cwd=cwd)
    except OSError:
        return None
    return (run.stdout.strip() or None) if run.returncode == 0 else None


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
              assignments: list[str] | None = None, baseline: tuple[Path, str] | None = None) -> dict:
    """Fresh-process grades of the corpus's coldstart cases under each cache condition (module docstring), of
    `assignments` only when given, and by the `baseline` grader (a tree and its name: `baseline_tree`) when
    given; each the fastest of `REPS` (a warm grade's 0.1-0.5 s moves by a third between runs); quick: of 1."""
    spec = QUICK_COLDSTART_CORPUS if quick else COLDSTART_CORPUS
    if assignments:
        unknown = [a for a in assignments if a not in COLDSTART_CORPUS]
        if unknown:
            raise ValueError(f"no coldstart cases for {', '.join(unknown)} (known: {', '.join(COLDSTART_CORPUS)})")
        spec = {a: COLDSTART_CORPUS[a] for a in assignments}
    reps = 1 if quick else REPS
    check_corpus(corpus, spec)
    sources = load_sources(cases_of(corpus, spec))
    tree, name = baseline if baseline is not None else (None, None)
    return {**_coldstart(spec, sources, quick, reps, tree, progress), "baseline": name}


def _coldstart(spec: Spec, sources: list, quick: bool, reps: int, tree: Path | None,
               progress: Callable[[str], None]) -> dict:
    rows: list[dict] = []
    warm_runs: dict[str, dict] = {}
    root = Path(tempfile.mkdtemp(prefix="grader-coldstart-"))
    paired = "off, cold" + (", before" if tree is not None else "")
    try:
        for assignment in spec:
            mine = [s for s in sources if s.case.assignment == assignment]
            filled = root / f"{assignment}-filled"
            for s in mine:
                progress(f"fresh-process grades: {s.case.label} {paired}")
                empty = root / f"{assignment}-{s.case.case}-cold"
                best = _interleaved(s.case.folder, assignment, s.profile.name, str(empty), reps, tree)
                rows += [{"case": s.case.label, "assignment": assignment, "condition": c, **best[c]}
                         for c in CONDITIONS if c in best]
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
            "grader warm", "student_time_field": STUDENT_TIME_FIELD, "reps": reps}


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


def _over(by: dict, condition: str, base: str, key: str) -> tuple[float | None, float | None]:
    """(`key` times of all cases together, of the worst case): `condition` over `base`, over the cases graded
    in both."""
    cases = [c for c, k in by if k == base and (c, condition) in by and by[(c, base)][key] > 0]
    if not cases:
        return None, None
    return (sum(by[(c, condition)][key] for c in cases) / sum(by[(c, base)][key] for c in cases),
            max(by[(c, condition)][key] / by[(c, base)][key] for c in cases))


def floors(data: dict) -> dict:
    """Issue 12's floors this section measures: (value, met) each, None where not measured; and cold / off,
    with no floor (the module docstring)."""
    warm = [r["ratio"] for r in data["ratios"] if r["assignment"] == FLOOR_ASSIGNMENT and r["condition"] == "warm"]
    by = {(r["case"], r["condition"]): r for r in data["rows"]}
    before, before_worst = _over(by, "cold", "before", "worker_s")
    before_wall, before_wall_worst = _over(by, "cold", "before", "wall_s")
    off, off_worst = _over(by, "cold", "off", "worker_s")
    own = [r["worker_s"] / r["student_s"] for r in data["rows"] if r["condition"] == "warm" and r.get("student_s")]
    return {"warm_wrong_over_correct": (max(warm), max(warm) <= WRONG_OVER_CORRECT_FLOOR) if warm else None,
            "warm_worker_over_student": (max(own), max(own) <= WORKER_OVER_STUDENT_FLOOR) if own else None,
            "cold_over_before": (before, before <= 1.0 and before_wall is not None and before_wall <= 1.0)
            if before is not None else None,
            "cold_over_before_worst": before_worst, "cold_over_before_wall": before_wall,
            "cold_over_before_wall_worst": before_wall_worst,
            "cold_over_off": off, "cold_over_off_worst": off_worst}


def section(data: dict) -> list[str]:
    """bench.md's section (markdown lines)."""
    rows = data["rows"]
    cases = list(dict.fromkeys(r["case"] for r in rows))
    shown_conditions = [c for c in CONDITIONS if any(r["condition"] == c for r in rows)]
    by = {(r["case"], r["condition"]): r for r in rows}
    ratio = {(r["case"], r["condition"]): r["ratio"] for r in data["ratios"]}
    f = floors(data)
    filled_by = "the cold grades (quick run)" if data["warm_source"] == "cold grades" else \
        "`grader warm --assignment A`"
    baseline = data.get("baseline")
    before = (f", `before` = the same grade by the grader at `{baseline}` (`grader bench --baseline "
              f"{baseline}`: before the persistent cache)") if baseline else ""
    paired = "off, cold and before" if baseline else "off and cold"
    lines = ["", "## Fresh-process grades: cold and warm render cache", "",
             "Each grade a new `grader grade CASE --assignment A --json` process (`grader/bench/coldstart.py` says "
             "how): `off` = `GRADER_CACHE_DIR=off` (every reference and mistake variant rendered in the "
             "process, as before the persistent cache), `cold` = an empty cache folder, `warm` = a folder filled by "
             f"{filled_by}{before}. Worker = the result's `duration_s` (the sandboxed worker's grade); wall = the "
             "whole process (interpreter, imports, GL context, worker start, and the cache writes a cold grade "
             "makes after its result). Seconds; ratio = the worker time over the correct submission's in the same "
             f"condition; each grade the fastest of {data['reps']} ({paired} interleaved; warm after them).", "",
             "| submission | " + " | ".join(f"{c}: worker / wall" for c in shown_conditions)
             + f" | ratio {' / '.join(shown_conditions)} | student program (warm; `{data['student_time_field']}`) |",
             "|---|" + "---:|" * (len(shown_conditions) + 2)]
    for case in cases:
        cells = []
        for c in shown_conditions:
            r = by.get((case, c))
            cells.append(f"{r['worker_s']:.2f} / {r['wall_s']:.2f}" if r else "")
        rs = " / ".join(f"{ratio[(case, c)]:.2f}" if (case, c) in ratio else "-" for c in shown_conditions)
        warm = by.get((case, "warm"))
        student = warm.get("student_s") if warm else None
        lines.append(f"| {case} | " + " | ".join(cells) + f" | {rs} | "
                     f"{'n/a' if student is None else f'{student:.2f}'} |")
    if data["warm"]:
        lines += ["", "`grader warm --assignment A` (entries, MiB, wall seconds): " + "; ".join(
            f"{a} {w['entries']}, {w['bytes'] / 2**20:.0f}, {w['wall_s']:.0f}" for a, w in data["warm"].items()) + "."]
    ww, cb = f["warm_wrong_over_correct"], f["cold_over_before"]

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
    if cb is not None:
        worker_now = shown(cb[0], at_most=True, digits=2)
        wall_now = shown(f["cold_over_before_wall"], at_most=True, digits=2)
        lines.append(f"| cold cache / before the cache (`{baseline}`): the worker times of all submissions together, "
                     f"and their wall times (worst submission {f['cold_over_before_worst']:.2f}, wall "
                     f"{f['cold_over_before_wall_worst']:.2f}) | "
                     f"{worker_now}, wall {wall_now} | <= 1 | {word(cb[1])} |")
    else:
        lines.append("| cold cache / before the cache | not measured (`grader bench --baseline "
                     f"{ISSUE_12_BASELINE}` from a source checkout) | <= 1 | |")
    if f["cold_over_off"] is not None:
        lines.append(f"| (no floor) cold cache / off: what the cache's bookkeeping costs a grade that finds nothing "
                     f"(worst submission {f['cold_over_off_worst']:.2f}) | {f['cold_over_off']:.2f} | | |")
    return lines


def run_coldstart_only(out: Path, *, corpus: Path, quick: bool = False, assignments: list[str] | None = None,
                       baseline: str | Path | None = None, progress: Callable[[str], None] = lambda m: None) -> dict:
    """Just this section, written to the JSON file `out` (`grader bench --coldstart-only FILE`)."""
    with baseline_tree(baseline) as tree:
        data = coldstart(corpus, quick=quick, assignments=assignments, baseline=tree, progress=progress)
    data["load"] = os.getloadavg()
    data["date"] = time.strftime("%Y-%m-%d %H:%M")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1))
    return data


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - `python -m grader.bench.coldstart`
    """`python -m grader.bench.coldstart [--quick] [--corpus DIR] [--assignment NAME ...] [--baseline REV|DIR]
    OUT.json`: this section alone (bench.md's section is printed)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m grader.bench.coldstart", description=main.__doc__)
    parser.add_argument("out", type=Path)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--corpus", type=Path, default=Path("tests/students"))
    parser.add_argument("--assignment", action="append", help="only these assignments (repeatable)")
    parser.add_argument("--baseline", help="also grade with this grader source tree or git revision")
    args = parser.parse_args(argv)
    data = run_coldstart_only(args.out, corpus=args.corpus, quick=args.quick, assignments=args.assignment,
                              baseline=args.baseline,
                              progress=lambda m: print(f"coldstart: {m}", file=sys.stderr))
    print("\n".join(section(data)))


if __name__ == "__main__":  # pragma: no cover
    main()
