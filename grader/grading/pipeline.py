"""Grade one submission: compile the student's program, render it on the assignment's scenes next to the
reference, compare, score and diagnose.

The GL part (`grade_job`) runs inside a sandboxed worker (grader.sandbox.pool) when a pool is given; it keeps a
warm Renderer and caches reference and mistake renders per worker. Everything crossing the process boundary
is plain data (pydantic models, strings, numbers, PNG bytes).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from grader import __version__
from grader.core.background import Background
from grader.core.errors import InputError, ShaderError
from grader.core.timing import stage
from grader.engine.compiler import Diagnostic, check_source, compile_program
from grader.engine.render import Frame, Renderer
from grader.grading.feedback import scoring_note
from grader.grading.matching import ModelMatch, ModelTee, add_model_errors, report_model
from grader.grading.mistakes import MISTAKES_BY_ID
from grader.grading.references import (
    closest_reference,
    reference_png,
    worker_cache,
)
from grader.grading.result import GradeRecord, Status
from grader.imaging.compare import (
    Comparison,
    flip_screen_map,
    score_scene,
)
from grader.imaging.images import diff_max_error, error_heatmap_png, flip_heatmap_png, load_png, png_bytes, to_uint8
from grader.interface.profiles import Profile
from grader.spec.assignments import Assignment, AssignmentScene
from grader.spec.scene import Scene

if TYPE_CHECKING:
    from grader.grading.terms import TermsReport
    from grader.sandbox.pool import WorkerState

IMAGE_KINDS = ("reference", "student", "diff", "flip", "residual")
INTERFACE = "interface"
PROFILE_SCENES = "profile"
"""The `errors` stage of an assignment whose scenes give one uniform's quantities different values."""
"""The `compile.errors` stage of a program that compiles but does not match its profile (names, types, layout)."""
TERMS_CHOICES = ("unexplained", "failing", "all", "off")
"""GradeOptions.terms: which graded scenes the lighting-term decomposition explains."""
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
    # decompose graded scenes into the reference's lighting terms (grader.grading.terms, docs/terms.md): the
    # scene's `terms` and, with `images`, its residual PNG. "unexplained": the scenes scoring under 100 that no
    # known mistake explains (a scene that passes has nothing to explain, and one the diagnosis names has its
    # mistake's hint: the fit's cost stays off correct submissions and off the library's mistakes); "failing":
    # every scene under 100; "all"; "off".
    terms: str = "unexplained"

    def __post_init__(self) -> None:
        if self.terms not in TERMS_CHOICES:
            raise ValueError(f"GradeOptions.terms must be one of {', '.join(TERMS_CHOICES)}, not {self.terms!r}")


def _model_fields(model: tuple[str, str] | None) -> dict[str, str | None]:
    """The result's three model fields for (shading, specular), or for no match."""
    shading, specular = model or (None, None)
    return {"matched_model": f"{shading}/{specular}" if model else None, "matched_shading": shading,
            "matched_specular": specular}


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
    # Where the time went (see _Phases): the student's program (compile, link, draws; what the time limit
    # counts), the grader's own work; and whether the grader's bound was hit (diagnosis left out from there on).
    student_s: float | None = None
    grader_s: float | None = None
    grader_bound_hit: bool = False

    @property
    def model(self) -> tuple[str, str] | None:
        """(matched_shading, matched_specular), or None when nothing was matched."""
        if self.matched_shading is None or self.matched_specular is None:
            return None
        return self.matched_shading, self.matched_specular

    @property
    def matched_model(self) -> str | None:
        """"SHADING/SPECULAR" of the matched model (either part may be UNDETERMINED), or None."""
        return _model_fields(self.model)["matched_model"]

    def to_model(self, image_paths: dict[str, dict[str, str]] | None = None) -> GradeRecord:
        """The typed record (grader.grading.result); `image_paths` (scene -> kind -> path) fill the scenes'
        `images`."""
        scenes = [{**s, "images": (image_paths or {}).get(s["name"], {})} for s in self.scenes]
        return GradeRecord.model_validate({
            "status": self.status, "assignment": self.assignment, "profile": self.profile,
            "score": self.score, "message": self.message,
            "compile": {"ok": self.compile_ok, "errors": self.errors, "warnings": self.warnings,
                        "binds_with": self.binds_with},
            "scenes": scenes, **_model_fields(self.model),
            "grader_version": __version__, "duration_s": round(self.duration_s, 3),
            "timing": None if self.student_s is None else {
                "student_s": round(self.student_s, 3), "grader_s": round(self.grader_s or 0.0, 3),
                "grader_bound_hit": self.grader_bound_hit},
            "visible": {
                "score": self.score if self.visible_score is None else self.visible_score,
                **_model_fields(self.model if self.visible_score is None else self.visible_model),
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
          options: GradeOptions = GradeOptions(), timeout_s: float | None = None,
          grader_timeout_s: float | None = None) -> GradeResult:
    """Grade a submission; in a sandboxed worker of `pool` (grader.sandbox.pool.WorkerPool) when given.

    `timeout_s` limits the student's program: its compile, link and draws on every scene (the sandbox's
    untrusted phase). `grader_timeout_s` bounds the grader's own work (references, variants, diagnosis,
    images; the trusted phase): from half of it on no more diagnosis is started, and at the bound the worker is
    stopped. Either None: the pool's (`timeout_s`, `trusted_timeout_s`).
    """
    job = prepare(submission, assignment, profile, options)
    if isinstance(job, GradeResult):
        return job
    if pool is None:
        return grade_job(job)
    outcome = pool.run(grade_job, job, timeout_s=timeout_s, trusted_timeout_s=grader_timeout_s)
    return result_of(outcome, assignment, profile)


def result_of(outcome, assignment: Assignment, profile: Profile) -> GradeResult:
    """The grade a sandbox `Outcome` of `grade_job` stands for.

    ``ok``: the job's result. A timeout of the student's program (or a crash) after the visible scenes were
    graded: `_hidden_unfinished`. The grader's own work stopped at its bound (the trusted phase): graded when
    every scene was scored by then (its checkpoint), diagnosis left out; else `crashed`, the message saying the
    student's program is not to blame -- never `timeout`, which is the student's program's time alone.
    """
    if outcome.status == "ok":
        return outcome.value
    checkpoint = outcome.checkpoint if isinstance(outcome.checkpoint, GradeResult) else None
    timing = {"student_s": outcome.untrusted_s, "grader_s": outcome.trusted_s}
    complete = checkpoint is not None and len(checkpoint.scenes) == len(assignment.loaded_scenes)
    if (outcome.status == "timeout" and outcome.phase == "trusted") or (outcome.status == "crashed" and complete):
        if checkpoint is not None and complete:  # every scene drawn and scored: the grade stands
            result = checkpoint
            result.duration_s = outcome.duration_s
            if outcome.status == "timeout":
                result.grader_bound_hit = True
                result.message = _bound_note(f"{outcome.limit_s:.1f} s reached")
            else:
                result.message = (f"The grader's worker stopped ({outcome.message}) after every scene was scored: "
                                  f"diagnosis and model matching were left out. The scores are complete.")
        else:
            result = GradeResult("crashed", assignment.name, profile.name, compile_ok=True,
                                 duration_s=outcome.duration_s,
                                 message=f"The grader's own work (not your program) did not finish within its "
                                         f"{outcome.limit_s:.1f} s bound before every scene was scored; your "
                                         f"program's time was {outcome.untrusted_s:.1f} s. Grade again.")
            result.grader_bound_hit = True
        result.student_s, result.grader_s = timing["student_s"], timing["grader_s"]
        return result
    if outcome.status in ("timeout", "crashed") and checkpoint is not None and \
            len(checkpoint.scenes) < len(assignment.loaded_scenes):
        result = _hidden_unfinished(checkpoint, assignment, outcome.status, _student_message(outcome),
                                    outcome.duration_s)
    else:
        status: Status = "timeout" if outcome.status == "timeout" else "crashed"
        result = GradeResult(status, assignment.name, profile.name, message=_student_message(outcome),
                             compile_ok=True, duration_s=outcome.duration_s)
    result.student_s, result.grader_s = timing["student_s"], timing["grader_s"]
    return result


def _student_message(outcome) -> str:
    if outcome.status != "timeout":
        return outcome.message
    return (f"the program did not finish within its time limit of {outcome.limit_s:.1f} s (the limit counts its "
            f"own compile, link and draws; an infinite loop in the shader?)")


def _bound_note(why: str) -> str:
    return (f"The grader's own work reached its time bound ({why}): diagnosis and model matching were left out "
            f"from there on. The scores are complete; your program's time was within its limit.")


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
                         warnings=partial.warnings, scenes=scenes,
                         matched_shading=partial.matched_shading, matched_specular=partial.matched_specular,
                         duration_s=duration_s, images=partial.images, visible_score=partial.score,
                         visible_model=partial.model, visible_duration_s=partial.duration_s)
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
                  reference_png: bytes | None = None, terms: TermsReport | None = None) -> dict[str, bytes]:
    """A scene's PNGs: reference, student, diff (and flip, and the terms' residual, when there)."""
    with stage("png"):
        images = {"reference": reference_png or png_bytes(to_uint8(ref.rgb)), "student": png_bytes(to_uint8(stu.rgb)),
                  "diff": error_heatmap_png(cmp.tolerant_error_map, max_error=diff_max_error(threshold))}
        if cmp.flip_map is not None:
            images["flip"] = _flip_png(cmp.flip_map)[0]
        if terms is not None:
            images["residual"] = terms.residual_png()
        return images


_ENCODER = Background("png-encoder")
"""Where a grade's PNGs are encoded (zlib and numpy, mostly without the GIL): beside the grade's other work."""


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


class _Phases:
    """A grade's time in two parts: the student's program (compile, link and draws: what the time limit counts)
    and the grader's own work. In a sandbox worker each part is the pool's phase of the same name
    (grader.sandbox.pool: `untrusted` is the student's, `trusted` the grader's), so the parent charges only the
    student's part to the time limit; elsewhere they are only measured.

    `grader_over()` is True once the grader's part has used half of its bound (the pool's `trusted_timeout_s`;
    no bound outside a worker): optional work (diagnosis, model matching) is then not started, so that the rest
    (the remaining scenes' references and scores) finishes well inside the bound."""

    def __init__(self) -> None:
        self.state: WorkerState | None
        try:
            from grader.sandbox.pool import worker_state
            self.state = worker_state()
        except (ImportError, RuntimeError):
            self.state = None
        self.seconds = {"student": 0.0, "grader": 0.0}
        self._part, self._since = "grader", time.perf_counter()
        limit = self.state.limit_s("trusted") if self.state is not None else float("inf")
        self.grader_limit_s = limit
        self.bound_hit = False

    def _enter(self, part: str) -> str:
        now = time.perf_counter()
        previous = self._part
        self.seconds[previous] += now - self._since
        self._part, self._since = part, now
        return previous

    @contextmanager
    def student(self) -> Iterator[None]:
        previous = self._enter("student")
        try:
            if self.state is None:
                yield
            else:
                with self.state.untrusted():
                    yield
        finally:
            self._enter(previous)

    @contextmanager
    def grader(self) -> Iterator[None]:
        previous = self._enter("grader")
        try:
            if self.state is None:
                yield
            else:
                with self.state.trusted():
                    yield
        finally:
            self._enter(previous)

    def used(self, part: str) -> float:
        return self.seconds[part] + (time.perf_counter() - self._since if part == self._part else 0.0)

    def grader_over(self) -> bool:
        if not self.bound_hit and self.used("grader") >= self.grader_limit_s / 2:
            self.bound_hit = True
        return self.bound_hit

    def fill(self, result: GradeResult) -> None:
        result.student_s, result.grader_s = self.used("student"), self.used("grader")
        if self.bound_hit and result.status == "graded":
            result.grader_bound_hit = True
            result.message = _bound_note(f"half of its {self.grader_limit_s:.1f} s used")


def grade_job(job: GradeJob) -> GradeResult:
    """Compile, render, compare, score and diagnose; runs where the GL context is (a sandbox worker).

    The student's compile, link and draws are `_Phases.student`, all else the grader's. Scenes go in two groups,
    the visible ones first: each group's scenes are drawn and scored first, then diagnosed and model-matched,
    so a checkpoint after a group holds every score so far (the visible group's is the grade a student sees if
    a hidden scene never ends; the last one is the grade when the grader's own work reaches its bound).
    """
    phases = _Phases()
    with phases.grader():
        result = _grade_job(job, phases)
    phases.fill(result)
    return result


@dataclass
class _Drawn:
    """A scene drawn and scored, waiting for its diagnosis, model matching and images."""

    index: int
    entry: AssignmentScene
    scene: Scene
    stu: Frame
    ref: Frame
    cmp: Comparison
    score: float


def _grade_job(job: GradeJob, phases: _Phases) -> GradeResult:
    started = time.perf_counter()
    cache = worker_cache()
    renderer = cache.renderer
    a, tol, model = job.assignment, job.assignment.tolerances, job.assignment.lighting_model
    result = GradeResult("graded", a.name, job.profile.name)
    try:
        with phases.student(), stage("compile"):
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
            with phases.student(), stage("compile"):
                binder = job.profile.binder(renderer.ctx, program, fragment_source=job.fragment_source,
                                            vertex_source=job.vertex_source)
        except InputError as err:
            _interface_error(result, err, renderer, program, job)
            return result
        scene_problems = [p for _, scene in a.loaded_scenes for p in binder.scene_problems(scene)]
        if scene_problems:  # the instructor's error: the assignment's scenes break the profile's promises
            result.status, result.compile_ok = "invalid", True
            result.message = (f"the assignment's scenes do not fit profile '{job.profile.name}' (an instructor's "
                              f"error, not the submission's):\n" + "\n".join(f"  - {p}" for p in scene_problems))
            result.errors = [Diagnostic(PROFILE_SCENES, None, None, "error", p, None).to_dict()
                             for p in scene_problems]
            return result
        result.warnings += [Diagnostic(INTERFACE, None, None, "warning", note, None).to_dict()
                            for note in binder.notes]  # accepted, but the student should know
        matcher = ModelMatch()
        entries = a.loaded_scenes
        any_hidden = any(entry.visibility == "hidden" for entry, _ in entries)
        visible_matcher = ModelMatch() if any_hidden else matcher
        models = ModelTee(matcher, visible_matcher)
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
        groups = [[i for i in range(len(entries)) if entries[i][0].visibility == visibility]
                  for visibility in ("visible", "hidden")]
        visible_count = len(visible_scenes)
        matching = job.options.match_model

        def report_visible() -> tuple[str, str] | None:
            if not (matching and visible_count) or phases.grader_over():
                return None
            with stage("match_model"):
                return report_model(visible_matcher, cache, visible_scenes, visible_diagnosed, tol,
                                    conventions=model.conventions)

        encoding: dict[str, Future[dict[str, bytes]]] = {}  # scene -> its PNGs, being encoded

        def collect() -> None:
            """The PNGs encoded so far into result.images, in the scenes' order."""
            for name, pngs in encoding.items():
                result.images[name] = pngs.result()
            encoding.clear()

        def send(score: float, model_: tuple[str, str] | None, duration: float) -> None:
            """The grade so far, to the sandbox parent: what stands if the rest never ends."""
            collect()
            shading, specular = model_ or (None, None)
            _checkpoint(GradeResult(
                "graded", a.name, job.profile.name, score=round(score, 2), compile_ok=True,
                warnings=result.warnings, scenes=[graded[k] for k in sorted(graded)], matched_shading=shading,
                matched_specular=specular, duration_s=duration, images=dict(result.images),
                visible_score=round(visible_score, 2) if any_hidden and len(graded) > visible_count else None,
                visible_model=visible_model, visible_duration_s=visible_done - started,
                student_s=phases.used("student"), grader_s=phases.used("grader"),
                grader_bound_hit=phases.bound_hit))

        if any_hidden and not visible_count:
            send(visible_score, None, visible_done - started)
        for group in groups:
            drawn: list[_Drawn] = []
            for i in group:  # draw and score
                entry, scene = entries[i]
                with phases.student():
                    stu = render_student(renderer, program, binder, scene, job.profile)
                ref, cmp = closest_reference(cache, scene, model, stu, tol, with_flip=job.options.flip)
                score = score_scene(cmp.metrics, pass_fraction=tol.pass_fraction, fail_fraction=tol.fail_fraction)
                graded[i] = {
                    "name": scene.name, "score": score, "weight": entry.weight, "visibility": entry.visibility,
                    "metrics": cmp.metrics.to_dict(), "diagnosis": None,
                    "notes": _notes(cmp.metrics) + scoring_note(score, cmp.metrics.fraction_over_threshold, tol),
                }
                drawn.append(_Drawn(i, entry, scene, stu, ref, cmp, score))
            if len(graded) == len(entries):  # every score: the grade if the grader's bound stops the rest
                send(sum(graded[k]["score"] * graded[k]["weight"] for k in sorted(graded)) / total_weight, None,
                     time.perf_counter() - started)
            for d in drawn:  # diagnose, match, images
                visible = d.entry.visibility == "visible"
                diagnosis = None
                if job.options.diagnose and d.score < 100 and not phases.grader_over():
                    diagnosis = _diagnose(cache, renderer, d, model, tol, phases, likely=diagnosed)
                    if diagnosis:
                        diagnosed.append(diagnosis["mistake_id"])
                        if visible:
                            visible_diagnosed.append(diagnosis["mistake_id"])
                graded[d.index]["diagnosis"] = diagnosis
                if matching and not phases.grader_over():
                    with stage("match_model"):
                        mistake = MISTAKES_BY_ID[diagnosis["mistake_id"]] if diagnosis else None
                        add_model_errors(models if visible else matcher, cache, d.scene, d.stu, d.ref, d.cmp, tol,
                                         mistake, conventions=model.conventions)
                wants_terms = job.options.terms == "all" or (d.score < 100 and (
                    job.options.terms == "failing" or (job.options.terms == "unexplained" and diagnosis is None)))
                terms = _scene_terms(graded[d.index], cache, d.scene, model, d.stu, d.ref, tol.threshold) \
                    if wants_terms and not phases.grader_over() else None
                if job.options.images:  # encoded beside what follows; collected before the result goes out
                    encoding[d.scene.name] = _ENCODER.submit(_scene_images, d.ref, d.stu, d.cmp, tol.threshold,
                                                             reference_png(cache, d.ref), terms)
                if visible:
                    visible_score += d.score * d.entry.weight / visible_weight
                    visible_done = time.perf_counter()
            if any_hidden and group is groups[0] and group:  # the hidden scenes come next
                visible_model = report_visible()
                send(visible_score, visible_model, visible_done - started)
        result.scenes = [graded[i] for i in range(len(entries))]
        for scene_result in result.scenes:  # in the assignment's order, as before hidden scenes went last
            result.score += scene_result["score"] * scene_result["weight"] / total_weight
        result.score = round(result.score, 2)
        if matching and not phases.grader_over():
            with stage("match_model"):
                result.matched_shading, result.matched_specular = report_model(
                    matcher, cache, [s for _, s in entries], diagnosed, tol, conventions=model.conventions)
        if any_hidden:
            result.visible_score = round(visible_score, 2)
            result.visible_model = visible_model
            result.visible_duration_s = visible_done - started
        collect()
        return result
    finally:
        if binder is not None:
            binder.release()
        program.release()
        result.duration_s = time.perf_counter() - started


def _diagnose(cache, renderer: Renderer, d: _Drawn, model, tol, phases: _Phases, *,
              likely: list[str]) -> dict | None:
    """The scene's diagnosis (grader.grading.diagnosis) as result data; None when nothing explains it, or when
    the grader's bound came first (diagnose stops between variants: `phases.grader_over`). `likely`: the
    mistakes diagnosed so far (tried first: the same answer, found sooner)."""
    from grader.grading.diagnosis import DiagnosisStopped, diagnose
    if len(cache.variants) > 256:  # ~1 MB per frame: keep a long-lived worker's memory bounded
        cache.variants.clear()
    if len(cache.differences) > 512:  # a head and a block per difference, up to a frame's area of float32 each
        cache.differences.clear()
    try:
        found = diagnose(renderer, d.scene, model, d.stu, threshold=tol.threshold, reference_frame=d.ref,
                         cache=cache.variants, stop=phases.grader_over, differences=cache.differences,
                         likely=likely)
    except DiagnosisStopped:
        return None
    return found.to_dict() if found else None


def _scene_terms(scene_result: dict, cache, scene: Scene, model, stu: Frame, ref: Frame,
                 threshold: float) -> TermsReport | None:
    """The term decomposition of one graded scene into `scene_result["terms"]`, and its report (None: a scene
    without lighting terms)."""
    from grader.grading.terms import decompose, scene_terms

    if not scene_terms(scene):
        return None
    report = decompose(cache.renderer, scene, model, stu, ref, threshold=threshold, stored=cache.terms)
    scene_result["terms"] = report.to_dict()
    return report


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
