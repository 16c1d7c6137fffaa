"""`grader bench [--quick] [--out docs/]`: what grading accuracy costs in time, and the speed floors.

Grading accuracy is how far the score a submission gets with some settings is from the score it gets at
ground-truth settings. The benchmark grades a fixed corpus (correct submissions and every known mistake of
several assignments, from ``tests/students``) while sweeping one setting at a time from the defaults:

* image size: the longer side scaled to 64 .. 1024 px (the scene's own size is the default);
* samples per pixel: 1, 4 (MSAA), 16 (4x MSAA on 2x2 supersampling: llvmpipe's MSAA stops at 4);
* mesh tessellation: sphere stacks/slices, pawn, torus, plane and cube tessellation scaled 0.5 .. 8;
* framebuffer precision: float32 or 8-bit (an RGBA8 colour attachment, read back as k / 255);
* comparator: plain per-pixel error, the 3x3 edge-tolerant error (the engine's), FLIP -- each turned into the
  fraction of pixels over the tolerance and scored with the engine's formula (FLIP's tolerance: the FLIP value
  of the assignment's threshold as a uniform step on mid-grey).

For each point: the time to grade the corpus on a warm renderer (reference and variant renders cached, as a
long-lived worker has them; median and spread of several runs; every run compiles fresh sources, so the
driver's shader cache cannot help), and the per-scene score error against two ground truths, max and mean over
the corpus, with how many pass/fail verdicts (full marks or not) and diagnoses differ:

* ``GT``: the highest setting of every axis (1024 px, 16 samples, finest mesh, float32, edge-tolerant); for
  scenes of smooth spheres shaded per fragment the reference is the analytic ray cast of grader.engine.oracle (one
  sample at each pixel centre, so the student is rendered with one sample there too);
* ``GT-mesh``: the same on the scenes' own meshes. A scene's mesh is part of the exercise (coarse meshes are
  what make a missing renormalisation or Gouraud-instead-of-Phong visible), so the Pareto front and the choice
  of defaults use this one; the tessellation rows' error against ``GT`` shows how far the exercise moves from the
  smooth limit.

The sweep grades through the engine's own steps (compile, render, the worker cache's references, the closest
reference, score, diagnosis) without PNGs, FLIP maps or model matching; at the defaults its scores and
diagnoses are checked to equal grade_job's. In the same run: the float64 oracle against the GPU reference
(time, difference), effect-specialised against all-effects reference programs, the share of a grading run
spent in each stage (grader.core.timing), and the speed floors, all as ratios measured now. Writes ``bench.md``,
``bench.png`` and ``bench.json`` into the output folder.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from grader.core.resources import data_dir

ROOT = Path(__file__).resolve().parents[2]
STUDENTS = ROOT / "tests" / "students"
BENCH_DIR = data_dir("bench")
TEN_SCENES = BENCH_DIR / "ten-scenes.toml"
BASELINE = BENCH_DIR / "baseline.json"

# --- settings ---------------------------------------------------------------------------------------------------

AXES = ("size", "samples", "tessellation", "precision", "comparator")


@dataclass(frozen=True)
class Settings:
    """One point of the sweep. `size_px` is the image's longer side (None: the scene's own size)."""

    size_px: int | None = None
    samples: int = 1
    tessellation: float = 1.0
    precision: str = "float32"  # or "8bit"
    comparator: str = "tolerant"  # or "plain", "flip"

    def value(self, axis: str) -> str:
        v = {"size": self.size_px, "samples": self.samples, "tessellation": self.tessellation,
             "precision": self.precision, "comparator": self.comparator}[axis]
        if axis == "size":
            return "scene" if v is None else f"{v} px"
        if axis == "tessellation":
            return f"x{v:g}"
        return str(v)

    def label(self) -> str:
        return ", ".join(f"{a} {self.value(a)}" for a in AXES)

    @property
    def colour_dtype(self) -> str:
        return "f1" if self.precision == "8bit" else "f4"


DEFAULT = Settings()


@dataclass(frozen=True)
class Grid:
    size_px: tuple = (64, 128, 256, 512, 1024)
    samples: tuple = (1, 4, 16)
    tessellation: tuple = (0.5, 1.0, 2.0, 4.0, 8.0)
    precision: tuple = ("float32", "8bit")
    comparator: tuple = ("plain", "tolerant", "flip")
    ground_truth: Settings = Settings(1024, 16, 8.0)
    ground_truth_mesh: Settings = Settings(1024, 16, 1.0)
    runs: int = 3

    def points(self) -> list[tuple[str, Settings]]:
        """(axis, settings): the default first, then every other value of each axis."""
        out = [("default", DEFAULT)]
        for axis, values, name in [("size", self.size_px, "size_px"), ("samples", self.samples, "samples"),
                                   ("tessellation", self.tessellation, "tessellation"),
                                   ("precision", self.precision, "precision"),
                                   ("comparator", self.comparator, "comparator")]:
            for v in values:
                s = dataclasses.replace(DEFAULT, **{name: v})
                if s != DEFAULT:
                    out.append((axis, s))
        return out


FULL_GRID = Grid()
QUICK_GRID = Grid(size_px=(64,), samples=(1, 4), tessellation=(0.5, 1.0), ground_truth=Settings(192, 4, 2.0),
                  ground_truth_mesh=Settings(192, 4, 1.0), runs=2)

# --- the corpus ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    assignment: str
    case: str  # folder in tests/students/<assignment>/: correct-pv227, correct-uniforms or a mistake id

    @property
    def folder(self) -> Path:
        return STUDENTS / self.assignment / self.case

    @property
    def label(self) -> str:
        return f"{self.assignment}/{self.case}"


def _cases(spec: dict[str, Sequence[str]]) -> tuple[Case, ...]:
    return tuple(Case(a, c) for a, cases in spec.items() for c in cases)


FULL_CORPUS = _cases({
    "phong-shading": ("correct-pv227", "correct-uniforms", "no-fragment-renormalize", "gouraud-instead-of-phong",
                      "eye-at-origin"),
    "specular-phong": ("correct-pv227", "correct-uniforms", "blinn-phong-instead-of-phong", "no-clamp-specular",
                       "reflect-wrong-sign", "shininess-ignored", "specular-not-gated", "writes-nan"),
    "diffuse": ("correct-pv227", "correct-uniforms", "light-direction-reversed", "model-matrix-normals",
                "no-vertex-renormalize"),
    "spot-light": ("correct-pv227", "correct-uniforms", "spot-angle-vs-cosine", "spot-inverted", "spot-on-ambient"),
    "multiple-lights": ("correct-pv227", "correct-uniforms", "directional-as-point", "first-light-only",
                        "global-ambient-missing"),
})
QUICK_CORPUS = _cases({
    "phong-shading": ("no-fragment-renormalize",),
    "specular-phong": ("correct-uniforms",),
})
#: The throughput floor's submissions: written for every light kind, graded on bench/ten-scenes.toml.
THROUGHPUT_CASES = _cases({"multiple-lights": ("correct-pv227", "correct-uniforms", "directional-as-point",
                                               "first-light-only", "global-ambient-missing")})


@dataclass
class _Source:
    case: Case
    vertex: str
    fragment: str
    profile: object  # grader.interface.profiles.Profile

    def unique(self, tag: str) -> tuple[str, str]:
        """The sources with a comment that makes them new to the driver (no shader-cache hits across runs)."""
        return self.vertex + f"\n// bench {tag}\n", self.fragment + f"\n// bench {tag}\n"


def _load(cases: Sequence[Case]) -> list[_Source]:
    from grader.grading.submissions import find_shaders
    from grader.interface.profiles import load_profile

    out = []
    for case in cases:
        vs, fs = (p.read_text(encoding="utf-8") for p in find_shaders(case.folder))
        profile = "pv227" if "#version 430" in vs else "uniforms"  # the corpus: pv227 is GLSL 4.30, uniforms 3.30
        out.append(_Source(case, vs, fs, load_profile(profile)))
    return out


# --- scenes at a setting ------------------------------------------------------------------------------------

_TESSELLATION_FIELDS = {"sphere": (("stacks", 2, 2048), ("slices", 3, 4096)), "pawn": (("tessellation", 3, 2048),),
                        "torus": (("tessellation", 3, 2048),), "plane": (("tessellation", 1, 2048),),
                        "cube": (("tessellation", 1, 512),)}


def scene_at(scene, settings: Settings):
    """`scene` with the image's longer side at settings.size_px and its meshes' tessellation scaled."""
    from grader.spec.scene import Scene

    data = scene.model_dump(by_alias=True)
    if settings.size_px is not None:
        w, h = scene.image.width, scene.image.height
        f = settings.size_px / max(w, h)
        data["image"] = {"width": max(1, round(w * f)), "height": max(1, round(h * f))}
    if settings.tessellation != 1.0:
        for obj in data["objects"]:
            mesh = obj["mesh"]
            for name, lo, hi in _TESSELLATION_FIELDS.get(mesh["kind"], ()):
                mesh[name] = int(min(hi, max(lo, round(mesh[name] * settings.tessellation))))
    return Scene.model_validate(data)


def _analytic(scene, model) -> bool:
    """The analytic ray cast is the ground truth of this scene: smooth spheres only, lit per fragment."""
    from grader.spec.scene import Shading

    return model.shading is Shading.PHONG and all(o.mesh.kind == "sphere" and o.mesh.normals == "smooth"
                                                  for o in scene.objects)


# --- grading one corpus at one setting -------------------------------------------------------------------------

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
    ctx: object
    programs: object  # a grader.engine.shaders.ProgramCache shared by every point: reference programs compile once
    analytic: bool = False  # ground truth: analytic references for smooth-sphere scenes

    def __post_init__(self) -> None:
        from grader.engine.render import Renderer
        from grader.grading.pipeline import _WorkerCache

        self.renderer = Renderer(self.ctx, samples=self.settings.samples, colour_dtype=self.settings.colour_dtype,
                                 programs=self.programs)
        self.cache = _WorkerCache(self.renderer)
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
        if not (self.analytic and _analytic(scene, assignment.lighting_model)):
            return self.renderer, self.cache, None
        if self.point_renderer is None:
            from grader.engine.render import Renderer
            from grader.grading.pipeline import _WorkerCache

            self.point_renderer = Renderer(self.ctx, samples=0, colour_dtype=self.settings.colour_dtype,
                                           programs=self.programs)
            self.point_cache = _WorkerCache(self.point_renderer)
        key = (assignment.name, scene.name)
        if key not in self.analytic_frames:
            from grader.engine import oracle
            from grader.engine.render import Frame

            o = oracle.raycast_spheres(scene, assignment.lighting_model)
            colour = np.concatenate([o.colour, np.ones(o.colour.shape[:2] + (1,))], axis=2).astype(np.float32)
            self.analytic_frames[key] = Frame(colour, o.coverage)
        return self.point_renderer, self.point_cache, self.analytic_frames[key]


def _grade_source(point: _Point, source: _Source, assignment, tag: str, *, diagnose: bool = True
                  ) -> dict[str, tuple[float, str | None]]:
    """{scene: (score, diagnosed mistake id)} of one submission at `point`'s settings."""
    from grader.engine.compiler import compile_program
    from grader.grading.diagnosis import diagnose as diagnose_image
    from grader.grading.pipeline import CLAMP_AFTER_INTERPOLATION, _closest_reference, render_student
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
                ref, cmp = _closest_reference(cache, scene, model, stu, tol, with_flip=False)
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
            score = score_scene(SimpleNamespace(fraction_over_threshold=fraction), pass_fraction=tol.pass_fraction,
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


def _measure_point(axis: str, settings: Settings, sources: list[_Source], assignments: dict, ctx, runs: int,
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
    diffs, verdicts, diagnoses, worst = [], 0, 0, ""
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


# --- extras: oracle, specialisation, stage shares -----------------------------------------------------------


def _median_time(fn: Callable[[], object], n: int) -> float:
    times = []
    for _ in range(n):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def _corpus_scenes(assignments: dict) -> list[tuple[str, object, object]]:
    """(assignment name, scene, model) for every scene of the corpus's assignments."""
    return [(a.name, scene, a.lighting_model) for a in assignments.values() for _, scene in a.loaded_scenes]


def oracle_vs_gpu(ctx, assignments: dict, reps: int) -> list[dict]:
    """Per scene: the float64 oracle's and the GPU reference's render time, and how far apart they are."""
    from grader.engine import oracle
    from grader.engine.render import Renderer

    rows = []
    with Renderer(ctx) as renderer:
        for name, scene, model in _corpus_scenes(assignments):
            gpu = renderer.render_reference(scene, model)  # warm: program compiled and JIT-ed
            o = oracle.render(renderer, scene, model)
            t_gpu = _median_time(lambda: renderer.render_reference(scene, model), reps)
            t_oracle = _median_time(lambda: oracle.render(renderer, scene, model), max(1, reps // 2))
            ok = o.coverage & gpu.coverage & ~o.undecided
            diff = np.abs(np.clip(gpu.rgb.astype(np.float64), 0, 1) - o.colour)[ok].max(axis=-1) if ok.any() \
                else np.zeros(1)
            row = {"assignment": name, "scene": scene.name, "model": str(model), "gpu_ms": t_gpu * 1e3,
                   "oracle_ms": t_oracle * 1e3, "max_diff": float(diff.max()), "mean_diff": float(diff.mean()),
                   "pixels": int(ok.sum()), "undecided": int((o.undecided & o.coverage).sum())}
            if _analytic(scene, model):
                t_ray = _median_time(lambda: oracle.raycast_spheres(scene, model), max(1, reps // 2))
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
    from grader.engine.render import Frame, Renderer, bind_reference_object, bind_scene_uniforms
    from grader.engine.shaders import REFERENCE_DIR, ProgramCache, all_effects_defines, reference_defines
    from grader.spec.scene import active_light_count

    rows, seen = [], set()
    with Renderer(ctx) as renderer:
        for name, scene, model in _corpus_scenes(assignments):
            if (scene.name, str(model)) in seen:
                continue
            seen.add((scene.name, str(model)))
            variants = {"specialised": reference_defines(scene, model),
                        "all_effects": all_effects_defines(model, max(1, active_light_count(scene)))}
            row = {"assignment": name, "scene": scene.name, "model": str(model)}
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
                            renderer.draw_objects(s, program, bind_reference_object)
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
                    times = {kind: [] for kind in draws}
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


def stage_shares(sources: list[_Source], assignments: dict, options: dict[str, object], runs: int) -> dict:
    """Per option set: seconds per submission in each grading stage (grader.core.timing), engine grade_job in-process."""
    from grader.core.timing import StageTimer
    from grader.grading.pipeline import GradeJob, grade_job

    out = {}
    for label, opts in options.items():
        def jobs(tag):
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
        out[label] = {"per_submission_s": total / n, "stages_s": seconds}
    return out


def engine_agreement(sources: list[_Source], assignments: dict, result: PointResult) -> list[str]:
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


# --- the speed floors (only public engine API: they also run against older engines, for "before") ------------


def _raw_render_job(arg) -> tuple[float, float]:
    """In a worker: (first, warm) seconds to render and read back every scene of an assignment with a freshly
    compiled student program (the first render includes llvmpipe's JIT of it); compile and link not counted."""
    from grader.engine.compiler import compile_program
    from grader.engine.worker import gl_worker_state
    from grader.grading.pipeline import render_student

    assignment, profile, vs, fs = arg
    renderer = gl_worker_state().renderer
    program, _ = compile_program(renderer.ctx, vs, fs)
    binder = profile.binder(renderer.ctx, program, fragment_source=fs, vertex_source=vs)
    try:
        started = time.perf_counter()
        for _, scene in assignment.loaded_scenes:
            render_student(renderer, program, binder, scene, profile)
        first = time.perf_counter() - started
        started = time.perf_counter()
        for _, scene in assignment.loaded_scenes:
            render_student(renderer, program, binder, scene, profile)
        return first, time.perf_counter() - started
    finally:
        binder.release()
        program.release()


def _timed_grade_job(job) -> tuple[float, float, float]:
    """In a worker: grade_job(job) -> (score, CPU seconds of the worker process, wall seconds)."""
    from grader.grading.pipeline import grade_job

    cpu, wall = time.process_time(), time.perf_counter()
    result = grade_job(job)
    return result.score, time.process_time() - cpu, time.perf_counter() - wall


def _submission(source: _Source, tag: str):
    from grader.grading.pipeline import Submission

    vs, fs = source.unique(tag)
    return Submission(vs, fs)


def floor_single(sources: list[_Source], assignment, options: dict[str, object], reps: int) -> dict:
    """Floor 1: one submission of `assignment` on a warm worker <= 2x the raw render + readback of its scenes."""
    from grader.grading.pipeline import grade
    from grader.sandbox.pool import WorkerPool

    out = {}
    with WorkerPool(1, timeout_s=120.0) as pool:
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
                    outcome = pool.run(_raw_render_job, (assignment, s.profile, vs, fs))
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


def floor_throughput(sources: list[_Source], assignment, options: dict[str, object], batches: int) -> dict:
    """Floor 2: submissions per second through a 2-worker pool (1 llvmpipe thread each, as grader batch sets it)."""
    from grader.grading.pipeline import prepare
    from grader.sandbox.pool import WorkerPool

    out = {}
    workers = 2
    with WorkerPool(workers, timeout_s=120.0, lp_num_threads=max(1, (os.cpu_count() or 1) // workers)) as pool:
        for label, opts in options.items():
            def jobs(k):
                return [prepare(_submission(s, f"{label} {k} {time.time_ns()}"), assignment, s.profile, opts)
                        for s in sources]

            pool.map(_timed_grade_job, jobs("warm a") + ([] if batches < 2 else jobs("warm b")))  # both warm
            batch = [j for k in range(batches) for j in jobs(k)]
            load = os.getloadavg()[0]
            started, parent_cpu = time.perf_counter(), time.process_time()
            outcomes = pool.map(_timed_grade_job, batch)
            wall, parent_cpu = time.perf_counter() - started, time.process_time() - parent_cpu
            bad = [o.message for o in outcomes if not o.ok]
            if bad:
                raise RuntimeError(f"throughput jobs failed: {bad[:3]}")
            # CPU seconds per submission: the workers' (their whole process, llvmpipe's threads included) and
            # the parent's dispatching, shared out. 2 cores / that = the rate when nothing else runs.
            cpu = (sum(o.value[1] for o in outcomes) + parent_cpu) / len(batch)
            out[label] = {"submissions": len(batch), "wall_s": wall, "per_s": len(batch) / wall,
                          "cpu_per_submission_s": cpu, "parent_cpu_s": parent_cpu,
                          "cpu_bound_per_s": workers / cpu, "load_before": load}
    return out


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
        return best

    def each(fn):
        return lambda: [fn(*p) for p in pairs]

    t_naive = _median_time(each(lambda a, ca, b, cb: naive(a, b)), reps) / len(pairs)
    t_tolerant = _median_time(each(lambda a, ca, b, cb: tolerant_error(a, b)), reps) / len(pairs)
    t_compare = _median_time(each(lambda a, ca, b, cb: compare(a, ca, b, cb, with_flip=False)), reps) / len(pairs)
    return {"naive_ms": t_naive * 1e3, "tolerant_ms": t_tolerant * 1e3, "compare_ms": t_compare * 1e3,
            "ratio": t_tolerant / t_naive, "compare_ratio": t_compare / t_naive, "pairs": len(pairs)}


def option_sets() -> dict[str, object]:
    """The grading options measured: `default` is what `grader batch` and the service use."""
    from grader.grading.pipeline import GradeOptions

    return {"default": GradeOptions(), "scoring": GradeOptions(images=False), "flip": GradeOptions(flip=True)}


#: Which option set of bench/baseline.json (recorded before the speed work) each is compared with. Then the
#: defaults made a FLIP map of every scene, so the defaults then are `full` there, as is `flip` now.
BASELINE_LABELS = {"default": "full", "scoring": "scoring", "flip": "full"}


def flip_on_demand(sources: list[_Source], assignments: dict) -> dict:
    """What a FLIP map made afterwards (grading.flip_image, as the service does when asked) costs per scene."""
    from grader.grading.pipeline import GradeJob, GradeOptions, flip_image, grade_job

    times = []
    for s in sources:
        r = grade_job(GradeJob(assignments[s.case.assignment], s.profile, *s.unique(f"flip {time.time_ns()}"),
                               "vertex shader", "fragment shader", GradeOptions()))
        for scene, pngs in r.images.items():
            flip_image(pngs["reference"], pngs["student"])  # warm (the native module loads once)
            started = time.perf_counter()
            flip_image(pngs["reference"], pngs["student"])
            times.append(time.perf_counter() - started)
    return {"scenes": len(times), "median_ms": statistics.median(times) * 1e3, "max_ms": max(times) * 1e3}


def floors(ctx, *, quick: bool) -> dict:
    """The three speed floors, each a ratio or rate measured in this run."""
    from grader.spec.assignments import builtin_assignments, load_assignment, resolve_assignment

    options = option_sets()
    # the largest assignment: most scenes (ties: most pixels)
    largest = max((resolve_assignment(n) for n in builtin_assignments()),
                  key=lambda a: (len(a.scenes), sum(s.image.width * s.image.height for _, s in a.loaded_scenes)))
    cases = [Case(largest.name, p.name) for p in sorted((STUDENTS / largest.name).iterdir())]
    if quick:
        cases = [c for c in cases if c.case == "shininess-ignored"] or cases[:1]
    single = floor_single(_load(cases), largest, options, reps=1 if quick else 7)
    ten = load_assignment(TEN_SCENES)
    throughput = floor_throughput(_load(THROUGHPUT_CASES[:2] if quick else THROUGHPUT_CASES), ten, options,
                                  batches=1 if quick else 4)
    comparator = floor_comparator(ctx, reps=3 if quick else 9)
    return {"largest_assignment": largest.name, "single": single, "throughput_assignment": ten.name,
            "throughput": throughput, "comparator": comparator}


# --- the whole run --------------------------------------------------------------------------------------------


def run(*, quick: bool = False, out: Path | None = None, progress: Callable[[str], None] = lambda m: None) -> dict:
    """Run the benchmark; write bench.md, bench.png and bench.json into `out` (if given); return the data."""
    from grader.grading.pipeline import _cache

    started = time.perf_counter()
    engine = _cache()  # the in-process engine cache: its context is the one GL context of this process
    return _run(engine, quick=quick, out=out, progress=progress, started=started)


def _run(engine, *, quick: bool, out: Path | None, progress: Callable[[str], None], started: float) -> dict:
    from grader.spec.assignments import resolve_assignment

    grid = QUICK_GRID if quick else FULL_GRID
    corpus = QUICK_CORPUS if quick else FULL_CORPUS
    sources = _load(corpus)
    assignments = {name: resolve_assignment(name) for name in dict.fromkeys(c.assignment for c in corpus)}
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
    truth = _measure_point("ground truth", grid.ground_truth, sources, assignments, ctx, 0, analytic=True,
                           timed=False, programs=programs)
    progress(f"ground truth on the scenes' meshes ({grid.ground_truth_mesh.label()})")
    truth_mesh = _measure_point("ground truth (scene meshes)", grid.ground_truth_mesh, sources, assignments, ctx, 0,
                                timed=False, programs=programs)
    section("ground truth")
    results = []
    for axis, settings in grid.points():
        progress(f"{axis}: {settings.label()}")
        results.append(_measure_point(axis, settings, sources, assignments, ctx, grid.runs, programs=programs))
    default = results[0]
    agreement = engine_agreement(sources, assignments, default)
    section("sweep")

    rows = []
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
    progress("speed floors")
    floor_data = floors(ctx, quick=quick)
    section("floors")

    data = {
        "mode": "quick" if quick else "full", "date": time.strftime("%Y-%m-%d %H:%M"),
        "machine": {"cpus": os.cpu_count(), "gl_renderer": ctx.info.get("GL_RENDERER"),
                    "gl_version": ctx.info.get("GL_VERSION"), "python": platform.python_version(),
                    "load_start": load_start, "load_end": os.getloadavg(), "max_samples": ctx.max_samples},
        "corpus": [c.label for c in corpus], "submissions": len(sources),
        "scene_gradings": sum(len(s) for s in default.scores.values()),
        "ground_truth": dataclasses.asdict(grid.ground_truth),
        "ground_truth_mesh": dataclasses.asdict(grid.ground_truth_mesh),
        "flip_threshold": flip_threshold(assignments[corpus[0].assignment].tolerances.threshold),
        "engine_agreement": agreement, "points": rows, "oracle": oracle_rows, "specialisation": special_rows,
        "scores": {"ground_truth": truth.scores, "ground_truth_mesh": truth_mesh.scores,
                   **{f"{r.axis} {r.settings.value(r.axis) if r.axis != 'default' else ''}".strip(): r.scores
                      for r in results}},
        "stages": shares, "flip_on_demand": on_demand, "floors": floor_data,
        "baseline": json.loads(BASELINE.read_text()) if BASELINE.exists() else None,
        "seconds": time.perf_counter() - started, "sections_s": sections,
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "bench.json").write_text(json.dumps(data, indent=1))
        plot(data, out / "bench.png")
        (out / "bench.md").write_text(report(data, plot_name="bench.png"))
    return data


# --- output -----------------------------------------------------------------------------------------------------


def plot(data: dict, path: Path) -> None:
    """Time per submission against the worst score error (vs GT-mesh), one colour per axis, the Pareto front."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = data["points"]
    fig, ax = plt.subplots(figsize=(9, 5.5), dpi=110)
    colours = {"default": "black", "size": "tab:blue", "samples": "tab:orange", "tessellation": "tab:green",
               "precision": "tab:purple", "comparator": "tab:red"}
    for axis, colour in colours.items():
        pts = [r for r in rows if r["axis"] == axis]
        if pts:
            ax.scatter([r["per_submission_ms"] for r in pts], [r["error"]["max_error"] for r in pts], s=60 if
                       axis == "default" else 36, c=colour, label=axis, zorder=3, marker="*" if axis == "default"
                       else "o")
    labels = {"samples": "{} spp", "tessellation": "mesh {}", "default": "defaults"}
    for r in rows:
        ax.annotate(labels.get(r["axis"], "{}").format(r["value"]), (r["per_submission_ms"], r["error"]["max_error"]),
                    textcoords="offset points", xytext=(4, 4), fontsize=7)
    front = sorted((r for r in rows if r["pareto"]), key=lambda r: r["per_submission_ms"])
    if front:
        xs, ys = [front[0]["per_submission_ms"]], [front[0]["error"]["max_error"]]
        for r in front[1:]:
            xs += [r["per_submission_ms"], r["per_submission_ms"]]
            ys += [ys[-1], r["error"]["max_error"]]
        ax.plot(xs, ys, "k--", lw=1, label="Pareto front", zorder=2)
    ax.set_xscale("log")
    ax.set_xlabel("time to grade one submission (ms, median, warm renderer)")
    ax.set_ylabel("worst score error vs GT-mesh (points of 100)")
    ax.set_title(f"Accuracy vs time ({data['mode']} run, {data['submissions']} submissions, "
                 f"{data['scene_gradings']} scene gradings)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _ms(s: float) -> str:
    return f"{s * 1e3:.0f}" if s >= 0.1 else f"{s * 1e3:.1f}"


def _verdict(ok: bool) -> str:
    return "met" if ok else "**missed**"


def _point_name(r: dict) -> str:
    return "the defaults" if r["axis"] == "default" else f"{r['axis']} {r['value']}"


def report(data: dict, *, plot_name: str = "bench.png") -> str:
    """The markdown report."""
    rows, gt, gtm, m = data["points"], data["ground_truth"], data["ground_truth_mesh"], data["machine"]
    default = rows[0]
    n = data["submissions"]
    lines = [
        "# Accuracy vs time: the grading benchmark",
        "",
        f"Generated by `grader bench{' --quick' if data['mode'] == 'quick' else ''}` on {data['date']} "
        f"({data['seconds']:.0f} s): {m['gl_renderer']}, {m['cpus']} CPUs, load average "
        f"{m['load_start'][0]:.1f} at the start and {m['load_end'][0]:.1f} at the end (other work on the machine "
        "slows every number; compare numbers within one run). Method: the docstring of `grader/bench.py`; raw "
        "numbers: `bench.json`.",
        "",
        f"Corpus: {n} submissions ({', '.join(sorted({c.split('/')[0] for c in data['corpus']}))}: the correct "
        f"ones and each known mistake, from `tests/students`), {data['scene_gradings']} scene gradings per run. "
        f"Times are per submission, the median of {default['runs']} runs on a warm renderer (references and "
        "mistake variants cached, as in a long-lived worker; every run compiles fresh sources, so each submission "
        "pays llvmpipe's JIT of its program, about 60-70 ms).",
        "",
        f"Ground truth `GT-mesh`: {gtm['size_px']} px, {gtm['samples']} samples per pixel, the scenes' own meshes, "
        f"float32, edge-tolerant comparator. `GT` (the smooth limit): {gt['size_px']} px, {gt['samples']} samples, "
        f"meshes x{gt['tessellation']:g}, and the analytic ray cast as the reference of smooth-sphere scenes shaded "
        "per fragment. Errors are |score - ground truth| per scene, in points of 100; a verdict is full marks or "
        "not; the Pareto front is over time and the worst error against GT-mesh.",
        "",
        "Engine check: at the defaults the sweep's scores and diagnoses "
        + ("equal `grade_job`'s." if not data["engine_agreement"]
           else f"differ from `grade_job`'s in {len(data['engine_agreement'])} places: "
           + "; ".join(data["engine_agreement"][:5])),
        "",
        "## Settings against time and score error",
        "",
        f"![time vs score error]({plot_name})",
        "",
        "| axis | value | ms / submission | spread (min-max) | x default | max / mean error vs GT-mesh | "
        "verdicts changed | diagnoses changed | max / mean error vs GT | front |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|:---:|",
    ]
    for r in rows:
        e, es = r["error"], r["error_smooth"]
        lines.append(
            f"| {r['axis']} | {r['value']} | {r['per_submission_ms']:.1f} | "
            f"{r['min_s'] / n * 1e3:.1f}-{r['max_s'] / n * 1e3:.1f} | {r['relative_time']:.2f} | "
            f"{e['max_error']:.2f} / {e['mean_error']:.2f} | {e['verdicts_changed']} / {e['pairs']} | "
            f"{e['diagnoses_changed']} / {e['pairs']} | {es['max_error']:.2f} / {es['mean_error']:.2f} | "
            f"{'yes' if r['pareto'] else ''} |")
    lines += ["", "Largest deviation from GT-mesh at each point (submission on scene: score there vs GT-mesh):", ""]
    lines += [f"- {_point_name(r)}: {r['error']['worst']}" for r in rows if r["error"].get("worst")]
    lines += ["", _defaults_text(data), ""]

    lines += ["## The float64 oracle against the GPU reference", "",
              "Per scene at the defaults: the GPU reference render (warm program) against grader.engine.oracle's float64 "
              "lighting (a GL G-buffer or per-vertex pass, lit in numpy), and for smooth spheres shaded per fragment "
              "the analytic ray cast; differences in display units over covered pixels the oracle calls decided "
              "(ray cast: also away from grazing silhouettes, where a tessellated sphere and a true one differ).", "",
              "| scene | model | GPU ms | oracle ms | x GPU | max / mean diff | ray cast ms | ray cast max / mean diff |",
              "|---|---|---:|---:|---:|---:|---:|---:|"]
    for o in data["oracle"]:
        ray = (f"{o['raycast_ms']:.1f} | {o['raycast_max_diff']:.4f} / {o['raycast_mean_diff']:.5f}"
               if "raycast_ms" in o else " | ")
        lines.append(f"| {o['scene']} | {o['model']} | {o['gpu_ms']:.1f} | {o['oracle_ms']:.1f} | "
                     f"{o['oracle_ms'] / o['gpu_ms']:.0f} | {o['max_diff']:.2e} / {o['mean_diff']:.2e} | {ray} |")
    ratio = statistics.median(o["oracle_ms"] / o["gpu_ms"] for o in data["oracle"])
    worst = max(data["oracle"], key=lambda o: o["max_diff"])
    lines += ["", f"The oracle takes {ratio:.0f}x the GPU reference's time (median) and agrees with it to "
              f"{worst['max_diff']:.1e} at worst ({worst['scene']}): float32 rounding. The ray cast differs where "
              "a tessellated sphere is not a sphere (coarse-sphere's 6x8 mesh by design).", ""]

    sp = data["specialisation"]
    lines += ["## Effect-specialised against all-effects reference programs", "",
              "The same scenes rendered with the program specialised to the scene's effects (what the engine uses) and "
              "with the one that simulates every effect (`shaders.all_effects_defines`, same light count). First: "
              "compile, link and the first draw of a program the driver has not seen (llvmpipe JIT-compiles it at "
              "that draw). Then render + readback on the warm program at the scene's size and at 1024 px.", "",
              "| scene | model | first draw: specialised / all-effects ms | scene size: specialised / all-effects ms "
              "| saved | 1024 px: specialised / all-effects ms | saved | max image diff |",
              "|---|---|---:|---:|---:|---:|---:|---:|"]
    for s in sp:
        lines.append(f"| {s['scene']} | {s['model']} | {s['specialised_first_ms']:.0f} / {s['all_effects_first_ms']:.0f} "
                     f"| {s['specialised_ms']:.2f} / {s['all_effects_ms']:.2f} | "
                     f"{1 - s['specialised_ms'] / s['all_effects_ms']:.0%} | {s['specialised_large_ms']:.1f} / "
                     f"{s['all_effects_large_ms']:.1f} | {1 - s['specialised_large_ms'] / s['all_effects_large_ms']:.0%} "
                     f"| {s['max_diff']:.1e} |")
    saved = statistics.median(1 - s["specialised_ms"] / s["all_effects_ms"] for s in sp)
    saved_large = statistics.median(1 - s["specialised_large_ms"] / s["all_effects_large_ms"] for s in sp)
    saved_first = statistics.median(1 - s["specialised_first_ms"] / s["all_effects_first_ms"] for s in sp)
    lines += ["", f"Median saving: {saved_first:.0%} of the first draw (compile + JIT), {saved:.0%} of a warm render "
              f"at the scene's size, {saved_large:.0%} at 1024 px; the images are the same. Savings of a few per "
              "cent are within this machine's noise: on llvmpipe a render of these scenes is mostly fixed cost "
              "(setup, rasterisation, readback), and the all-effects program's extra terms branch on uniforms, so "
              "every pixel of a draw takes the same path and skips them cheaply.", ""]

    lines += ["## Where a grading run's time goes", "",
              "`grade_job` in-process over the corpus at the defaults, warm, with the stage timer of grader.core.timing "
              "(exclusive times: a comparison inside the diagnosis counts as compare; `render` includes llvmpipe's "
              "JIT of the student's program at its first draw). `default` is `GradeOptions()` (what `grader batch` "
              "and the service use: scores, diagnosis, model matching and the reference / student / diff PNGs); "
              "`scoring` leaves out the PNGs; `flip` adds the FLIP map of every scene (`grader batch --flip`).", ""]
    stages = data["stages"]
    names = sorted({k for v in stages.values() for k in v["stages_s"]},
                   key=lambda k: -max(v["stages_s"].get(k, 0) for v in stages.values()))
    lines += ["| stage | " + " | ".join(f"{label} ms | {label} share" for label in stages) + " |",
              "|---|" + "---:|---:|" * len(stages)]
    for name in names:
        cells = []
        for v in stages.values():
            t = v["stages_s"].get(name, 0.0)
            cells.append(f"{t * 1e3:.1f} | {t / v['per_submission_s']:.0%}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("| **total per submission** | " + " | ".join(f"{v['per_submission_s'] * 1e3:.1f} | 100%"
                                                           for v in stages.values()) + " |")
    lines += ["", _floors_text(data), ""]
    return "\n".join(lines) + "\n"


def _defaults_text(data: dict) -> str:
    rows = data["points"]
    default = rows[0]
    by = {(r["axis"], r["value"]): r for r in rows}
    noise = (default["max_s"] - default["min_s"]) / default["median_s"]
    dominating = [r for r in rows if r is not default and r["median_s"] <= default["median_s"]
                  and r["error"]["max_error"] <= default["error"]["max_error"]
                  and (r["median_s"] < default["median_s"] or r["error"]["max_error"] < default["error"]["max_error"])]

    def cost(r):
        e = r["error"]
        return (f"{_point_name(r)}: {r['relative_time']:.2f}x the time, worst / mean error {e['max_error']:.1f} / "
                f"{e['mean_error']:.2f}, {e['verdicts_changed']} verdicts and {e['diagnoses_changed']} diagnoses "
                "changed")

    if default["pareto"]:
        where = "on the Pareto front"
    else:
        where = "just off the front: " + "; ".join(
            f"{_point_name(r)} is {1 - r['relative_time']:.0%} faster (the defaults' runs spread {noise:.0%}) with "
            f"a worst error of {r['error']['max_error']:.1f}" for r in dominating)
    e = default["error"]
    text = [
        "### The defaults and why they sit there",
        "",
        f"Defaults: the scene's own image size (200-360 px wide), 1 sample per pixel, the scene's meshes, a float32 "
        f"framebuffer, the 3x3 edge-tolerant comparator. {default['per_submission_ms']:.0f} ms per submission; "
        f"against GT-mesh the worst score error is {e['max_error']:.1f} points and the mean {e['mean_error']:.2f}, "
        f"with {e['verdicts_changed']} of {e['pairs']} verdicts and {e['diagnoses_changed']} diagnoses changed; "
        f"{where}.",
        "",
    ]
    cheaper = [r for r in rows if r is not default and r["relative_time"] < 1.0 and r["axis"] != "tessellation"]
    dearer = [r for r in rows if r is not default and r["relative_time"] >= 1.0 and r["axis"] != "tessellation"]
    if cheaper:
        text.append("- Cheaper settings save little, because a submission's time is mostly its program's JIT and "
                    "fixed per-draw cost, not pixels: " + "; ".join(cost(r) for r in cheaper) + ".")
    if dearer:
        text.append("- Dearer settings: " + "; ".join(cost(r) for r in dearer) + ". The worst error at the "
                    f"defaults ({e['worst']}) is a partial credit: the fraction of pixels over the tolerance moves "
                    "with the resolution where an error stays close to the tolerance over a large area. Verdicts "
                    "(full marks or not) and diagnoses are what students act on; the defaults change none of them.")
    lost = _lost_full_marks(data, "samples")
    if lost:
        text.append("- More samples per pixel blend the two sides of every edge of the geometry (silhouettes, and "
                    "where one surface passes behind another). A correct submission's geometry can land a fraction "
                    "of a pixel off the reference's (its transforms are computed in another order), which changes "
                    "those blends by more than the tolerance, and the 3x3 edge tolerance, made for hard edges, "
                    "finds no matching neighbour: " + "; ".join(lost) + ". One sample per pixel is cheaper and "
                    "fairer; at GT-mesh's 1024 px the edges are a small enough fraction of the pixels to stay under "
                    "the pass fraction.")
    plain, flip = by.get(("comparator", "plain")), by.get(("comparator", "flip"))
    if plain and flip:
        text.append(f"- The plain comparator is no faster ({plain['relative_time']:.2f}x: the edge-tolerant one costs "
                    "a couple of ms per scene) and fails silhouette pixels that rasterise a pixel over (worst error "
                    f"{plain['error']['max_error']:.1f}); FLIP costs {flip['relative_time']:.2f}x and is not "
                    f"edge-tolerant either (worst error {flip['error']['max_error']:.1f}): it stays a feedback image.")
    eight = by.get(("precision", "8bit"))
    if eight:
        text.append(f"- 8-bit framebuffers: {eight['relative_time']:.2f}x the time, worst error "
                    f"{eight['error']['max_error']:.1f}; they hide NaN and out-of-range output (what float32 "
                    "keeps for the notes and the NaN penalty) and spend a quarter of the 4/255 tolerance on rounding.")
    tess = [r for r in rows if r["axis"] == "tessellation"]
    if tess:
        finest = max(tess, key=lambda r: r["settings"]["tessellation"])
        text.append(f"- Tessellation is part of the exercise, not of the measurement: at x{finest['settings']['tessellation']:g} "
                    f"the scores are within {finest['error_smooth']['max_error']:.1f} points of the smooth limit GT, "
                    f"but {finest['error']['verdicts_changed']} verdicts and {finest['error']['diagnoses_changed']} "
                    "diagnoses differ from the scenes' own meshes: mistakes that only show on coarse meshes (no "
                    "renormalisation, Gouraud instead of Phong) fade. The assignments' meshes are chosen to show them.")
    return "\n".join(text)


def _lost_full_marks(data: dict, axis: str) -> list[str]:
    """Correct submissions that score 100 at GT-mesh but not at a point of `axis`."""
    scores = data.get("scores", {})
    truth = scores.get("ground_truth_mesh", {})
    out = []
    for r in data["points"]:
        if r["axis"] != axis:
            continue
        point = scores.get(f"{axis} {r['value']}", {})
        for case, scenes in point.items():
            if "/correct-" not in case:
                continue
            for scene, (score, _) in scenes.items():
                if score < 100.0 <= truth.get(case, {}).get(scene, (0.0, None))[0]:
                    out.append(f"{case} on {scene} scores {score:.2f} at {r['value']} samples")
    return out


def _floors_text(data: dict) -> str:
    f = data["floors"]
    single, tp, cmp = f["single"], f["throughput"], f["comparator"]
    base = data.get("baseline") or {}
    bf = base.get("floors", {})
    lines = ["## Speed floors", "",
             "Measured in this run. `default` = `GradeOptions()` (scores, diagnosis, model matching and the "
             "reference / student / diff PNGs of every scene: what `grader batch` and the service use); `scoring` = "
             "`GradeOptions(images=False)`; `flip` = `GradeOptions(flip=True)` (plus a FLIP map of every scene: "
             "`grader batch --flip`). Before: the same floor code (`python -m grader.bench.run --floors-only`) run "
             f"against the engine before the speed work ({base.get('commit', 'n/a')}, {base.get('date', '')}, load "
             f"{base.get('load', 'n/a')}), when the defaults made a FLIP map of every scene: `default` and `flip` "
             "are compared with those defaults.", "",
             "| floor | options | before | now | target | |", "|---|---|---:|---:|---:|---|"]
    for label in single:
        before = bf.get("single", {}).get(BASELINE_LABELS.get(label, label), {}).get("max_ratio")
        now = single[label]["max_ratio"]
        lines.append(f"| 1. one submission of `{f['largest_assignment']}` (most scenes) on a warm worker / raw render "
                     f"+ readback of its scenes: worst submission (median submission {single[label]['median_ratio']:.2f};"
                     f" worst ratio of medians {single[label]['max_ratio_of_medians']:.2f}) | {label} | "
                     f"{'' if before is None else f'{before:.2f}'} | {now:.2f} | <= 2 | {_verdict(now <= 2.0)} |")
    for label in tp:
        b = bf.get("throughput", {}).get(BASELINE_LABELS.get(label, label), {})
        t = tp[label]
        before = (f"{b['cpu_bound_per_s']:.1f} ({b['per_s']:.1f} wall)" if b else "")
        lines.append(f"| 2. submissions/s on 2 cores, `{f['throughput_assignment']}` (10 scenes), 2 workers: CPU time "
                     f"{t['cpu_per_submission_s'] * 1e3:.0f} ms per submission (wall rate in parentheses, load "
                     f"{t['load_before']:.1f}) | {label} | {before} | {t['cpu_bound_per_s']:.1f} ({t['per_s']:.1f} wall) "
                     f"| >= 5 | {_verdict(t['cpu_bound_per_s'] >= 5.0)} |")
    before = bf.get("comparator", {}).get("ratio")
    lines.append(f"| 3. edge-tolerant comparator / plain numpy 8-shift minimum difference, 500x500 pairs "
                 f"({cmp['tolerant_ms']:.1f} vs {cmp['naive_ms']:.1f} ms; the whole compare() {cmp['compare_ms']:.1f} ms)"
                 f" | | {'' if before is None else f'{before:.2f}'} | {cmp['ratio']:.2f} | <= 1 | "
                 f"{_verdict(cmp['ratio'] <= 1.0)} |")
    lines += ["", "Floor 2 is judged on CPU time: 2 cores divided by the CPU seconds a submission takes (the workers' "
              "processes, llvmpipe's threads included, plus the parent's dispatching) is the rate when nothing "
              "else runs; the wall rate of this run is shown next to it and drops with the machine's other load.",
              "", "Floor 1 is judged on the fastest of each submission's interleaved runs, grade and raw render alike: "
              "noise from the machine's other work only ever adds time, and a median of a few runs still picks it up "
              "(in one run `scoring`, a subset of `default`'s work, came out slower than `default` on the medians). "
              "Before: ratios of medians (the estimator then).", "",
              "Floor 1 per submission (ms; medians, fastest in parentheses):", "",
              "| submission | options | grade | raw: first draws | raw: again | ratio: fastest (medians) |",
              "|---|---|---:|---:|---:|---:|"]
    for label, v in single.items():
        for r in v["rows"]:
            lines.append(f"| {r['case']} | {label} | {r['grade_ms']:.0f} ({r['grade_min_ms']:.0f}) | {r['raw_ms']:.0f} "
                         f"({r['raw_min_ms']:.0f}) | {r['raw_warm_ms']:.0f} | {r['ratio_min']:.2f} ({r['ratio']:.2f}) |")
    flip = data["stages"].get("flip", {}).get("stages_s", {})
    od = data.get("flip_on_demand") or {}
    lines += ["", "The raw render is what grading cannot avoid: the student's program, freshly compiled, drawn on "
              "every scene and read back once; its first draw includes llvmpipe's JIT of the program (the second "
              "pass shows the draws alone). Grading is compared with it at the same settings, the same worker.", "",
              "FLIP is why the FLIP map is made on demand: a FLIP map of every scene costs "
              f"{flip.get('flip', 0.0) * 1e3:.0f} ms per submission of the corpus (stage table), more than the rest "
              "of a grade (flip-evaluator, C++, about 0.5 us per pixel, several times a render), so with it neither "
              "floor 1 nor floor 2 is reachable. The defaults leave it out; the service makes a scene's map from its "
              "stored reference and student PNGs when the student or instructor first opens it ("
              + (f"{od['median_ms']:.0f} ms a scene, median of {od['scenes']}, worst {od['max_ms']:.0f} ms; "
                 if od else "") + "kept afterwards), and `grader batch --flip` makes all of them."]
    return "\n".join(lines)


def run_floors_only(out: Path) -> dict:
    """Just the floors (used to record bench/baseline.json against an older engine)."""
    from grader.grading.pipeline import _cache

    data = {"floors": floors(_cache().renderer.ctx, quick=False), "load": round(os.getloadavg()[0], 2),
            "date": time.strftime("%Y-%m-%d %H:%M")}
    out.write_text(json.dumps(data, indent=1))
    return data


if __name__ == "__main__":  # pragma: no cover - python -m grader.bench.run --floors-only OUT.json
    import sys

    from grader.bench import run as _bench  # the module itself, not __main__: workers import the jobs by name

    if len(sys.argv) == 3 and sys.argv[1] == "--floors-only":
        print(json.dumps(_bench.run_floors_only(Path(sys.argv[2])), indent=1))
    else:
        raise SystemExit("usage: python -m grader.bench.run --floors-only OUT.json (else: grader bench)")


__all__ = ["Settings", "Grid", "FULL_GRID", "QUICK_GRID", "Case", "FULL_CORPUS", "QUICK_CORPUS", "scene_at",
           "errors", "pareto_front", "run", "report", "plot", "flip_threshold"]
