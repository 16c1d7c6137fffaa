"""Reference renders of one worker: the warm cache keyed by what determines an image, the reference a student
is graded against (Gouraud's two readings of the clamp), the reference PNG encoded once."""

from __future__ import annotations

import weakref

from grader.core.timing import stage
from grader.engine.render import Frame, Renderer
from grader.engine.shaders import reference_version
from grader.grading.mistakes import scene_digest
from grader.imaging.compare import (
    STUDENT,
    STUDENT_PENALISED,
    Comparison,
    compare_prepared,
    difference_box,
    error_maps,
    fit,
)
from grader.imaging.images import png_bytes, to_uint8
from grader.spec.scene import LightingModel, Scene, Shading

# --- worker side -----------------------------------------------------------------------------------------

class WorkerCache:
    """Per-process warm state: the renderer and reference / mistake renders keyed by what determines them
    (scene contents, lighting model, extra defines, the renderer's settings, the reference version)."""

    def __init__(self, renderer: Renderer) -> None:
        self.renderer = renderer
        self.frames: dict[tuple, Frame] = {}
        self.variants: dict[tuple, Frame] = {}  # grader.grading.diagnosis's cache, keyed by mistakes.variant_key
        self.reference_pngs: weakref.WeakKeyDictionary[Frame, bytes] = weakref.WeakKeyDictionary()
        self.distinct: dict[tuple, bool] = {}  # grader.grading.matching's tells-apart answers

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


_local_cache: WorkerCache | None = None


def worker_cache() -> WorkerCache:
    """The worker's cache (inside a sandbox worker) or a process-local one."""
    global _local_cache
    try:
        from grader.engine.worker import gl_worker_state as worker_state
        state = worker_state()
    except (ImportError, RuntimeError):
        state = None
    if state is not None:  # a sandbox.WorkerState: its renderer lives on the worker's context
        if "grading" not in state.cache:
            state.cache["grading"] = WorkerCache(state.renderer)
        return state.cache["grading"]
    if _local_cache is None:
        _local_cache = WorkerCache(Renderer())
    return _local_cache


CLAMP_AFTER_INTERPOLATION = (("CLAMP_AFTER_INTERPOLATION", ""),)


def closest_reference(cache: WorkerCache, scene: Scene, model: LightingModel, stu: Frame, tol,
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


def reference_png(cache: WorkerCache, ref: Frame) -> bytes:
    """The reference image's PNG, encoded once per worker (it is the same for every submission)."""
    png = cache.reference_pngs.get(ref)
    if png is None:
        with stage("png"):
            png = cache.reference_pngs[ref] = png_bytes(to_uint8(ref.rgb))
    return png
