"""Model matching: which lighting model (shading and specular, each possibly undetermined) a student's images
match, over the scenes that can tell the models apart and the models a diagnosed mistake allows."""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from grader.engine.framestore import source_digest
from grader.engine.render import Frame
from grader.grading.mistakes import MISTAKES_BY_ID, Mistake, variant_key
from grader.grading.references import WorkerCache
from grader.imaging import compare as _compare
from grader.imaging.compare import (
    REFERENCE,
    STUDENT,
    BoundSums,
    Comparison,
    block_fit,
    block_mean_bounds,
    difference_box,
    fit,
    known_fit,
    tolerant_map,
)
from grader.spec.conventions import LECTURE, Conventions
from grader.spec.scene import Effect, LightingModel, Scene, Shading, SpecularModel, all_models

if TYPE_CHECKING:
    from grader.grading.diagnosis import Difference

_TELLS_APART_CODE = source_digest(Path(_compare.__file__), Path(__file__))
"""The code a stored tells-apart answer comes from: another version never reads it."""

UNDETERMINED = "undetermined"
"""matched_shading / matched_specular when the scenes cannot tell that part of the lighting model."""


class ModelMatch:
    """The lighting model (of the candidates asked about) whose references the student's images match best:
    the smallest sum over the scenes of the edge-tolerant mean error (ties: the model met first). Errors are
    given exactly, or as bounds with a way to compute them (grader.imaging.compare.tolerant_mean_bounds); exact
    values are computed only while the bounds leave more than one model in the running, so the answer is the
    one the exact sums give."""

    def __init__(self) -> None:
        # model -> per scene [low, high, refine or None]; refine() gives the next (low, high, refine or None)
        self._entries: dict[str, list[list]] = {}

    def add(self, model: str, *, exact: float | None = None, bounds: tuple[float, float] | None = None,
            compute=None, bound=None) -> list:
        """Add a scene's error of `model`: `exact`, or `compute()` it (when needed) within `bounds` -- or within
        what `bound()` gives, itself asked only when needed (until then the error is known to be >= 0). Returns
        its entry (for :meth:`share`)."""
        entry: list
        if exact is not None:
            entry = [exact, exact, None]
        elif compute is None or (bounds is None) == (bound is None):
            raise ValueError("add() needs an exact error, or compute with bounds or bound")
        elif bounds is not None:
            entry = [bounds[0], bounds[1], partial(_exactly, compute)]
        else:
            entry = [0.0, math.inf, partial(_bounded, bound, compute)]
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
            # best first: the widest open entry of the running model with the smallest lower bound (it is the
            # answer, or its bound rises above another's)
            contenders = [m for m in running if any(e[2] is not None for e in entries[m])]
            if not contenders:
                break
            first = min(contenders, key=lambda m: low[m])
            _, widest = max(((e[1] - e[0], e) for e in entries[first] if e[2] is not None), key=lambda item: item[0])
            widest[0], widest[1], widest[2] = widest[2]()
        totals: dict[str, float] = {}
        for m in running:  # all exact: summed in scene order, as the plain sum would be
            total = 0.0
            for e in entries[m]:
                total += e[0]
            totals[m] = total
        return min(totals, key=lambda m: totals[m])


def _exactly(compute) -> tuple[float, float, None]:
    value = compute()
    return value, value, None


def _bounded(bound, compute) -> tuple[float, float, partial]:
    low, high = bound()
    return low, high, partial(_exactly, compute)


class ModelTee:
    """Adds each model error to several ModelMatch at once (the whole result's and the visible scenes'): they
    share one entry, so an error computed on demand for one is known to all."""

    def __init__(self, *matchers: ModelMatch) -> None:
        self.matchers = list(dict.fromkeys(matchers))  # the same matcher once

    def add(self, model: str, *, exact: float | None = None, bounds: tuple[float, float] | None = None,
            compute=None, bound=None) -> list:
        entry = self.matchers[0].add(model, exact=exact, bounds=bounds, compute=compute, bound=bound)
        for m in self.matchers[1:]:
            m.share(model, entry)
        return entry

    def share(self, model: str, entry: list) -> None:
        for m in self.matchers:
            m.share(model, entry)


def add_model_errors(matcher: ModelMatch | ModelTee, cache: WorkerCache, scene: Scene, stu: Frame, ref: Frame,
                      cmp: Comparison, tol, mistake: Mistake | None = None, *,
                      conventions: Conventions = LECTURE) -> None:
    """The student's edge-tolerant mean error against the reference of every lighting model that makes a
    difference for the scene, under the assignment's `conventions` (compared as compare() does by default: NaN
    and Inf fail).

    When the scene's diagnosis names `mistake`, the image is compared with that mistake's variant of each
    model it applies to (its render as grader.grading.diagnosis caches it): a student who forgot to renormalise the
    interpolated normal is matched by a Blinn-Phong variant without the renormalisation, not by whichever
    correct reference their darkened highlights happen to resemble.

    Another model's reference (or variant) mostly looks like the graded one (Phong and Blinn-Phong differ in the
    highlights): outside the window where the two differ (grader.imaging.compare.difference_box) the student's
    tolerant map against it is the one against the graded reference, so only the window is compared, from the
    image's Block there (kept with the diagnosis's in `cache.differences`: a fresh process reads no frame). Such
    an error is bounded from the window (block_mean_bounds), and computed, only as far as ModelMatch needs."""
    from grader.grading.diagnosis import block_against, variant_frame

    student = stu.prepared(STUDENT)
    graded = ref.prepared(REFERENCE)
    union = graded.coverage | student.coverage
    size = (scene.image.width, scene.image.height)
    base: np.ndarray | None = None  # the student's tolerant map against the graded reference, when first needed
    sums: BoundSums | None = None  # its lower bound and plain maps and their sums, when first needed

    def windowed(difference: Difference) -> float:
        """The error against the image that differs from the graded reference as `difference` says."""
        nonlocal base
        if base is None:
            base = tolerant_map(graded, student)
        return block_fit(difference.block, student, base, union, threshold=tol.threshold).tolerant_mean_error

    def bounds(difference: Difference) -> tuple[float, float]:
        """block_mean_bounds of that image, from the window alone."""
        nonlocal sums
        if sums is None:
            sums = BoundSums.of(graded, student)
        return block_mean_bounds(difference.block, student, sums)

    def add(m: LightingModel, difference: Difference | None) -> list:
        """The error against the image that differs from the graded reference as `difference` says (None: the
        graded reference itself); its bounds, then the error, computed only when ModelMatch needs them."""
        if difference is None:  # looks exactly like the graded reference
            return matcher.add(str(m), exact=fit(graded, student, threshold=tol.threshold).tolerant_mean_error)
        return matcher.add(str(m), bound=partial(bounds, difference), compute=partial(windowed, difference))

    for m in all_models(scene.effects, conventions):
        if mistake is not None and mistake.defines and mistake.applies(scene, m):
            key = variant_key(scene, m, mistake, size, cache.renderer.settings)
            entry = add(m, block_against(key, partial(variant_frame, cache.renderer, scene, m, mistake, size,
                                                      cache.variants), ref, cache.differences))
        elif cache.frames.peek(cache.reference_key(scene, m)) is ref and not tol.penalise_out_of_range:
            entry = matcher.add(str(m), exact=cmp.metrics.tolerant_mean_error)  # this very comparison gave the score
        else:
            frame = cache.frames.peek(cache.reference_key(scene, m))
            prepared = None if frame is None else frame.prepared_if_made(REFERENCE)
            known = None if prepared is None else known_fit(prepared, student, threshold=tol.threshold)
            if known is not None:  # compared in full already (closest_reference: the Gouraud reading not taken)
                entry = matcher.add(str(m), exact=known.tolerant_mean_error)
            else:
                entry = add(m, block_against(("reference", cache.reference_key(scene, m)),
                                             partial(cache.reference, scene, m), ref, cache.differences))
        _share_specular(matcher, scene, m, entry)


def _share_specular(matcher: ModelMatch | ModelTee, scene: Scene, m: LightingModel, entry: list) -> None:
    """A scene without specular renders alike under every specular model: m's entry counts for them all."""
    if Effect.SPECULAR not in scene.effects:
        for sp in SpecularModel:
            if sp != m.specular:
                matcher.share(str(m.model_copy(update={"specular": sp})), entry)


def tells_apart(cache: WorkerCache, scene: Scene, a: LightingModel, b: LightingModel, tol) -> bool:
    """Whether `scene` tells lighting models `a` and `b` apart: a student drawing exactly a's reference would
    lose points against b's (more than the assignment's pass_fraction of pixels over its threshold).
    Answers are cached per worker and in the render store (they depend on reference images only)."""
    if a == b or (a.shading == b.shading and Effect.SPECULAR not in scene.effects):
        return False
    key = (cache.reference_key(scene, a), cache.reference_key(scene, b), tol.threshold, tol.pass_fraction,
           _TELLS_APART_CODE)
    stored = cache.distinct.get(key)
    if stored is not None and stored.get("known") is not None and stored["known"].shape == (1,):
        return bool(stored["known"][0])
    if len(cache.distinct) > 4096:
        cache.distinct.clear()
    fa, fb = cache.reference(scene, a), cache.reference(scene, b)
    pa = fa.prepared(REFERENCE)
    if difference_box(pa, fb.prepared(REFERENCE)) is None:
        known = False
    else:
        known = fit(pa, fb.prepared(STUDENT), threshold=tol.threshold).fraction_over_threshold > tol.pass_fraction
    cache.distinct[key] = {"known": np.array([known], bool)}
    return known


def report_model(matcher: ModelMatch, cache: WorkerCache, scenes: list[Scene], diagnosed: list[str],
                  tol, *, conventions: Conventions = LECTURE) -> tuple[str, str]:
    """(shading, specular) the student's images match, each a model's value or UNDETERMINED.

    Candidates are the models every diagnosed mistake allows (Mistake.possible_shading / possible_specular;
    a part the diagnoses disagree on is UNDETERMINED). The best candidate is ModelMatch's. A part is
    reported only when the diagnoses fix it, or when the scenes tell the best model apart (tells_apart, on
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
    candidates = {str(m): m for m in (LightingModel(shading=sh, specular=sp, conventions=conventions)
                                      for sh in shadings for sp in speculars)}
    found = matcher.best(set(candidates))
    if found is None:
        return UNDETERMINED, UNDETERMINED
    best = candidates[found]

    def told_apart(values: set, part: str) -> bool:
        others = [best.model_copy(update={part: v}) for v in values if v != getattr(best, part)]
        return all(any(tells_apart(cache, scene, best, other, tol) for scene in scenes) for other in others)

    shading = UNDETERMINED if shading_conflict or not told_apart(shadings, "shading") else best.shading.value
    specular = UNDETERMINED if specular_conflict or not told_apart(speculars, "specular") else best.specular.value
    return shading, specular


def describe_model(shading: str | None, specular: str | None) -> str | None:
    """The matched model in words (CLI, exports): 'phong shading, blinn-phong specular', 'undetermined' parts
    explained; None when nothing was matched."""
    if shading is None or specular is None:
        return None
    parts = [f"{shading} shading" if shading != UNDETERMINED else "shading undetermined",
             f"{specular} specular" if specular != UNDETERMINED else "specular undetermined"]
    why = " (the scenes cannot tell it, or their diagnoses disagree)" if UNDETERMINED in (shading, specular) else ""
    return ", ".join(parts) + why
