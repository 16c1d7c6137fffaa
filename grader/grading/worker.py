"""The grading worker: the state of the sandbox workers that grade (`grader grade`, `grader batch`, the service,
`grader warm`, the bench). Its GL context and the grading code are made ready before the worker reports ready,
so that a fresh worker's first grade pays for neither (~40 ms for the context, ~40 ms for the imports on an
idle machine): they are the worker's start, not a submission's time."""

from __future__ import annotations

import importlib
import os
from typing import Any

from grader.engine.worker import GLWorkerState
from grader.sandbox.pool import WorkerPool

GRADING_STATE = "grader.grading.worker:GradingWorkerState"
"""The name `WorkerPool(state=...)` takes for this state (resolved in the spawned workers)."""
_GRADING_MODULES = ("grader.grading.pipeline", "grader.grading.diagnosis", "grader.grading.matching",
                    "grader.grading.terms", "grader.grading.uniform_variants", "grader.grading.warming",
                    "numpy.ma")  # numpy.median imports numpy.ma on its first call (~8 ms)


class GradingWorkerState(GLWorkerState):
    """A GLWorkerState whose context exists and whose grading modules are imported at construction."""

    def __init__(self) -> None:
        super().__init__()
        for name in _GRADING_MODULES:
            importlib.import_module(name)
        _ = self.renderer  # the GL context and its renderer, made now


def grading_pool(workers: int = 1, **options: Any) -> WorkerPool:
    """A sandbox pool of `workers` grading workers (GradingWorkerState); with several, llvmpipe's threads are
    split between them (LP_NUM_THREADS: the CPUs // workers), so that they do not oversubscribe the machine.
    `options`: WorkerPool's (timeout_s, trusted_timeout_s, memory_limit_bytes, ...)."""
    if workers > 1:
        options.setdefault("lp_num_threads", max(1, (os.cpu_count() or 1) // workers))
    return WorkerPool(workers, state=GRADING_STATE, **options)


__all__ = ["GRADING_STATE", "GradingWorkerState", "grading_pool"]
