"""The measurements beside the sweep: the float64 oracle against the GPU reference, effect-specialised against
all-effects reference programs, the share of a grading run spent in each stage, and FLIP maps on demand."""

from __future__ import annotations

import functools
import statistics
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from grader.bench.corpus import Source
from grader.bench.settings import Settings, is_analytic, scene_at

if TYPE_CHECKING:
    from grader.grading.pipeline import GradeOptions
    from grader.spec.scene import LightingModel, Scene


def median_time(fn: Callable[[], object], n: int) -> float:
    times = []
    for _ in range(n):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def corpus_scenes(assignments: dict) -> list[tuple[str, Scene, LightingModel]]:
    """(assignment name, scene, model) for every scene of the corpus's assignments."""
    return [(a.name, scene, a.lighting_model) for a in assignments.values() for _, scene in a.loaded_scenes]


def oracle_vs_gpu(ctx, assignments: dict, reps: int) -> list[dict]:
    """Per scene: the float64 oracle's and the GPU reference's render time, and how far apart they are."""
    from grader.engine import oracle
    from grader.engine.render import Renderer

    rows = []
    with Renderer(ctx) as renderer:
        for name, scene, model in corpus_scenes(assignments):
            gpu = renderer.render_reference(scene, model)  # warm: program compiled and JIT-ed
            o = oracle.render(renderer, scene, model)
            t_gpu = median_time(functools.partial(renderer.render_reference, scene, model), reps)
            t_oracle = median_time(functools.partial(oracle.render, renderer, scene, model), max(1, reps // 2))
            ok = o.coverage & gpu.coverage & ~o.undecided
            diff = np.abs(np.clip(gpu.rgb.astype(np.float64), 0, 1) - o.colour)[ok].max(axis=-1) if ok.any() \
                else np.zeros(1)
            row = {"assignment": name, "scene": scene.name, "model": str(model), "gpu_ms": t_gpu * 1e3,
                   "oracle_ms": t_oracle * 1e3, "max_diff": float(diff.max()), "mean_diff": float(diff.mean()),
                   "pixels": int(ok.sum()), "undecided": int((o.undecided & o.coverage).sum())}
            if is_analytic(scene, model):
                t_ray = median_time(functools.partial(oracle.raycast_spheres, scene, model), max(1, reps // 2))
                ray = oracle.raycast_spheres(scene, model, near=1e-3, grazing=0.2)
                ok = ray.coverage & gpu.coverage & ~ray.undecided
                d = np.abs(np.clip(gpu.rgb.astype(np.float64), 0, 1) - ray.colour)[ok].max(axis=-1)
                row.update(raycast_ms=t_ray * 1e3, raycast_max_diff=float(d.max()),
                           raycast_mean_diff=float(d.mean()))
            rows.append(row)
    return rows


def specialised_vs_all_effects(ctx, assignments: dict, reps: int, large_px: int = 1024) -> list[dict]:
    """Per scene: the effect-specialised reference program against the all-effects one (same light count):
    compile + link + the first draw (llvmpipe JIT-compiles at the first draw) on a fresh program cache, and
    render + readback on the warm program at the scene's size and at `large_px`."""
    from grader.engine.render import Frame, Renderer, bind_scene_uniforms
    from grader.engine.shaders import REFERENCE_DIR, ProgramCache, all_effects_defines, reference_defines
    from grader.spec.scene import active_light_count

    rows, seen = [], set()
    with Renderer(ctx) as renderer:
        for name, scene, model in corpus_scenes(assignments):
            if (scene.name, str(model)) in seen:
                continue
            seen.add((scene.name, str(model)))
            variants = {"specialised": reference_defines(scene, model),
                        "all_effects": all_effects_defines(model, max(1, active_light_count(scene)))}
            row: dict[str, str | float] = {"assignment": name, "scene": scene.name, "model": str(model)}
            frames, draws, caches = {}, {}, []
            try:
                for kind, defines in variants.items():
                    programs = ProgramCache(ctx)
                    caches.append(programs)
                    nonce = (("BENCH_NONCE", str(time.time_ns())),)  # a source the driver has not seen

                    def draw(s=scene, defines=tuple(defines) + nonce, programs=programs):
                        size = (s.image.width, s.image.height)
                        program = programs.get(REFERENCE_DIR / "reference.vert", REFERENCE_DIR / "reference.frag",
                                               defines)
                        bind_scene_uniforms(program, s, size)
                        with renderer.target(size) as read:
                            renderer.draw_objects(s, program, renderer.reference_binder(s))
                            (colour,), coverage = read()
                        return Frame(colour, coverage)

                    started = time.perf_counter()
                    frames[kind] = draw()
                    row[f"{kind}_first_ms"] = (time.perf_counter() - started) * 1e3
                    draws[kind] = draw
                large = scene_at(scene, Settings(size_px=large_px))
                for draw in draws.values():
                    draw(large)
                for label, target, n in (("", scene, reps), ("_large", large, max(1, reps // 2))):
                    times: dict[str, list[float]] = {kind: [] for kind in draws}
                    for _ in range(n):  # alternating, so both programs see the same machine
                        for kind, draw in draws.items():
                            started = time.perf_counter()
                            draw(target)
                            times[kind].append(time.perf_counter() - started)
                    for kind in draws:
                        row[f"{kind}{label}_ms"] = statistics.median(times[kind]) * 1e3
            finally:
                for programs in caches:
                    programs.release()
            a, b = frames["specialised"], frames["all_effects"]
            row["max_diff"] = float(np.abs(np.clip(a.rgb, 0, 1) - np.clip(b.rgb, 0, 1)).max())
            rows.append(row)
    return rows


def stage_shares(sources: list[Source], assignments: dict, options: dict[str, GradeOptions], runs: int) -> dict:
    """Per option set: seconds per submission in each grading stage (grader.core.timing), engine grade_job
    in-process."""
    from grader.core.timing import StageTimer
    from grader.grading.pipeline import GradeJob, grade_job

    out = {}
    for label, opts in options.items():
        def jobs(tag, opts=opts):
            return [GradeJob(assignments[s.case.assignment], s.profile, *s.unique(tag), "vertex shader",
                             "fragment shader", opts) for s in sources]

        for job in jobs(f"warm {label} {time.time_ns()}"):
            grade_job(job)
        with StageTimer() as timer:
            started = time.perf_counter()
            n = 0
            for k in range(runs):
                for job in jobs(f"{label} {k} {time.time_ns()}"):
                    grade_job(job)
                    n += 1
            total = time.perf_counter() - started
        seconds = {name: s / n for name, s in timer.seconds.items()}
        seconds["other"] = max(total / n - sum(seconds.values()), 0.0)
        out[label] = {"per_submission_s": total / n, "stages_s": seconds,
                      "beside_s": {name: s / n for name, s in timer.beside.items()}}
    return out


def flip_on_demand(sources: list[Source], assignments: dict) -> dict:
    """What a FLIP map made afterwards (grading.flip_image, as the service does when asked) costs per scene."""
    from grader.grading.pipeline import GradeJob, GradeOptions, flip_image, grade_job

    times = []
    for s in sources:
        r = grade_job(GradeJob(assignments[s.case.assignment], s.profile, *s.unique(f"flip {time.time_ns()}"),
                               "vertex shader", "fragment shader", GradeOptions()))
        for pngs in r.images.values():
            flip_image(pngs["reference"], pngs["student"])  # warm (the native module loads once)
            started = time.perf_counter()
            flip_image(pngs["reference"], pngs["student"])
            times.append(time.perf_counter() - started)
    return {"scenes": len(times), "median_ms": statistics.median(times) * 1e3, "max_ms": max(times) * 1e3}
