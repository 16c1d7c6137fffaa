"""grader.core.background: calls run in order on one thread of their own, results and errors come back through
futures, wait() waits for everything submitted, and a fork's child gets a thread of its own."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from grader.core.background import Background
from grader.core.timing import StageTimer, stage


def test_calls_run_in_order_on_their_thread_and_report_through_futures():
    background = Background("test-background")
    seen: list[tuple[int, str]] = []

    def record(k: int) -> int:
        time.sleep(0.002 * (3 - k % 3))  # later calls are quicker: order comes from the queue, not from luck
        seen.append((k, threading.current_thread().name))
        return k * k

    futures = [background.submit(record, k) for k in range(9)]
    failed = background.submit(lambda: 1 / 0)
    background.wait()
    assert [k for k, _ in seen] == list(range(9)) and {name for _, name in seen} == {"test-background"}
    assert [f.result() for f in futures] == [k * k for k in range(9)]
    with pytest.raises(ZeroDivisionError):
        failed.result()
    assert background.submit(record, 9).result(timeout=5) == 81  # the thread lives on after an error
    Background("never-used").wait()  # nothing submitted: returns at once


def test_a_stage_on_a_background_thread_counts_beside_the_timed_thread():
    background = Background("test-stages")

    def staged() -> None:
        with stage("png"):
            time.sleep(0.02)

    with StageTimer() as timer:
        with stage("compare"):
            background.submit(staged).result()
    assert timer.beside["png"] >= 0.02 and "png" not in timer.seconds
    assert timer.seconds["compare"] >= 0.02  # the timed thread waited in its own stage


def test_a_forked_child_runs_its_calls_on_a_thread_of_its_own():
    script = """
import os
from grader.core.background import Background
background = Background("forked")
assert background.submit(lambda: 1).result() == 1
pid = os.fork()
if pid == 0:
    ok = background.submit(lambda: 2).result(timeout=5) == 2
    background.wait()
    os._exit(0 if ok else 1)
_, status = os.waitpid(pid, 0)
raise SystemExit(os.waitstatus_to_exitcode(status))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
