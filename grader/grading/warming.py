"""Filling the persistent render store ahead of time (`grader warm`): every reference and mistake variant a grade
of an assignment may render, so that a fresh process (a `grader grade`, a Gradescope or PrairieLearn container,
a restarted service) grades without compiling any reference program.

What a grade of a scene may render (grader.grading.pipeline, diagnosis, matching), and so what is warmed:
- the reference of the assignment's model, and for Gouraud shading its second reading of the clamp
  (grader.grading.references.closest_reference);
- the reference of every lighting model that makes a difference for the scene (the model report);
- where the variant of every known mistake that applies to the scene under the assignment's model differs from
  the graded reference (each reading, for Gouraud shading), at the scene's size (the diagnosis), and the same
  for every model such a mistake applies to and for every model's reference (the model report): the variants'
  Blocks (grader.grading.diagnosis), not their frames, which no grade reads once those are stored;
- whether the scene tells each model's reference from each other's (the model report);
- the scene's lighting-term images (the decomposition of a failing scene).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial

from grader.engine.render import Frame
from grader.grading.diagnosis import block_against, variant_difference
from grader.grading.matching import tells_apart
from grader.grading.mistakes import MISTAKES, scene_digest
from grader.grading.references import CLAMP_AFTER_INTERPOLATION, WorkerCache, worker_cache
from grader.grading.terms import render_terms, scene_terms
from grader.sandbox.pool import Outcome, WorkerPool
from grader.spec.assignments import Assignment
from grader.spec.scene import LightingModel, Scene, Shading, all_models


@dataclass
class WarmReport:
    """What warming did: entries read rather than made (stored before, or by another job of the same run: jobs
    share the graded references), entries written and their bytes, the time it took."""

    present: int = 0
    written: int = 0
    bytes_written: int = 0
    seconds: float = 0.0


def warm_scene(cache: WorkerCache, scene: Scene, assignment: Assignment, part: LightingModel | None = None) -> None:
    """Every frame a grade of `scene` in `assignment` may render, through `cache` (rendered and stored unless
    stored already); with `part`, only the frames rendered with that lighting model (one of
    all_models(scene.effects): a job of `warm`)."""
    model = assignment.lighting_model
    size = (scene.image.width, scene.image.height)
    models = all_models(scene.effects)
    if model not in models:
        models.insert(0, model)
    applicable = [mistake for mistake in MISTAKES if mistake.applies(scene, model)]
    # variant frames in memory only: a grade reads where each differs from a graded reference (its Block in
    # cache.differences), never the frame, so storing frames too would double the folder for nothing
    variants: dict[tuple, Frame] = {}
    graded = [cache.reference(scene, model)]  # the references a student may be graded against
    if model.shading is Shading.GOURAUD:
        graded.append(cache.reference(scene, model, CLAMP_AFTER_INTERPOLATION))
    for m in models if part is None else [part]:
        own = cache.reference(scene, m)
        for reference in graded:  # the model report: where this model's reference differs from the graded one
            if own is not reference:
                block_against(("reference", cache.reference_key(scene, m)), partial(cache.reference, scene, m),
                              reference, cache.differences)
        for other in models:  # the model report: whether the scene tells m's reference from the others'
            tells_apart(cache, scene, m, other, assignment.tolerances)
        if m == model:
            if scene_terms(scene):  # the lighting-term decomposition of a failing scene, laid out for each
                for reference in graded:
                    render_terms(cache.renderer, scene, model, size, cache.terms, reference)
            for mistake in applicable:  # the variants, and where they differ from either reference
                for reference in graded:
                    variant_difference(cache.renderer, scene, model, mistake, reference, variants,
                                       cache.differences)
        else:  # grader.grading.matching.add_model_errors of a scene one of these mistakes explains
            for mistake in applicable:
                if mistake.defines and mistake.applies(scene, m):
                    for reference in graded:
                        variant_difference(cache.renderer, scene, m, mistake, reference, variants,
                                           cache.differences)


def warm_job(job: tuple[Assignment, int, str]) -> tuple[int, int, int]:
    """A sandbox worker's job: warm scene `index` of the assignment, the frames of one lighting model, into the
    worker's store (the one GRADER_CACHE_DIR names); (entries already there, entries written, bytes written)."""
    assignment, index, part = job
    cache = worker_cache()
    if cache.store is None:
        raise ValueError("the render cache is off (GRADER_CACHE_DIR=off): there is nothing to warm")
    stats = cache.store.stats
    before = (stats.hits, stats.writes, stats.bytes_written)
    try:
        warm_scene(cache, assignment.loaded_scenes[index][1], assignment, LightingModel.parse(part))
        cache.flush()
    finally:  # a long warm holds one job's frames at a time
        cache.frames.clear()
        cache.variants.clear()
        cache.differences.clear()
        cache.terms.clear()
    return stats.hits - before[0], stats.writes - before[1], stats.bytes_written - before[2]


def warm(pool: WorkerPool, assignments: list[Assignment], *,
         progress: Callable[[str], None] = lambda message: None) -> WarmReport:
    """Warm the store the pool's workers use for every scene of `assignments`: a job per scene and lighting model
    (what two assignments share, once); RuntimeError naming the scene if a job fails."""
    started = time.perf_counter()
    jobs: dict[tuple[str, str, str], tuple[Assignment, int, str]] = {}
    for a in assignments:
        model = a.lighting_model
        for i, (_, scene) in enumerate(a.loaded_scenes):
            for m in dict.fromkeys([model, *all_models(scene.effects)]):
                jobs.setdefault((scene_digest(scene), str(model), str(m)), (a, i, str(m)))
    report = WarmReport()
    progress(f"{len(assignments)} assignment(s), {len(jobs)} job(s) (scene x lighting model), "
             f"{pool.size} worker(s)")

    def run(job: tuple[Assignment, int, str]) -> tuple[tuple[Assignment, int, str], Outcome]:
        return job, pool.run(warm_job, job)

    with ThreadPoolExecutor(pool.size) as threads:  # pool.run from several threads: a worker each
        for done, ((a, i, part), outcome) in enumerate(threads.map(run, jobs.values()), start=1):
            name = a.loaded_scenes[i][1].name
            if not outcome.ok:
                raise RuntimeError(f"warming {a.name} scene {name} ({part}) failed ({outcome.status}): "
                                   f"{outcome.message}")
            present, written, size = outcome.value
            report.present += present
            report.written += written
            report.bytes_written += size
            progress(f"{done}/{len(jobs)} {a.name} {name} {part}: {written} written, {present} there")
    report.seconds = time.perf_counter() - started
    return report


__all__ = ["WarmReport", "warm", "warm_job", "warm_scene"]
