"""The speed floors, each a ratio or rate measured now: one submission on a warm worker against the raw render
of its scenes (1), submissions per second on 2 cores (2), the edge-tolerant comparator against a plain numpy
minimum difference (3). Only public engine API: this code also runs against older engines, for "before"."""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from grader.bench.corpus import THROUGHPUT_CORPUS, Source, Spec, assignment_cases, cases_of, check_corpus, load_sources
from grader.bench.extras import median_time
from grader.bench.jobs import raw_render_job, timed_grade_job
from grader.core.resources import data_dir
from grader.grading.worker import grading_pool

if TYPE_CHECKING:
    from grader.grading.pipeline import GradeOptions

#: The throughput floor's assignment: ten scenes, every light kind (package data).
TEN_SCENES = data_dir("bench") / "ten-scenes.toml"


def _submission(source: Source, tag: str):
    from grader.grading.pipeline import Submission

    vs, fs = source.unique(tag)
    return Submission(vs, fs)


def floor_single(sources: list[Source], assignment, options: dict[str, GradeOptions], reps: int,
                 environment: dict[str, str] | None = None) -> dict:
    """Floor 1: one submission of `assignment` on a warm worker <= 2x the raw render + readback of its scenes.
    `environment`: set in the worker (WorkerPool), e.g. another llvmpipe JIT setting."""
    from grader.grading.pipeline import grade

    out = {}
    # environment only when given: this code also runs against engines whose pools take none
    with grading_pool(1, timeout_s=120.0, **({"environment": environment} if environment else {})) as pool:
        for s in sources:  # warm the worker: references, variants, programs
            for opts in options.values():
                grade(_submission(s, f"warm {time.time_ns()}"), assignment, s.profile, pool=pool, options=opts)
        for label, opts in options.items():
            rows = []
            for s in sources:
                grades, raws, warms = [], [], []
                for k in range(reps):  # interleaved, so both see the same machine
                    started = time.perf_counter()
                    r = grade(_submission(s, f"{label} {k} {time.time_ns()}"), assignment, s.profile, pool=pool,
                              options=opts)
                    grades.append(time.perf_counter() - started)
                    vs, fs = s.unique(f"raw {k} {time.time_ns()}")
                    outcome = pool.run(raw_render_job, (assignment, s.profile, vs, fs))
                    if not outcome.ok:
                        raise RuntimeError(f"raw render job failed: {outcome.message}")
                    raws.append(outcome.value[0])
                    warms.append(outcome.value[1])
                rows.append({"case": s.case.label, "status": r.status, "grade_ms": statistics.median(grades) * 1e3,
                             "raw_ms": statistics.median(raws) * 1e3, "raw_warm_ms": statistics.median(warms) * 1e3,
                             "grade_min_ms": min(grades) * 1e3, "raw_min_ms": min(raws) * 1e3,
                             "ratio": statistics.median(grades) / statistics.median(raws),
                             "ratio_min": min(grades) / min(raws)})
            # The verdict: the fastest of the interleaved runs each (on a shared machine a slower run is another
            # process's doing); the ratio of the medians beside it.
            out[label] = {"rows": rows, "median_ratio": statistics.median(r["ratio_min"] for r in rows),
                          "max_ratio": max(r["ratio_min"] for r in rows),
                          "max_ratio_of_medians": max(r["ratio"] for r in rows)}
    return out


def floor_llvm_default(sources: list[Source], assignment, options: GradeOptions, reps: int) -> dict | None:
    """Floor 1's `default` runs again with llvmpipe's own JIT setting (GALLIVM_PERF="": LLVM's optimisation passes
    on, as before the grader set "nopt"), in a worker of its own with a render cache of its own (a temporary
    folder: its renders are not this machine's settings'); None when this run's setting is llvmpipe's already.
    Not a floor: what the JIT setting does to the grade and to the raw render, measured beside them."""
    if not os.environ.get("GALLIVM_PERF", ""):
        return None
    with tempfile.TemporaryDirectory(prefix="grader-bench-jit-") as cache:
        return floor_single(sources, assignment, {"default": options}, reps,
                            environment={"GALLIVM_PERF": "", "GRADER_CACHE_DIR": cache})["default"]


def floor_throughput(sources: list[Source], assignment, options: dict[str, GradeOptions], batches: int,
                     rounds: int = 3) -> dict:
    """Floor 2: submissions per second through a 2-worker pool (1 llvmpipe thread each, as grader batch sets it):
    `rounds` timed batches per option set, interleaved, the one with the least CPU time per submission counting
    (noise from the machine's other work only ever adds time, as for floor 1)."""
    from grader.grading.pipeline import prepare

    workers = 2
    runs: dict[str, list[dict]] = {label: [] for label in options}
    with grading_pool(workers, timeout_s=120.0) as pool:
        def jobs(label: str, k) -> list:
            return [prepare(_submission(s, f"{label} {k} {time.time_ns()}"), assignment, s.profile, options[label])
                    for s in sources]

        for label in options:
            pool.map(timed_grade_job, jobs(label, "warm a") + ([] if batches < 2 else jobs(label, "warm b")))
        for r in range(rounds):
            for label in options:
                runs[label].append(_throughput_round(pool, [j for k in range(batches) for j in jobs(label, (r, k))],
                                                     workers))
    out = {}
    for label, rs in runs.items():
        best = min(rs, key=lambda run: run["cpu_per_submission_s"])
        out[label] = {**best, "rounds_cpu_per_submission_s": [run["cpu_per_submission_s"] for run in rs]}
    return out


def _throughput_round(pool, batch: list, workers: int) -> dict:
    load = os.getloadavg()[0]
    started, parent_cpu = time.perf_counter(), time.process_time()
    outcomes = pool.map(timed_grade_job, batch)
    wall, parent_cpu = time.perf_counter() - started, time.process_time() - parent_cpu
    bad = [o.message for o in outcomes if not o.ok]
    if bad:
        raise RuntimeError(f"throughput jobs failed: {bad[:3]}")
    # CPU seconds per submission: the workers' (their whole process, llvmpipe's threads included) and the parent's
    # dispatching, shared out. 2 cores / that = the rate when nothing else runs.
    cpu = (sum(o.value[1] for o in outcomes) + parent_cpu) / len(batch)
    return {"submissions": len(batch), "wall_s": wall, "per_s": len(batch) / wall, "cpu_per_submission_s": cpu,
            "parent_cpu_s": parent_cpu, "cpu_bound_per_s": workers / cpu, "load_before": load}


def floor_comparator(ctx, reps: int) -> dict:
    """Floor 3: the edge-tolerant comparator against a plain numpy 8-shift minimum difference, 500x500 pairs."""
    from grader.engine.render import Renderer
    from grader.grading.mistakes import get_mistake, render_mistake
    from grader.imaging.compare import compare, tolerant_error
    from grader.spec.scene import resolve_scene

    pairs = []
    with Renderer(ctx) as r:
        for name, mistake in [("specular-spheres", "shininess-ignored"), ("spot-light-pawns", "spot-inverted"),
                              ("per-pixel-pawns", "no-fragment-renormalize")]:
            scene = resolve_scene(name)
            a = r.render_reference(scene, size=(500, 500))
            b = render_mistake(r, scene, None, get_mistake(mistake), size=(500, 500))
            pairs.append((np.clip(a.rgb, 0, 1), a.coverage, np.clip(b.rgb, 0, 1), b.coverage))

    def naive(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """min over the 3x3 neighbourhood q of max_c |a(p) - b(q)|: planar numpy, one direction, 9 shifts."""
        h, w, _ = a.shape
        ap = np.ascontiguousarray(a.transpose(2, 0, 1))
        bp = np.pad(np.ascontiguousarray(b.transpose(2, 0, 1)), ((0, 0), (1, 1), (1, 1)), mode="edge")
        best = None
        for dy in range(3):
            for dx in range(3):
                q = bp[:, dy:dy + h, dx:dx + w]
                d = np.maximum(np.maximum(np.abs(ap[0] - q[0]), np.abs(ap[1] - q[1])), np.abs(ap[2] - q[2]))
                best = d if best is None else np.minimum(best, d, out=best)
        if best is None:  # cannot happen: nine shifts
            raise RuntimeError("no shift compared")
        return best

    def each(fn):
        return lambda: [fn(*p) for p in pairs]

    t_naive = median_time(each(lambda a, ca, b, cb: naive(a, b)), reps) / len(pairs)
    t_tolerant = median_time(each(lambda a, ca, b, cb: tolerant_error(a, b)), reps) / len(pairs)
    t_compare = median_time(each(lambda a, ca, b, cb: compare(a, ca, b, cb, with_flip=False)), reps) / len(pairs)
    return {"naive_ms": t_naive * 1e3, "tolerant_ms": t_tolerant * 1e3, "compare_ms": t_compare * 1e3,
            "ratio": t_tolerant / t_naive, "compare_ratio": t_compare / t_naive, "pairs": len(pairs)}


def option_sets() -> dict[str, GradeOptions]:
    """The grading options measured: `default` is what `grader batch` and the service use."""
    from grader.grading.pipeline import GradeOptions

    return {"default": GradeOptions(), "scoring": GradeOptions(images=False), "flip": GradeOptions(flip=True)}


#: Floor 1's assignment, as the floor was set (then the built-in assignment with the most scenes; since the
#: mistake-coverage scenes, specular-blinn-phong ties with it). Named, so the floor measures the same work.
FLOOR_ONE_ASSIGNMENT = "specular-phong"


def largest_assignment():
    """Floor 1's assignment (FLOOR_ONE_ASSIGNMENT)."""
    from grader.spec.assignments import resolve_assignment

    return resolve_assignment(FLOOR_ONE_ASSIGNMENT)


def check_floor_corpus(corpus: Path, *specs: Spec) -> None:
    """InputError unless the corpus at `corpus` has every folder the floors grade (and those of `specs`)."""
    check_corpus(corpus, *specs, THROUGHPUT_CORPUS, {largest_assignment().name: ()})


def floors(ctx, corpus: Path, *, quick: bool) -> dict:
    """The three speed floors, each a ratio or rate measured in this run, on submissions of the corpus at
    `corpus`."""
    from grader.spec.assignments import load_assignment

    check_floor_corpus(corpus)
    options = option_sets()
    largest = largest_assignment()
    cases = list(assignment_cases(corpus, largest.name))
    if quick:
        cases = [c for c in cases if c.case == "shininess-ignored"] or cases[:1]
    sources = load_sources(cases)
    single = floor_single(sources, largest, options, reps=1 if quick else 9)
    llvm_default = floor_llvm_default(sources, largest, options["default"], reps=1 if quick else 9)
    ten = load_assignment(TEN_SCENES)
    throughput_cases = cases_of(corpus, THROUGHPUT_CORPUS)
    throughput = floor_throughput(load_sources(throughput_cases[:2] if quick else throughput_cases), ten, options,
                                  batches=1 if quick else 4, rounds=1 if quick else 3)
    comparator = floor_comparator(ctx, reps=3 if quick else 9)
    return {"largest_assignment": largest.name, "single": single, "single_llvm_default": llvm_default,
            "jit_setting": os.environ.get("GALLIVM_PERF", ""), "throughput_assignment": ten.name,
            "throughput": throughput, "comparator": comparator}
