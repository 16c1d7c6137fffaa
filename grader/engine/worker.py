"""The GL state of a sandbox worker: the state factory `grader.sandbox.pool.WorkerPool` uses by default.

Inside a pool job, ``worker_state()`` (grader.sandbox.pool, or `gl_worker_state` here, typed) gives the worker's
`GLWorkerState`: ``.ctx`` (the process's GL context, `grader.engine.gl.shared_context`, made on first use by
the one place contexts are made, and kept warm for later jobs), ``.renderer`` (a `grader.engine.render.Renderer`
on it, with its program cache) and, from the generic `WorkerState`, ``.cache`` (a dict jobs may fill, e.g.
compiled programs keyed by source) and ``.jobs_run``. It is per process and only exists inside a worker.

The pool names the factory (``grader.engine.worker:GLWorkerState``) and each spawned worker imports it before it
reports ready; the GL modules are imported on first use, so a pool with ``preload=()`` still starts its workers
without numpy or moderngl (the pool's `preload` decides what is imported before a job's timeout starts).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from grader.sandbox.pool import WorkerState, worker_state

if TYPE_CHECKING:
    import moderngl

    from grader.engine.render import Renderer

__all__ = ["GLWorkerState", "gl_worker_state"]


class GLWorkerState(WorkerState):
    """A `WorkerState` with the worker's GL context and renderer, both made on first use."""

    def __init__(self) -> None:
        super().__init__()
        self._ctx: moderngl.Context | None = None
        self._renderer: Renderer | None = None

    @property
    def ctx(self) -> moderngl.Context:
        """The worker's moderngl context, created on first use and kept for every later job."""
        if self._ctx is None:
            from grader.engine.gl import shared_context
            self._ctx = shared_context()
        return self._ctx

    @property
    def renderer(self) -> Renderer:
        """A `grader.engine.render.Renderer` on `ctx` (its program cache lives as long as the worker)."""
        if self._renderer is None:
            from grader.engine.render import Renderer
            self._renderer = Renderer(self.ctx)
        return self._renderer


def gl_worker_state() -> GLWorkerState:
    """The current worker's `GLWorkerState`: RuntimeError outside a pool job, TypeError in a pool made with
    another `state` factory."""
    state = worker_state()
    if not isinstance(state, GLWorkerState):
        raise TypeError(f"this worker's state is a {type(state).__qualname__}, not a GLWorkerState: its pool was "
                        f"made with another state factory")
    return state
