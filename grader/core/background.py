"""One background thread that runs calls in the order they are handed to it.

For work whose heavy part runs without the GIL (zlib, numpy loops), so that it proceeds on another core while the
caller goes on: a grade's PNG encoding (grader.grading.pipeline). `submit` returns a Future; `wait` returns once
everything submitted so far has run. The thread starts at the first submit, with a small stack (a sandbox
worker's memory limit counts thread stacks), as a daemon; a fork's child starts its own (the parent's thread
does not exist there).
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

T = TypeVar("T")

STACK_BYTES = 1 << 20
"""Stack of a background thread."""


class Background:
    """A named background thread (see the module docstring)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._queue: queue.Queue | None = None
        self._pid = 0
        self._lock = threading.Lock()

    def submit(self, fn: Callable[..., T], *args: Any) -> Future[T]:
        """Run fn(*args) on the thread, after everything submitted before; its result or exception is the
        Future's."""
        future: Future[T] = Future()
        self._started().put((future, fn, args))
        return future

    def wait(self) -> None:
        """Return once everything submitted so far has run (at once when nothing was)."""
        if self._queue is not None and self._pid == os.getpid():
            self._queue.join()

    def _started(self) -> queue.Queue:
        with self._lock:
            if self._queue is None or self._pid != os.getpid():
                self._queue, self._pid = queue.Queue(), os.getpid()
                previous = threading.stack_size(STACK_BYTES)
                try:
                    threading.Thread(target=_run, args=(self._queue,), name=self.name, daemon=True).start()
                finally:
                    threading.stack_size(previous)
            return self._queue


def _run(calls: queue.Queue) -> None:
    while True:
        future, fn, args = calls.get()
        try:
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(fn(*args))
                except BaseException as exc:  # the caller's to see, through the Future
                    future.set_exception(exc)
        finally:
            calls.task_done()


__all__ = ["Background", "STACK_BYTES"]
