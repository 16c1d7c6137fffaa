"""Reference renders of one worker: the warm cache keyed by what determines an image (in memory, over the
persistent store of grader.engine.framestore), the reference a student is graded against (Gouraud's two
readings of the clamp), the reference PNG encoded once."""

from __future__ import annotations

import weakref
from collections.abc import Iterator, MutableMapping
from pathlib import Path
from typing import TypeVar

import moderngl
import numpy as np

from grader import __version__
from grader.core.timing import stage
from grader.engine.framestore import FrameStore, cache_dir_setting, source_digest, user_cache_dir
from grader.engine.gl import describe, driver_settings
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
    error_maps_like,
    fit,
)
from grader.imaging.images import png_bytes, to_uint8
from grader.spec.scene import LightingModel, Scene, Shading

V = TypeVar("V")

# --- worker side -----------------------------------------------------------------------------------------

_PACKAGE = Path(__file__).resolve().parents[1]


def render_environment(ctx: moderngl.Context) -> tuple:
    """What besides a render's key decides its pixels, for the persistent store's names: the GL vendor, renderer
    and version strings of `ctx`, the driver's settings (grader.engine.gl.driver_settings), the grader's version
    with a digest of the code that draws (grader.engine, grader.spec, the mistakes' definitions and the variants
    drawn with the reference's program, the quantities' definitions) and the reference shaders, numpy's and
    moderngl's versions."""
    gl = describe(ctx)
    code = source_digest(_PACKAGE / "engine", _PACKAGE / "spec", _PACKAGE / "grading" / "mistakes.py",
                         _PACKAGE / "grading" / "uniform_variants.py", _PACKAGE / "interface" / "vocabulary.py",
                         Path(__file__))
    return (("gl", gl["GL_VENDOR"], gl["GL_RENDERER"], gl["GL_VERSION"]), ("driver", *driver_settings()),
            ("grader", __version__, code), ("reference", reference_version()), ("numpy", np.__version__),
            ("moderngl", getattr(moderngl, "__version__", "")))


def open_store(ctx: moderngl.Context, default: Path | None = None) -> FrameStore | None:
    """The persistent store in the folder GRADER_CACHE_DIR names (None when it says ``off``), else in `default`
    (the command line's: the user's cache folder; grader.engine.framestore). Its writes are deferred until
    WorkerCache.flush()."""
    directory = cache_dir_setting(user_cache_dir() if default is None else default)
    if directory is None:
        return None
    return FrameStore(directory, environment=render_environment(ctx), deferred=True)


class _StoreMap(MutableMapping[tuple, V]):
    """Values by key in memory, read through from and written through to a persistent `FrameStore` (if any)
    under `namespace`. ``clear()`` and ``del`` drop the memory copies only: the stored entries stay right (the
    store has its own bound). ``len`` and iteration are over the memory copies. `made` holds what callers make
    from the values (by their own keys, in memory only: grader.grading.diagnosis's Difference objects) and is
    cleared with them."""

    def __init__(self, store: FrameStore | None, namespace: str) -> None:
        self.store, self.namespace = store, namespace
        self._memory: dict[tuple, V] = {}
        self.made: dict[tuple, object] = {}

    def _load(self, store: FrameStore, key: tuple) -> V | None:
        raise NotImplementedError

    def _save(self, store: FrameStore, key: tuple, value: V) -> None:
        raise NotImplementedError

    def __getitem__(self, key: tuple) -> V:
        value = self._memory.get(key)
        if value is None and self.store is not None:
            with stage("render_cache"):
                value = self._load(self.store, (self.namespace, key))
            if value is not None:
                self._memory[key] = value
        if value is None:
            raise KeyError(key)
        return value

    def __setitem__(self, key: tuple, value: V) -> None:
        self._memory[key] = value
        if self.store is not None:
            with stage("render_cache"):
                self._save(self.store, (self.namespace, key), value)

    def __delitem__(self, key: tuple) -> None:
        del self._memory[key]

    def peek(self, key: tuple) -> V | None:
        """The memory copy of `key`'s value, or None (the store is not read)."""
        return self._memory.get(key)

    def __iter__(self) -> Iterator[tuple]:
        return iter(self._memory)

    def __len__(self) -> int:
        return len(self._memory)

    def clear(self) -> None:
        self._memory.clear()
        self.made.clear()


class FrameMap(_StoreMap[Frame]):
    """Frames by key, in memory over the persistent store (see _StoreMap)."""

    def _load(self, store: FrameStore, key: tuple) -> Frame | None:
        return store.get(key)

    def _save(self, store: FrameStore, key: tuple, value: Frame) -> None:
        store.put(key, value)


class ArraysMap(_StoreMap[dict[str, np.ndarray]]):
    """Named arrays by key (data derived from renders), in memory over the persistent store (see _StoreMap)."""

    def _load(self, store: FrameStore, key: tuple) -> dict[str, np.ndarray] | None:
        return store.get_arrays(key)

    def _save(self, store: FrameStore, key: tuple, value: dict[str, np.ndarray]) -> None:
        store.put_arrays(key, value)


class WorkerCache:
    """Per-process warm state: the renderer and reference / mistake renders keyed by what determines them
    (scene contents, lighting model, extra defines, the renderer's settings, the reference version), in memory
    and in the persistent `store` (grader.engine.framestore; None: memory only)."""

    def __init__(self, renderer: Renderer, store: FrameStore | None = None) -> None:
        self.renderer = renderer
        self.store = store
        self.frames = FrameMap(store, "reference")
        # mistake variants, keyed by mistakes.variant_key: in memory only, since a grade reads a variant's block
        # (`differences`, stored) and never its frame once the block is known; a cold grade writes less
        self.variants = FrameMap(None, "variant")
        # grader.grading.terms's term images of a scene, stacked for the fit (TermImages.arrays), keyed by
        # render_terms, with their layout per graded reference: a decomposed scene reads its layout and head
        self.terms = ArraysMap(store, "term-images")
        # grader.grading.diagnosis's variant differences (where a variant differs from the reference it is judged
        # against, and by how much at least; its block there apart): keyed by the variant's key and the
        # reference's digest
        self.differences = ArraysMap(store, "variant-difference")
        self.reference_pngs: weakref.WeakKeyDictionary[Frame, bytes] = weakref.WeakKeyDictionary()
        # grader.grading.matching's tells-apart answers (whether a scene tells two models apart: from their
        # references alone), stored too: a fresh process then reads no other model's reference to know them
        self.distinct = ArraysMap(store, "tells-apart")

    def flush(self) -> None:
        """Write what this process stored and the store still holds (its writes are deferred: FrameStore.flush)."""
        if self.store is not None:
            self.store.flush()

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
        return frame.name(repr(("reference", key)))  # the key determines the pixels (what the store relies on)


_local_cache: WorkerCache | None = None


def worker_cache() -> WorkerCache:
    """The worker's cache (inside a sandbox worker) or a process-local one, over the persistent store that
    GRADER_CACHE_DIR names when the cache is first made (open_store)."""
    global _local_cache
    try:
        from grader.engine.worker import gl_worker_state as worker_state
        state = worker_state()
    except (ImportError, RuntimeError):
        state = None
    if state is not None:  # a sandbox.WorkerState: its renderer lives on the worker's context
        if "grading" not in state.cache:
            state.cache["grading"] = WorkerCache(state.renderer, open_store(state.renderer.ctx))
        return state.cache["grading"]
    if _local_cache is None:
        renderer = Renderer()
        _local_cache = WorkerCache(renderer, open_store(renderer.ctx))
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
            other_plain, other_tolerant = error_maps_like(other_prepared, student, prepared, box)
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
