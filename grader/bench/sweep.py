"""Grading the corpus at one point of the sweep, and how far its scores are from a ground truth's.

The sweep grades through the engine's own steps (compile, render, the worker cache's references, the closest
reference, score, diagnosis) without PNGs, FLIP maps or model matching; engine_agreement checks that at the
defaults it scores and diagnoses as grade_job does.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from grader.bench.corpus import Source
from grader.bench.settings import Settings, is_analytic, scene_at

if TYPE_CHECKING:
    import moderngl

    from grader.engine.shaders import ProgramCache

_FLIP_THRESHOLDS: dict[float, float] = {}


def flip_threshold(threshold: float) -> float:
    """The FLIP value of a uniform step of `threshold` (display units) on mid-grey: the FLIP comparator's tolerance."""
    if threshold not in _FLIP_THRESHOLDS:
        import flip_evaluator

        grey = np.full((32, 32, 3), 0.5, np.float32)
        flip, _, _ = flip_evaluator.evaluate(grey, grey + np.float32(threshold), "LDR", inputsRGB=True,
                                             applyMagma=False, computeMeanError=True, parameters={})
        _FLIP_THRESHOLDS[threshold] = float(np.asarray(flip).reshape(32, 32)[16, 16])
    return _FLIP_THRESHOLDS[threshold]


def _fraction_over(comparator: str, reference, student, threshold: float) -> float:
    """The fraction of compared pixels a plain or FLIP comparator fails (prepared images)."""
    from grader.imaging.compare import flip_map

    union = reference.coverage | student.coverage
    n = int(np.count_nonzero(union))
    if not n:
        return 0.0
    if comparator == "plain":
        err = np.abs(reference.screen.shown - student.screen.shown).max(axis=0)  # failing pixels: >= 1
        return int(np.count_nonzero((err > threshold) & union)) / n
    return int(np.count_nonzero((flip_map(reference, student) > flip_threshold(threshold)) & union)) / n


@dataclass
class _Point:
    """The engine objects of one setting: renderers (cold caches) and the corpus's scenes at that setting."""

    settings: Settings
    ctx: moderngl.Context
    programs: ProgramCache  # shared by every point: reference programs compile once
    analytic: bool = False  # ground truth: analytic references for smooth-sphere scenes

    def __post_init__(self) -> None:
        from grader.engine.render import Renderer
        from grader.grading.references import WorkerCache

        self.renderer = Renderer(self.ctx, samples=self.settings.samples, colour_dtype=self.settings.colour_dtype,
                                 programs=self.programs)
        self.cache = WorkerCache(self.renderer)
        self.point_renderer = None  # one sample per pixel, for scenes compared with the analytic ray cast
        self.point_cache = None
        self.scenes: dict[tuple[str, str], object] = {}
        self.analytic_frames: dict[tuple[str, str], object] = {}

    def release(self) -> None:
        self.renderer.release()
        if self.point_renderer is not None:
            self.point_renderer.release()

    def scenes_of(self, assignment) -> list:
        out = []
        for entry, scene in assignment.loaded_scenes:
            key = (assignment.name, scene.name)
            if key not in self.scenes:
                self.scenes[key] = scene_at(scene, self.settings)
            out.append((entry, self.scenes[key]))
        return out

    def for_scene(self, assignment, scene):
        """(renderer, cache, analytic reference frame or None) to grade `scene` with."""
        if not (self.analytic and is_analytic(scene, assignment.lighting_model)):
            return self.renderer, self.cache, None
        if self.point_renderer is None:
            from grader.engine.render import Renderer
            from grader.grading.references import WorkerCache

            self.point_renderer = Renderer(self.ctx, samples=0, colour_dtype=self.settings.colour_dtype,
                                           programs=self.programs)
            self.point_cache = WorkerCache(self.point_renderer)
        key = (assignment.name, scene.name)
        if key not in self.analytic_frames:
            from grader.engine import oracle
            from grader.engine.render import Frame

            o = oracle.raycast_spheres(scene, assignment.lighting_model)
            colour = np.concatenate([o.colour, np.ones(o.colour.shape[:2] + (1,))], axis=2).astype(np.float32)
            self.analytic_frames[key] = Frame(colour, o.coverage)
        return self.point_renderer, self.point_cache, self.analytic_frames[key]


@dataclass(frozen=True)
class _Fraction:
    """A plain or FLIP comparator's result, as score_scene reads it."""

    fraction_over_threshold: float


def _grade_source(point: _Point, source: Source, assignment, tag: str, *, diagnose: bool = True
                  ) -> dict[str, tuple[float, str | None]]:
    """{scene: (score, diagnosed mistake id)} of one submission at `point`'s settings."""
    from grader.engine.compiler import compile_program
    from grader.grading.diagnosis import diagnose as diagnose_image
    from grader.grading.pipeline import render_student
    from grader.grading.references import CLAMP_AFTER_INTERPOLATION, closest_reference
    from grader.imaging.compare import STUDENT, STUDENT_PENALISED, fit, score_scene
    from grader.spec.scene import Shading

    model, tol = assignment.lighting_model, assignment.tolerances
    vs, fs = source.unique(tag)
    ctx = point.renderer.ctx
    program, _ = compile_program(ctx, vs, fs)
    binder = source.profile.binder(ctx, program, fragment_source=fs, vertex_source=vs)
    out = {}
    try:
        for _, scene in point.scenes_of(assignment):
            renderer, cache, analytic = point.for_scene(assignment, scene)
            stu = render_student(renderer, program, binder, scene, source.profile)
            comparator = point.settings.comparator
            if analytic is not None:
                ref = analytic
                fraction = fit(ref.prepared(), stu.prepared(STUDENT_PENALISED if tol.penalise_out_of_range
                                                            else STUDENT),
                               threshold=tol.threshold).fraction_over_threshold
            elif comparator == "tolerant":
                ref, cmp = closest_reference(cache, scene, model, stu, tol, with_flip=False)
                fraction = cmp.metrics.fraction_over_threshold
            else:
                student = stu.prepared(STUDENT_PENALISED if tol.penalise_out_of_range else STUDENT)
                candidates = [cache.reference(scene, model)]
                if model.shading is Shading.GOURAUD:
                    candidates.append(cache.reference(scene, model, CLAMP_AFTER_INTERPOLATION))
                scored = [(_fraction_over(comparator, c.prepared(), student, tol.threshold), k)
                          for k, c in enumerate(candidates)]
                fraction, k = min(scored)
                ref = candidates[k]
            score = score_scene(_Fraction(fraction), pass_fraction=tol.pass_fraction,
                                fail_fraction=tol.fail_fraction)
            found = None
            if diagnose and score < 100:
                d = diagnose_image(renderer, scene, model, stu, threshold=tol.threshold, reference_frame=ref,
                                   cache=cache.variants)
                found = d.mistake_id if d else None
            out[scene.name] = (score, found)
    finally:
        binder.release()
        program.release()
    return out


@dataclass
class PointResult:
    axis: str
    settings: Settings
    cold_s: float
    run_s: list[float]
    scores: dict[str, dict[str, tuple[float, str | None]]]  # case label -> scene -> (score, diagnosis)

    @property
    def median_s(self) -> float:
        return statistics.median(self.run_s)


def measure_point(axis: str, settings: Settings, sources: list[Source], assignments: dict, ctx, runs: int,
                   *, analytic: bool = False, timed: bool = True, programs=None) -> PointResult:
    """Grade the corpus at `settings`: a cold run (fills the point's reference and variant caches), then `runs`
    timed warm runs. Reference programs come from `programs` (shared across points, as in a long-lived worker)."""
    point = _Point(settings, ctx, programs, analytic=analytic)
    try:
        def run(tag: str) -> tuple[float, dict]:
            started = time.perf_counter()
            scores = {s.case.label: _grade_source(point, s, assignments[s.case.assignment], tag) for s in sources}
            return time.perf_counter() - started, scores

        stamp = time.time_ns()
        cold, scores = run(f"cold {stamp}")
        times = []
        for k in range(runs if timed else 0):
            t, scores = run(f"{k} {stamp}")
            times.append(t)
        return PointResult(axis, settings, cold, times or [cold], scores)
    finally:
        point.release()


# --- comparing against the ground truth -----------------------------------------------------------------------


# --- comparing against the ground truth -----------------------------------------------------------------------


@dataclass(frozen=True)
class Errors:
    max_error: float
    mean_error: float
    verdicts_changed: int
    diagnoses_changed: int
    pairs: int
    worst: str = ""  # "case scene: score vs truth" of the largest error


def errors(result: PointResult, truth: PointResult) -> Errors:
    """Per (submission, scene): |score - truth|, full marks or not, the diagnosis; over the corpus."""
    diffs: list[float] = []
    verdicts, diagnoses, worst = 0, 0, ""
    for case, scenes in truth.scores.items():
        for scene, (score_t, diag_t) in scenes.items():
            score, diag = result.scores[case][scene]
            if not diffs or abs(score - score_t) > max(diffs):
                worst = f"{case} on {scene}: {score:.2f} vs {score_t:.2f}"
            diffs.append(abs(score - score_t))
            verdicts += (score >= 100.0) != (score_t >= 100.0)
            diagnoses += diag != diag_t
    return Errors(max(diffs), sum(diffs) / len(diffs), verdicts, diagnoses, len(diffs), worst)


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both time and error (lower is better), by time."""
    front = []
    for i, (t, e) in enumerate(points):
        dominated = any((t2 <= t and e2 <= e) and (t2 < t or e2 < e) for j, (t2, e2) in enumerate(points) if j != i)
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: points[i])


def engine_agreement(sources: list[Source], assignments: dict, result: PointResult) -> list[str]:
    """Where the sweep's default point disagrees with grade_job (scores, diagnoses): should be nowhere."""
    from grader.grading.pipeline import GradeJob, GradeOptions, grade_job

    opts = GradeOptions(images=False, flip=False, match_model=False)
    problems = []
    for s in sources:
        r = grade_job(GradeJob(assignments[s.case.assignment], s.profile, *s.unique("agreement"), "vertex shader",
                               "fragment shader", opts))
        for scene in r.scenes:
            got = result.scores[s.case.label][scene["name"]]
            want = (scene["score"], scene["diagnosis"] and scene["diagnosis"]["mistake_id"])
            if got != want:
                problems.append(f"{s.case.label} {scene['name']}: sweep {got}, grade_job {want}")
    return problems
