"""Term decomposition: explain a student's image by the reference's lighting terms (docs/terms.md).

The reference colour is ``clamp(T_ambient + sum_i (T_diffuse_i + T_specular_i))``, every term an image of its
own: the reference program with ``TERMS_ONLY`` (reference_shaders/lighting.glsl) returns the term two uniforms
choose, unclamped, drawn with the same meshes, camera and render settings as the graded render, into float32. Two
*counterparts* per light stand for light where the reference has none: ``diffuse-back`` (the light's diffuse
from the other side, ``max(-N.L, 0)``) and ``specular-ungated`` (its highlight where the reference gates it off,
``N.L <= 0``).

The fit (docs/terms.md has the reasoning): over the *fitted pixels* (covered in both images, the coverage eroded
by one pixel; every term and the student's value finite; the reference equal to the clamped sum of its terms,
which per-vertex clamping breaks under Gouraud shading; per channel, the student's value below 1 - 0.5/255, since
a saturated pixel says only "at least 1") the shares ``a_kc`` minimising ``sum_px,c (S_c - sum_k a_kc T_kc)^2``,
``a >= 0`` for the reference terms and the specular counterpart, ``-1.5 <= a <= 1.5`` for the diffuse one
(negative: an unclamped N.L darkens the far side). Parsimoniously: from the reference (shares 1, counterparts 0)
the term whose one share for all channels lowers the error most is freed, while that gains more than GAIN of the
error left and the error is above the noise; then a freed term gets a share per channel if that gains GAIN
again. Each step is an exact box-constrained least-squares problem of a few unknowns on the channels' Gram
matrices. The selection is run again without the outliers of the first (residual over ``max(OUTLIER_FLOOR,
4 x 1.4826 x MAD)``), so that a misplaced highlight does not bend the shares of the terms that are right.

Verdicts of a freed reference term, from its share ``s`` (the channels' shares weighted by the term's energy in
each) and per-channel shares: ``missing`` (s < MISSING_BELOW), ``coloured`` (channels differ by more than
COLOUR_SPREAD, absolutely and relatively), ``misplaced`` (a specular term below 0.5 while the student is brighter
than the fit where the term is zero), ``scaled`` (|s - 1| > SCALE_TOLERANCE), else ``as reference``; a term with
under MIN_SUPPORT fitted pixels is ``not seen``. A counterpart is ``extra`` above EXTRA_ABOVE, ``negative`` below
-EXTRA_ABOVE, else ``absent``. The *residual* ``S - clamp(sum a T)`` over the covered pixels is a map of its own
(a PNG: red where the student is brighter than the fit, blue where darker); its unexplained fraction is the share
of fitted pixels where it exceeds the assignment's threshold, reported over UNEXPLAINED_FRACTION.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, MutableMapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from grader.core.timing import stage
from grader.engine.framestore import source_digest
from grader.engine.render import Frame, Renderer, bind_scene_uniforms, set_uniform
from grader.engine.shaders import REFERENCE_DIR, reference_defines, reference_version
from grader.grading.mistakes import scene_digest
from grader.imaging.images import png_bytes
from grader.spec.scene import Effect, LightingModel, Scene, active_light_count

MISSING_BELOW = 0.15
"""A reference term whose share is below this is missing."""
SCALE_TOLERANCE = 0.10
"""A share further than this from 1 is a scaled term."""
COLOUR_SPREAD = 0.15
"""Per-channel shares further apart than this (and than this fraction of the largest) are another colour."""
EXTRA_ABOVE = 0.15
"""A counterpart (light where the reference has none) whose |share| exceeds this is present."""
UNEXPLAINED_FRACTION = 0.01
"""A residual over the threshold on more than this fraction of the fitted pixels is reported."""
COLLINEAR = 0.995
"""Two terms whose images correlate more than this (cosine over the fitted pixels) cannot be told apart."""
MIN_SUPPORT = 20
"""Fitted pixels a term must reach (value > 2/255 in a channel) to be judged at all."""
OUTLIER_FLOOR = 0.02
"""Residuals below this never make a pixel an outlier of the robust refit."""
GAIN = 0.10
CENSORED_ROUNDS = 4
"""Active-set rounds of the censored fit (the saturated pixels the fit leaves under 1)."""
"""A term is freed when fitting it removes more than this fraction of the squared error left."""
MAX_FREED = 6
"""At most this many terms are freed (an image that needs more is not a change of a few terms)."""
CONSISTENT = 1e-3
"""Pixels where the reference differs from the clamped sum of its terms by more than this are not fitted."""
_SHARE_BOUND = 8.0
_SATURATED = 1.0 - 0.5 / 255.0
#: A candidate is skipped only when its lower bound is above the best error by this much of |y|^2 (far more than
#: the bound's rounding, far less than any gain the selection acts on).
_BOUND_SLACK = 1e-7
_SEEN = 2.0 / 255.0
_BACK_BOUND = 1.5

UNDEFINED_HIT = 0.25
"""A light's specular is `undefined` when the student is black (or NaN) on more than this fraction of the pixels
where its cosine is negative under the gate (pow() of a negative base) ..."""
UNDEFINED_INSIDE = 0.5
"""... and more than this fraction of the student's black pixels (where the reference is not) lie there (within
UNDEFINED_REACH pixels: per-vertex shading spreads a vertex's NaN over its triangles)."""
UNDEFINED_REACH = 3
_BLACK = 0.5 / 255.0

REFERENCE_KINDS = ("ambient", "diffuse", "specular")
COUNTERPART_KINDS = ("diffuse-back", "specular-ungated")
SHAPE_KINDS = ("specular-broad", "specular-narrow")
"""Shape columns of a light's specular: its lobe at exponent 1 and at 4 x the shininess. Never freed alone: the
fit frees them with the light's specular (a *reshape*), which is then judged `reshaped`."""
SHAPE_EXPONENTS = {"specular-broad": "1", "specular-narrow": "4 x the shininess"}
_KIND_CODES = {"ambient": 0, "diffuse": 1, "specular": 2, "diffuse-back": 3, "specular-ungated": 4,
               "specular-broad": 5, "specular-narrow": 6}
"""u_term_kind of the reference program with TERMS_ONLY (reference_shaders/lighting.glsl)."""
_TITLES = {"ambient": "ambient", "diffuse": "diffuse", "specular": "specular",
           "diffuse-back": "diffuse on the far side", "specular-ungated": "specular on the far side",
           "specular-broad": "specular of exponent 1", "specular-narrow": "specular of exponent 4 x the shininess"}


@dataclass(frozen=True)
class Term:
    """One term image: `kind` (REFERENCE_KINDS or COUNTERPART_KINDS) of light `light` (None: ambient)."""

    kind: str
    light: int | None = None

    @property
    def id(self) -> str:
        return self.kind if self.light is None else f"{self.kind}-{self.light}"

    @property
    def counterpart(self) -> bool:
        return self.kind in COUNTERPART_KINDS

    @property
    def shape(self) -> bool:
        """A shape column of the light's specular (SHAPE_KINDS): part of the fit, not a term of the report."""
        return self.kind in SHAPE_KINDS

    @property
    def reference(self) -> bool:
        """A term of the reference's sum (its share starts at 1; counterparts and shapes start at 0)."""
        return self.kind in REFERENCE_KINDS

    @property
    def title(self) -> str:
        return _TITLES[self.kind] + ("" if self.light is None else f" of light {self.light}")

    @property
    def code(self) -> tuple[int, int]:
        """(u_term_kind, u_term_light) of the term program (reference_shaders/lighting.glsl)."""
        return _KIND_CODES[self.kind], -1 if self.light is None else self.light


def scene_terms(scene: Scene) -> list[Term]:
    """The terms of `scene`'s lighting: ambient, then per active light diffuse, specular, their counterparts and
    the specular's shape columns (only the effects the scene calls for)."""
    effects = scene.effects
    terms = [Term("ambient")] if Effect.AMBIENT in effects else []
    for i in range(active_light_count(scene)):
        if Effect.DIFFUSE in effects:
            terms.append(Term("diffuse", i))
        if Effect.SPECULAR in effects:
            terms.append(Term("specular", i))
        if Effect.DIFFUSE in effects:
            terms.append(Term("diffuse-back", i))
        if Effect.SPECULAR in effects:
            terms.append(Term("specular-ungated", i))
            terms.extend(Term(kind, i) for kind in SHAPE_KINDS)
    return terms


# --- rendering ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TermImages:
    """A scene's term images stacked for the fit: `stack` (K, H, W, 3) float32 in the order of `terms` (non-finite
    values zeroed), `finite` (H, W) where every term is finite, `total` (H, W, 3) the clamped sum of the reference
    terms (what the reference is, where the linear model holds), `undefined` per light with specular the (H, W)
    pixels where its cosine is negative under the gate (its broad shape rendered signed: there an unclamped
    pow() is undefined); the shape columns in `stack` are clamped at 0."""

    terms: tuple[Term, ...]
    stack: np.ndarray | None
    """None in images read for a grade whose reference's layout the render cache holds (render_terms with a
    `reference`): the fit reads the layout only, so the stack is not read at all."""
    finite: np.ndarray | None
    total: np.ndarray | None
    undefined: dict[int, np.ndarray] = field(default_factory=dict)
    layouts: dict[int, _Layout] = field(default_factory=dict, compare=False, repr=False)
    """The fit's layout of these images against a reference frame (_layout), by the frame's id."""
    stored_layouts: set[str] = field(default_factory=set, compare=False, repr=False)
    """The digests of the reference frames whose layouts the render cache has (read from it, or written)."""
    beyond: dict[int, np.ndarray] = field(default_factory=dict, compare=False, repr=False)
    """Per light of `undefined`: the pixels over UNDEFINED_REACH pixels from its area (_undefined_area), once asked."""

    @classmethod
    def of(cls, images: Mapping[str, np.ndarray], terms: list[Term] | tuple[Term, ...]) -> TermImages:
        terms = tuple(terms)
        if not terms:
            raise ValueError("a scene without lighting terms has nothing to decompose")
        stack = np.stack([np.asarray(images[t.id], np.float32)[..., :3] for t in terms], axis=0)
        is_finite = np.isfinite(stack)
        finite = np.asarray(is_finite.all(axis=(0, 3)))
        if not finite.all():
            stack[~is_finite] = np.float32(0.0)
        undefined = {}
        for k, t in enumerate(terms):
            if t.kind == "specular-broad" and t.light is not None:
                undefined[t.light] = np.asarray((stack[k] < 0.0).any(axis=2))
                stack[k] = np.maximum(stack[k], 0.0)
        start = np.array([1.0 if t.reference else 0.0 for t in terms], np.float32)
        total = np.clip(np.tensordot(start, stack, axes=1), 0.0, 1.0)
        return cls(terms, stack, finite, total, undefined)

    def image(self, term_id: str) -> np.ndarray:
        return self._full()[0][[t.id for t in self.terms].index(term_id)]

    def _full(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.stack is None or self.finite is None or self.total is None:
            raise RuntimeError("these term images were read for one reference's layout only (render_terms with "
                               "a reference): their stack was not read")
        return self.stack, self.finite, self.total

    def head(self) -> dict[str, np.ndarray]:
        """The arrays a fit reads besides its layout (the undefined-pow masks): the render cache's head entry."""
        lights = sorted(self.undefined)
        out = {"undefined_lights": np.asarray(lights, np.int64)}
        if lights:
            out["undefined"] = np.stack([self.undefined[light] for light in lights])
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The named arrays of this (of_arrays inverts it): what the render cache stores, ready for the fit."""
        stack, finite, total = self._full()
        return {"stack": stack, "finite": finite, "total": total, **self.head()}

    @staticmethod
    def undefined_of(arrays: Mapping[str, np.ndarray], shape: tuple[int, int]) -> dict[int, np.ndarray] | None:
        """The undefined-pow masks of `head()` (or `arrays()`) for images of `shape` (H, W), or None when they do
        not fit."""
        lights, masks = arrays.get("undefined_lights"), arrays.get("undefined")
        if lights is None or lights.ndim != 1 or \
                (lights.size and (masks is None or masks.shape != (lights.size, *shape))):
            return None
        return {int(light): masks[i].astype(bool, copy=False) for i, light in enumerate(lights)} \
            if masks is not None and lights.size else {}

    @classmethod
    def of_arrays(cls, arrays: Mapping[str, np.ndarray], terms: list[Term] | tuple[Term, ...]) -> TermImages | None:
        """The TermImages of `arrays()`, or None when they do not fit `terms` (another scene's, or damaged)."""
        terms = tuple(terms)
        stack, finite, total = arrays.get("stack"), arrays.get("finite"), arrays.get("total")
        lights = arrays.get("undefined_lights")
        if stack is None or finite is None or total is None or lights is None or stack.ndim != 4 \
                or stack.shape[0] != len(terms) or stack.shape[3] != 3 or stack.dtype != np.float32:
            return None
        if finite.shape != stack.shape[1:3] or total.shape != stack.shape[1:]:
            return None
        undefined = cls.undefined_of(arrays, finite.shape)
        if undefined is None:
            return None
        return cls(terms, stack, finite.astype(bool, copy=False), total, undefined)


_CACHE: dict[tuple, TermImages] = {}
_TERMS_CODE = source_digest(Path(__file__))
"""The code stored term images are stacked by (TermImages.of): another version never reads them."""
_CACHE_LIMIT = 64


def render_terms(renderer: Renderer, scene: Scene, model: LightingModel, size: tuple[int, int],
                 stored: MutableMapping[tuple, dict[str, np.ndarray]] | None = None,
                 reference: Frame | None = None) -> TermImages:
    """Every term of `scene` (scene_terms) as an (H, W, 3) float32 image, unclamped, drawn like the reference
    (same meshes, camera, samples), always into float32, stacked for the fit (TermImages). Reference code:
    memoised per process by (scene digest, model, size, renderer settings, reference version), and in `stored`
    when given (a worker cache's `terms`: the persistent render cache, so that a new process neither draws nor
    stacks them again).

    With `reference` (the frame a student is fitted against) the images come with their layout for it
    (_layout), and `stored` keeps that layout too, by the frame's digest: a new process that finds it and the
    images' head (TermImages.head) neither reads the stack nor lays it out again (the stack is then None)."""
    key = (scene_digest(scene), str(model), tuple(size), renderer.settings, reference_version())
    terms = scene_terms(scene)
    stored_key = (key, _TERMS_CODE)
    images = _CACHE.get(key)
    if images is not None and (images.stack is not None or reference is not None and _known_layout(images, reference)):
        if reference is not None and stored is not None:
            _store_layout(images, reference, stored, stored_key)
        return images
    if reference is not None and stored is not None:
        lazy = images or _head_images(stored, stored_key, terms, size)
        if lazy is not None and _stored_layout(lazy, reference, stored, stored_key):
            return _remember(key, lazy)
    images = _full_images(renderer, scene, model, size, terms, stored, stored_key)
    if reference is not None and stored is not None:
        _store_layout(images, reference, stored, stored_key)
    return _remember(key, images)


def _full_images(renderer: Renderer, scene: Scene, model: LightingModel, size: tuple[int, int], terms: list[Term],
                 stored: MutableMapping[tuple, dict[str, np.ndarray]] | None, stored_key: tuple) -> TermImages:
    """The term images with their stack: read from `stored`, else drawn (and stored, with their head)."""
    found = None if stored is None else stored.get(stored_key)
    if found is not None:
        images_of = TermImages.of_arrays(found, terms)
        if images_of is not None:
            return images_of
    images: dict[str, np.ndarray] = {}
    # one program draws every term (chosen by two uniforms): one compile per scene, one draw per term
    program = renderer.programs.get(REFERENCE_DIR / "reference.vert", REFERENCE_DIR / "reference.frag",
                                    {**dict(reference_defines(scene, model)), "TERMS_ONLY": ""})
    bind_scene_uniforms(program, scene, size)
    for term in terms:
        kind, light = term.code
        set_uniform(program, "u_term_kind", kind)
        set_uniform(program, "u_term_light", light)
        with renderer.target(size, samples=renderer.samples, dtype="f4") as read:
            renderer.draw_objects(scene, program, renderer.reference_binder(scene))
            (colour,), _coverage = read()
        images[term.id] = colour[..., :3]
    result = TermImages.of(images, terms)
    if stored is not None:
        stored[stored_key] = result.arrays()
        stored[(*stored_key, "head")] = result.head()
    return result


def _head_images(stored: MutableMapping[tuple, dict[str, np.ndarray]], stored_key: tuple, terms: list[Term],
                 size: tuple[int, int]) -> TermImages | None:
    """Term images without their stack, from the stored head (None: not stored, or not of these terms' size)."""
    head = stored.get((*stored_key, "head"))
    undefined = None if head is None else TermImages.undefined_of(head, (size[1], size[0]))
    if undefined is None:
        return None
    return TermImages(tuple(terms), None, None, None, undefined)


def _layout_key(stored_key: tuple, reference: Frame) -> tuple:
    return (*stored_key, "layout", reference.digest())


def _kept_layout(images: TermImages, reference: Frame) -> _Layout | None:
    """The layout kept with `images` for `reference` (_keep_layout), or None."""
    found = images.layouts.get(id(reference))
    return found if found is not None and found.reference is reference else None


def _known_layout(images: TermImages, reference: Frame) -> bool:
    return _kept_layout(images, reference) is not None


def _stored_layout(images: TermImages, reference: Frame, stored: MutableMapping[tuple, dict[str, np.ndarray]],
                   stored_key: tuple) -> bool:
    """Whether `images` have their layout for `reference`: known, or read from `stored` (then kept with them)."""
    if _known_layout(images, reference):
        return True
    found = stored.get(_layout_key(stored_key, reference))
    layout = None if found is None else _Layout.of_arrays(found, reference, images.terms)
    if layout is None:
        return False
    _keep_layout(images, layout)
    images.stored_layouts.add(reference.digest())
    return True


def _store_layout(images: TermImages, reference: Frame, stored: MutableMapping[tuple, dict[str, np.ndarray]],
                  stored_key: tuple) -> None:
    """Lay `images` out for `reference` (_layout) and store the layout, unless it was read from or written to the
    store already."""
    layout = _layout(images, reference)
    if reference.digest() not in images.stored_layouts:  # (Gouraud's two readings may be the same image)
        stored[_layout_key(stored_key, reference)] = layout.arrays()
        images.stored_layouts.add(reference.digest())


def _remember(key: tuple, images: TermImages) -> TermImages:
    if len(_CACHE) >= _CACHE_LIMIT:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = images
    return images


# --- the fit -----------------------------------------------------------------------------------------------

def box_least_squares(gram: np.ndarray, rhs: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      *, sweeps: int = 500, tol: float = 1e-10) -> np.ndarray:
    """argmin_a |A a - y|^2 subject to lower <= a <= upper, given gram = A^T A and rhs = A^T y.

    The unconstrained minimum when it lies in the box; else, for a well-conditioned problem, the exact active-set
    minimum (_active_set); else exact coordinate descent (the problem is convex; each step minimises over one
    unknown in its box); columns with no energy keep the value nearest 0 in their box."""
    k = gram.shape[0]
    diag = np.diag(gram)
    if k and np.all(diag > 0):
        unconstrained = None
        try:
            a = np.linalg.solve(gram, rhs)
        except np.linalg.LinAlgError:
            pass
        else:
            if np.all(np.isfinite(a)):
                if np.all(a >= lower) and np.all(a <= upper):
                    return a  # the unconstrained minimum lies in the box: it is the answer
                unconstrained = a
        exact = _active_set(gram, rhs, lower, upper, unconstrained)
        if exact is not None:
            return exact
    a = np.clip(np.zeros(k), lower, upper)
    for _ in range(sweeps):
        change = 0.0
        for j in range(k):
            if diag[j] <= 0:
                continue
            value = (rhs[j] - gram[j] @ a + diag[j] * a[j]) / diag[j]
            value = min(max(value, lower[j]), upper[j])
            change = max(change, abs(value - a[j]))
            a[j] = value
        if change < tol:
            break
    return a


_WELL_CONDITIONED = 1e8
"""Gram matrices up to this condition number have one minimiser, which _active_set finds exactly."""


def _active_set(gram: np.ndarray, rhs: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                start: np.ndarray | None = None) -> np.ndarray | None:
    """The box-constrained minimum by a primal active-set method (exact in finitely many steps) where `gram` is
    well conditioned, so that the minimum is unique and coordinate descent would converge to it too; None (use
    coordinate descent) otherwise, or if it does not settle within its step bound. It starts from `start` clipped
    to the box (the unconstrained minimum: the unknowns inside the box are free from the first step), or from 0."""
    k = gram.shape[0]
    singular = np.linalg.svd(gram, compute_uv=False)  # the condition number, as np.linalg.cond (without its checks)
    if not singular[-1] > 0 or singular[0] / singular[-1] > _WELL_CONDITIONED:
        return None
    a = np.clip(np.zeros(k) if start is None else start, lower, upper)
    fixed = (a <= lower) | (a >= upper)
    scale = float(np.max(np.abs(np.diag(gram)))) or 1.0
    for _ in range(4 * k + 8):
        free = ~fixed
        if free.any():
            rows = gram[free]
            target = np.linalg.solve(rows[:, free], rhs[free] - rows[:, fixed] @ a[fixed])
            current = a[free]
            low, high = lower[free], upper[free]
            outside = (target < low) | (target > high)
            if outside.any():  # step towards the target until the first free unknown meets its bound
                delta = target - current
                with np.errstate(divide="ignore", invalid="ignore"):
                    reach = np.where(delta < 0, (low - current) / delta, (high - current) / delta)
                reach = np.where(outside, reach, np.inf)
                first = int(np.argmin(reach))
                alpha = min(max(float(reach[first]), 0.0), 1.0)
                moved = np.clip(current + alpha * delta, low, high)
                moved[first] = low[first] if delta[first] < 0 else high[first]  # exactly on its bound
                a[free] = moved
                fixed = fixed | (a <= lower) | (a >= upper)
                continue
            a[free] = target
        gradient = gram @ a - rhs
        # a bound unknown may move into the box where the gradient points inwards
        violation = np.where(a <= lower, -gradient, np.where(a >= upper, gradient, 0.0))
        violation[~fixed] = 0.0
        j = int(np.argmax(violation))
        if violation[j] <= 1e-12 * scale:
            return a
        fixed[j] = False
    return None


def erode(mask: np.ndarray) -> np.ndarray:
    """`mask` shrunk by one pixel (3x3): a pixel stays when it and its 8 neighbours are set."""
    p = np.pad(mask, 1)
    h, w = mask.shape
    return np.logical_and.reduce([p[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)])


@dataclass
class TermFit:
    """One term's outcome: its fitted share (scalar and per channel; None for a channel it does not carry)."""

    term: Term
    share: float | None
    channels: list[float | None]
    verdict: str
    sentence: str
    correlated_with: str | None = None
    """Another term whose image is (nearly) proportional to this one's on the scene: they cannot be told apart."""
    rank: int | None = None
    """The order in which the fit freed this term (0: the change that explains most); None: held."""

    def to_dict(self) -> dict:
        return {"id": self.term.id, "kind": self.term.kind, "light": self.term.light, "title": self.term.title,
                "share": None if self.share is None else round(self.share, 3),
                "channels": [None if c is None else round(c, 3) for c in self.channels],
                "verdict": self.verdict, "sentence": self.sentence}


@dataclass
class TermsReport:
    """A scene's decomposition: every term's fit, the residual and what it blames."""

    terms: list[TermFit]
    fitted_pixels: int
    unexplained_fraction: float
    brighter_fraction: float
    darker_fraction: float
    residual_map: np.ndarray = field(repr=False)
    """(H, W) signed residual (max-|.| channel) over the covered pixels, 0 elsewhere."""
    threshold: float = 0.0

    @property
    def residual_flagged(self) -> bool:
        return self.unexplained_fraction > UNEXPLAINED_FRACTION

    @property
    def blamed(self) -> list[str]:
        """Ids of the terms that differ from the reference (and "residual" when the residual is reported)."""
        changed = [f for f in self.terms if f.verdict not in ("as reference", "not seen", "absent")]
        out = [f.term.id for f in sorted(changed, key=lambda f: (f.rank is None, f.rank or 0))]
        return out + (["residual"] if self.residual_flagged else [])

    def summary(self) -> str:
        """One line: what the decomposition blames, the biggest change first."""
        by_id = {f.term.id: f for f in self.terms}
        changed = [by_id[i] for i in self.blamed if i in by_id]
        parts = [f"{f.term.title} {f.verdict}" + (f" x{f.share:.2f}" if f.verdict in ("scaled", "extra", "negative")
                                                  and f.share is not None else "") for f in changed]
        if self.residual_flagged:
            parts.append(f"{100 * self.unexplained_fraction:.1f} % unexplained")
        return "; ".join(parts) if parts else "every term as the reference's"

    def to_dict(self) -> dict:
        return {"terms": [f.to_dict() for f in self.terms], "blamed": self.blamed, "summary": self.summary(),
                "fitted_pixels": self.fitted_pixels, "unexplained_fraction": round(self.unexplained_fraction, 4),
                "brighter_fraction": round(self.brighter_fraction, 4),
                "darker_fraction": round(self.darker_fraction, 4), "threshold": self.threshold,
                "residual": self.residual_sentence()}

    def residual_sentence(self) -> str:
        if not self.residual_flagged:
            return "The terms explain your image: no residual over the threshold worth reporting."
        return (f"{100 * self.unexplained_fraction:.1f} % of the pixels are not explained by any combination of the "
                f"reference's terms ({100 * self.brighter_fraction:.1f} % brighter, "
                f"{100 * self.darker_fraction:.1f} % darker): see the residual map.")

    def residual_png(self) -> bytes:
        """The residual as an image: red where the student is brighter than the fit, blue where darker, black
        where it is explained (full colour at 4 x the threshold, or 0.25)."""
        scale = max(4 * self.threshold, 0.05) if self.threshold else 0.25
        t = np.clip(self.residual_map.astype(np.float64) / scale, -1.0, 1.0)
        rgb = np.empty((*t.shape, 3), np.uint8)  # channel by channel: (H, W) arrays, not strided (H, W, 3) ones
        rgb[..., 0] = np.rint(np.maximum(t, 0.0) * 255)
        rgb[..., 2] = np.rint(np.maximum(-t, 0.0) * 255)
        rgb[..., 1] = np.rint(0.35 * (t * t) * 255)  # brighter towards the large end, still red / blue
        return png_bytes(rgb)


@dataclass
class _Normal:
    """The least-squares problem of one channel in Gram form: |y - A a|^2 = yy - 2 a.b + a^T G a."""

    gram: np.ndarray
    rhs: np.ndarray
    yy: float
    pixels: int
    saturated: np.ndarray | None = None
    """(N_sat, K) the term values of the pixels where the student saturates this channel: each says "at least
    1 - 0.5/255", a squared hinge max(0, 1 - 0.5/255 - fit)^2 of the fit (censored least squares)."""

    sat_gram: np.ndarray | None = field(default=None, repr=False)
    """saturated^T saturated, for adding most of the saturated rows at once (with_rows)."""

    @classmethod
    def of(cls, A: np.ndarray, y: np.ndarray, saturated: np.ndarray | None = None) -> _Normal:
        return cls(A.T @ A, A.T @ y, float(y @ y), y.size, saturated)

    def first(self, m: int) -> _Normal:
        """The problem of the first m columns alone."""
        return _Normal(self.gram[:m, :m], self.rhs[:m], self.yy, self.pixels,
                       None if self.saturated is None else np.ascontiguousarray(self.saturated[:, :m]))

    def sse(self, a: np.ndarray) -> float:
        return max(self.yy - 2.0 * float(a @ self.rhs) + float(a @ self.gram @ a), 0.0)

    def hinge(self, a: np.ndarray) -> float:
        if self.saturated is None or not self.saturated.shape[0]:
            return 0.0
        return _hinge(self.saturated @ a)

    def with_saturated(self, active: np.ndarray) -> _Normal:
        """The problem with the saturated rows `active` added, target 1 - 0.5/255 (the saturated pixels the fit leaves
        below 1); when they are most of them, as all of them less the others (fewer rows to multiply)."""
        S = self.saturated
        assert S is not None
        n = int(np.count_nonzero(active))
        if 2 * n > S.shape[0]:
            if self.sat_gram is None:
                self.sat_gram = S.T @ S
            rest = S[~active]
            gram, rhs = self.sat_gram - rest.T @ rest, S.sum(axis=0) - rest.sum(axis=0)
        else:
            rows = S[active]
            gram, rhs = rows.T @ rows, rows.sum(axis=0)
        return _Normal(self.gram + gram, self.rhs + _SATURATED * rhs, self.yy + n * _SATURATED ** 2, self.pixels)


def _hinge(fit: np.ndarray) -> float:
    """The saturated pixels' error of their fit: the squared shortfall below 1 - 0.5/255 (censored least
    squares)."""
    return float(np.sum(np.maximum(_SATURATED - fit, 0.0) ** 2))


def _grey_reduced(total: _Normal, grey: list[int], start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normal equations (gram, rhs) of the terms `grey` of the one problem `total` (_summed), every other term
    held at `start`."""
    fixed = [k for k in range(start.size) if k not in grey]
    rhs = total.rhs - total.gram[:, fixed] @ start[fixed] if fixed else total.rhs
    return total.gram.take(grey, 0).take(grey, 1), rhs.take(grey)


def _summed(problems: list[_Normal]) -> _Normal:
    """The channels' problems as one, for shares the same in every channel: the sums of their Gram forms."""
    first, *rest = problems
    gram, rhs, yy, pixels = first.gram, first.rhs, first.yy, first.pixels
    for p in rest:
        gram, rhs, yy, pixels = gram + p.gram, rhs + p.rhs, yy + p.yy, pixels + p.pixels
    return _Normal(gram, rhs, yy, pixels)


def _fit_subset(problems: list[_Normal], grey: list[int], colour: list[int], start: np.ndarray,
                lower: np.ndarray, upper: np.ndarray, warm: np.ndarray | None = None,
                augmented: dict[tuple[int, bytes], _Normal] | None = None) -> tuple[np.ndarray, float]:
    """_fit_linear with the saturated pixels as lower bounds: the squared error of the unsaturated pixels plus
    max(0, 1 - fit)^2 of the saturated ones, minimised by active sets (the saturated pixels the fit leaves under
    1 are fitted to 1, the others not at all; a few rounds until the set is stable). The error is exact for the
    shares returned. `warm`: (K, 3) shares whose active set to start from (the selection's fit so far);
    `augmented`: a memo of the problems with their active saturated rows, for fits of the same `problems`."""
    if all(p.saturated is None or not p.saturated.shape[0] for p in problems):
        return _fit_linear(problems, grey, colour, start, lower, upper)
    if not grey and not colour:  # nothing free: the shares are `start`, the error theirs
        shares = np.repeat(start[:, None], 3, axis=1)
        return shares, _summed(problems).sse(shares[:, 0]) + sum(p.hinge(shares[:, c]) for c, p in enumerate(problems))
    shares = np.repeat(start[:, None], 3, axis=1) if warm is None else warm
    previous: list[np.ndarray] | None = None
    fits: list[np.ndarray] | None = None  # the saturated rows' fit by `shares`, when known
    for _ in range(CENSORED_ROUNDS):
        fits = [np.zeros(0) if p.saturated is None else p.saturated @ shares[:, c] for c, p in enumerate(problems)]
        active = [f < _SATURATED for f in fits]
        if previous is not None and all(np.array_equal(a, b) for a, b in zip(previous, active, strict=True)):
            break
        previous = active
        with_rows = [_with_saturated(p, c, a, augmented) for c, (p, a) in enumerate(zip(problems, active, strict=True))]
        shares, _ = _fit_linear(with_rows, grey, colour, start, lower, upper)
        fits = None
    if fits is None:
        hinge = sum(p.hinge(shares[:, c]) for c, p in enumerate(problems))
    else:
        hinge = sum(_hinge(f) for f in fits)
    if not colour:  # the same shares in every channel
        return shares, _summed(problems).sse(shares[:, 0]) + hinge
    return shares, sum(p.sse(shares[:, c]) for c, p in enumerate(problems)) + hinge


def _with_saturated(p: _Normal, channel: int, active: np.ndarray,
                    memo: dict[tuple[int, bytes], _Normal] | None) -> _Normal:
    """p.with_saturated(active), memoised in `memo` by channel and active set (the candidates of one selection
    step start from the same shares, hence the same active sets)."""
    if p.saturated is None or not active.any():
        return p
    if memo is None:
        return p.with_saturated(active)
    key = (channel, np.packbits(active).tobytes())
    found = memo.get(key)
    if found is None:
        found = memo[key] = p.with_saturated(active)
    return found


def _reduced(problems: list[_Normal], grey: list[int], colour: list[int],
             start: np.ndarray) -> tuple[list[tuple[int, int | None]], np.ndarray, np.ndarray]:
    """The normal equations of the unknowns (`names`: one (k, None) per term in `grey`, shared by the channels,
    then (k, c) per channel of each term in `colour`) with every other term held at `start`: (names, gram, rhs)."""
    fixed = [k for k in range(start.size) if k not in grey and k not in colour]
    names: list[tuple[int, int | None]] = [(k, None) for k in grey] + [(k, c) for k in colour for c in range(3)]
    m = len(names)
    gram = np.zeros((m, m))
    rhs = np.zeros(m)
    for channel, p in enumerate(problems):
        base = p.rhs - (p.gram[:, fixed] @ start[fixed] if fixed else 0.0)
        rows = [i for i, (_k, cc) in enumerate(names) if cc is None or cc == channel]
        ks = [names[i][0] for i in rows]
        gram[np.ix_(rows, rows)] += p.gram[np.ix_(ks, ks)]
        rhs[rows] += base[ks]
    return names, gram, rhs


def _fit_linear(problems: list[_Normal], grey: list[int], colour: list[int], start: np.ndarray,
               lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, float]:
    """Shares (K, 3) and the total SSE: the terms in `grey` fitted with one share for all channels, those in
    `colour` with one per channel, the others held at `start`."""
    if not colour:  # the same shares in every channel: one problem, the channels' sum
        total = _summed(problems)
        a = start.copy()
        if grey:
            a[grey] = box_least_squares(*_grey_reduced(total, grey, start), lower.take(grey), upper.take(grey))
        return np.repeat(a[:, None], 3, axis=1), total.sse(a)
    names, gram, rhs = _reduced(problems, grey, colour, start)
    lo = np.array([lower[k] for k, _ in names])
    hi = np.array([upper[k] for k, _ in names])
    x = box_least_squares(gram, rhs, lo, hi) if names else np.zeros(0)
    shares = np.repeat(start[:, None], 3, axis=1)
    for value, (k, cc) in zip(x, names, strict=True):
        if cc is None:
            shares[k, :] = value
        else:
            shares[k, cc] = value
    return shares, sum(p.sse(shares[:, c]) for c, p in enumerate(problems))


def _lower_bound(problems: list[_Normal], grey: list[int], start: np.ndarray, colour: Sequence[int] = ()) -> float:
    """A lower bound of _fit_subset's error with the terms `grey` freed (one share for all channels) and `colour`
    (one per channel), the others at `start`: the least-squares error of the unsaturated pixels alone, without the
    box (dropping the saturated pixels' hinge and the bounds can only lower the minimum). A term with nothing on
    those pixels does not change that error, and is left out of it; -inf where the problem is singular otherwise."""
    if colour:
        held = start.copy()
        held[[*grey, *colour]] = 0.0
        rest = sum(p.sse(held) for p in problems)
        _, gram, rhs = _reduced(problems, grey, list(colour), held)
        keep = np.flatnonzero(np.diag(gram) > 0.0)  # an all-zero column: its row of the Gram form is 0
        return rest if not keep.size else _minimum(rest, gram[np.ix_(keep, keep)], rhs[keep])
    total = _summed(problems)
    held = start.copy()
    held[grey] = 0.0
    rest = total.sse(held)
    grey = [k for k in grey if total.gram[k, k] > 0.0]  # an all-zero column: its row of the Gram form is 0
    if not grey:
        return rest
    return _minimum(rest, *_grey_reduced(total, grey, held))


def _minimum(rest: float, gram: np.ndarray, rhs: np.ndarray) -> float:
    """min over x of rest - 2 x.rhs + x^T gram x (-inf where gram is singular)."""
    try:
        x = np.linalg.solve(gram, rhs)
    except np.linalg.LinAlgError:
        return -np.inf
    value = float(rest - rhs @ x)
    return value if np.isfinite(value) else -np.inf


_Candidate = tuple[list[int], int, np.ndarray, float]
"""A selection step's candidate: (the columns it frees, the term it counts as, its shares, its error)."""


def _fit_freeing(problems: list[_Normal], free: list[int], start: np.ndarray, lower: np.ndarray,
                 upper: np.ndarray, shares: np.ndarray, memo: dict[tuple[int, bytes], _Normal],
                 columns: list[int]) -> tuple[np.ndarray, float]:
    """_fit_subset with `columns` freed besides `free` (one share for all channels), from `shares`."""
    return _fit_subset(problems, [*free, *columns], [], start, lower, upper, shares, memo)


def _best_plain(fit: Callable[[list[int]], tuple[np.ndarray, float]], ranked: list[int], bounds: dict[int, float],
                cap: float | None, slack: float) -> _Candidate | None:
    """The best single term of `ranked` (by its lower bound in `bounds`, best first; ties: the lower index),
    fitting each while its bound is within the best error so far and `cap` (None: no cap) plus `slack`."""
    plain: _Candidate | None = None
    for k in ranked:
        cut = cap if plain is None else (plain[3] if cap is None else min(cap, plain[3]))
        if cut is not None and bounds[k] > cut + slack:
            break
        cand = fit([k])
        if plain is None or cand[1] < plain[3] or (cand[1] == plain[3] and k < plain[1]):
            plain = ([k], k, cand[0], cand[1])
    return plain


def _best_reshape(fit: Callable[[list[int]], tuple[np.ndarray, float]], groups_left: dict[int, list[int]],
                  group_bounds: dict[int, float], needed: float, slack: float) -> _Candidate | None:
    """The best reshape of `groups_left` (specular term -> the columns it frees) among those whose lower bound
    leaves less than `needed` plus `slack` (the first of equal errors)."""
    reshape: _Candidate | None = None
    for spec, columns in groups_left.items():
        if group_bounds[spec] > needed + slack:
            continue
        cand = fit(columns)
        if reshape is None or cand[1] < reshape[3]:
            reshape = (columns, spec, cand[0], cand[1])
    return reshape


def _beats(reshape: _Candidate, plain: _Candidate | None, slack: float) -> bool:
    """Whether the reshape is taken over the best single term: it leaves less than 1 - GAIN of that one's error,
    by more than the errors' rounding."""
    return plain is None or plain[3] - reshape[3] > max(GAIN * plain[3], slack)


@dataclass
class _Selection:
    """What the selection freed: `shares` (K, 3); `order` the freed terms in the order they were freed (a reshape
    counts as its specular term); `reshaped` the specular terms freed with their shape columns."""

    shares: np.ndarray
    order: list[int]
    reshaped: list[int]


def _select(problems: list[_Normal], start: np.ndarray, lower: np.ndarray, upper: np.ndarray,
            noise: float, groups: Mapping[int, list[int]]) -> _Selection:
    """Greedy forward selection: free, one at a time, the term whose fit (one share for all channels) lowers the
    error most, while that lowers it by more than GAIN of what is left and what is left is above the noise; then
    give each freed term a share per channel where that again lowers the error by more than GAIN (module
    docstring). `groups` maps a specular term to its shape columns: a *reshape* frees them together (one step),
    and is taken over the best single term only when it leaves less than 1 - GAIN of that one's error."""
    pixels = sum(p.pixels for p in problems) or 1
    floor = pixels * noise * noise
    scale = sum(p.yy for p in problems) + 1.0  # the size of the errors' rounding: |y|^2
    shape_columns = {j for js in groups.values() for j in js}
    free: list[int] = []
    order: list[int] = []
    reshaped: list[int] = []
    memo: dict[tuple[int, bytes], _Normal] = {}
    shares, sse = _fit_subset(problems, free, [], start, lower, upper, augmented=memo)
    slack = _BOUND_SLACK * scale
    while len(order) < MAX_FREED and sse > floor:
        # Candidates are ruled out by a lower bound of their error where that cannot change the choice (the same
        # as fitting every one). A step's choice: the best single term, or the best reshape when it leaves less
        # than 1 - GAIN of the single term's error, by more than the errors' rounding (between the rounding noise
        # of two exact fits the simpler change is the answer); and that choice must leave less than `gained`.
        gained = sse - max(GAIN * sse, floor)
        bounds = {k: _lower_bound(problems, [*free, k], start) for k in range(start.size)
                  if k not in free and k not in shape_columns}
        ranked = sorted(bounds, key=lambda j: (bounds[j], j))
        groups_left = {spec: [c for c in (spec, *shapes) if c not in free] for spec, shapes in groups.items()
                       if spec not in reshaped}
        group_bounds = {spec: _lower_bound(problems, [*free, *columns], start) for spec, columns in groups_left.items()}

        fit = partial(_fit_freeing, problems, free, start, lower, upper, shares, memo)
        if groups_left and (not bounds or min(group_bounds.values()) < min(bounds.values())):
            # the reshape first (it looks best): a single term matters only if it can stop it (leave at most
            # `stops`), or, with no reshape to weigh, gain enough itself (a reshape that cannot gain enough cannot
            # be taken: the single term it beats gains less)
            reshape = _best_reshape(fit, groups_left, group_bounds, gained, slack)
            if reshape is None:
                best = _best_plain(fit, ranked, bounds, gained, slack)
            else:
                stops = max(reshape[3] / (1.0 - GAIN), reshape[3] + slack)  # a single term above it: beaten
                plain = _best_plain(fit, ranked, bounds, stops + slack, slack)
                # above `stops` (plus the rounding) the best single term, whichever it is, lets the reshape be taken
                best = reshape if plain is None or plain[3] > stops + slack or _beats(reshape, plain, slack) \
                    else plain
        else:
            # the single terms first; with no reshape left to weigh, one matters only if it can gain enough
            plain = _best_plain(fit, ranked, bounds, None if groups_left else gained, slack)
            needed = gained if plain is None else min(gained, plain[3] - max(GAIN * plain[3], slack))
            reshape = _best_reshape(fit, groups_left, group_bounds, needed, slack)
            best = reshape if reshape is not None and _beats(reshape, plain, slack) else plain
        if best is None or sse - best[3] <= max(GAIN * sse, floor):
            break
        free.extend(best[0])
        if best is reshape:
            reshaped.append(best[1])
        if best[1] not in order:
            order.append(best[1])
        shares, sse = best[2], best[3]
    colour: list[int] = []
    for k in list(order):
        if sse <= floor:
            break
        if k in reshaped:  # a reshaped highlight keeps one share per column
            continue
        rest = [j for j in free if j != k and j not in colour]
        if _lower_bound(problems, rest, start, [*colour, k]) > sse - max(GAIN * sse, floor) + _BOUND_SLACK * scale:
            continue  # cannot gain enough: not fitted
        cand_shares, cand_sse = _fit_subset(problems, rest, [*colour, k], start, lower, upper, shares, memo)
        if sse - cand_sse > max(GAIN * sse, floor):
            colour.append(k)
            shares, sse = cand_shares, cand_sse
    return _Selection(shares, order, reshaped)


@dataclass
class _Layout:
    """A scene's term images laid out for the fit against one reference frame, made once per reference: at the
    reference's covered pixels (raster order), per channel an (N, K) float32 matrix, a pixel's terms in a row, the
    columns in `order` (the terms without shape, then the `shapes` shape columns); `usable` (H, W) where every term
    is finite and the reference is the clamped sum of its terms (elsewhere, per-vertex clamping under Gouraud
    shading, the linear model does not hold: such pixels are left out)."""

    reference: Frame
    order: list[int]
    shapes: int
    channels: list[np.ndarray]
    usable: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {"order": np.asarray(self.order, np.int64), "shapes": np.asarray([self.shapes], np.int64),
                "channels": np.stack(self.channels), "usable": self.usable}

    @classmethod
    def of_arrays(cls, arrays: Mapping[str, np.ndarray], reference: Frame, terms: tuple[Term, ...]) -> _Layout | None:
        """The layout `arrays()` gave, for `reference` and `terms`, or None when it does not fit them."""
        order, shapes, channels, usable = (arrays.get(n) for n in ("order", "shapes", "channels", "usable"))
        if order is None or shapes is None or channels is None or usable is None:
            return None
        plain = [k for k, t in enumerate(terms) if not t.shape]
        want = plain + [k for k, t in enumerate(terms) if t.shape]
        n = int(np.count_nonzero(reference.coverage))
        if order.tolist() != want or shapes.tolist() != [len(want) - len(plain)] or \
                channels.shape != (3, n, len(terms)) or channels.dtype != np.float32 or \
                usable.shape != reference.coverage.shape or usable.dtype != bool:
            return None
        return cls(reference, want, len(want) - len(plain), [channels[c] for c in range(3)], usable)


def _keep_layout(images: TermImages, layout: _Layout) -> _Layout:
    """Keep `layout` with `images` (for the last two references it was made for)."""
    if len(images.layouts) >= 2:  # a scene's reference, and the other one closest_reference may pick
        images.layouts.pop(next(iter(images.layouts)))
    images.layouts[id(layout.reference)] = layout
    return layout


def _layout(images: TermImages, reference: Frame) -> _Layout:
    """images' _Layout for `reference`, memoised on `images` (_keep_layout)."""
    found = _kept_layout(images, reference)
    if found is not None:
        return found
    terms = images.terms
    stack, finite, total = images._full()
    plain = [k for k, t in enumerate(terms) if not t.shape]
    shapes = [k for k, t in enumerate(terms) if t.shape]
    order = plain + shapes
    at = np.flatnonzero(reference.coverage)
    pixels = stack.reshape(len(terms), -1, 3)[order][:, at]  # (K, N, 3)
    channels = [np.ascontiguousarray(pixels[:, :, c].T) for c in range(3)]
    consistent = _channel_max(np.abs(total - reference.rgb)) <= CONSISTENT
    return _keep_layout(images, _Layout(reference, order, len(shapes), channels, finite & consistent))


def explain(student: Frame, reference: Frame, images: TermImages, *, threshold: float) -> TermsReport:
    """Fit the student's image by the term images (module docstring) and judge every term."""
    with stage("terms"):
        return _explain(student, reference, images, threshold)


def _explain(student: Frame, reference: Frame, images: TermImages, threshold: float) -> TermsReport:
    terms = list(images.terms)
    K = len(terms)
    s_rgb = student.rgb
    covered = student.coverage & reference.coverage
    layout = _layout(images, reference)  # the term images as the fit reads them, and the pixels it may use
    s_finite = np.isfinite(s_rgb[..., 0]) & np.isfinite(s_rgb[..., 1]) & np.isfinite(s_rgb[..., 2])
    base = erode(covered) & layout.usable
    # an unclamped pow() of a negative cosine: black (or NaN) where a light's cosine is negative under the gate
    hole, undefined = _undefined_area(s_rgb, reference.rgb, base, images, threshold)
    valid = base & s_finite & ~hole
    lower = np.array([-_BACK_BOUND if t.kind == "diffuse-back" else 0.0 for t in terms])
    upper = np.array([_BACK_BOUND if t.kind == "diffuse-back" else _SHARE_BOUND for t in terms])
    start = np.array([1.0 if t.reference else 0.0 for t in terms])
    noise = threshold / 4.0
    index = {t.id: k for k, t in enumerate(terms)}
    groups = {index[f"specular-{t.light}"]: [index[f"{kind}-{t.light}"] for kind in SHAPE_KINDS]
              for t in terms if t.kind == "specular" and all(f"{kind}-{t.light}" in index for kind in SHAPE_KINDS)}

    rows = np.flatnonzero(valid[covered])  # the fitted pixels among the covered ones
    # the student's covered pixels as on screen (NaN / Inf: 0 / 1), and the fitted ones among them (finite there)
    y_cov = np.clip(np.nan_to_num(s_rgb[covered].astype(np.float64), nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    y_valid = y_cov[rows]  # (N, 3)
    # a saturated pixel only says "at least 1": in its channel's fit it is a lower bound (censored least squares)
    masks = [y_valid[:, c] < _SATURATED for c in range(3)]
    targets = [y_valid[masks[c], c] for c in range(3)]

    # the term images at the covered pixels, per channel (N_covered, K) float32, columns in `layout.order`
    at = np.flatnonzero(covered[reference.coverage])  # the covered pixels among the reference's
    everywhere = at.size == layout.channels[0].shape[0]
    on_covered = [m if everywhere else np.take(m, at, axis=0) for m in layout.channels]
    # the fitted pixels' rows, float64: each channel's unsaturated ones (the least squares) and saturated ones
    # (np.take: several times faster than fancy indexing)
    full = [np.take(on_covered[c], rows[masks[c]], axis=0).astype(np.float64) for c in range(3)]
    full_sat = [np.take(on_covered[c], rows[~masks[c]], axis=0).astype(np.float64) for c in range(3)]
    plain = len(layout.order) - layout.shapes

    # the shape columns only take part when the reference's terms as they are leave an error over the noise
    with_shapes = [_Normal.of(full[c], targets[c], full_sat[c]) for c in range(3)]
    idx = layout.order[:plain]
    problems = [p.first(plain) for p in with_shapes]
    floor = sum(p.pixels for p in problems) * noise * noise
    if groups and _fit_subset(problems, [], [], start[idx], lower[idx], upper[idx])[1] > floor:
        idx, problems = layout.order, with_shapes
    m = len(idx)
    blocks = [full[c][:, :m] for c in range(3)]  # channel c's unsaturated fitted pixels, (N_c, m)

    local = {k: i for i, k in enumerate(idx)}
    l_start, l_lower, l_upper = start[idx], lower[idx], upper[idx]
    l_groups = {local[k]: [local[j] for j in js] for k, js in groups.items() if all(j in local for j in js)}
    selection = _select(problems, l_start, l_lower, l_upper, noise, l_groups)
    # once more without the outliers of that fit (a misplaced highlight must not bend the other terms' shares)
    trimmed = []
    for c in range(3):
        r = targets[c] - blocks[c] @ selection.shares[:, c]
        mad = float(np.median(np.abs(r - np.median(r)))) if r.size else 0.0
        cutoff = max(OUTLIER_FLOOR, 4 * 1.4826 * mad)
        out = np.abs(r) > cutoff
        p = problems[c]
        sat = p.saturated
        sat_out = None if sat is None else _SATURATED - sat @ selection.shares[:, c] > cutoff  # far below its bound
        if out.any() or (sat_out is not None and sat_out.any()):
            # the Gram form without the outliers' rows: subtract what they added
            A, y = blocks[c][out], targets[c][out]
            trimmed.append(_Normal(p.gram - A.T @ A, p.rhs - A.T @ y, p.yy - float(y @ y), p.pixels - int(out.sum()),
                                   None if sat is None or sat_out is None else sat[~sat_out]))
        else:
            trimmed.append(p)
    if any(p is not q for p, q in zip(problems, trimmed, strict=True)):
        selection = _select(trimmed, l_start, l_lower, l_upper, noise, l_groups)
    # back to the indices of `terms` (terms left out of the fit: held at their start)
    shares = np.repeat(start[:, None], 3, axis=1)
    shares[idx] = selection.shares
    free = [idx[i] for i in selection.order]
    reshaped = [idx[i] for i in selection.reshaped]

    # the residual over every covered pixel (NaN / Inf of the student: shown as 0 / 1, as on screen)
    fitted = np.clip(np.stack([on_covered[c][:, :m] @ selection.shares[:, c].astype(np.float32) for c in range(3)],
                              axis=1), 0.0, 1.0)
    r_cov = y_cov - fitted
    signed = np.zeros(covered.shape, np.float32)
    signed[covered] = _largest_magnitude(r_cov)
    n = int(np.count_nonzero(valid))
    r_valid = signed[valid]
    over = np.abs(r_valid) > threshold
    unexplained = float(np.count_nonzero(over)) / n if n else 0.0
    brighter = float(np.count_nonzero(over & (r_valid > 0))) / n if n else 0.0
    darker = float(np.count_nonzero(over & (r_valid < 0))) / n if n else 0.0

    support = np.zeros((K, 3), np.int64)
    energy = np.zeros((K, 3))
    # column sums as products with ones (BLAS; counts exact in float32 below 2^24): faster than sums over axis 0
    support[idx] = np.stack([np.ones(b.shape[0], np.float32) @ (b > _SEEN).astype(np.float32) for b in blocks],
                            axis=1).astype(np.int64)
    energy[idx] = np.stack([np.ones(b.shape[0]) @ b for b in blocks], axis=1)
    fits: list[TermFit] = []
    for k, term in enumerate(terms):
        if term.shape:  # part of its specular's fit (a reshape), not a term of its own
            continue
        carries = [bool(support[k, c] >= MIN_SUPPORT) for c in range(3)]
        if term.light in undefined and term.kind == "specular":
            channels = [1.0 if carries[c] else None for c in range(3)]
            fits.append(TermFit(term, 1.0, channels, "undefined", _undefined_sentence(term, undefined[term.light]),
                                rank=-1))
            continue
        if k in reshaped:
            fits.append(_reshaped(term, k, groups[k], shares, energy, carries, free.index(k)))
            continue
        channels = [float(shares[k, c]) if carries[c] else None for c in range(3)]
        if not any(carries):
            verdict = "absent" if term.counterpart else "not seen"
            fits.append(TermFit(term, None, channels, verdict, _sentence(term, verdict, None, channels)))
            continue
        weights = np.array([energy[k, c] if carries[c] else 0.0 for c in range(3)])
        share = float(np.sum(weights * shares[k]) / np.sum(weights)) if weights.sum() > 0 else float(start[k])
        twin = _twin(problems, [terms[i] for i in idx], local[k]) if k in free else None
        elsewhere = 0.0  # brighter than the fit where this term has nothing: its light seems to be elsewhere
        if n and k in free:
            column = [np.take(on_covered[c][:, local[k]], rows) for c in range(3)]
            outside = np.maximum(np.maximum(column[0], column[1]), column[2]) <= _SEEN
            elsewhere = float(np.count_nonzero(over & (r_valid > 0) & outside)) / n
        verdict = _verdict(term, share, [c for c in channels if c is not None], elsewhere) if k in free else \
            ("as reference" if term.reference else "absent")
        fits.append(TermFit(term, share, channels, verdict, _sentence(term, verdict, share, channels, twin),
                            twin.id if twin else None, free.index(k) if k in free else None))
    return TermsReport(fits, n, unexplained, brighter, darker, signed, threshold)


def _twin(problems: list[_Normal], terms: list[Term], k: int) -> Term | None:
    """Another reference term whose image is (nearly) a multiple of term k's on the fitted pixels."""
    gram = _summed(problems).gram
    for j, other in enumerate(terms):
        if j == k or not other.reference or not terms[k].reference:
            continue
        denom = float(np.sqrt(gram[k, k] * gram[j, j]))
        if denom > 0 and gram[k, j] / denom > COLLINEAR:
            return other
    return None


def _channel_max(rgb: np.ndarray) -> np.ndarray:
    """(...) the largest of the three channels of (..., 3) (as .max(axis=-1), several times faster on a short last
    axis; NaN propagates)."""
    return np.maximum(np.maximum(rgb[..., 0], rgb[..., 1]), rgb[..., 2])


def _largest_magnitude(rgb: np.ndarray) -> np.ndarray:
    """(...) the channel of (..., 3) with the largest magnitude, the first of equal ones (as a take_along_axis of
    argmax(abs) over the last axis, without its slow short-axis reduction)."""
    a = np.abs(rgb)
    first = a[..., 1] > a[..., 0]
    out = np.where(first, rgb[..., 1], rgb[..., 0])
    return np.where(a[..., 2] > np.maximum(a[..., 0], a[..., 1]), rgb[..., 2], out)


def _undefined_area(s_rgb: np.ndarray, ref_rgb: np.ndarray, base: np.ndarray,
                    images: TermImages, threshold: float) -> tuple[np.ndarray, dict[int, float]]:
    """The student's black (or NaN) pixels that an unclamped pow() of a negative cosine explains, and per light
    whose negative-cosine area (`images.undefined`) they fill the fraction of it that is black. A light's area is
    judged when it has MIN_SUPPORT fitted pixels: black on over UNDEFINED_HIT of them, and over UNDEFINED_INSIDE of
    the student's black pixels (where the reference is not black) within UNDEFINED_REACH pixels of it."""
    negative = images.undefined
    hole = np.zeros(base.shape, bool)
    if not negative:
        return hole, {}
    # black or NaN (NaN compares false and propagates through the channels' max)
    dark = ~(_channel_max(s_rgb) >= _BLACK) & base & (_channel_max(ref_rgb) > threshold)
    n_dark = int(np.count_nonzero(dark))
    found: dict[int, float] = {}
    if n_dark < MIN_SUPPORT:
        return hole, found
    for light, area in negative.items():
        inside = area & base
        n_inside = int(np.count_nonzero(inside))
        if n_inside < MIN_SUPPORT:
            continue
        hit = float(np.count_nonzero(inside & dark)) / n_inside
        reach = images.beyond.get(light)
        if reach is None:  # the scene's alone: kept with its images
            reach = ~area
            for _ in range(UNDEFINED_REACH):
                reach = erode(reach)
            images.beyond[light] = reach
        near = dark & ~reach
        if hit > UNDEFINED_HIT and np.count_nonzero(near) > UNDEFINED_INSIDE * n_dark:
            found[light] = hit
            hole |= ~reach  # the whole area, not only its black pixels: per-vertex shading blends it out
    return hole, found


def _reshaped(term: Term, k: int, shapes: list[int], shares: np.ndarray, energy: np.ndarray, carries: list[bool],
              rank: int) -> TermFit:
    """The verdict of a specular term freed with its shape columns. Every lobe is the light's specular colour at
    its peak (cos = 1), so the sum of the lobes' shares is the highlight's peak against the reference's (the
    share); which lobe carries most of the fitted highlight's light says broader or narrower."""
    columns = [k, *shapes]
    peak = shares[columns].sum(axis=0)  # (3,)
    channels = [float(peak[c]) if carries[c] else None for c in range(3)]
    weights = np.array([energy[k, c] if carries[c] else 0.0 for c in range(3)])
    share = float(np.sum(weights * peak) / np.sum(weights)) if weights.sum() > 0 else float(peak.mean())
    light = [float(np.sum(shares[j] * energy[j])) for j in columns]
    total = sum(light) or 1.0
    broad, narrow = light[1] / total, light[2] / total
    if share < MISSING_BELOW or broad + narrow <= 0.0:
        verdict = "missing" if share < MISSING_BELOW else "scaled" if abs(share - 1.0) > SCALE_TOLERANCE else \
            "as reference"
        return TermFit(term, share, channels, verdict, _verdict_sentence(term, verdict, share, channels), rank=rank)
    what = term.title[0].upper() + term.title[1:]
    if broad >= narrow:
        shape = (f"your highlight is broader than the reference's, as if the shininess were lower or ignored "
                 f"({100 * broad:.0f} % of its light fits a lobe of exponent {SHAPE_EXPONENTS['specular-broad']})")
    else:
        shape = (f"your highlight is narrower than the reference's, as if the shininess were higher "
                 f"({100 * narrow:.0f} % of its light fits a lobe of exponent "
                 f"{SHAPE_EXPONENTS['specular-narrow']})")
    bright = "" if abs(share - 1.0) <= SCALE_TOLERANCE else f", {share:.2f} times as bright at its peak"
    return TermFit(term, share, channels, "reshaped",
                   f"{what}: {shape}{bright}: check the exponent of pow() and the vectors whose cosine it raises.",
                   rank=rank)


def _undefined_sentence(term: Term, hit: float) -> str:
    what = term.title[0].upper() + term.title[1:]
    return (f"{what}: your image is black (or NaN) on {100 * hit:.0f} % of the lit pixels where its cosine "
            f"(R.V or N.H) is negative: pow() of a negative number is undefined, clamp with max(cos, 0.0) before "
            f"pow().")


def _verdict(term: Term, share: float, channels: list[float], elsewhere: float) -> str:
    if term.counterpart:
        if share > EXTRA_ABOVE:
            return "extra"
        if share < -EXTRA_ABOVE:
            return "negative"
        return "absent"
    if share < MISSING_BELOW:
        return "missing"
    spread = max(channels) - min(channels) if channels else 0.0
    if len(channels) > 1 and spread > COLOUR_SPREAD and spread > COLOUR_SPREAD * max(channels):
        return "coloured"
    if term.kind == "specular" and share < 0.5 and elsewhere > UNEXPLAINED_FRACTION / 2:
        return "misplaced"
    if abs(share - 1.0) > SCALE_TOLERANCE:
        return "scaled"
    return "as reference"


_CHANNEL_NAMES = ("red", "green", "blue")


def _sentence(term: Term, verdict: str, share: float | None, channels: list[float | None],
              twin: Term | None = None) -> str:
    text = _verdict_sentence(term, verdict, share, channels)
    if twin is not None:
        text += f" On this scene it cannot be told apart from the {twin.title}."
    return text


def _verdict_sentence(term: Term, verdict: str, share: float | None, channels: list[float | None]) -> str:
    what = term.title[0].upper() + term.title[1:]
    if verdict == "not seen":
        return f"{what}: too little of it on this scene to judge."
    if verdict == "absent":
        return f"{what}: none, as in the reference."
    assert share is not None
    if verdict == "as reference":
        return f"{what}: as in the reference (share {share:.2f})."
    if verdict == "missing":
        return f"{what}: missing from your image (share {share:.2f})."
    if verdict == "scaled":
        return f"{what}: {share:.2f} times the reference's ({'too bright' if share > 1 else 'too dark'})."
    if verdict == "coloured":
        parts = ", ".join(f"{name} x{c:.2f}" for name, c in zip(_CHANNEL_NAMES, channels, strict=True) if c is not None)
        return f"{what}: another colour than the reference's ({parts})."
    if verdict == "misplaced":
        return (f"{what}: the reference's highlights are missing (share {share:.2f}) and your image has bright "
                f"spots no term explains: the highlight seems to be elsewhere.")
    if verdict == "extra":
        if term.kind == "diffuse-back":
            return (f"{what}: your image lights the side facing away from light {term.light} "
                    f"(share {share:.2f}), where the reference has no diffuse light.")
        return (f"{what}: your image has highlights of light {term.light} where the surface faces away from it "
                f"(share {share:.2f}); the reference has none there.")
    if verdict == "negative":
        return (f"{what}: the side facing away from light {term.light} is darker than the other terms allow "
                f"(share {share:.2f}): light subtracted where N.L < 0.")
    return f"{what}: {verdict}."


def decompose(renderer: Renderer, scene: Scene, model: LightingModel, student: Frame, reference: Frame, *,
              threshold: float, stored: MutableMapping[tuple, dict[str, np.ndarray]] | None = None) -> TermsReport:
    """Render (or reuse: `stored`, see render_terms) the scene's term images at the student image's size and
    explain the student's image."""
    h, w = student.colour.shape[:2]
    with stage("terms"):
        images = render_terms(renderer, scene, model, (w, h), stored, reference)
    return explain(student, reference, images, threshold=threshold)


def measure(scene_names: list[str] | None = None, repeats: int = 5) -> list[dict]:
    """What the decomposition costs per scene (docs/bench.md): the term renders (once per worker and scene: they
    are reference code, memoised: compiling their programs included), the fit (every graded scene, the median of
    `repeats`) of the reference itself and of a wrong image (the reference with its last reference term at half
    its share: the selection runs, with the shape columns), the reference render for scale (its program
    compiled). Seconds of CPU time of this process (all its threads, llvmpipe's included), so that the other
    load of a shared machine does not count."""
    import time

    from grader.core.resources import data_dir
    from grader.spec.scene import resolve_scene

    names = scene_names or sorted(p.stem for p in data_dir("scenes").glob("*.toml"))
    renderer = Renderer()
    rows = []
    try:
        for name in names:
            scene = resolve_scene(name)
            model = scene.default_model
            if not scene_terms(scene):
                continue
            size = (scene.image.width, scene.image.height)
            t0 = time.process_time()
            ref = renderer.render_reference(scene, model)
            t1 = time.process_time()
            _CACHE.clear()
            images = render_terms(renderer, scene, model, size)
            t2 = time.process_time()
            shares = np.array([1.0 if t.reference else 0.0 for t in images.terms], np.float32)
            shares[max(k for k, t in enumerate(images.terms) if t.reference)] = 0.5
            wrong_rgb = np.clip(np.tensordot(shares, images._full()[0], axes=1), 0.0, 1.0)
            wrong = Frame(np.concatenate([wrong_rgb, np.ones((*wrong_rgb.shape[:2], 1), np.float32)], axis=2),
                          ref.coverage)
            fits: dict[str, list[float]] = {"fit_s": [], "fit_wrong_s": []}
            for _ in range(repeats):
                for key, student in (("fit_s", ref), ("fit_wrong_s", wrong)):
                    start = time.process_time()
                    explain(student, ref, images, threshold=0.02)
                    fits[key].append(time.process_time() - start)
            rows.append({"scene": name, "model": str(model), "pixels": size[0] * size[1], "terms": len(images.terms),
                         "reference_s": t1 - t0, "term_renders_s": t2 - t1,
                         **{key: sorted(v)[len(v) // 2] for key, v in fits.items()}})
    finally:
        renderer.release()
    return rows


__all__ = ["Term", "TermImages", "TermFit", "TermsReport", "scene_terms", "render_terms", "explain", "decompose",
           "box_least_squares", "erode", "MISSING_BELOW", "SCALE_TOLERANCE", "COLOUR_SPREAD", "EXTRA_ABOVE",
           "UNEXPLAINED_FRACTION", "COLLINEAR", "MIN_SUPPORT", "measure"]


if __name__ == "__main__":  # python -m grader.grading.terms [SCENE ...]: the cost table of docs/bench.md
    import sys

    table = measure(sys.argv[1:] or None)
    print("| scene | model | terms | reference render ms | term renders ms (once per worker) | fit ms (per grade) | "
          "fit ms, a wrong image |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for row in table:
        print(f"| {row['scene']} | {row['model']} | {row['terms']} | {1000 * row['reference_s']:.0f} | "
              f"{1000 * row['term_renders_s']:.0f} | {1000 * row['fit_s']:.0f} | {1000 * row['fit_wrong_s']:.0f} |")

    def median(key: str) -> float:
        values = sorted(r[key] for r in table)
        return 1000 * values[len(values) // 2]

    print(f"\nmedian over {len(table)} scenes: fit {median('fit_s'):.0f} ms (a wrong image "
          f"{median('fit_wrong_s'):.0f} ms), term renders {median('term_renders_s'):.0f} ms")
