"""Grade one submission: compile the student's program, render it on the assignment's scenes next to the
reference, compare, score and diagnose.

The GL part (`grade_job`) runs inside a sandboxed worker (grader.sandbox.pool) when a pool is given; it keeps a
warm Renderer and caches reference and mistake renders per worker. Everything crossing the process boundary
is plain data (pydantic models, strings, numbers, PNG bytes).
"""

from __future__ import annotations

import hashlib
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grader import __version__
from grader.core.errors import InputError, ShaderError
from grader.core.timing import stage
from grader.engine.compiler import Diagnostic, check_source, compile_program
from grader.engine.render import Frame, Renderer
from grader.engine.shaders import reference_version
from grader.grading.mistakes import MISTAKES_BY_ID, Mistake, scene_digest
from grader.grading.result import GradeRecord, Status
from grader.imaging.compare import (
    REFERENCE,
    STUDENT,
    STUDENT_PENALISED,
    Comparison,
    compare_prepared,
    difference_box,
    error_maps,
    fit,
    flip_screen_map,
    score_scene,
    tolerant_map,
    tolerant_mean_bounds,
)
from grader.imaging.images import error_heatmap_png, flip_heatmap_png, load_png, png_bytes, to_uint8
from grader.interface.profiles import Profile
from grader.spec.assignments import Assignment
from grader.spec.scene import Effect, LightingModel, Scene, Shading, SpecularModel, all_models

STATUSES = ("graded", "compile_error", "timeout", "crashed", "invalid")
IMAGE_KINDS = ("reference", "student", "diff", "flip")
UNDETERMINED = "undetermined"
"""matched_shading / matched_specular when the scenes cannot tell that part of the lighting model."""
INTERFACE = "interface"
"""The `compile.errors` stage of a program that compiles but does not match its profile (names, types, layout)."""
FLIP_MEAN_KEY = "FLIP mean"
"""The PNG text chunk of a flip image that holds the map's mean (FLIP's own score of the scene)."""


@dataclass(frozen=True)
class Submission:
    vertex_source: str | bytes
    fragment_source: str | bytes
    vertex_name: str = "vertex shader"
    fragment_name: str = "fragment shader"

    def digest(self) -> str:
        h = hashlib.sha256()
        for part in (self.vertex_source, self.fragment_source):
            h.update(part.encode() if isinstance(part, str) else part)
            h.update(b"\0")
        return h.hexdigest()


@dataclass(frozen=True)
class GradeOptions:
    images: bool = True  # encode PNGs (reference, student, diff; flip too with `flip`) per scene
    diagnose: bool = True  # render the known-mistake variants and name the best explanation
    match_model: bool = True  # which reference lighting model the student's image matches best
    # compute the FLIP map (metrics flip_mean*, the flip PNG) of every scene. Off by default: it costs more than
    # the rest of a grade together (docs/bench.md); the service and `grader batch --flip` make it from the
    # reference and student PNGs when asked (flip_image).
    flip: bool = False


@dataclass
class GradeResult:
    """The result object; `to_dict()` is what `grader grade --json` prints and the API returns."""

    status: Status
    assignment: str
    profile: str
    score: float = 0.0
    message: str = ""
    compile_ok: bool = False
    errors: list[dict] = field(default_factory=list)
    warnings: list[dict] = field(default_factory=list)
    binds_with: list[str] = field(default_factory=list)  # built-in profiles an interface mismatch binds with
    scenes: list[dict] = field(default_factory=list)
    matched_model: str | None = None  # "SHADING/SPECULAR", either part may be UNDETERMINED
    matched_shading: str | None = None  # a Shading value or UNDETERMINED; None: not matched
    matched_specular: str | None = None  # a SpecularModel value or UNDETERMINED
    duration_s: float = 0.0
    images: dict[str, dict[str, bytes]] = field(default_factory=dict, repr=False)  # scene -> kind -> PNG
    # The same three over the visible scenes alone (what a student may see; grader.grading.visibility): the weighted
    # mean of their scores, the model their images match best, the time until the last of them was graded
    # (they are graded first). None: as the whole result (nothing was rendered, or no scene is hidden).
    visible_score: float | None = None
    visible_model: tuple[str, str] | None = None  # (shading, specular) as matched_shading / matched_specular
    visible_duration_s: float | None = None

    def _visible_model(self) -> dict:
        if self.visible_score is None:
            shading, specular = self.matched_shading, self.matched_specular
            return {"matched_model": self.matched_model, "matched_shading": shading, "matched_specular": specular}
        shading, specular = self.visible_model or (None, None)
        return {"matched_model": f"{shading}/{specular}" if self.visible_model else None,
                "matched_shading": shading, "matched_specular": specular}

    def to_model(self, image_paths: dict[str, dict[str, str]] | None = None) -> GradeRecord:
        """The typed record (grader.grading.result); `image_paths` (scene -> kind -> path) fill the scenes'
        `images`."""
        scenes = [{**s, "images": (image_paths or {}).get(s["name"], {})} for s in self.scenes]
        return GradeRecord.model_validate({
            "status": self.status, "assignment": self.assignment, "profile": self.profile,
            "score": self.score, "message": self.message,
            "compile": {"ok": self.compile_ok, "errors": self.errors, "warnings": self.warnings,
                        "binds_with": self.binds_with},
            "scenes": scenes, "matched_model": self.matched_model, "matched_shading": self.matched_shading,
            "matched_specular": self.matched_specular,
            "grader_version": __version__, "duration_s": round(self.duration_s, 3),
            "visible": {
                "score": self.score if self.visible_score is None else self.visible_score,
                **self._visible_model(),
                "duration_s": round(self.duration_s if self.visible_duration_s is None else self.visible_duration_s,
                                    3),
            },
        })

    def to_dict(self, image_paths: dict[str, dict[str, str]] | None = None) -> dict:
        """The result object as JSON data (docs/results.md)."""
        return self.to_model(image_paths).model_dump(mode="json")

    def write_images(self, out: Path, scenes: set[str] | None = None) -> dict[str, dict[str, str]]:
        """Write each scene's PNGs (of `scenes` only, when given) as OUT/SCENE/KIND.png; their paths relative to
        `out`."""
        paths: dict[str, dict[str, str]] = {}
        for scene, images in self.images.items():
            if scenes is not None and scene not in scenes:
                continue
            (out / scene).mkdir(parents=True, exist_ok=True)
            for kind, data in images.items():
                (out / scene / f"{kind}.png").write_bytes(data)
                paths.setdefault(scene, {})[kind] = f"{scene}/{kind}.png"
        return paths


@dataclass(frozen=True)
class GradeJob:
    assignment: Assignment
    profile: Profile
    vertex_source: str
    fragment_source: str
    vertex_name: str
    fragment_name: str
    options: GradeOptions


# --- parent side -----------------------------------------------------------------------------------------

def prepare(submission: Submission, assignment: Assignment, profile: Profile,
            options: GradeOptions = GradeOptions()) -> GradeJob | GradeResult:
    """Check the sources' limits at the edge; a violation is an `invalid` result, not an exception."""
    try:
        vs = check_source(submission.vertex_source, stage="vertex", filename=submission.vertex_name)
        fs = check_source(submission.fragment_source, stage="fragment", filename=submission.fragment_name)
    except InputError as err:
        return GradeResult("invalid", assignment.name, profile.name, message=str(err),
                           errors=[{"stage": "source", "file": err.file, "line": err.line, "column": None,
                                    "message": err.detail, "source_line": None}])
    return GradeJob(assignment, profile, vs, fs, submission.vertex_name, submission.fragment_name, options)


def grade(submission: Submission, assignment: Assignment, profile: Profile, *, pool=None,
          options: GradeOptions = GradeOptions(), timeout_s: float | None = None) -> GradeResult:
    """Grade a submission; in a sandboxed worker of `pool` (grader.sandbox.pool.WorkerPool) when given."""
    job = prepare(submission, assignment, profile, options)
    if isinstance(job, GradeResult):
        return job
    if pool is None:
        return grade_job(job)
    outcome = pool.run(grade_job, job, timeout_s=timeout_s)
    if outcome.status == "ok":
        return outcome.value
    if outcome.status in ("timeout", "crashed") and isinstance(outcome.checkpoint, GradeResult):
        return _hidden_unfinished(outcome.checkpoint, assignment, outcome.status, outcome.message,
                                  outcome.duration_s)
    status = outcome.status if outcome.status in ("timeout", "crashed") else "crashed"
    return GradeResult(status, assignment.name, profile.name, message=outcome.message, compile_ok=True,
                       duration_s=outcome.duration_s)


def _hidden_unfinished(partial: GradeResult, assignment: Assignment, status: str, message: str,
                       duration_s: float) -> GradeResult:
    """The grade of a submission whose visible scenes were graded (`partial`, the job's checkpoint) but which
    then timed out or crashed on a hidden scene: it stays `graded` -- a student must not learn from the status
    what a hidden scene made their program do -- and each hidden scene not graded scores 0, its note (the
    instructor's) saying why. `matched_model` is then the visible scenes'."""
    done = {s["name"]: s for s in partial.scenes}
    total_weight = sum(entry.weight for entry, _ in assignment.loaded_scenes)
    scenes = []
    for entry, scene in assignment.loaded_scenes:
        scenes.append(done.get(scene.name) or {
            "name": scene.name, "score": 0.0, "weight": entry.weight, "visibility": entry.visibility,
            "metrics": None, "diagnosis": None, "images": {},
            "notes": [f"Not graded ({status}): {message}. The submission's status stays `graded`, so that "
                      f"students cannot tell what a hidden scene does to their program."]})
    result = GradeResult("graded", partial.assignment, partial.profile, compile_ok=True, errors=partial.errors,
                         warnings=partial.warnings, scenes=scenes, matched_model=partial.matched_model,
                         matched_shading=partial.matched_shading, matched_specular=partial.matched_specular,
                         duration_s=duration_s, images=partial.images, visible_score=partial.score,
                         visible_model=(partial.matched_shading, partial.matched_specular)
                         if partial.matched_model else None, visible_duration_s=partial.duration_s)
    result.score = round(sum(s["score"] * s["weight"] for s in scenes) / total_weight, 2)
    return result


def _checkpoint(value) -> None:
    """Give the sandbox parent a partial result (nothing outside a worker)."""
    try:
        from grader.sandbox.pool import worker_state
        state = worker_state()
    except (ImportError, RuntimeError):
        return
    state.checkpoint(value)


# --- worker side -----------------------------------------------------------------------------------------

class _WorkerCache:
    """Per-process warm state: the renderer and reference / mistake renders keyed by what determines them
    (scene contents, lighting model, extra defines, the renderer's settings, the reference version)."""

    def __init__(self, renderer: Renderer) -> None:
        self.renderer = renderer
        self.frames: dict[tuple, Frame] = {}
        self.variants: dict[tuple, Frame] = {}  # grader.grading.diagnosis's cache, keyed by mistakes.variant_key
        self.reference_pngs: weakref.WeakKeyDictionary[Frame, bytes] = weakref.WeakKeyDictionary()
        self.distinct: dict[tuple, bool] = {}  # _tells_apart's answers

    def reference_key(self, scene: Scene, model: LightingModel, extra: tuple = ()) -> tuple:
        return (scene_digest(scene), str(model), extra, self.renderer.settings, reference_version())

    def reference(self, scene: Scene, model: LightingModel, extra: tuple = ()) -> Frame:
        key = self.reference_key(scene, model, extra)
        frame = self.frames.get(key)
        if frame is None:
            if len(self.frames) > 512:
                self.frames.clear()
            frame = self.renderer.render_reference(scene, model, extra_defines=extra) if extra else \
                self.renderer.render_reference(scene, model)
            self.frames[key] = frame
        return frame


_local_cache: _WorkerCache | None = None


def _cache() -> _WorkerCache:
    """The worker's cache (inside a sandbox worker) or a process-local one."""
    global _local_cache
    try:
        from grader.engine.worker import gl_worker_state as worker_state
        state = worker_state()
    except (ImportError, RuntimeError):
        state = None
    if state is not None:  # a sandbox.WorkerState: its renderer lives on the worker's context
        if "grading" not in state.cache:
            state.cache["grading"] = _WorkerCache(state.renderer)
        return state.cache["grading"]
    if _local_cache is None:
        _local_cache = _WorkerCache(Renderer())
    return _local_cache


def render_student(renderer: Renderer, program, binder, scene: Scene, profile: Profile) -> Frame:
    """The student's program drawn on `scene`, with the renderer's settings (multisampling, colour format)."""
    size = (scene.image.width, scene.image.height)
    with stage("render"):
        binder.bind_scene(scene, size)
    with renderer.target(size, samples=renderer.samples, dtype=renderer.colour_dtype) as read:
        renderer.draw_objects(scene, program, lambda p, obj, geometry: binder.bind_object(obj, geometry),
                              attributes=profile.attribute_names)
        (colour,), coverage = read()
    return Frame(colour, coverage)


def _notes(metrics) -> list[str]:
    notes = []
    if metrics.nan_pixels:
        notes.append(f"{metrics.nan_pixels} pixels are NaN (shown magenta): look for normalize() of a zero "
                     f"vector, pow() of a negative base, or division by zero.")
    if metrics.inf_pixels:
        notes.append(f"{metrics.inf_pixels} pixels are infinite: look for a division by zero.")
    if metrics.out_of_range_pixels:
        penalty = "penalised: this assignment asks you to clamp" if metrics.out_of_range_penalised else \
            "not penalised: the framebuffer clamps them"
        notes.append(f"{metrics.out_of_range_pixels} pixels are outside [0, 1] ({penalty}).")
    if metrics.tolerant_coverage_mismatch_pixels:
        notes.append(f"{metrics.tolerant_coverage_mismatch_pixels} pixels are covered in one image but not the "
                     f"other: check the vertex transformation (gl_Position).")
    return notes


def _scene_images(ref: Frame, stu: Frame, cmp: Comparison, threshold: float,
                  reference_png: bytes | None = None) -> dict[str, bytes]:
    with stage("png"):
        images = {"reference": reference_png or png_bytes(to_uint8(ref.rgb)), "student": png_bytes(to_uint8(stu.rgb)),
                  "diff": error_heatmap_png(cmp.tolerant_error_map, max_error=max(0.25, 4 * threshold))}
        if cmp.flip_map is not None:
            images["flip"] = _flip_png(cmp.flip_map)[0]
        return images


def _flip_png(flip_map) -> tuple[bytes, float]:
    """The flip image of a FLIP map, its mean in the FLIP_MEAN_KEY text chunk: (PNG, mean)."""
    mean = float(flip_map.mean())
    return flip_heatmap_png(flip_map, text={FLIP_MEAN_KEY: f"{mean:.6g}"}), mean


def flip_image(reference_png: bytes, student_png: bytes) -> tuple[bytes, float]:
    """The FLIP map of a graded scene made afterwards from its reference and student PNGs: (PNG, mean).

    The PNGs are what the student sees (8-bit, NaN pixels magenta), so this is the FLIP of the images on
    screen; it differs from the in-grade map (GradeOptions(flip=True)) only by the 8-bit rounding.
    Raises InputError when either is not a readable PNG or their sizes differ.
    """
    reference, _ = load_png(reference_png, name="reference.png")
    student, _ = load_png(student_png, name="student.png")
    if reference.shape != student.shape:
        raise InputError(f"the reference image is {reference.shape[1]}x{reference.shape[0]} px and the student "
                         f"image {student.shape[1]}x{student.shape[0]} px", file="student.png")
    return _flip_png(flip_screen_map(reference, student))


def grade_job(job: GradeJob) -> GradeResult:
    """Compile, render, compare, score and diagnose; runs where the GL context is (a sandbox worker)."""
    started = time.perf_counter()
    cache = _cache()
    renderer = cache.renderer
    a, tol, model = job.assignment, job.assignment.tolerances, job.assignment.lighting_model
    result = GradeResult("graded", a.name, job.profile.name)
    try:
        with stage("compile"):
            program, warnings = compile_program(renderer.ctx, job.vertex_source, job.fragment_source,
                                                vertex_name=job.vertex_name, fragment_name=job.fragment_name)
    except ShaderError as err:
        result.status, result.message = "compile_error", str(err)
        result.errors = [d.to_dict() for d in err.diagnostics if d.severity != "warning"]
        result.warnings = [d.to_dict() for d in err.diagnostics if d.severity == "warning"]
        result.duration_s = time.perf_counter() - started
        return result
    result.compile_ok = True
    result.warnings = [d.to_dict() for d in warnings]
    binder = None
    try:
        try:
            with stage("compile"):
                binder = job.profile.binder(renderer.ctx, program, fragment_source=job.fragment_source,
                                            vertex_source=job.vertex_source)
        except InputError as err:
            _interface_error(result, err, renderer, program, job)
            return result
        result.warnings += [Diagnostic(INTERFACE, None, None, "warning", note, None).to_dict()
                            for note in binder.notes]  # accepted, but the student should know
        matcher = _ModelMatch()
        entries = a.loaded_scenes
        any_hidden = any(entry.visibility == "hidden" for entry, _ in entries)
        visible_matcher = _ModelMatch() if any_hidden else matcher
        models = _Tee(matcher, visible_matcher)
        diagnosed: list[str] = []  # mistake ids, all scenes
        visible_diagnosed: list[str] = []
        total_weight = sum(entry.weight for entry, _ in entries)
        visible_weight = sum(entry.weight for entry, _ in entries if entry.visibility == "visible")
        visible_scenes = [scene for entry, scene in entries if entry.visibility == "visible"]
        visible_score = 0.0
        visible_model: tuple[str, str] | None = None  # (shading, specular) over the visible scenes
        graded: dict[int, dict] = {}
        visible_done = time.perf_counter()  # when the last visible scene was graded (compiled: no scene yet)
        # visible scenes first, so that what a student sees (visible_*) is done before any hidden scene starts
        order = sorted(range(len(entries)), key=lambda i: entries[i][0].visibility == "hidden")
        visible_count = len(visible_scenes)

        def report_visible() -> tuple[str, str] | None:
            if not (job.options.match_model and visible_count):
                return None
            with stage("match_model"):
                return _report_model(visible_matcher, cache, visible_scenes, visible_diagnosed, tol)

        def send_visible() -> None:
            """The visible scenes' grade, to the sandbox parent: what stands if a hidden scene never ends."""
            shading, specular = visible_model or (None, None)
            _checkpoint(GradeResult(
                "graded", a.name, job.profile.name, score=round(visible_score, 2), compile_ok=True,
                warnings=result.warnings, scenes=[graded[k] for k in sorted(graded)],
                matched_model=f"{shading}/{specular}" if visible_model else None, matched_shading=shading,
                matched_specular=specular, duration_s=visible_done - started, images=dict(result.images)))

        if any_hidden and not visible_count:
            send_visible()
        for i in order:
            entry, scene = entries[i]
            visible = entry.visibility == "visible"
            stu = render_student(renderer, program, binder, scene, job.profile)
            ref, cmp = _closest_reference(cache, scene, model, stu, tol, with_flip=job.options.flip)
            score = score_scene(cmp.metrics, pass_fraction=tol.pass_fraction, fail_fraction=tol.fail_fraction)
            diagnosis = None
            if job.options.diagnose and score < 100:
                from grader.grading.diagnosis import diagnose
                if len(cache.variants) > 256:  # ~1 MB per frame: keep a long-lived worker's memory bounded
                    cache.variants.clear()
                found = diagnose(renderer, scene, model, stu, threshold=tol.threshold, reference_frame=ref,
                                 cache=cache.variants)
                diagnosis = found.to_dict() if found else None
                if found:
                    diagnosed.append(found.mistake_id)
                    if visible:
                        visible_diagnosed.append(found.mistake_id)
            if job.options.match_model:
                with stage("match_model"):
                    mistake = MISTAKES_BY_ID[diagnosis["mistake_id"]] if diagnosis else None
                    _add_model_errors(models if visible else matcher, cache, scene, stu, ref, cmp, tol, mistake)
            graded[i] = {
                "name": scene.name, "score": score, "weight": entry.weight, "visibility": entry.visibility,
                "metrics": cmp.metrics.to_dict(), "diagnosis": diagnosis, "notes": _notes(cmp.metrics),
            }
            if job.options.images:
                result.images[scene.name] = _scene_images(ref, stu, cmp, tol.threshold, _reference_png(cache, ref))
            if visible:
                visible_score += score * entry.weight / visible_weight
                visible_done = time.perf_counter()
            if any_hidden and visible and i == order[visible_count - 1]:  # the hidden scenes come next
                visible_model = report_visible()
                send_visible()
        result.scenes = [graded[i] for i in range(len(entries))]
        for scene_result in result.scenes:  # in the assignment's order, as before hidden scenes went last
            result.score += scene_result["score"] * scene_result["weight"] / total_weight
        result.score = round(result.score, 2)
        if job.options.match_model:
            with stage("match_model"):
                shading, specular = _report_model(matcher, cache, [s for _, s in entries], diagnosed, tol)
                result.matched_shading, result.matched_specular = shading, specular
                result.matched_model = f"{shading}/{specular}"
        if any_hidden:
            result.visible_score = round(visible_score, 2)
            result.visible_model = visible_model
            result.visible_duration_s = visible_done - started
        return result
    finally:
        if binder is not None:
            binder.release()
        program.release()
        result.duration_s = time.perf_counter() - started


def describe_model(shading: str | None, specular: str | None) -> str | None:
    """The matched model in words (CLI, exports): 'phong shading, blinn-phong specular', 'undetermined' parts
    explained; None when nothing was matched."""
    if shading is None or specular is None:
        return None
    parts = [f"{shading} shading" if shading != UNDETERMINED else "shading undetermined",
             f"{specular} specular" if specular != UNDETERMINED else "specular undetermined"]
    why = " (the scenes cannot tell it, or their diagnoses disagree)" if UNDETERMINED in (shading, specular) else ""
    return ", ".join(parts) + why


def _interface_error(result: GradeResult, err: InputError, renderer: Renderer, program, job: GradeJob) -> None:
    """The program compiled but does not match the profile: one `interface` error per problem, and the
    built-in profiles it would bind with."""
    from grader.interface.profiles import profiles_that_bind

    problems = getattr(err, "problems", None) or [err.detail]
    result.status, result.compile_ok = "compile_error", False
    result.errors = [Diagnostic(INTERFACE, None, None, "error", p, None).to_dict() for p in problems]
    result.binds_with = profiles_that_bind(renderer.ctx, program, vertex_source=job.vertex_source,
                                           fragment_source=job.fragment_source, besides=job.profile.name)
    head, _, rest = str(err).partition("\n")
    if result.binds_with:  # first: the problems of a program written for another profile are many
        head += "\nIt binds with " + " and with ".join(
            f"profile '{name}' (--profile {name})" for name in result.binds_with) + "."
    result.message = head + ("\n" + rest if rest else "")


CLAMP_AFTER_INTERPOLATION = (("CLAMP_AFTER_INTERPOLATION", ""),)


def _closest_reference(cache: _WorkerCache, scene: Scene, model: LightingModel, stu: Frame, tol,
                       *, with_flip: bool) -> tuple[Frame, Comparison]:
    """The reference to grade against, and the comparison with it.

    Gouraud shading has two correct readings of "clamped to [0, 1]": clamp each vertex colour, or
    interpolate and let the fragment stage (or the 8-bit framebuffer) clamp. They differ where vertex
    colours exceed 1, so the student is compared with the reading their image is closer to (fewer pixels
    over the threshold, then smaller tolerant mean error; the first on a tie). The second reading's
    tolerant map is computed only where the two readings differ (grader.imaging.compare.difference_box): elsewhere
    it is the first's.
    """
    student = stu.prepared(STUDENT_PENALISED if tol.penalise_out_of_range else STUDENT)
    ref = cache.reference(scene, model)
    prepared = ref.prepared()
    plain, tolerant = error_maps(prepared, student)
    if model.shading is Shading.GOURAUD:
        other = cache.reference(scene, model, CLAMP_AFTER_INTERPOLATION)
        other_prepared = other.prepared()
        box = difference_box(other_prepared, prepared)
        if box is not None:
            y0, y1, x0, x1 = box
            other_plain, other_tolerant = plain.copy(), tolerant.copy()
            other_plain[y0:y1, x0:x1], other_tolerant[y0:y1, x0:x1] = error_maps(other_prepared, student, box)
            first = fit(prepared, student, threshold=tol.threshold, tolerant=tolerant)
            second = fit(other_prepared, student, threshold=tol.threshold, tolerant=other_tolerant)
            if (second.fraction_over_threshold, second.tolerant_mean_error) < \
                    (first.fraction_over_threshold, first.tolerant_mean_error):
                ref, prepared, plain, tolerant = other, other_prepared, other_plain, other_tolerant
    return ref, compare_prepared(prepared, student, threshold=tol.threshold, with_flip=with_flip,
                                 tolerant=tolerant, plain=plain)


class _ModelMatch:
    """The lighting model (of the candidates asked about) whose references the student's images match best:
    the smallest sum over the scenes of the edge-tolerant mean error (ties: the model met first). Errors are
    given exactly, or as bounds with a way to compute them (grader.imaging.compare.tolerant_mean_bounds); exact
    values are computed only while the bounds leave more than one model in the running, so the answer is the
    one the exact sums give."""

    def __init__(self) -> None:
        self._entries: dict[str, list[list]] = {}  # model -> per scene [low, high, compute or None]

    def add(self, model: str, *, exact: float | None = None, bounds: tuple[float, float] | None = None,
            compute=None) -> list:
        """Add a scene's error of `model`; returns its entry (for :meth:`share`)."""
        entry = [exact, exact, None] if exact is not None else [bounds[0], bounds[1], compute]
        self._entries.setdefault(model, []).append(entry)
        return entry

    def share(self, model: str, entry: list) -> None:
        """Count another model's entry for `model` too (a scene where the two render the same image)."""
        self._entries.setdefault(model, []).append(entry)

    def best(self, candidates: set[str] | None = None) -> str | None:
        """The best model, of `candidates` when given (those with errors)."""
        entries = {m: es for m, es in self._entries.items() if candidates is None or m in candidates}
        if not entries:
            return None
        while True:
            low = {m: sum(e[0] for e in es) for m, es in entries.items()}
            best_high = min(sum(e[1] for e in es) for es in entries.values())
            running = [m for m in entries if low[m] <= best_high]
            if len(running) == 1:
                return running[0]
            open_ = [(e[1] - e[0], e) for m in running for e in entries[m] if e[2] is not None]
            if not open_:
                break
            _, widest = max(open_, key=lambda item: item[0])
            widest[0] = widest[1] = widest[2]()
            widest[2] = None
        totals = {}
        for m in running:  # all exact: summed in scene order, as the plain sum would be
            total = 0.0
            for e in entries[m]:
                total += e[0]
            totals[m] = total
        return min(totals, key=totals.get)


class _Tee:
    """Adds each model error to several _ModelMatch at once (the whole result's and the visible scenes'): they
    share one entry, so an error computed on demand for one is known to all."""

    def __init__(self, *matchers: _ModelMatch) -> None:
        self.matchers = list(dict.fromkeys(matchers))  # the same matcher once

    def add(self, model: str, *, exact: float | None = None, bounds: tuple[float, float] | None = None,
            compute=None) -> list:
        entry = self.matchers[0].add(model, exact=exact, bounds=bounds, compute=compute)
        for m in self.matchers[1:]:
            m.share(model, entry)
        return entry

    def share(self, model: str, entry: list) -> None:
        for m in self.matchers:
            m.share(model, entry)


#: A model's reference that differs from the graded one over at most this share of the image has its error
#: computed at once (in that window); over more, it gets cheap bounds first (_ModelMatch).
EXACT_WINDOW_SHARE = 0.25


def _add_model_errors(matcher: _ModelMatch | _Tee, cache: _WorkerCache, scene: Scene, stu: Frame, ref: Frame,
                      cmp: Comparison, tol, mistake: Mistake | None = None) -> None:
    """The student's edge-tolerant mean error against the reference of every lighting model that makes a
    difference for the scene (compared as compare() does by default: NaN and Inf fail).

    When the scene's diagnosis names `mistake`, the image is compared with that mistake's variant of each
    model it applies to (its render as grader.grading.diagnosis caches it): a student who forgot to renormalise the
    interpolated normal is matched by a Blinn-Phong variant without the renormalisation, not by whichever
    correct reference their darkened highlights happen to resemble.

    Another model's reference mostly looks like the graded one (Phong and Blinn-Phong differ in the
    highlights): outside the window where the two differ (grader.imaging.compare.difference_box) the student's
    tolerant map against it is the one against the graded reference, so only the window is compared."""
    student = stu.prepared(STUDENT)
    graded = ref.prepared(REFERENCE)
    base: np.ndarray | None = None  # the student's tolerant map against the graded reference, when first needed

    def windowed(p, box) -> float:
        nonlocal base
        if base is None:
            base = tolerant_map(graded, student)
        tolerant = base.copy()
        y0, y1, x0, x1 = box
        tolerant[y0:y1, x0:x1] = tolerant_map(p, student, box)
        return fit(p, student, threshold=tol.threshold, tolerant=tolerant).tolerant_mean_error

    height, width = graded.shape
    for m in all_models(scene.effects):
        if mistake is not None and mistake.defines and mistake.applies(scene, m):
            from grader.grading.diagnosis import variant_frame
            variant = variant_frame(cache.renderer, scene, m, mistake, (scene.image.width, scene.image.height),
                                    cache.variants)
            entry = matcher.add(str(m), exact=fit(variant.prepared(REFERENCE), student,
                                                  threshold=tol.threshold).tolerant_mean_error)
            _share_specular(matcher, scene, m, entry)
            continue
        frame = cache.reference(scene, m)
        if frame is ref and not tol.penalise_out_of_range:
            entry = matcher.add(str(m), exact=cmp.metrics.tolerant_mean_error)  # this very comparison gave the score
        else:
            prepared = frame.prepared(REFERENCE)
            box = difference_box(prepared, graded)
            if box is None:  # looks exactly like the graded reference
                entry = matcher.add(str(m), exact=fit(graded, student, threshold=tol.threshold).tolerant_mean_error)
            elif (box[1] - box[0]) * (box[3] - box[2]) <= EXACT_WINDOW_SHARE * height * width:
                entry = matcher.add(str(m), exact=windowed(prepared, box))
            else:
                entry = matcher.add(str(m), bounds=tolerant_mean_bounds(prepared, student),
                                    compute=lambda p=prepared, b=box: windowed(p, b))
        _share_specular(matcher, scene, m, entry)


def _share_specular(matcher: _ModelMatch | _Tee, scene: Scene, m: LightingModel, entry: list) -> None:
    """A scene without specular renders alike under every specular model: m's entry counts for them all."""
    if Effect.SPECULAR not in scene.effects:
        for sp in SpecularModel:
            if sp != m.specular:
                matcher.share(str(m.model_copy(update={"specular": sp})), entry)


def _tells_apart(cache: _WorkerCache, scene: Scene, a: LightingModel, b: LightingModel, tol) -> bool:
    """Whether `scene` tells lighting models `a` and `b` apart: a student drawing exactly a's reference would
    lose points against b's (more than the assignment's pass_fraction of pixels over its threshold).
    Answers are cached per worker (they depend on reference images only)."""
    if a == b or (a.shading == b.shading and Effect.SPECULAR not in scene.effects):
        return False
    key = (cache.reference_key(scene, a), str(b), tol.threshold, tol.pass_fraction)
    known = cache.distinct.get(key)
    if known is None:
        if len(cache.distinct) > 4096:
            cache.distinct.clear()
        fa, fb = cache.reference(scene, a), cache.reference(scene, b)
        pa = fa.prepared(REFERENCE)
        if difference_box(pa, fb.prepared(REFERENCE)) is None:
            known = False
        else:
            known = fit(pa, fb.prepared(STUDENT), threshold=tol.threshold).fraction_over_threshold > \
                tol.pass_fraction
        cache.distinct[key] = known
    return known


def _report_model(matcher: _ModelMatch, cache: _WorkerCache, scenes: list[Scene], diagnosed: list[str],
                  tol) -> tuple[str, str]:
    """(shading, specular) the student's images match, each a model's value or UNDETERMINED.

    Candidates are the models every diagnosed mistake allows (Mistake.possible_shading / possible_specular;
    a part the diagnoses disagree on is UNDETERMINED). The best candidate is _ModelMatch's. A part is
    reported only when the diagnoses fix it, or when the scenes tell the best model apart (_tells_apart, on
    at least one scene) from every other candidate that differs from it in that part alone: a diffuse-only
    assignment has no specular to tell, so its specular model is UNDETERMINED.
    """
    shadings, speculars = set(Shading), set(SpecularModel)
    for mistake_id in diagnosed:
        mistake = MISTAKES_BY_ID[mistake_id]
        shadings &= mistake.possible_shading
        speculars &= mistake.possible_specular
    shading_conflict, specular_conflict = not shadings, not speculars
    shadings, speculars = shadings or set(Shading), speculars or set(SpecularModel)
    candidates = {str(LightingModel(shading=sh, specular=sp)) for sh in shadings for sp in speculars}
    found = matcher.best(candidates)
    if found is None:
        return UNDETERMINED, UNDETERMINED
    best = LightingModel.parse(found)

    def told_apart(values: set, part: str) -> bool:
        others = [best.model_copy(update={part: v}) for v in values if v != getattr(best, part)]
        return all(any(_tells_apart(cache, scene, best, other, tol) for scene in scenes) for other in others)

    shading = UNDETERMINED if shading_conflict or not told_apart(shadings, "shading") else best.shading.value
    specular = UNDETERMINED if specular_conflict or not told_apart(speculars, "specular") else best.specular.value
    return shading, specular


def _reference_png(cache: _WorkerCache, ref: Frame) -> bytes:
    """The reference image's PNG, encoded once per worker (it is the same for every submission)."""
    png = cache.reference_pngs.get(ref)
    if png is None:
        with stage("png"):
            png = cache.reference_pngs[ref] = png_bytes(to_uint8(ref.rgb))
    return png
