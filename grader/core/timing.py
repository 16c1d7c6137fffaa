"""An optional, cheap stage timer for the grading pipeline (used by `grader bench`).

Engine code marks its stages with ``with stage("compare"): ...``. Nothing is measured unless a
:class:`StageTimer` is active (``with StageTimer() as timer: grade(...)``); then each stage's *exclusive*
wall time is added up -- time spent in a stage nested inside another is counted for the inner one only,
so the totals add up to the time spent inside any stage. With no timer active, ``stage()`` returns one
shared do-nothing context manager: a function call and a global lookup per stage.

While a timer is active, GL work is finished (``ctx.finish()``) at the end of a draw so that the time
the rasteriser takes is counted as "render", not as "readback" (GL returns from draw calls before the
pixels exist). That is the only behaviour a timer changes, and it does not change any pixel.

Stage names used by the engine: ``compile`` (the student's program, including the profile checks),
``render`` (drawing: the student's scenes, reference and variant renders), ``readback`` (copying pixels
back, resolving multisampling), ``compare`` (image comparison and scoring statistics), ``diagnosis``
(the diagnosis's own work outside its renders and comparisons), ``match_model``, ``flip`` (the FLIP map),
``png`` (PNG encoding, heatmaps included), ``render_cache`` (reading and writing the persistent render store,
grader.engine.framestore).
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from contextlib import AbstractContextManager, nullcontext

_active: StageTimer | None = None
_NULL = nullcontext()


class _Stage:
    __slots__ = ("timer", "name", "started", "inner")

    def __init__(self, timer: StageTimer, name: str) -> None:
        self.timer, self.name = timer, name

    def __enter__(self) -> None:
        self.inner = 0.0
        self.timer._stack.append(self)
        self.started = time.perf_counter()

    def __exit__(self, *exc) -> None:
        elapsed = time.perf_counter() - self.started
        stack = self.timer._stack
        stack.pop()
        self.timer.seconds[self.name] += elapsed - self.inner
        self.timer.calls[self.name] += 1
        if stack:
            stack[-1].inner += elapsed


class _Beside:
    """A stage on another thread than the timer's: its wall time goes to `beside`, outside the exclusive totals."""

    __slots__ = ("timer", "name", "started")

    def __init__(self, timer: StageTimer, name: str) -> None:
        self.timer, self.name = timer, name

    def __enter__(self) -> None:
        self.started = time.perf_counter()

    def __exit__(self, *exc) -> None:
        elapsed = time.perf_counter() - self.started
        with self.timer._lock:
            self.timer.beside[self.name] += elapsed


class StageTimer:
    """Exclusive wall seconds per stage name, while active (a context manager; not re-entrant). Stages run on
    other threads (grader.core.background: beside the timed thread's work) are added up in `beside`."""

    def __init__(self) -> None:
        self.seconds: defaultdict[str, float] = defaultdict(float)
        self.beside: defaultdict[str, float] = defaultdict(float)
        self._lock = threading.Lock()
        self.calls: defaultdict[str, int] = defaultdict(int)
        self._stack: list[_Stage] = []
        self._previous: StageTimer | None = None
        self.thread = 0  # the thread that entered it

    def __enter__(self) -> StageTimer:
        global _active
        self._previous, _active = _active, self
        self.thread = threading.get_ident()
        return self

    def __exit__(self, *exc) -> None:
        global _active
        _active = self._previous

    def total(self) -> float:
        return sum(self.seconds.values())


def stage(name: str) -> AbstractContextManager:
    """A context manager that times `name` when a StageTimer is active, else does nothing. On another thread than
    the timer's (work handed to grader.core.background, beside the timed thread's) it counts in `beside`."""
    timer = _active
    if timer is None:
        return _NULL
    return _Stage(timer, name) if timer.thread == threading.get_ident() else _Beside(timer, name)


def active() -> bool:
    """True while a StageTimer is active (engine code may then synchronise GL, see the module docstring)."""
    return _active is not None


__all__ = ["StageTimer", "stage", "active"]
