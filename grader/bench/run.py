"""`grader bench`: the orchestration. Measures every part in turn and writes bench.json, bench.png and bench.md."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from grader.bench.coldstart import COLDSTART_CORPUS, QUICK_COLDSTART_CORPUS, baseline_tree, coldstart
from grader.bench.corpus import FULL_CORPUS, QUICK_CORPUS, cases_of, check_corpus, load_sources
from grader.bench.extras import flip_on_demand, oracle_vs_gpu, specialised_vs_all_effects, stage_shares
from grader.bench.floors import check_floor_corpus, floors, option_sets
from grader.bench.plot import plot
from grader.bench.report import report
from grader.bench.settings import FULL_GRID, QUICK_GRID
from grader.bench.sweep import engine_agreement, errors, flip_threshold, measure_point, pareto_front
from grader.core.resources import data_dir

#: The floors recorded before the engine's speed work (package data; the report's "before" column).
BASELINE = data_dir("bench") / "baseline.json"


TERMS_SCENES = ("diffuse-spheres", "specular-spheres", "per-pixel-pawns", "spot-light-pawns", "attenuation",
                "multiple-lights", "multiple-lights-spheres")
"""Scenes whose lighting-term decomposition is timed (grader.grading.terms.measure): one to seventeen terms."""


def run(*, corpus: Path, quick: bool = False, out: Path | None = None,
        progress: Callable[[str], None] = lambda m: None, class_sizes: Sequence[int] | None = None,
        baseline: str | Path | None = None) -> dict:
    """Run the benchmark on the corpus folder `corpus` (laid out as tests/students); write bench.md, bench.png and
    bench.json into `out` (if given); return the data. `baseline`: another grader's source tree or a git
    revision, which the fresh-process grades also run (grader.bench.coldstart). A corpus folder without the
    benchmark's submissions, or a baseline that is neither, is an InputError, raised before anything is
    measured."""
    from grader.grading.references import worker_cache

    started = time.perf_counter()
    check_floor_corpus(corpus, QUICK_CORPUS if quick else FULL_CORPUS)  # before anything is measured
    check_corpus(corpus, QUICK_COLDSTART_CORPUS if quick else COLDSTART_CORPUS)
    with baseline_tree(baseline) as tree:
        engine = worker_cache()  # the in-process engine cache: its context is the one GL context of this process
        return _run(engine, corpus, quick=quick, out=out, progress=progress, started=started,
                    class_sizes=class_sizes, baseline=tree)


def _run(engine, corpus: Path, *, quick: bool, out: Path | None, progress: Callable[[str], None],
         started: float, class_sizes: Sequence[int] | None = None, baseline: tuple[Path, str] | None = None) -> dict:
    from grader.spec.assignments import resolve_assignment

    grid = QUICK_GRID if quick else FULL_GRID
    cases = cases_of(corpus, QUICK_CORPUS if quick else FULL_CORPUS)
    sources = load_sources(cases)
    assignments = {name: resolve_assignment(name) for name in dict.fromkeys(c.assignment for c in cases)}
    ctx = engine.renderer.ctx
    programs = engine.renderer.programs
    load_start = os.getloadavg()
    sections: dict[str, float] = {}
    mark = [time.perf_counter()]

    def section(name: str) -> None:
        now = time.perf_counter()
        sections[name] = now - mark[0]
        mark[0] = now

    progress(f"ground truth ({grid.ground_truth.label()})")
    truth = measure_point("ground truth", grid.ground_truth, sources, assignments, ctx, 0, analytic=True,
                           timed=False, programs=programs)
    progress(f"ground truth on the scenes' meshes ({grid.ground_truth_mesh.label()})")
    truth_mesh = measure_point("ground truth (scene meshes)", grid.ground_truth_mesh, sources, assignments, ctx, 0,
                                timed=False, programs=programs)
    section("ground truth")
    results = []
    for axis, settings in grid.points():
        progress(f"{axis}: {settings.label()}")
        results.append(measure_point(axis, settings, sources, assignments, ctx, grid.runs, programs=programs))
    default = results[0]
    agreement = engine_agreement(sources, assignments, default)
    section("sweep")

    rows: list[dict[str, Any]] = []
    for r in results:
        e, e_smooth = errors(r, truth_mesh), errors(r, truth)
        rows.append({"axis": r.axis, "value": r.settings.value(r.axis) if r.axis != "default" else "defaults",
                     "settings": dataclasses.asdict(r.settings), "median_s": r.median_s, "min_s": min(r.run_s),
                     "max_s": max(r.run_s), "cold_s": r.cold_s, "runs": len(r.run_s),
                     "per_submission_ms": r.median_s / len(sources) * 1e3,
                     "relative_time": r.median_s / default.median_s, "error": dataclasses.asdict(e),
                     "error_smooth": dataclasses.asdict(e_smooth)})
    front = pareto_front([(row["median_s"], row["error"]["max_error"]) for row in rows])
    for i, row in enumerate(rows):
        row["pareto"] = i in front

    progress("oracle vs GPU reference")
    oracle_rows = oracle_vs_gpu(ctx, assignments, reps=3 if quick else 7)
    progress("specialised vs all-effects programs")
    special_rows = specialised_vs_all_effects(ctx, assignments, reps=3 if quick else 9)
    section("oracle and specialisation")
    progress("stage shares")
    shares = stage_shares(sources, assignments, option_sets(), runs=1 if quick else 2)
    on_demand = flip_on_demand(sources, assignments)
    section("stage shares")
    progress("lighting terms")
    from grader.grading.terms import measure as measure_terms
    terms_rows = measure_terms(list(TERMS_SCENES), repeats=3 if quick else 7)
    section("terms")
    progress("speed floors")
    floor_data = floors(ctx, corpus, quick=quick)
    section("floors")
    scaling_data = run_scaling(corpus, quick=quick, class_sizes=class_sizes, progress=progress)
    section("scaling")
    progress("fresh-process grades (render cache off, cold, warm)")
    cold_data = coldstart(corpus, quick=quick, progress=progress, baseline=baseline)
    section("fresh-process grades")

    data = {
        "mode": "quick" if quick else "full", "date": time.strftime("%Y-%m-%d %H:%M"),
        "machine": {"cpus": os.cpu_count(), "gl_renderer": ctx.info.get("GL_RENDERER"),
                    "gl_version": ctx.info.get("GL_VERSION"), "python": platform.python_version(),
                    "load_start": load_start, "load_end": os.getloadavg(), "max_samples": ctx.max_samples},
        "corpus_dir": str(corpus), "corpus": [c.label for c in cases], "submissions": len(sources),
        "scene_gradings": sum(len(s) for s in default.scores.values()),
        "ground_truth": dataclasses.asdict(grid.ground_truth),
        "ground_truth_mesh": dataclasses.asdict(grid.ground_truth_mesh),
        "flip_threshold": flip_threshold(assignments[cases[0].assignment].tolerances.threshold),
        "engine_agreement": agreement, "points": rows, "oracle": oracle_rows, "specialisation": special_rows,
        "scores": {"ground_truth": truth.scores, "ground_truth_mesh": truth_mesh.scores,
                   **{f"{r.axis} {r.settings.value(r.axis) if r.axis != 'default' else ''}".strip(): r.scores
                      for r in results}},
        "stages": shares, "flip_on_demand": on_demand, "terms": terms_rows, "floors": floor_data,
        "scaling": scaling_data, "coldstart": cold_data,
        "baseline": json.loads(BASELINE.read_text()) if BASELINE.exists() else None,
        "seconds": time.perf_counter() - started, "sections_s": sections,
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "bench.json").write_text(json.dumps(data, indent=1))
        plot(data, out / "bench.png")
        (out / "bench.md").write_text(report(data, plot_name="bench.png"))
    return data


def run_floors_only(out: Path, *, corpus: Path, quick: bool = False) -> dict:
    """Just the floors, written to the JSON file `out` (`grader bench --floors-only FILE`: how the package's
    bench/baseline.json was recorded, against an older engine)."""
    from grader.grading.references import worker_cache

    check_floor_corpus(corpus)
    data = {"floors": floors(worker_cache().renderer.ctx, corpus, quick=quick), "load": round(os.getloadavg()[0], 2),
            "date": time.strftime("%Y-%m-%d %H:%M")}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1))
    return data


def run_scaling(corpus: Path, *, quick: bool = False, class_sizes: Sequence[int] | None = None,
                progress: Callable[[str], None] = lambda m: None) -> dict:
    """The grade / student-program ratio per assignment and the generated classes (grader.bench.scaling)."""
    from grader.bench.scaling import CLASS_SIZES, QUICK_CLASS_SIZES, measure
    from grader.spec.assignments import builtin_assignments

    sizes = class_sizes or (QUICK_CLASS_SIZES if quick else CLASS_SIZES)
    names = ("diffuse",) if quick else tuple(sorted(builtin_assignments()))
    return measure(corpus, assignments=names, sizes=sizes, reps=1 if quick else 3, progress=progress)


def run_scaling_only(out: Path, *, corpus: Path, quick: bool = False, class_sizes: Sequence[int] | None = None,
                     progress: Callable[[str], None] = lambda m: None) -> dict:
    """Just the scaling part, written to the JSON file `out` with its bench.md section beside it (OUT.md)."""
    from grader.bench.scaling import report_lines

    data: dict[str, Any] = {"scaling": run_scaling(corpus, quick=quick, class_sizes=class_sizes, progress=progress),
            "date": time.strftime("%Y-%m-%d %H:%M")}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1))
    out.with_suffix(".md").write_text("\n".join(report_lines(data["scaling"])) + "\n")
    return data
