"""Diagnosis: which known mistake (grader/mistakes.py) explains a student's image, and which reference
lighting model it matches best.

Rule (per scene). Every error below is grader.imaging.compare's edge-tolerant mean error ``e`` and fraction of
pixels over the threshold ``f``, of the student's image against a candidate image:

* ``e_ref``, ``f_ref``: the student against the correct reference. If ``f_ref <= PASS_FRACTION`` (the
  fraction that still scores 100) nothing is wrong and there is nothing to explain: no diagnosis.
* For every mistake that applies to the scene and model, ``e_var``, ``f_var``: the student against that
  mistake's variant of the reference. The mistake *explains the image clearly better* than the reference
  when all three hold:

  - ``e_var <= ERROR_RATIO * e_ref``       (at most half the reference's mean error),
  - ``f_var <= ERROR_RATIO * f_ref``       (at most half the reference's failing pixels), and
  - ``f_var <= MAX_VARIANT_FRACTION``      (the variant reproduces the image: at most 5 % of pixels off).

* Of the mistakes that explain it, the one with the smallest ``e_var`` is reported (ties: registry order).
  Others within ``ALTERNATIVE_SLACK`` of its error are listed as alternatives -- some mistakes render the
  same image (in Phong specular ``reflect(L, N)`` and a reversed eye vector are both ``-R.V``).

Images are compared as the student sees them on an 8-bit framebuffer: NaN shows as 0 there (GL's
float-to-normalised conversion), so a NaN pixel may be explained by a variant that renders black (e.g. an
unclamped ``pow`` of a negative cosine). Scoring (grader.imaging.compare) keeps penalising NaN; only the diagnosis
maps it.

Variant frames are reference code (trusted, deterministic), so callers may cache them: pass a mutable
mapping as ``cache``; keys are :func:`grader.grading.mistakes.variant_key` (scene digest, model, mistake id or
"reference", size, the renderer's settings, the reference version).

Speed (the numbers are exactly the rule's, only cheaper to get; tests/test_diagnoses_recorded.py holds them to
grades recorded before each change): a variant usually differs from the reference
in part of the image only (a spot's cone, the highlights). Outside that block the student's tolerant error
against the variant *is* the error against the reference (a tolerant error reads a 3x3 neighbourhood, and
there both images agree), so only the block is compared; and when the student's failing pixels outside the
block -- plus those a cheap lower bound proves failing inside it (first err(V, S) >= err(V, R) - err(R, S),
whose err(V, R) part is kept per variant and reference, then grader.imaging.compare.tolerant_lower_bound) --
already exceed what the rule allows the variant (or that bound already makes its mean error too large), it
cannot explain the image and is not compared at all. Where the variant differs from the reference and that
first bound depend on the two images alone, and the rest of the rule reads the variant inside the box only: so
where it differs (`Difference`: the box, the variant's coverage there and that first bound's err(V, R) part) is
kept with the variant frames (`differences`: in the persistent render store too, next to the frames), its block
(colours and 3x3 variation there; grader.imaging.compare.Block) beside it, read only for a variant the first
bound does not rule out -- and a fresh process diagnoses without reading a variant frame at all. Once a variant
explains the image, the same bounds also rule out every variant that could be neither the best nor an
alternative to it (a mean error over ALTERNATIVE_SLACK of the best so far); the pipeline names the mistakes of the
student's other scenes as `likely`, tried first.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, MutableMapping, Sequence
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

import numpy as np

from grader.core.timing import stage
from grader.engine.framestore import source_digest
from grader.engine.render import Frame, Renderer
from grader.grading.mistakes import MISTAKES, Mistake, render_mistake, scene_digest, variant_key
from grader.grading.uniform_variants import render_uniform_variant
from grader.imaging import compare as _compare
from grader.imaging.compare import (
    DEFAULT_THRESHOLD,
    Block,
    PreparedImage,
    block_fit,
    block_floor,
    block_lower_bound,
    difference_box,
    error_maps,
    fit,
)
from grader.spec.scene import LightingModel, Scene, all_models

PASS_FRACTION = 0.002
"""Student images with at most this fraction of pixels over the threshold need no diagnosis."""
ERROR_RATIO = 0.5
"""A variant must halve both the mean error and the failing fraction of the reference."""
MAX_VARIANT_FRACTION = 0.05
"""...and leave at most this fraction of pixels over the threshold."""
ALTERNATIVE_SLACK = 1.10
"""Mistakes whose variant error is within this factor of the best one's are reported as alternatives."""

FrameCache = MutableMapping[tuple, Frame]
DifferenceCache = MutableMapping[tuple, dict[str, np.ndarray]]
"""Where images differ from a reference (`block_against`), by (image key, reference digest, code digest)."""

_SUM_MARGIN = 1e-9
"""Slack on the lower bound of a mean error assembled from partial float64 sums (their rounding)."""


@dataclass(frozen=True)
class Diagnosis:
    """The mistake that best explains a student's image, with the numbers that support it."""

    mistake_id: str
    title: str
    hint: str
    error_vs_reference: float
    """Edge-tolerant mean error of the student's image against the correct reference."""
    error_vs_variant: float
    """The same against the mistake's variant: clearly smaller (see the module's rule)."""
    fraction_over_threshold_vs_reference: float
    fraction_over_threshold_vs_variant: float
    alternatives: tuple[str, ...] = ()
    """Ids of other mistakes that explain the image about as well."""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["alternatives"] = list(self.alternatives)
        return d


@dataclass(frozen=True)
class _Fit:
    error: float
    fraction: float


def _fit(candidate: Frame, student: Frame, threshold: float) -> _Fit:
    """Edge-tolerant mean error and fraction over `threshold` of the student against a candidate, both as
    an 8-bit framebuffer shows them: NaN -> 0, +-Inf -> 1 / 0, the rest clamped (compare() in the reference
    role does exactly that to an image)."""
    f = fit(candidate.prepared(), student.prepared(), threshold=threshold)
    return _Fit(f.tolerant_mean_error, f.fraction_over_threshold)


_APPLICABLE: dict[tuple, tuple[Mistake, ...]] = {}


def _applicable(scene: Scene, model: LightingModel, mistakes: Iterable[Mistake]) -> Sequence[Mistake]:
    """The mistakes of `mistakes` that apply to (scene, model), in order; memoised for the registry (scenes and
    models are immutable, and applies() decides from them alone)."""
    if mistakes is not MISTAKES:
        return [m for m in mistakes if m.applies(scene, model)]
    key = (scene_digest(scene), str(model))
    found = _APPLICABLE.get(key)
    if found is None:
        if len(_APPLICABLE) > 1024:
            _APPLICABLE.clear()
        found = _APPLICABLE[key] = tuple(m for m in MISTAKES if m.applies(scene, model))
    return found


def _size(frame: Frame) -> tuple[int, int]:
    h, w = frame.colour.shape[:2]
    return w, h


def _cached(cache: FrameCache | None, key: tuple, render) -> Frame:
    if cache is None:
        return render()
    frame = cache.get(key)
    if frame is None:
        frame = cache[key] = render()
    return frame


def variant_frame(renderer: Renderer, scene: Scene, model: LightingModel, mistake: Mistake | None,
                  size: tuple[int, int], cache: FrameCache | None = None) -> Frame:
    """The reference (mistake None) or a mistake's variant at `size`, through `cache` when given."""
    key = variant_key(scene, model, mistake, size, renderer.settings)
    if mistake is None:
        return _cached(cache, key, lambda: renderer.render_reference(scene, model, size=size))
    return _cached(cache, key, lambda: _render_variant(renderer, scene, model, mistake, size))


def _render_variant(renderer: Renderer, scene: Scene, model: LightingModel, mistake: Mistake,
                    size: tuple[int, int]) -> Frame:
    """A mistake's variant: with the reference's own program when only uniforms differ (no compile, no JIT;
    the same pixels: grader.grading.uniform_variants), else its hook's program."""
    shared = render_uniform_variant(renderer, scene, model, mistake, size)
    return shared if shared is not None else render_mistake(renderer, scene, model, mistake, size=size)


_DIFFERENCE_CODE = source_digest(Path(_compare.__file__), Path(__file__))
"""The code a stored difference comes from (the comparison's and this module's): another version never reads it."""


class Difference:
    """Where an image differs from a reference (difference_box: outside `window` the two are the same on screen
    and in coverage): the window, the image's coverage there and its floor against the reference
    (grader.imaging.compare.block_floor: it needs no student) -- and the image's Block there, read or made only
    when first asked for (most variants are ruled out by the floor alone, and a block is several times its size)."""

    __slots__ = ("window", "coverage", "floor", "_block", "_load")

    def __init__(self, window: tuple[int, int, int, int], coverage: np.ndarray, floor: np.ndarray, *,
                 block: Block | None = None, load: Callable[[], Block] | None = None) -> None:
        if (block is None) == (load is None):
            raise ValueError("a Difference needs its block or a way to load it")
        self.window, self.coverage, self.floor = window, coverage, floor
        self._block, self._load = block, load

    @property
    def block(self) -> Block:
        """The image's Block in the window (grader.imaging.compare.Block)."""
        if self._block is None:
            assert self._load is not None
            self._block = self._load()
        return self._block


_NOWHERE = {"window": np.zeros(0, np.int64)}
"""A stored difference of an image that equals its reference."""


def _head(window: tuple[int, int, int, int], coverage: np.ndarray, floor: np.ndarray) -> dict[str, np.ndarray]:
    """A difference's head as stored: the coverage as bits, the floor at least 0 (below, floor - plain error
    rules out nothing either) in float16 rounded down (a lower bound still: it only rules out fewer variants,
    which are then compared exactly), less than half the bytes."""
    floor = np.maximum(floor, 0.0)
    low = floor.astype(np.float16)
    above = low.astype(np.float32) > floor
    low[above] = np.nextafter(low[above], np.float16(-np.inf))
    return {"window": np.array(window, np.int64), "coverage": np.packbits(coverage), "floor": low}


def _head_of(arrays: dict[str, np.ndarray], shape: tuple[int, int]) -> tuple | None:
    """(window, coverage, floor) of a stored difference's head (_head), () for an image equal to its reference,
    or None when the arrays do not describe one of an image of `shape` (H, W)."""
    window, bits, low = arrays.get("window"), arrays.get("coverage"), arrays.get("floor")
    if window is not None and window.size == 0:
        return ()
    if window is None or bits is None or low is None or window.shape != (4,):
        return None
    y0, y1, x0, x1 = (int(v) for v in window)
    h, w = y1 - y0, x1 - x0
    if not (0 <= y0 < y1 <= shape[0] and 0 <= x0 < x1 <= shape[1]) or bits.shape != ((h * w + 7) // 8,) or \
            bits.dtype != np.uint8 or low.shape != (h, w) or low.dtype != np.float16:
        return None
    coverage = np.unpackbits(bits, count=h * w).reshape(h, w).view(bool)
    floor = low.astype(np.float32)
    coverage.flags.writeable = floor.flags.writeable = False  # kept (block_against's `made`), shared by grades
    return (y0, y1, x0, x1), coverage, floor


def block_against(key: tuple, frame: Callable[[], Frame], reference: Frame,
                  differences: DifferenceCache | None) -> Difference | None:
    """Where the image that `frame()` renders differs from `reference`, through `differences` (module docstring):
    its Difference, or None where it does not differ at all. `key` names what determines the image (a variant
    or reference key); the frame is asked for only when `differences` does not know it. Stored in two entries:
    the head (window, coverage, floor) that every diagnosis reads, and the block, read when first asked for."""
    ref = reference.prepared()
    base = (key, reference.digest(), _DIFFERENCE_CODE)
    # the Differences made from `differences` so far (its `made`, when it keeps them: a worker's ArraysMap), so
    # that a warm worker unpacks a head and reads a block once
    made: dict | None = getattr(differences, "made", None)
    if made is not None and base in made:
        return made[base]
    difference = _difference(base, frame, ref, differences)
    if made is not None:
        made[base] = difference
    return difference


def _difference(base: tuple, frame: Callable[[], Frame], ref: PreparedImage,
                differences: DifferenceCache | None) -> Difference | None:
    """block_against's answer, from `differences` or made (and stored there)."""
    stored = differences.get((*base, "head")) if differences is not None else None
    head = None if stored is None else _head_of(stored, ref.shape)
    if head == ():
        return None
    if head is not None and differences is not None:
        window, coverage, floor = head
        return Difference(window, coverage, floor, load=partial(_block, base, window, ref.shape, frame, differences))
    image = frame().prepared()
    box = difference_box(image, ref)
    if box is None:
        if differences is not None:
            differences[(*base, "head")] = dict(_NOWHERE)
        return None
    block = Block.of(image, box)
    floor = block_floor(block, ref)
    floor.flags.writeable = False
    if differences is not None:
        differences[(*base, "block")] = block.arrays()
        differences[(*base, "head")] = _head(box, block.coverage, floor)
    return Difference(box, block.coverage, floor, block=block)


def _block(base: tuple, window: tuple[int, int, int, int], shape: tuple[int, int], frame: Callable[[], Frame],
           differences: DifferenceCache) -> Block:
    """The Block of a stored difference whose head says `window` (of an image of `shape`): read, or made again
    from `frame()` when the store no longer has it (and stored again)."""
    stored = differences.get((*base, "block"))
    found = None if stored is None else Block.of_arrays(stored, shape)
    if found is not None and found.window == window:
        return found
    block = Block.of(frame().prepared(), window)
    differences[(*base, "block")] = block.arrays()
    return block


def variant_difference(renderer: Renderer, scene: Scene, model: LightingModel, mistake: Mistake,
                       reference: Frame, cache: FrameCache | None = None,
                       differences: DifferenceCache | None = None) -> None:
    """Render (or read from `cache`) a mistake's variant at the reference's size and keep in `differences` where
    it differs from `reference` (what `grader warm` stores for diagnose)."""
    size = _size(reference)
    block_against(variant_key(scene, model, mistake, size, renderer.settings),
                  lambda: variant_frame(renderer, scene, model, mistake, size, cache), reference, differences)


class DiagnosisStopped(Exception):
    """`diagnose`'s `stop` said to stop before the diagnosis was complete (there is no partial answer: the best
    explanation is the best over every applicable mistake)."""


def diagnose(renderer: Renderer, scene: Scene, model: LightingModel | None, student_frame: Frame, *,
             threshold: float, reference_frame: Frame | None = None, cache: FrameCache | None = None,
             mistakes: Iterable[Mistake] = MISTAKES, stop: Callable[[], bool] | None = None,
             differences: DifferenceCache | None = None, likely: Iterable[str] = ()) -> Diagnosis | None:
    """The known mistake that explains `student_frame` clearly better than the reference, or None.

    Renders every mistake of `mistakes` that applies to (scene, model) at the student image's size and
    applies the rule of this module's docstring. `reference_frame` (same size) saves a render. `stop` is asked
    before each variant; when it answers True, DiagnosisStopped is raised (a time bound: grader.grading.pipeline).
    `cache` keeps the variant frames, `differences` where they differ from the reference (module docstring).
    `likely`: ids of mistakes to try first (the student's other scenes' diagnoses). Once a variant explains the
    image, the others need only be compared as far as they could still be the best or an alternative to it, so
    finding it early saves work; the answer is the same in any order (ties go to the registry's order).
    """
    model = model or scene.default_model
    size = _size(student_frame)
    reference = reference_frame or variant_frame(renderer, scene, model, None, size, cache)
    if _size(reference) != size:
        raise ValueError(f"reference frame is {_size(reference)} but the student's is {size} (W, H)")
    with stage("diagnosis"):
        student, ref = student_frame.prepared(), reference.prepared()
        ref_plain, ref_tolerant = error_maps(ref, student)
        ref_fit = fit(ref, student, threshold=threshold, tolerant=ref_tolerant)
        if ref_fit.fraction_over_threshold <= PASS_FRACTION:
            return None
        ref_union = ref.coverage | student.coverage
        ref_over = (ref_tolerant > threshold) & ref_union
        ref_sum = float(np.sum(ref_tolerant[ref_union], dtype=np.float64))
        allowed = min(ERROR_RATIO * ref_fit.fraction_over_threshold, MAX_VARIANT_FRACTION)
        # the largest mean error a variant may have and still matter: explain the image (the rule) and, once one
        # does, be the best or within ALTERNATIVE_SLACK of the best so far (the best only gets better)
        allowed_error = ERROR_RATIO * ref_fit.tolerant_mean_error
        explaining: list[tuple[int, Mistake, _Fit]] = []  # (registry position, ...)
        applicable = _applicable(scene, model, mistakes)
        first = set(likely)
        for position in sorted(range(len(applicable)), key=lambda i: applicable[i].id not in first):
            mistake = applicable[position]
            if stop is not None and stop():
                raise DiagnosisStopped(f"stopped before the variant of {mistake.id}")
            key = variant_key(scene, model, mistake, size, renderer.settings)
            difference = block_against(key, partial(variant_frame, renderer, scene, model, mistake, size, cache),
                                       reference, differences)
            if difference is None:  # the variant looks exactly like the reference
                fit_ = _Fit(ref_fit.tolerant_mean_error, ref_fit.fraction_over_threshold)
            else:
                y0, y1, x0, x1 = difference.window
                # Outside the box the student fails against the variant where it fails against the reference:
                # a lower bound on the variant's failing fraction, exact enough to reject it (see the rule).
                union_box = difference.coverage | student.coverage[y0:y1, x0:x1]
                compared = ref_fit.pixels_compared - int(np.count_nonzero(ref_union[y0:y1, x0:x1])) \
                    + int(np.count_nonzero(union_box))
                over_outside = ref_fit.pixels_over_threshold - int(np.count_nonzero(ref_over[y0:y1, x0:x1]))
                if compared and over_outside / compared > allowed:
                    continue
                outside: list[float] = []  # the reference's error sum outside the box, once needed

                def ruled_out(low: np.ndarray) -> bool:
                    """`low` <= the tolerant error inside the box proves the variant cannot explain the image."""
                    if not compared:
                        return False
                    over = over_outside + int(np.count_nonzero((low > threshold) & union_box))
                    if over / compared > allowed:
                        return True
                    if not outside:
                        outside.append(ref_sum - float(np.sum(ref_tolerant[y0:y1, x0:x1][ref_union[y0:y1, x0:x1]],
                                                              dtype=np.float64)))
                    error = (outside[0] + float(np.sum(np.maximum(low, 0.0)[union_box], dtype=np.float64))) \
                        / compared
                    return error - _SUM_MARGIN > allowed_error

                # Inside it, two lower bounds of the tolerant error: the cheaper one uses only what is known
                # already (err(V, S) >= err(V, R) - err(R, S)); the other compares the student once
                # (grader.imaging.compare.tolerant_lower_bound). Both, and the tolerant map, need only the
                # variant's block (the first only its head: Difference).
                if ruled_out(difference.floor - ref_plain[y0:y1, x0:x1]):
                    continue
                block = difference.block
                if ruled_out(block_lower_bound(block, student)[0]):
                    continue
                f = block_fit(block, student, ref_tolerant, ref_union, threshold=threshold)
                fit_ = _Fit(f.tolerant_mean_error, f.fraction_over_threshold)
            if (fit_.error <= ERROR_RATIO * ref_fit.tolerant_mean_error
                    and fit_.fraction <= ERROR_RATIO * ref_fit.fraction_over_threshold
                    and fit_.fraction <= MAX_VARIANT_FRACTION):
                explaining.append((position, mistake, fit_))
                allowed_error = min(allowed_error, ALTERNATIVE_SLACK * fit_.error + 1e-9)
        if not explaining:
            return None
        ranked = [(m, f) for _, m, f in sorted(explaining, key=lambda item: item[0])]  # the registry's order
        best, best_fit = min(ranked, key=lambda item: item[1].error)  # min keeps the first of equal errors
        alternatives = tuple(m.id for m, f in ranked
                             if m is not best and f.error <= ALTERNATIVE_SLACK * best_fit.error + 1e-9)
        return Diagnosis(best.id, best.title, best.hint_for(scene, model),
                         error_vs_reference=ref_fit.tolerant_mean_error, error_vs_variant=best_fit.error,
                         fraction_over_threshold_vs_reference=ref_fit.fraction_over_threshold,
                         fraction_over_threshold_vs_variant=best_fit.fraction,
                         alternatives=alternatives)


def match_model(renderer: Renderer, scene: Scene, student_frame: Frame,
                models: Sequence[LightingModel | str] | None = None, *, threshold: float | None = None,
                cache: FrameCache | None = None) -> tuple[str, dict[str, float]]:
    """The reference lighting model whose image `student_frame` matches best.

    Returns (best model as "shading/specular", {model: edge-tolerant mean error}). `models` defaults to every
    model that makes a difference for the scene (grader.spec.scene.all_models); ties go to the first listed.
    """
    if models is None:
        models = all_models(scene.effects)
    parsed = [m if isinstance(m, LightingModel) else LightingModel.parse(m) for m in models]
    if not parsed:
        raise ValueError("match_model needs at least one lighting model")
    size = _size(student_frame)
    threshold = DEFAULT_THRESHOLD if threshold is None else threshold
    errors: dict[str, float] = {}
    for model in parsed:
        frame = variant_frame(renderer, scene, model, None, size, cache)
        errors.setdefault(str(model), _fit(frame, student_frame, threshold).error)
    best = min(errors, key=errors.__getitem__)
    return best, errors


__all__ = ["Diagnosis", "DiagnosisStopped", "Difference", "diagnose", "match_model", "variant_frame",
           "variant_difference", "block_against",
           "PASS_FRACTION", "ERROR_RATIO",
           "MAX_VARIANT_FRACTION", "ALTERNATIVE_SLACK"]
