"""grader.sandbox.pool with real worker processes and real GL contexts (Mesa llvmpipe through EGL)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import _sandbox_jobs as jobs
import pytest

from grader.sandbox.pool import Outcome, WorkerPool, WorkerStartError, worker_state

TIMEOUT_S = 3.0   # for the jobs that are meant to time out
SANDBOX_KILL_S = 2.0  # for noticing a deadline and killing the worker on a loaded machine
SLACK_S = 60.0    # for every other job: generous, so a loaded CI machine cannot turn a render into a timeout


@pytest.fixture(scope="module")
def pool():
    with WorkerPool(workers=1, timeout_s=SLACK_S) as p:
        yield p


def _gone(pid: int) -> bool:
    """The process has exited: no /proc entry, or a zombie waiting for init (a killed job's grandchild)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return True


def _wait_gone(pid: int, within_s: float = 3.0) -> bool:
    end = time.monotonic() + within_s
    while not _gone(pid):
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def _assert_next_job_grades(pool: WorkerPool) -> Outcome:
    after = pool.run(jobs.render_scene, "ambient-spheres")
    assert after.status == "ok", after
    assert after.value["coverage"] > 0.1 and after.value["max"] > 0.1
    return after


# --------------------------------------------------------------------------------------------- ok jobs

def test_render_job_returns_ok_and_keeps_the_context_warm(pool):
    first = pool.run(jobs.render_scene, "ambient-spheres")
    second = pool.run(jobs.render_scene, "diffuse-spheres")
    assert first.status == second.status == "ok", (first, second)
    assert first.message == "" and first.value["shape"] == (32, 72, 4)
    assert 0.1 < first.value["coverage"] < 0.9 and first.value["max"] > 0.1
    assert first.value["renderer"]
    assert first.value["state"] == "grader.engine.worker.GLWorkerState"  # the default state factory
    # same process, same GL context and Renderer, one more job on it
    assert first.pid == second.pid == first.value["pid"]
    assert first.value["context"] == second.value["context"]
    assert second.value["jobs_run"] == first.value["jobs_run"] + 1
    assert first.pid in pool.pids() and first.pid != os.getpid()


def test_exception_is_error_and_the_worker_is_reused(pool):
    before = pool.run(jobs.identity_and_pid, 1)
    failed = pool.run(jobs.raise_value_error, "the scene has no lights")
    assert failed.status == "error" and failed.value is None
    assert failed.error_type == "ValueError"
    assert failed.message == "ValueError: the scene has no lights"
    assert "raise ValueError(text)" in failed.traceback and "_sandbox_jobs.py" in failed.traceback
    after = pool.run(jobs.identity_and_pid, 2)
    assert before.pid == failed.pid == after.pid == after.value[1]
    assert after.value[0] == 2


def test_unpicklable_return_value_is_an_error_not_a_crash(pool):
    outcome = pool.run(jobs.unpicklable_result)
    assert outcome.status == "error"
    assert "cannot be sent back to the caller" in outcome.message
    assert pool.run(jobs.echo, "still here").value == "still here"
    unloadable = pool.run(jobs.unloadable_result)
    assert unloadable.status == "error" and "cannot be loaded by the caller" in unloadable.message
    assert unloadable.pid == pool.run(jobs.identity_and_pid, None).pid


# --------------------------------------------------------------------------------------------- timeouts

def test_endless_fragment_shader_times_out_and_the_next_job_grades(pool):
    hung_pid = pool.run(jobs.identity_and_pid, None).pid
    t0 = time.monotonic()
    outcome = pool.run(jobs.render_fragment, (jobs.HANG_FS, (160, 120)), timeout_s=TIMEOUT_S)
    waited = time.monotonic() - t0
    assert outcome.status == "timeout", outcome
    assert outcome.message == "the render did not finish within 3.0 s (an infinite loop in the shader?)"
    assert TIMEOUT_S <= outcome.duration_s < TIMEOUT_S + 2.0
    assert waited < TIMEOUT_S + 2.0
    assert outcome.pid == hung_pid and _gone(hung_pid)
    after = _assert_next_job_grades(pool)
    assert after.pid != hung_pid


def test_plain_while_loop_is_cut_short_by_llvmpipe_or_times_out(pool):
    """llvmpipe ends every shader invocation after 65535 loop iterations (all loops together), so the classic
    `while (x > 0.0)` that never changes x finishes, with x still 1; a GPU driver would hang until the timeout."""
    outcome = pool.run(jobs.render_fragment, (jobs.PLAIN_LOOP_FS, (16, 16)), timeout_s=10.0)
    if "llvmpipe" in pool.run(jobs.process_facts).value["renderer"]:
        assert outcome.status == "ok", outcome
        iterations, x = outcome.value[0, 0, :2]
        assert (iterations, x) == (65535.0, 1.0)
    else:
        assert outcome.status in ("ok", "timeout")


def test_per_call_timeout_overrides_the_pool_default(pool):
    outcome = pool.run(jobs.sleep_then_return, 30.0, timeout_s=0.5)
    assert outcome.status == "timeout" and "within 0.5 s" in outcome.message
    assert 0.5 <= outcome.duration_s < 2.0
    assert pool.run(jobs.sleep_then_return, 0.0).status == "ok"


def test_timeout_kills_what_the_job_started(pool):
    outcome = pool.run(jobs.spawn_grandchild, timeout_s=2.0)
    assert outcome.status == "timeout"
    grandchild = int(outcome.stderr.split("grandchild ")[1].split()[0])
    assert _wait_gone(grandchild), "the job's own child process survived the timeout"


# --------------------------------------------------------------------------------------------- crashes

def test_sigkill_mid_render_is_crashed_and_the_next_job_grades(pool):
    outcome = pool.run(jobs.render_then_kill_self)
    assert outcome.status == "crashed", outcome
    assert outcome.message == "the worker process died (signal 9: SIGKILL) while rendering"
    assert _gone(outcome.pid)
    assert _assert_next_job_grades(pool).pid != outcome.pid


@pytest.mark.parametrize(("job", "arg", "message"), [
    (jobs.kill_self, None, "the worker process died (signal 9: SIGKILL) while rendering"),
    (jobs.exit_hard, 3, "the worker process exited unexpectedly (exit code 3) while rendering"),
    (jobs.segfault, None, "the worker process died (signal 11: SIGSEGV) while rendering"),
])
def test_dying_worker_is_crashed_and_replaced(pool, job, arg, message):
    outcome = pool.run(job, arg)
    assert outcome.status == "crashed", outcome
    assert outcome.message == message and outcome.value is None
    assert pool.run(jobs.echo, "next").value == "next"
    assert outcome.pid not in pool.pids()


def test_segfault_leaves_a_python_traceback_in_stderr(pool):
    outcome = pool.run(jobs.segfault)
    assert "Segmentation fault" in outcome.stderr and "in segfault" in outcome.stderr


def test_memory_limit_ends_a_runaway_allocation_and_the_pool_carries_on():
    limit = int(1.5 * 2**30)
    with WorkerPool(timeout_s=SLACK_S, memory_limit_bytes=limit) as small:
        assert small.run(jobs.process_facts).value["rlimit_data"] == (limit, limit)
        # a real render plus 0.5 GiB fits: the limit does not get in llvmpipe's way
        assert small.run(jobs.allocate_gib, 0.5).status == "ok"
        outcome = small.run(jobs.allocate_gib, 3.0)
        assert outcome.status == "crashed", outcome
        assert outcome.message == "ran out of memory (limit 1.5 GiB) while rendering"
        assert "MemoryError" in outcome.error_type and "Unable to allocate 3.00 GiB" in outcome.traceback
        assert small.run(jobs.render_scene, "ambient-spheres").status == "ok"


# --------------------------------------------------------------------------------------------- map

def test_map_runs_two_at_a_time_and_keeps_the_order():
    with WorkerPool(workers=2, timeout_s=SLACK_S, preload=()) as two:  # no GL in these jobs
        two.map(jobs.sleep_then_return, [0.2, 0.2])  # both workers started and ready
        delays = [0.4, 0.1, 0.2, 0.0, 0.3]
        t0 = time.monotonic()
        outcomes = two.map(jobs.sleep_then_return, delays)
        elapsed = time.monotonic() - t0
        assert [o.status for o in outcomes] == ["ok"] * 5
        assert [o.value[0] for o in outcomes] == delays
        assert len({o.pid for o in outcomes}) == 2
        assert elapsed < 0.85  # concurrent (0.5 s), not one after another (1.0 s)
        assert two.map(jobs.echo, []) == []


def test_map_with_mixed_outcomes_keeps_the_order_and_recovers():
    with WorkerPool(workers=2, timeout_s=2.0, preload=()) as two:
        outcomes = two.map(jobs.act, [("echo", 1), ("raise", "bad"), ("kill", None), ("sleep", 30.0),
                                      ("echo", 5)])
        assert [o.status for o in outcomes] == ["ok", "error", "crashed", "timeout", "ok"]
        assert outcomes[0].value == 1 and outcomes[4].value == 5
        assert outcomes[1].message == "ValueError: bad"
        assert two.map(jobs.act, [("echo", 6), ("echo", 7)])[1].value == 7


def test_concurrent_callers_share_the_pool(pool):
    results: list[Outcome] = []

    def call(i: int) -> None:
        results.append(pool.run(jobs.sleep_then_return, i / 20))

    threads = [threading.Thread(target=call, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(o.value[0] for o in results) == [0 / 20, 1 / 20, 2 / 20, 3 / 20]
    assert len({o.pid for o in results}) == 1


# --------------------------------------------------------------------------------------------- isolation

def test_worker_process_environment(pool):
    facts = pool.run(jobs.process_facts).value
    assert facts["stdin"] == "/dev/null"
    assert facts["ppid"] == os.getpid()
    assert facts["pgid"] == facts["pid"] != os.getpgid(0)  # its own process group
    assert facts["rlimit_data"] == (4 * 2**30, 4 * 2**30)
    assert facts["rlimit_core"] == (0, 0)


def test_worker_output_stays_out_of_the_parents(pool, capfd):
    outcome = pool.run(jobs.chatter, "hello")
    assert outcome.stderr == "stdout: hello\nstderr: hello\nfd2: hello\n"
    out, err = capfd.readouterr()
    assert "hello" not in out and "hello" not in err
    assert pool.run(jobs.echo, None).stderr == ""  # per job, not accumulated


def test_grader_worker_stderr_shows_worker_output(monkeypatch, capfd):
    monkeypatch.setenv("GRADER_WORKER_STDERR", "1")
    with WorkerPool(preload=()) as debug:
        assert debug.run(jobs.chatter, "visible").stderr == ""
    out, err = capfd.readouterr()
    assert "stdout: visible" in err and "stderr: visible" in err and "visible" not in out


def test_lp_num_threads_is_set_in_workers():
    with WorkerPool(lp_num_threads=1) as one:
        facts = one.run(jobs.process_facts).value
    assert facts["lp_num_threads"] == "1"


# --------------------------------------------------------------------------------------------- lifecycle

def test_close_reaps_every_worker_and_refuses_new_jobs():
    p = WorkerPool(workers=2, timeout_s=1.0, preload=())
    p.map(jobs.act, [("sleep", 30.0), ("kill", None)])  # both replaced once
    pids = p.pids()
    assert len(pids) == 2
    p.close()
    p.close()  # idempotent
    assert all(not Path(f"/proc/{pid}").exists() for pid in pids)  # gone and reaped: no zombies
    with pytest.raises(RuntimeError, match="closed"):
        p.run(jobs.echo, 1)


def test_a_jobs_deferred_cache_writes_come_after_its_reply_and_survive_close(tmp_path):
    """A job's reply does not wait for its cache's deferred writes: the worker writes them after it, before the
    next job, and close() lets an idle worker finish them."""
    from grader.engine.framestore import FrameStore

    p = WorkerPool(workers=1, timeout_s=SLACK_S)
    try:
        first = p.run(jobs.deferred_put, (str(tmp_path), "first"))
        assert first.status == "ok" and first.value == {"pending": 1, "on_disk": []}, first
        second = p.run(jobs.deferred_put, (str(tmp_path), "second"))
        assert second.status == "ok" and second.value["pending"] == 1 and len(second.value["on_disk"]) == 1
    finally:
        p.close()
    store = FrameStore(tmp_path, environment=("env",))
    assert store.get(("first",)) is not None and store.get(("second",)) is not None


def test_a_worker_flushes_its_caches_after_the_reply(tmp_path):
    p = WorkerPool(workers=1, timeout_s=SLACK_S, preload=())
    try:
        out = p.run(jobs.flush_waits_for_reply, str(tmp_path))
        assert out.status == "ok" and not (tmp_path / "flushed").exists()
        (tmp_path / "replied").write_text("")
        assert p.run(jobs.echo, 1).value == 1  # the next job runs once the flush is done
        assert (tmp_path / "flushed").read_text() == "after the reply"
    finally:
        p.close()


def test_workers_die_with_the_pool_process(tmp_path):
    """A parent killed with SIGKILL cannot clean up: its workers go too, even one stuck in the driver."""
    script = textwrap.dedent(f"""
        import os, signal, sys, threading, time
        sys.path[:0] = {[str(Path(jobs.__file__).parent), str(Path.cwd())]!r}
        import _sandbox_jobs as jobs
        from grader.sandbox.pool import WorkerPool
        pool = WorkerPool(workers=2, timeout_s=60)
        pids = pool.map(jobs.identity_and_pid, [0, 1])
        threading.Thread(target=pool.map, args=(jobs.render_fragment, [(jobs.HANG_FS, (160, 120))] * 2),
                         daemon=True).start()
        time.sleep(1.0)
        print(*pool.pids(), flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert run.returncode == -signal.SIGKILL, run.stderr
    pids = [int(p) for p in run.stdout.split()]
    assert len(pids) == 2
    assert all(_wait_gone(pid) for pid in pids), "a worker outlived the pool's process"


# --------------------------------------------------------------------------------------------- misuse

def test_jobs_must_be_importable_functions_with_picklable_arguments(pool):
    with pytest.raises(TypeError, match="module-level functions"):
        pool.run(lambda x: x, 1)
    with pytest.raises(TypeError, match="picklable"):
        pool.run(jobs.echo, threading.Lock())
    with pytest.raises(TypeError, match="module-level function"):
        pool.run("jobs.echo", 1)


@pytest.mark.parametrize("kwargs", [{"workers": 0}, {"timeout_s": 0}, {"timeout_s": float("inf")},
                                    {"memory_limit_bytes": 0}, {"lp_num_threads": -1},
                                    {"environment": {"A=B": "1"}}, {"environment": {"": "1"}},
                                    {"environment": {"GALLIVM_PERF": 1}}, {"environment": {"X": "a\0b"}},
                                    {"state": "grader.engine.worker.GLWorkerState"}, {"state": "a:"},
                                    {"state": 3}, {"state": lambda: None}])
def test_bad_pool_settings_are_rejected(kwargs):
    with pytest.raises(ValueError):
        WorkerPool(**kwargs)


def test_worker_state_exists_only_in_workers():
    with pytest.raises(RuntimeError, match="only available inside a job"):
        worker_state()


def test_only_the_untrusted_phase_is_charged_to_timeout_s(pool):
    # 1.6 s of trusted work around 0.4 s of untrusted work, under a 1 s limit: the job ends ok
    steps = [("trusted", 0.8), ("untrusted", 0.2), ("trusted", 0.8), ("untrusted", 0.2)]
    done = pool.run(jobs.phased, steps, timeout_s=1.0, trusted_timeout_s=30.0)
    assert done.status == "ok", done
    assert done.value["limits"] == {"untrusted": 1.0, "trusted": 30.0} and done.value["phase"] == "untrusted"
    assert 0.4 <= done.untrusted_s < 0.9 and 1.6 <= done.trusted_s < 2.6, done
    assert abs(done.value["used"]["trusted"] - done.trusted_s) < 0.2  # the worker's and the parent's measures
    # untrusted time adds up over the phases: 3 x 0.4 s > 1 s, killed in the third, near its limit
    started = time.monotonic()
    cut = pool.run(jobs.phased, [("untrusted", 0.4), ("trusted", 0.5), ("untrusted", 0.4), ("untrusted", 5.0)],
                   timeout_s=1.0, trusted_timeout_s=30.0)
    assert cut.status == "timeout" and cut.phase == "untrusted", cut
    assert "did not finish within 1.0 s" in cut.message
    assert 0.95 <= cut.untrusted_s < 1.5 and time.monotonic() - started < 1.5 + 0.5 + SANDBOX_KILL_S


def test_the_trusted_phase_has_its_own_bound(pool):
    cut = pool.run(jobs.phased, [("untrusted", 0.1), ("trusted", 30.0)], timeout_s=5.0, trusted_timeout_s=0.5)
    assert cut.status == "timeout" and cut.phase == "trusted", cut
    assert "trusted work did not finish within its bound of 0.5 s" in cut.message
    assert 0.5 <= cut.trusted_s < 1.5 and cut.untrusted_s < 1.0
    _assert_next_job_grades(pool)


def test_a_checkpoint_survives_a_timeout_or_a_crash_and_is_dropped_when_the_job_ends(pool):
    timed_out = pool.run(jobs.checkpoints_then, (["first", {"part": 2}], 30.0), timeout_s=0.5)
    assert timed_out.status == "timeout" and timed_out.checkpoint == {"part": 2}  # the last one
    crashed = pool.run(jobs.checkpoints_then, ([b"x" * 200_000], None))  # larger than a pipe's buffer
    assert crashed.status == "crashed" and crashed.checkpoint == b"x" * 200_000
    finished = pool.run(jobs.checkpoints_then, (["partial"], 0.0))
    assert finished.status == "ok" and finished.value == "done" and finished.checkpoint is None
    plain = pool.run(jobs.identity_and_pid, 1)  # the next job starts without the last one's checkpoint
    assert plain.status == "ok" and plain.checkpoint is None


# --------------------------------------------------------------------------------------------- worker state

@pytest.mark.parametrize("state", ["_sandbox_jobs:TaggedState", jobs.TaggedState])
def test_a_pool_made_with_another_state_factory(state):
    with WorkerPool(timeout_s=SLACK_S, preload=(), state=state) as tagged:
        first, second = tagged.run(jobs.tagged_state_facts), tagged.run(jobs.tagged_state_facts)
    assert first.status == second.status == "ok", (first, second)
    assert first.value["type"] == "TaggedState" and first.value["tag"] == f"tagged in {first.pid}"
    assert (first.value["calls"], second.value["calls"]) == (1, 2)  # one state per worker, kept between jobs
    assert second.value["jobs_run"] == first.value["jobs_run"] + 1
    assert "not a GLWorkerState" in first.value["gl_worker_state"]


def test_a_pools_environment_is_set_before_its_workers_state_is_made():
    with WorkerPool(timeout_s=SLACK_S, preload=(), state=jobs.TaggedState,
                    environment={"GRADER_TEST_VARIABLE": "given"}) as given, \
            WorkerPool(timeout_s=SLACK_S, preload=(), state=jobs.TaggedState) as plain:
        assert given.run(jobs.tagged_state_facts).value["seen"] == "given"
        assert plain.run(jobs.tagged_state_facts).value["seen"] is None


def test_a_state_factory_that_returns_something_else_stops_the_worker():
    with WorkerPool(preload=(), state="_sandbox_jobs:not_a_state") as broken:
        with pytest.raises(WorkerStartError, match="returned dict, not a grader.sandbox.pool.WorkerState"):
            broken.run(jobs.echo, 1)


def test_the_sandbox_imports_no_gl(tmp_path):
    """grader.sandbox is generic: neither importing it nor running its workers with another state loads the
    GL engine (the default GL state is only a name, grader.engine.worker, imported by the workers)."""
    (tmp_path / "plain_jobs.py").write_text(textwrap.dedent("""
        import sys
        from grader.sandbox.pool import WorkerState

        def heavy_modules(_=None):
            return sorted(m for m in sys.modules if m.split(".")[0] in ("moderngl", "glcontext", "numpy")
                          or m.startswith("grader.") and not m.startswith(("grader.sandbox", "grader.core")))
    """))
    script = textwrap.dedent(f"""
        import sys
        sys.path[:0] = {[str(tmp_path), str(Path.cwd())]!r}
        import grader.sandbox, grader.sandbox.pool
        import plain_jobs
        if __name__ == "__main__":  # not again when a spawned worker imports this script
            print(plain_jobs.heavy_modules())
            with grader.sandbox.pool.WorkerPool(preload=(), state="plain_jobs:WorkerState") as pool:
                outcome = pool.run(plain_jobs.heavy_modules)
            print(outcome.status, outcome.value, outcome.message)
    """)
    (tmp_path / "main.py").write_text(script)
    run = subprocess.run([sys.executable, str(tmp_path / "main.py")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines() == ["[]", "ok [] "]
