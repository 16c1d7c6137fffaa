"""Compare a student's rendered image with the reference (pure numpy, no GL).

Inputs are float (H, W, 3) images in display units 0..1 (the values the framebuffer would show) plus
boolean (H, W) coverage masks derived from depth. "Compare what the student would see on screen":

* Both images are clipped to [0, 1] like an 8-bit framebuffer (the comparison itself stays float).
  Outside its coverage an image is background: colour 0, "uncovered".
* A covered student pixel with a NaN or +-Inf channel never passes: it gets the maximal error 1
  (and cannot serve as a match for a neighbour either). With ``penalise_out_of_range`` a covered
  pixel with a finite channel < 0 or > 1 is treated the same way; otherwise it is only counted.
* Plain error at p: ``err(A[p], B[p])`` with ``err(x, y) = max_c |x_c - y_c|``.
* Edge-tolerant error at p (after the position-deviation compare of the Khronos conformance suite):
  ``max(min_{q in N(p)} err(A[p], B[q]), min_{q in N(p)} err(B[p], A[q]))`` with N(p) the 3x3
  neighbourhood clamped to the image. It is symmetric in A and B.
* The reference is trusted: its non-finite values are only counted (NaN shows as 0).
* Statistics are taken over the union of both coverages (``pixels_compared``); coverage
  (silhouette) mismatches are reported on their own and do not enter the score.
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import asdict, dataclass
from functools import cached_property
from typing import Protocol

import numpy as np

from grader.core.errors import InputError
from grader.core.timing import stage

DEFAULT_THRESHOLD = 4.0 / 255.0
"""Default per-pixel tolerance in display units (4 steps of an 8-bit framebuffer)."""

_OFFSETS = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1))
_CENTRE = _OFFSETS.index((0, 0))
_UNMATCHABLE = np.float32(2.0)
"""Colour given to failing pixels: at distance >= 1 from every display colour in [0, 1]."""


class FractionOver(Protocol):
    """What score_scene reads of a comparison: Metrics, or a bench's own comparator's result."""

    @property
    def fraction_over_threshold(self) -> float: ...


@dataclass(frozen=True)
class Metrics:
    """Scalar results of one comparison; errors and thresholds are in display units 0..1.

    Errors and fractions are over the ``pixels_compared`` pixels covered in either image (0 when
    none is). ``*_abs_error`` is the plain per-pixel error, ``tolerant_*`` the edge-tolerant one;
    ``fraction_over_threshold`` counts tolerant error > ``threshold``. ``coverage_mismatch_*`` count
    pixels covered in exactly one image, ``tolerant_coverage_mismatch_*`` those not explained by a
    1-pixel shift. ``nan_pixels``, ``inf_pixels``, ``out_of_range_pixels`` classify covered student
    pixels (disjoint, in that priority). ``flip_mean`` is the FLIP map's mean over the whole frame
    (FLIP's own definition), ``flip_mean_covered`` its mean over the compared pixels; both are None
    when FLIP was not computed.
    """

    mean_abs_error: float
    max_abs_error: float
    tolerant_mean_error: float
    tolerant_max_error: float
    fraction_over_threshold: float
    pixels_over_threshold: int
    pixels_compared: int
    coverage_mismatch_pixels: int
    coverage_mismatch_fraction: float
    tolerant_coverage_mismatch_pixels: int
    tolerant_coverage_mismatch_fraction: float
    nan_pixels: int
    inf_pixels: int
    out_of_range_pixels: int
    out_of_range_penalised: bool
    reference_nonfinite_pixels: int
    flip_mean: float | None
    flip_mean_covered: float | None
    threshold: float

    def to_dict(self) -> dict[str, float | int | bool | None]:
        """JSON-ready plain Python values (flip_* are None when FLIP was not computed)."""
        return asdict(self)


@dataclass(frozen=True, eq=False)
class Comparison:
    """Metrics plus the per-pixel maps, all (H, W) float32, for report images."""

    metrics: Metrics
    error_map: np.ndarray
    tolerant_error_map: np.ndarray
    flip_map: np.ndarray | None
    coverage_mismatch_map: np.ndarray
    """Bool (H, W): coverage differs and no covered pixel of the other image is within 1 pixel."""


@dataclass(frozen=True, eq=False)
class _Screen:
    """One image as shown on screen, planar (3, H, W) with background 0, plus covered-pixel masks.

    ``padded`` is edge-padded by _PAD pixels; the padding is filled only by _ready_for_matching.
    """

    padded: np.ndarray
    coverage: np.ndarray
    nan: np.ndarray
    inf: np.ndarray
    out_of_range: np.ndarray

    @property
    def shown(self) -> np.ndarray:
        """(3, H, W) view of the displayed colours."""
        return _interior(self.padded)


def compare(reference_rgb: np.ndarray, reference_coverage: np.ndarray,
            student_rgb: np.ndarray, student_coverage: np.ndarray, *,
            threshold: float = DEFAULT_THRESHOLD, penalise_out_of_range: bool = False,
            with_flip: bool = True) -> Comparison:
    """Compare the student's image with the reference; see the module docstring for the rules.

    ``threshold`` is the per-pixel tolerance in display units (0..1) used for
    ``fraction_over_threshold``: a pixel fails when its tolerant error is > threshold.
    """
    threshold = _check_threshold(threshold)
    reference_rgb, reference_coverage = _check_image(reference_rgb, reference_coverage, "reference")
    student_rgb, student_coverage = _check_image(student_rgb, student_coverage, "student")
    if student_rgb.shape != reference_rgb.shape:
        raise InputError(f"student image is {student_rgb.shape[:2]} but the reference is "
                         f"{reference_rgb.shape[:2]} (H, W)", field="student_rgb")
    failing = STUDENT_PENALISED if penalise_out_of_range else STUDENT
    return compare_prepared(_prepare(reference_rgb, reference_coverage, REFERENCE),
                            _prepare(student_rgb, student_coverage, failing),
                            threshold=threshold, with_flip=with_flip)


# --- prepared images: one image compared with many ---------------------------------------------------

REFERENCE = "reference"
"""Failing mode of a trusted image: nothing fails (NaN shows as 0); how compare() treats the reference."""
STUDENT = "student"
"""A covered NaN or +-Inf pixel fails (matches nothing); how compare() treats the student."""
STUDENT_PENALISED = "student-penalised"
"""As STUDENT, and covered finite pixels outside [0, 1] fail too (``penalise_out_of_range``)."""
_MODES = (REFERENCE, STUDENT, STUDENT_PENALISED)


@dataclass(frozen=True, eq=False)
class PreparedImage:
    """An image made ready once for any number of comparisons: what compare() computes per call for
    each of its images (screen colours, covered-pixel classes, edge padding, failing pixels made
    unmatchable). Build with :func:`prepare`; compare with :func:`compare_prepared`,
    :func:`error_maps` and :func:`fit`.
    """

    screen: _Screen
    mode: str
    failing: np.ndarray | None
    """Bool (H, W) of the pixels made unmatchable, or None."""
    failing_colours: np.ndarray | None
    """(3, n) their screen colours before that (FLIP compares what is on screen)."""

    @property
    def coverage(self) -> np.ndarray:
        return self.screen.coverage

    @property
    def shape(self) -> tuple[int, int]:
        return self.screen.coverage.shape

    @cached_property
    def covered_box(self) -> tuple[int, int, int, int] | None:
        """The smallest window (y0, y1, x0, x1) holding every covered pixel, or None."""
        return _box(self.coverage)

    @cached_property
    def flip_input(self) -> np.ndarray:
        """(H, W, 3) float32 C-contiguous: the screen colours, what FLIP is given."""
        shown = self.screen.shown
        if self.failing is not None:
            shown = shown.copy()
            shown[:, self.failing] = self.failing_colours
        return np.ascontiguousarray(shown.transpose(1, 2, 0))


@dataclass(frozen=True)
class Fit:
    """The tolerant statistics compare() reports, from one tolerant error map."""

    tolerant_mean_error: float
    fraction_over_threshold: float
    pixels_over_threshold: int
    pixels_compared: int


def prepare(rgb: np.ndarray, coverage: np.ndarray, mode: str = REFERENCE) -> PreparedImage:
    """`rgb` (H, W, 3) and `coverage` (H, W) ready for comparisons in role `mode` (REFERENCE, STUDENT or
    STUDENT_PENALISED: which pixels fail, as compare() decides for its reference and student)."""
    rgb, coverage = _check_image(rgb, coverage, "image")
    return _prepare(rgb, coverage, mode)


def _prepare(rgb: np.ndarray, coverage: np.ndarray, mode: str) -> PreparedImage:
    if mode not in _MODES:
        raise ValueError(f"unknown mode {mode!r}: expected one of {_MODES}")
    with stage("compare"):
        screen = _screen(rgb, coverage)
        failing = colours = None
        if mode != REFERENCE:
            failing = screen.nan | screen.inf
            if mode == STUDENT_PENALISED:
                failing = failing | screen.out_of_range
            if failing.any():
                colours = screen.shown[:, failing]
            else:
                failing = None
        _ready_for_matching(screen.padded, failing)
        return PreparedImage(screen, mode, failing, colours)


def with_mode(image: PreparedImage, mode: str) -> PreparedImage:
    """`image` prepared for role `mode` without preparing it again: the same buffers when no pixel of it fails
    in either role; else a copy of its screen made ready for `mode` (its pixels' classes are kept, not found
    again) -- either way what prepare() of the image's colours gives for `mode`, bit for bit."""
    if mode not in _MODES:
        raise ValueError(f"unknown mode {mode!r}: expected one of {_MODES}")
    if mode == image.mode:
        return image
    screen = image.screen
    failing = None
    if mode != REFERENCE:
        failing = screen.nan | screen.inf
        if mode == STUDENT_PENALISED:
            failing = failing | screen.out_of_range
        if not failing.any():
            failing = None
    if image.failing is None and failing is None:
        return dataclasses.replace(image, mode=mode)
    with stage("compare"):
        padded = screen.padded.copy()
        if image.failing is not None:  # the colours on screen before they were made unmatchable
            _interior(padded)[:, image.failing] = image.failing_colours
        colours = _interior(padded)[:, failing] if failing is not None else None
        _ready_for_matching(padded, failing)
        return PreparedImage(dataclasses.replace(screen, padded=padded), mode, failing, colours)


def compare_prepared(reference: PreparedImage, student: PreparedImage, *, threshold: float = DEFAULT_THRESHOLD,
                     with_flip: bool = True, tolerant: np.ndarray | None = None,
                     plain: np.ndarray | None = None) -> Comparison:
    """compare() of two prepared images (the student prepared as STUDENT, or STUDENT_PENALISED for
    ``penalise_out_of_range``). `tolerant` and `plain`, when given, are this pair's maps from
    :func:`tolerant_map` / :func:`error_maps` (saves computing them again)."""
    threshold = _check_threshold(threshold)
    if reference.shape != student.shape:
        raise InputError(f"student image is {student.shape} but the reference is {reference.shape} (H, W)",
                         field="student_rgb")
    if student.mode == REFERENCE:
        raise ValueError("compare_prepared: the student image must be prepared as STUDENT or STUDENT_PENALISED")
    ref, stu = reference.screen, student.screen
    flip_map = _flip_map(reference, student) if with_flip else None
    with stage("compare"):
        if tolerant is None or plain is None:
            plain, tolerant = error_maps(reference, student)
        mismatch = tolerant_coverage_mismatch(ref.coverage, stu.coverage)
        metrics = _metrics(ref, stu, plain, tolerant, mismatch, flip_map, threshold=threshold,
                           penalise_out_of_range=student.mode == STUDENT_PENALISED)
        return Comparison(metrics, plain, tolerant, flip_map, mismatch)


def error_maps(a: PreparedImage, b: PreparedImage,
               window: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(plain, tolerant) error maps of two prepared images, as compare() computes them.

    `window` = (y0, y1, x0, x1) computes only that block of both maps (shape (y1 - y0, x1 - x0)); its
    values are exactly the full maps' there (each pixel reads its real 3x3 neighbourhood).
    """
    if a.shape != b.shape:
        raise ValueError(f"images differ in size: {a.shape} and {b.shape}")
    if window is None:
        pairs = _MAPS.setdefault(a.screen, weakref.WeakKeyDictionary())
        maps = pairs.get(b.screen)
        if maps is None:
            maps = pairs[b.screen] = _error_maps(a, b)
            for m in maps:
                m.flags.writeable = False  # shared by every caller of this pair
        return maps
    return _error_maps(a, b, window)


def known_fit(a: PreparedImage, b: PreparedImage, *, threshold: float = DEFAULT_THRESHOLD) -> Fit | None:
    """fit(a, b) when their full error maps are known already (error_maps memoises them), else None: no map is
    computed."""
    pairs = _MAPS.get(a.screen)
    maps = None if pairs is None else pairs.get(b.screen)
    return None if maps is None else fit(a, b, threshold=threshold, tolerant=maps[1])


def error_maps_like(a: PreparedImage, b: PreparedImage, like: PreparedImage,
                    box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """error_maps(a, b), the same values, from error_maps(like, b) where `a` and `like` differ only inside `box`
    (difference_box(a, like)): only the box is computed, the rest copied; memoised as error_maps(a, b) is."""
    pairs = _MAPS.setdefault(a.screen, weakref.WeakKeyDictionary())
    maps = pairs.get(b.screen)
    if maps is None:
        y0, y1, x0, x1 = box
        plain, tolerant = (m.copy() for m in error_maps(like, b))
        plain[y0:y1, x0:x1], tolerant[y0:y1, x0:x1] = error_maps(a, b, box)
        plain.flags.writeable = tolerant.flags.writeable = False
        maps = pairs[b.screen] = (plain, tolerant)
    return maps


_MAPS: weakref.WeakKeyDictionary[_Screen, weakref.WeakKeyDictionary] = weakref.WeakKeyDictionary()
"""Full error maps per pair of prepared screens (memoised: the score's comparison, the diagnosis's reference
fit and model matching all ask for the student against the same reference). Read-only arrays."""


def _error_maps(a: PreparedImage, b: PreparedImage,
                window: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    with stage("compare"):
        height, width = a.shape
        if window is None:
            # Outside both coverages both images are background (0): both errors are 0 there.
            box = _hull(a.covered_box, b.covered_box)
            if box == (0, height, 0, width):
                return _pixel_errors(a.screen.padded, b.screen.padded)
            plain, tolerant = np.zeros((2, height, width), dtype=np.float32)
            if box is not None:
                y0, y1, x0, x1 = box
                plain[y0:y1, x0:x1], tolerant[y0:y1, x0:x1] = _pixel_errors(_window(a.screen.padded, box),
                                                                            _window(b.screen.padded, box))
            return plain, tolerant
        y0, y1, x0, x1 = window
        if not (0 <= y0 < y1 <= height and 0 <= x0 < x1 <= width):
            raise ValueError(f"window {window} is empty or outside the {height}x{width} image")
        return _pixel_errors(_window(a.screen.padded, window), _window(b.screen.padded, window))


def tolerant_map(a: PreparedImage, b: PreparedImage,
                 window: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """The edge-tolerant error map of two prepared images (or its `window`, see :func:`error_maps`)."""
    return error_maps(a, b, window)[1]


def fit(a: PreparedImage, b: PreparedImage, *, threshold: float = DEFAULT_THRESHOLD,
        tolerant: np.ndarray | None = None) -> Fit:
    """compare()'s tolerant_mean_error, fraction_over_threshold and counts for a (reference role) and b
    (student role), exactly; `tolerant` is their tolerant map if already computed."""
    threshold = _check_threshold(threshold)
    if tolerant is None:
        tolerant = tolerant_map(a, b)
    return fit_map(tolerant, a.coverage | b.coverage, threshold=threshold)


def fit_map(tolerant: np.ndarray, union: np.ndarray, *, threshold: float = DEFAULT_THRESHOLD) -> Fit:
    """fit() from a tolerant map and the union of the two coverages (the pixels compared)."""
    threshold = _check_threshold(threshold)
    with stage("compare"):
        compared = int(np.count_nonzero(union))
        over = int(np.count_nonzero((tolerant > threshold) & union))
        return Fit(_mean(tolerant, union), _fraction(over, compared), over, compared)


ROUNDING_MARGIN = 1e-6
"""Display units a float32 lower bound is lowered by, so that rounding never lifts it above the exact value."""


def tolerant_lower_bound(reference: PreparedImage, student: PreparedImage,
                         window: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(lower bound, plain error) maps of the tolerant error of `student` against `reference`, cheaply (or
    their `window`, see :func:`error_maps`); the plain error is an upper bound of it.

    For every pixel q of the neighbourhood, err(S[p], R[q]) >= err(S[p], R[p]) - err(R[p], R[q]) (err is a
    max-norm), so the tolerant error is at least the plain error minus the reference's own variation over
    the 3x3 (:func:`variation`, computed once per reference and window), lowered by ROUNDING_MARGIN.
    """
    if reference.shape != student.shape:
        raise ValueError(f"images differ in size: {reference.shape} and {student.shape}")
    with stage("compare"):
        ref, stu, var = reference.screen.shown, student.screen.shown, variation(reference, window)
        if window is not None:
            y0, y1, x0, x1 = window
            ref, stu = ref[:, y0:y1, x0:x1], stu[:, y0:y1, x0:x1]
        return _lower_bound(ref, stu, var)


def _lower_bound(ref: np.ndarray, stu: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # plane by plane through one scratch plane: a whole image's bound in 0.26 ms instead of 0.83 (a 3-plane
    # temporary is fresh memory every call), the same values
    plain = np.subtract(ref[0], stu[0])
    np.abs(plain, out=plain)
    scratch = np.empty_like(plain)
    for c in (1, 2):
        np.subtract(ref[c], stu[c], out=scratch)
        np.abs(scratch, out=scratch)
        np.maximum(plain, scratch, out=plain)
    np.minimum(plain, 1.0, out=plain)
    low = np.add(var, np.float32(ROUNDING_MARGIN), out=scratch)
    np.subtract(plain, low, out=low)
    np.maximum(low, 0.0, out=low)
    return low, plain


def difference_floor(a: PreparedImage, b: PreparedImage, window: tuple[int, int, int, int]) -> np.ndarray:
    """err(a, b) - variation(a) - ROUNDING_MARGIN over `window`, memoised per pair and window (it needs no third
    image): for any image S, tolerant(a, S) >= this - plain(b, S), since err(a, S) >= err(a, b) - err(b, S)
    (see tolerant_lower_bound). Read-only."""
    memo = _FLOORS.setdefault(a, weakref.WeakKeyDictionary()).setdefault(b, {})
    floor = memo.get(window)
    if floor is None:
        with stage("compare"):
            y0, y1, x0, x1 = window
            floor = _floor(a.screen.shown[:, y0:y1, x0:x1], b.screen.shown[:, y0:y1, x0:x1], variation(a, window))
            floor.flags.writeable = False
            memo[window] = floor
    return floor


def _floor(a_shown: np.ndarray, b_shown: np.ndarray, a_variation: np.ndarray) -> np.ndarray:
    d = np.abs(a_shown - b_shown)
    floor = np.maximum(np.maximum(d[0], d[1]), d[2])
    floor -= a_variation + np.float32(ROUNDING_MARGIN)
    return floor


@dataclass(frozen=True)
class Block:
    """What the comparisons of one block `window` (y0, y1, x0, x1) of a prepared image (reference role) read:
    its padded planes there (the block and _PAD pixels of its real surroundings, as _window copies them), its
    coverage and its variation. The block functions below give exactly what the whole image gives in the
    window; a Block is plain arrays (`arrays()`), so it can be stored and read without the image."""

    window: tuple[int, int, int, int]
    padded: np.ndarray
    """(3, h + 2 _PAD, w + 2 _PAD) float32."""
    coverage: np.ndarray
    """(h, w) bool."""
    variation: np.ndarray
    """(h, w) float32: variation() of the image in the window."""

    @classmethod
    def of(cls, image: PreparedImage, window: tuple[int, int, int, int]) -> Block:
        if image.mode != REFERENCE:
            raise ValueError("a Block is of an image prepared in the reference role")
        y0, y1, x0, x1 = window
        return cls(window, _window(image.screen.padded, window)[:, :-1], image.coverage[y0:y1, x0:x1].copy(),
                   np.array(variation(image, window)))

    @property
    def shown(self) -> np.ndarray:
        return self.padded[:, _PAD:-_PAD, _PAD:-_PAD]

    def arrays(self) -> dict[str, np.ndarray]:
        return {"window": np.array(self.window, np.int64), "padded": self.padded, "coverage": self.coverage,
                "variation": self.variation}

    @classmethod
    def of_arrays(cls, arrays: dict[str, np.ndarray], shape: tuple[int, int]) -> Block | None:
        """The block `arrays()` gave, or None when they do not describe a block of an image of `shape`."""
        try:
            window, padded = arrays["window"], arrays["padded"]
            coverage, var = arrays["coverage"], arrays["variation"]
        except KeyError:
            return None
        if window.shape != (4,):
            return None
        y0, y1, x0, x1 = (int(v) for v in window)
        h, w = y1 - y0, x1 - x0
        if not (0 <= y0 < y1 <= shape[0] and 0 <= x0 < x1 <= shape[1]) or \
                padded.shape != (3, h + 2 * _PAD, w + 2 * _PAD) or padded.dtype != np.float32 or \
                coverage.shape != (h, w) or coverage.dtype != bool or var.shape != (h, w) or var.dtype != np.float32:
            return None
        return cls((y0, y1, x0, x1), padded, coverage, var)


def block_floor(block: Block, other: PreparedImage) -> np.ndarray:
    """difference_floor(image, other, block.window) from the block."""
    y0, y1, x0, x1 = block.window
    with stage("compare"):
        return _floor(block.shown, other.screen.shown[:, y0:y1, x0:x1], block.variation)


def block_lower_bound(block: Block, student: PreparedImage) -> tuple[np.ndarray, np.ndarray]:
    """tolerant_lower_bound(image, student, block.window) from the block: (lower bound, plain error)."""
    y0, y1, x0, x1 = block.window
    with stage("compare"):
        return _lower_bound(block.shown, student.screen.shown[:, y0:y1, x0:x1], block.variation)


def block_union(block: Block, student: PreparedImage, union: np.ndarray) -> np.ndarray:
    """The coverage union of the image and `student`, from `union`, that of an image it equals outside the block."""
    y0, y1, x0, x1 = block.window
    out = union.copy()
    out[y0:y1, x0:x1] = block.coverage | student.coverage[y0:y1, x0:x1]
    return out


def block_fit(block: Block, student: PreparedImage, tolerant: np.ndarray, union: np.ndarray, *,
              threshold: float = DEFAULT_THRESHOLD) -> Fit:
    """fit(image, student) from the block, given `tolerant` and `union`: the student's tolerant map against an
    image the block's image equals outside the block (difference_box: its 3x3 neighbourhoods included), and
    their coverage union."""
    y0, y1, x0, x1 = block.window
    full = tolerant.copy()
    full[y0:y1, x0:x1] = block_tolerant_map(block, student)
    return fit_map(full, block_union(block, student, union), threshold=threshold)


def block_tolerant_map(block: Block, student: PreparedImage) -> np.ndarray:
    """tolerant_map(image, student, block.window) from the block."""
    y0, y1, x0, x1 = block.window
    with stage("compare"):
        padded = _padded_planes(y1 - y0, x1 - x0)
        np.copyto(padded[:, :-1], block.padded)
        return _pixel_errors(padded, _window(student.screen.padded, block.window))[1]


_FLOORS: weakref.WeakKeyDictionary[PreparedImage, weakref.WeakKeyDictionary] = weakref.WeakKeyDictionary()


def tolerant_mean_bounds(reference: PreparedImage, student: PreparedImage) -> tuple[float, float]:
    """Cheap (low, high) bounds on fit(reference, student).tolerant_mean_error (see tolerant_lower_bound)."""
    return BoundSums.of(reference, student).bounds()


def _mean_bounds(low_sum: float, plain_sum: float, compared: int) -> tuple[float, float]:
    """(low, high) mean error bounds from the sums of the lower-bound and plain maps over `compared` pixels."""
    if not compared:
        return 0.0, ROUNDING_MARGIN
    return max(low_sum / compared - ROUNDING_MARGIN, 0.0), plain_sum / compared + ROUNDING_MARGIN


@dataclass(frozen=True)
class BoundSums:
    """tolerant_lower_bound's maps of a (reference, student) pair and their sums over the pair's coverage union:
    what block_mean_bounds starts from for images that equal the reference outside a block."""

    low: np.ndarray
    plain: np.ndarray
    union: np.ndarray
    low_sum: float
    plain_sum: float
    compared: int

    @classmethod
    def of(cls, reference: PreparedImage, student: PreparedImage) -> BoundSums:
        low, plain = tolerant_lower_bound(reference, student)
        union = reference.coverage | student.coverage
        with stage("compare"):
            return cls(low, plain, union, _sum(low, union), _sum(plain, union), int(np.count_nonzero(union)))

    def bounds(self) -> tuple[float, float]:
        """tolerant_mean_bounds of the pair itself."""
        return _mean_bounds(self.low_sum, self.plain_sum, self.compared)


def block_mean_bounds(block: Block, student: PreparedImage, sums: BoundSums) -> tuple[float, float]:
    """tolerant_mean_bounds of the block's image against `student`, where that image equals `sums`' reference
    outside the block (as in block_fit), from the window alone: the sums outside it are `sums`' less the window's.
    Their float64 rounding (about 1e-16 of a sum of at most an image's pixels) is far inside ROUNDING_MARGIN, so
    these are bounds of the exact mean as tolerant_mean_bounds' are."""
    y0, y1, x0, x1 = block.window
    low, plain = block_lower_bound(block, student)
    with stage("compare"):
        before = sums.union[y0:y1, x0:x1]
        after = block.coverage | student.coverage[y0:y1, x0:x1]
        compared = sums.compared - int(np.count_nonzero(before)) + int(np.count_nonzero(after))
        low_sum = sums.low_sum - _sum(sums.low[y0:y1, x0:x1], before) + _sum(low, after)
        plain_sum = sums.plain_sum - _sum(sums.plain[y0:y1, x0:x1], before) + _sum(plain, after)
        return _mean_bounds(low_sum, plain_sum, compared)


_VARIATIONS: weakref.WeakKeyDictionary[_Screen, dict] = weakref.WeakKeyDictionary()
"""variation() per screen (an image prepared for two roles shares one when no pixel fails) and window."""


def variation(image: PreparedImage, window: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """(H, W) float32: max over the 3x3 neighbourhood q of err(X[p], X[q]) on the matching-ready image (or its
    `window` (y0, y1, x0, x1): exactly the full map's values there). Memoised per image (its screen) and window;
    read-only.

    Computed as ``max(max_q X[q] - X[p], X[p] - min_q X[q])`` per channel, the 3x3 max and min separable: the
    same float32 values as the maximum of ``|X[p] - X[q]|`` over the neighbours (rounding is monotone, so the
    largest rounded difference is the rounded difference of the extreme neighbour), in a third of the work."""
    memo = _VARIATIONS.setdefault(image.screen, {})
    full = memo.get(None)
    if full is not None:
        if window is None:
            return full
        y0, y1, x0, x1 = window
        return full[y0:y1, x0:x1]
    height, width = image.shape
    key = None if window is None or window == (0, height, 0, width) else window
    v = memo.get(key)
    if v is None:
        with stage("compare"):
            v = _variation(image.screen.padded, key) if key is not None else _full_variation(image)
        v.flags.writeable = False
        memo[key] = v
    return v


def _full_variation(image: PreparedImage) -> np.ndarray:
    """variation() of the whole image, computed over its covered box and a 1-pixel ring: elsewhere every pixel of
    a 3x3 is background (0 on screen, edge padding included), so the variation there is 0."""
    height, width = image.shape
    box = image.covered_box
    v = np.zeros((height, width), np.float32)
    if box is not None:
        y0, y1, x0, x1 = max(box[0] - 1, 0), min(box[1] + 1, height), max(box[2] - 1, 0), min(box[3] + 1, width)
        v[y0:y1, x0:x1] = _variation(image.screen.padded, (y0, y1, x0, x1))
    return v


def _variation(padded: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
    y0, y1, x0, x1 = window
    block = padded[:, _PAD + y0 - 1:_PAD + y1 + 1, _PAD + x0 - 1:_PAD + x1 + 1]  # the window and its 1-px ring
    centre = block[:, 1:-1, 1:-1]
    rows = np.maximum(block[:, :, :-2], block[:, :, 1:-1])
    np.maximum(rows, block[:, :, 2:], out=rows)
    high = np.maximum(rows[:, :-2], rows[:, 1:-1])
    np.maximum(high, rows[:, 2:], out=high)
    np.minimum(block[:, :, :-2], block[:, :, 1:-1], out=rows)
    np.minimum(rows, block[:, :, 2:], out=rows)
    low = np.minimum(rows[:, :-2], rows[:, 1:-1])
    np.minimum(low, rows[:, 2:], out=low)
    np.subtract(high, centre, out=high)
    np.subtract(centre, low, out=low)
    np.maximum(high, low, out=high)
    v = np.maximum(high[0], high[1])
    np.maximum(v, high[2], out=v)
    return v


_BOXES: weakref.WeakKeyDictionary[PreparedImage, weakref.WeakKeyDictionary] = weakref.WeakKeyDictionary()


def difference_box(a: PreparedImage, b: PreparedImage) -> tuple[int, int, int, int] | None:
    """The smallest window (y0, y1, x0, x1) outside which any third image's error maps against `a`
    equal its maps against `b` (None: everywhere): the pixels where `a` and `b` differ on screen or in
    coverage, grown by the 3x3 neighbourhood a tolerant error reads. Memoised per pair (prepared images
    do not change)."""
    if a.shape != b.shape:
        raise ValueError(f"images differ in size: {a.shape} and {b.shape}")
    boxes = _BOXES.setdefault(a, weakref.WeakKeyDictionary())
    if b not in boxes:
        boxes[b] = _difference_box(a, b)
    return boxes[b]


def _difference_box(a: PreparedImage, b: PreparedImage) -> tuple[int, int, int, int] | None:
    with stage("compare"):
        differs = _any_plane(np.not_equal(a.screen.shown, b.screen.shown)) | np.not_equal(a.coverage, b.coverage)
    rows, cols = np.flatnonzero(differs.any(axis=1)), np.flatnonzero(differs.any(axis=0))
    if rows.size == 0:
        return None
    height, width = a.shape
    return (max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, height),
            max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, width))


def score_scene(metrics: FractionOver, *, pass_fraction: float = 0.002,
                fail_fraction: float = 0.30) -> float:
    """Score one scene in [0, 100] from the fraction f of compared pixels over the threshold.

    score = 100                                        if f <= pass_fraction
          = 0                                          if f >= fail_fraction
          = 100 * (fail_fraction - f) / (fail_fraction - pass_fraction)   otherwise (partial credit)

    rounded to 2 decimals. NaN/Inf pixels (and out-of-range ones when penalised) already count in f
    as failing pixels; coverage mismatches only count through the colours they change.
    """
    if not (0.0 <= pass_fraction < fail_fraction <= 1.0):
        raise ValueError(f"need 0 <= pass_fraction < fail_fraction <= 1, "
                         f"got {pass_fraction}, {fail_fraction}")
    f = metrics.fraction_over_threshold
    if f <= pass_fraction:
        return 100.0
    if f >= fail_fraction:
        return 0.0
    return round(100.0 * (fail_fraction - f) / (fail_fraction - pass_fraction), 2)


def tolerant_error(a_rgb: np.ndarray, b_rgb: np.ndarray) -> np.ndarray:
    """Edge-tolerant error map (H, W) float32 of two (H, W, 3) images in [0, 1]; symmetric."""
    a_rgb, b_rgb = np.asarray(a_rgb, dtype=np.float32), np.asarray(b_rgb, dtype=np.float32)
    if a_rgb.shape != b_rgb.shape or a_rgb.ndim != 3 or a_rgb.shape[2] != 3:
        raise ValueError(f"need two (H, W, 3) images of one shape, got {a_rgb.shape} {b_rgb.shape}")
    if not all(rgb.min() >= 0.0 and rgb.max() <= 1.0 for rgb in (a_rgb, b_rgb)):
        raise ValueError("tolerant_error needs finite values in [0, 1]; compare() handles the rest")
    buffers = []
    for rgb in (a_rgb, b_rgb):
        padded = _padded_planes(*np.shape(rgb)[:2])
        np.copyto(_interior(padded), np.asarray(rgb, dtype=np.float32).transpose(2, 0, 1))
        buffers.append(_ready_for_matching(padded, None))
    return _pixel_errors(*buffers)[1]


def coverage_mismatch(a_coverage: np.ndarray, b_coverage: np.ndarray) -> np.ndarray:
    """Bool (H, W): pixels covered in exactly one of the two masks (no tolerance)."""
    return np.not_equal(a_coverage, b_coverage)


def tolerant_coverage_mismatch(a_coverage: np.ndarray, b_coverage: np.ndarray) -> np.ndarray:
    """Bool (H, W): covered pixels with no covered pixel of the other mask in their 3x3."""
    return (a_coverage & ~_dilate3x3(b_coverage)) | (b_coverage & ~_dilate3x3(a_coverage))


# --- implementation -------------------------------------------------------------------------------

_PAD = 2
"""Edge padding of the planar working buffers: B is read 2 pixels beyond the image (see below)."""
_STRIP_ROWS = 64
"""Rows per strip in _pixel_errors: keeps the working set in L2 cache."""


def _pixel_errors(a_padded: np.ndarray, b_padded: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(plain, tolerant) error maps (H, W) float32, capped at 1, of two padded planar buffers.

    For each 3x3 offset e one channel-max difference map G_e[r] = err(A1[r], B2[r + 1 + e]) is
    computed over A's 1-pixel padded grid (A1, B2: the images edge-padded by 1 and 2 pixels).
    Both directions read the same map: A[p] against B[p + e] is G_e[p + 1], and B[p] against
    A[p - e] is G_e[p + 1 - e]. Edge padding only repeats in-image neighbours.

    Speed: work runs in row strips (cache) folding each G_e into two running minima, and every
    array is addressed flat with the buffers' row pitch, so each ufunc call streams one contiguous
    range per plane; the few wrap-around columns this computes are dropped at the end.
    """
    _, height, width = _interior(a_padded).shape
    pitch = a_padded.shape[2]
    a_flat, b_flat = a_padded.reshape(3, -1), b_padded.reshape(3, -1)
    plain = np.empty(height * pitch, dtype=np.float32)
    a_to_b = np.empty(height * pitch, dtype=np.float32)
    b_to_a = np.empty(height * pitch, dtype=np.float32)
    g_size = (_STRIP_ROWS + 2) * pitch + 2
    diff_buffer = np.empty((3, g_size), dtype=np.float32)
    g_buffer = np.empty(g_size, dtype=np.float32)
    for y0 in range(0, height, _STRIP_ROWS):
        n = min(_STRIP_ROWS, height - y0)
        size = (n + 2) * pitch + 2              # G over rows y0 .. y0 + n + 1 (+2 for windows)
        diff, g = diff_buffer[:, :size], g_buffer[:size]
        a_start = (y0 + 1) * pitch + 1
        out = slice(y0 * pitch, (y0 + n) * pitch)
        for k, (dy, dx) in enumerate(_OFFSETS):
            b_start = a_start + dy * pitch + dx
            np.subtract(a_flat[:, a_start:a_start + size], b_flat[:, b_start:b_start + size],
                        out=diff)
            np.abs(diff, out=diff)
            np.maximum(diff[0], diff[1], out=g)
            np.maximum(g, diff[2], out=g)
            _fold_min(a_to_b[out], g[pitch + 1:pitch + 1 + n * pitch], first=k == 0)
            w = (1 - dy) * pitch + 1 - dx
            _fold_min(b_to_a[out], g[w:w + n * pitch], first=k == 0)
            if k == _CENTRE:
                np.copyto(plain[out], g[pitch + 1:pitch + 1 + n * pitch])
    tolerant = np.maximum(a_to_b, b_to_a, out=a_to_b)
    return _crop_capped(plain, height, pitch, width), _crop_capped(tolerant, height, pitch, width)


def _fold_min(running: np.ndarray, values: np.ndarray, *, first: bool) -> None:
    if first:
        np.copyto(running, values)
    else:
        np.minimum(running, values, out=running)


def _crop_capped(flat: np.ndarray, height: int, pitch: int, width: int) -> np.ndarray:
    return np.minimum(flat.reshape(height, pitch)[:, :width], 1.0)


def _padded_planes(height: int, width: int) -> np.ndarray:
    """Planar buffer with _PAD pixels of edge padding, plus one spare zero row for flat reads."""
    padded = np.empty((3, height + 2 * _PAD + 1, width + 2 * _PAD), dtype=np.float32)
    padded[:, -1] = 0.0
    return padded


def _box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return None
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _hull(a: tuple[int, int, int, int] | None, b: tuple[int, int, int, int] | None):
    if a is None or b is None:
        return a or b
    return min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])


def _interior(padded: np.ndarray) -> np.ndarray:
    return padded[:, _PAD:-_PAD - 1, _PAD:-_PAD]


def _window(padded: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
    """A matching-ready padded buffer of an image block, copied with its real surroundings as padding."""
    y0, y1, x0, x1 = window
    out = _padded_planes(y1 - y0, x1 - x0)
    np.copyto(out[:, :-1], padded[:, y0:y1 + 2 * _PAD, x0:x1 + 2 * _PAD])
    return out


def _ready_for_matching(padded: np.ndarray, failing: np.ndarray | None) -> np.ndarray:
    """In place: give failing pixels an unmatchable colour, then fill the edge padding."""
    if failing is not None and failing.any():
        _interior(padded)[:, failing] = _UNMATCHABLE
    bottom = padded.shape[1] - 1 - _PAD             # first padding row below the image
    padded[:, :_PAD, _PAD:-_PAD] = padded[:, _PAD:_PAD + 1, _PAD:-_PAD]
    padded[:, bottom:-1, _PAD:-_PAD] = padded[:, bottom - 1:bottom, _PAD:-_PAD]
    padded[:, :-1, :_PAD] = padded[:, :-1, _PAD:_PAD + 1]
    padded[:, :-1, -_PAD:] = padded[:, :-1, -_PAD - 1:-_PAD]
    return padded


def _dilate3x3(mask: np.ndarray) -> np.ndarray:
    padded = np.pad(mask, 1, constant_values=False)
    rows = padded[:-2] | padded[1:-1] | padded[2:]
    return rows[:, :-2] | rows[:, 1:-1] | rows[:, 2:]


def _check_threshold(threshold: float) -> float:
    threshold = float(threshold)
    if not (0.0 <= threshold <= 1.0):
        raise ValueError(f"threshold is in display units and must be in [0, 1], got {threshold}")
    return threshold


def _check_image(rgb: np.ndarray, coverage: np.ndarray,
                 name: str) -> tuple[np.ndarray, np.ndarray]:
    rgb = np.asarray(rgb, dtype=np.float32)
    coverage = np.asarray(coverage)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise InputError(f"expected a non-empty (H, W, 3) image, got shape {rgb.shape}",
                         field=f"{name}_rgb")
    if coverage.shape != rgb.shape[:2]:
        raise InputError(f"coverage shape {coverage.shape} does not match image {rgb.shape[:2]}",
                         field=f"{name}_coverage")
    return rgb, coverage.astype(bool, copy=False)


def _screen(rgb: np.ndarray, coverage: np.ndarray) -> _Screen:
    """Clip to [0, 1] (NaN -> 0), blank the background, and classify the covered pixels."""
    padded = _padded_planes(*coverage.shape)
    shown = _interior(padded)
    np.copyto(shown, rgb.transpose(2, 0, 1))  # planar from here on: contiguous rows per channel
    none = np.zeros(coverage.shape, dtype=bool)
    nan, inf, out_of_range = none, none, none
    lo, hi = shown.min(), shown.max()         # NaN propagates: "in range" also means finite
    if not (lo >= 0.0 and hi <= 1.0):
        nan, inf, out_of_range = _classify(shown, coverage,
                                           finite=bool(np.isfinite(lo) and np.isfinite(hi)))
        np.clip(shown, 0.0, 1.0, out=shown)
        if np.isnan(lo):
            np.nan_to_num(shown, copy=False, nan=0.0)
    if not coverage.all():
        np.copyto(shown, 0.0, where=~coverage)
    return _Screen(padded, coverage, nan, inf, out_of_range)


def _classify(channels: np.ndarray, coverage: np.ndarray, *,
              finite: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Covered (NaN, Inf, out-of-range) masks of raw planar channels: disjoint, in that order."""
    outside = _any_plane(np.less(channels, 0.0)) | _any_plane(np.greater(channels, 1.0))
    if finite:
        none = np.zeros(coverage.shape, dtype=bool)
        return none, none, outside & coverage
    nan = _any_plane(np.isnan(channels)) & coverage
    inf = _any_plane(np.isinf(channels)) & coverage & ~nan
    return nan, inf, outside & coverage & ~nan & ~inf


def _any_plane(masks: np.ndarray) -> np.ndarray:
    return masks[0] | masks[1] | masks[2]


FLIP_MARGIN_PX = 16
"""FLIP is computed on the block holding every non-black pixel of either image grown by this margin; outside
it both images are black for longer than FLIP's widest filter reaches (10 px at its default 67 pixels per
degree), so the map is exactly 0 there -- tests/test_compare.py checks the cropped map equals the full one."""


def flip_map(reference: PreparedImage, student: PreparedImage) -> np.ndarray:
    """The FLIP (LDR) error map (H, W) float32 that compare() reports, of two prepared images."""
    if reference.shape != student.shape:
        raise ValueError(f"images differ in size: {reference.shape} and {student.shape}")
    return _flip_map(reference, student)


def _flip_map(reference: PreparedImage, student: PreparedImage) -> np.ndarray:
    """FLIP (LDR) error map (H, W) float32 of the on-screen images.

    LDR-FLIP expects sRGB-encoded values in [0, 1]; the images already are what the framebuffer
    shows, so they are passed as they are. Non-finite student pixels become the colour farthest
    from the reference (per channel 0 or 1) so they show as maximal error.
    """
    with stage("flip"):
        ref_img, test = reference.flip_input, student.flip_input
        nonfinite = student.screen.nan | student.screen.inf
        if nonfinite.any():
            test = test.copy()
            test[nonfinite] = np.where(ref_img[nonfinite] < 0.5, 1.0, 0.0)
        return flip_screen_map(ref_img, test)


def flip_screen_map(reference: np.ndarray, test: np.ndarray) -> np.ndarray:
    """FLIP (LDR) error map (H, W) float32 of two on-screen images, (H, W, 3) float32 in [0, 1].

    Computed on the block holding every non-black pixel of either image (see FLIP_MARGIN_PX); 0 elsewhere.
    """
    if reference.shape != test.shape or reference.ndim != 3 or reference.shape[2] != 3:
        raise ValueError(f"FLIP needs two (H, W, 3) images of one size, got {reference.shape} and {test.shape}")
    height, width = reference.shape[:2]
    flip = np.zeros((height, width), dtype=np.float32)
    lit = _any_plane(reference.transpose(2, 0, 1) > 0.0) | _any_plane(test.transpose(2, 0, 1) > 0.0)
    rows, cols = np.flatnonzero(lit.any(axis=1)), np.flatnonzero(lit.any(axis=0))
    if rows.size == 0:
        return flip  # both black: FLIP is 0
    y0, y1 = max(int(rows[0]) - FLIP_MARGIN_PX, 0), min(int(rows[-1]) + 1 + FLIP_MARGIN_PX, height)
    x0, x1 = max(int(cols[0]) - FLIP_MARGIN_PX, 0), min(int(cols[-1]) + 1 + FLIP_MARGIN_PX, width)
    flip[y0:y1, x0:x1] = _flip_evaluate(np.ascontiguousarray(reference[y0:y1, x0:x1], dtype=np.float32),
                                        np.ascontiguousarray(test[y0:y1, x0:x1], dtype=np.float32))
    return flip


def _flip_evaluate(reference: np.ndarray, test: np.ndarray) -> np.ndarray:
    import flip_evaluator  # imported lazily: loading the native module costs time

    _check_flip_input(reference)
    _check_flip_input(test)
    error_map, _mean, _parameters = flip_evaluator.evaluate(
        reference, test, "LDR", inputsRGB=True, applyMagma=False, computeMeanError=True,
        parameters={})
    flip = np.asarray(error_map, dtype=np.float32).reshape(reference.shape[:2])
    return np.nan_to_num(flip, nan=1.0, posinf=1.0, neginf=0.0)


def _check_flip_input(image: np.ndarray) -> None:
    """flip_evaluator's Python layer calls sys.exit on bad input: make sure it never sees any."""
    if not (image.dtype == np.float32 and image.ndim == 3 and image.shape[2] == 3
            and image.flags.c_contiguous and np.isfinite(image).all()
            and image.min() >= 0.0 and image.max() <= 1.0):
        raise AssertionError("internal error: FLIP input not sanitised")


def _metrics(ref: _Screen, stu: _Screen, error: np.ndarray, tolerant: np.ndarray,
             mismatch: np.ndarray, flip_map: np.ndarray | None, *, threshold: float,
             penalise_out_of_range: bool) -> Metrics:
    union = ref.coverage | stu.coverage
    compared = int(np.count_nonzero(union))
    over = int(np.count_nonzero((tolerant > threshold) & union))
    strict_mismatch = int(np.count_nonzero(coverage_mismatch(ref.coverage, stu.coverage)))
    tolerant_mismatch = int(np.count_nonzero(mismatch))
    return Metrics(
        mean_abs_error=_mean(error, union),
        max_abs_error=_max(error, union),
        tolerant_mean_error=_mean(tolerant, union),
        tolerant_max_error=_max(tolerant, union),
        fraction_over_threshold=_fraction(over, compared),
        pixels_over_threshold=over,
        pixels_compared=compared,
        coverage_mismatch_pixels=strict_mismatch,
        coverage_mismatch_fraction=_fraction(strict_mismatch, compared),
        tolerant_coverage_mismatch_pixels=tolerant_mismatch,
        tolerant_coverage_mismatch_fraction=_fraction(tolerant_mismatch, compared),
        nan_pixels=int(np.count_nonzero(stu.nan)),
        inf_pixels=int(np.count_nonzero(stu.inf)),
        out_of_range_pixels=int(np.count_nonzero(stu.out_of_range)),
        out_of_range_penalised=bool(penalise_out_of_range),
        reference_nonfinite_pixels=int(np.count_nonzero(ref.nan | ref.inf)),
        flip_mean=None if flip_map is None else float(np.mean(flip_map, dtype=np.float64)),
        flip_mean_covered=None if flip_map is None else _mean(flip_map, union),
        threshold=threshold,
    )


def _mean(values: np.ndarray, mask: np.ndarray) -> float:
    selected = values[mask]
    return float(np.mean(selected, dtype=np.float64)) if selected.size else 0.0


def _sum(values: np.ndarray, mask: np.ndarray) -> float:
    return float(np.sum(values[mask], dtype=np.float64))


def _max(values: np.ndarray, mask: np.ndarray) -> float:
    selected = values[mask]
    return float(selected.max()) if selected.size else 0.0


def _fraction(count: int, total: int) -> float:
    return count / total if total else 0.0
