"""Worker processes for jobs that touch untrusted GLSL: wall-clock timeouts, a memory limit, crash isolation.

A student's shader can loop (practically) forever, make the driver allocate without bound, or crash it. So
every compile and render of student code runs in a `WorkerPool` worker, a separate process with its own GL
context; the caller gets an `Outcome` whatever happens and the pool carries on with fresh workers::

    with WorkerPool(workers=2, timeout_s=5.0) as pool:
        outcome = pool.run(grade_scene, job)           # blocks; never raises for what the job does
        outcomes = pool.map(grade_scene, jobs)         # up to `workers` at once, outcomes in input order

`fn` must be a module-level function (it is sent by qualified name, like multiprocessing's); `arg` and the
return value must be picklable. Expected failures (e.g. a `ShaderError` with diagnostics) are best returned as
values: an exception that escapes `fn` comes back only as text (`error_type`, `message`, `traceback`).

Outcome statuses:
- ``ok``: `value` is what `fn` returned.
- ``error``: `fn` raised; the worker survives and is reused.
- ``timeout``: a phase of the job ran out of its limit (enforced by the parent; see "Phases"): the worker's whole
  process group is SIGKILLed and replaced. `Outcome.phase` says which limit.
- ``crashed``: the worker died (any signal, ``os._exit``, a segfault in the driver) or ran out of memory (a
  ``MemoryError`` under the limit, or a death whose stderr says so); it is replaced.

Workers import `preload` (default: grader.engine.render, i.e. numpy, moderngl and the scene model) before they report
ready, so no job's timeout pays for imports. Inside a job, `worker_state()` gives the worker's long-lived state, a
`WorkerState` (``.cache``, a dict jobs may fill, e.g. compiled programs keyed by source; ``.jobs_run``) made once per
worker, before it reports ready, by `state`: a factory named ``"module:name"`` (or a module-level callable), so a
spawned worker can import it. The default, ``grader.engine.worker:GLWorkerState``, adds the worker's GL context and
renderer (``.ctx``, ``.renderer``; see that module). It is per process and only exists inside a worker.
``.checkpoint(value)`` sends the parent a partial result; a job that then times out or crashes comes back with
the last one in `Outcome.checkpoint` (grading sends the visible scenes' result before it starts the hidden
ones). Both defaults are names, resolved only in the workers: this package imports nothing of the GL engine
(a test checks).

Phases: a job's time is charged to one of two budgets. Everything is ``untrusted`` by default: `timeout_s`
bounds its total. Work a job marks with ``with worker_state().trusted(): ...`` (its own, trusted code: grading's
references, diagnosis and images) is charged to `trusted_timeout_s` instead (default 300 s, a guard against a
hang), and ``untrusted()`` marks a stretch inside it as untrusted again (the student's compile and draws). The
worker reports each change through its pipe with its own clock (CLOCK_MONOTONIC, the same in both processes),
so the parent's deadline is always that of the phase the job is in: the untrusted time used so far plus what is
left of its limit. An infinite loop in an untrusted draw is killed when the untrusted time reaches `timeout_s`,
however long the trusted work took. `Outcome.untrusted_s` / `trusted_s` are the seconds spent in each;
``WorkerState.used_s(phase)`` and ``limit_s(phase)`` give a job its own accounting (e.g. to stop optional
trusted work before its bound).

Worker processes:
- started with multiprocessing's "spawn" method (a fresh interpreter; never a fork of a process holding a GL
  context), from a dedicated thread of the pool, and put in their own process group (a terminal's Ctrl-C does
  not reach them; a timeout kills the group, so anything a job started dies with it);
- stdin is /dev/null; stdout and stderr (Mesa's warnings, tracebacks from `faulthandler` on a crash) go to a
  per-worker unlinked temporary file whose text for each job is in `Outcome.stderr` (last 8 KB), never into the
  parent's output. ``GRADER_WORKER_STDERR=1`` (read when a worker starts) sends them to the parent's stderr;
- killed when the pool's process dies, even in the middle of a draw call (PR_SET_PDEATHSIG, Linux; elsewhere a
  watchdog thread, which cannot run while a job holds the GIL in a driver call: moderngl's draws do), and exit
  when the pool closes their pipe; core dumps are off (RLIMIT_CORE = 0).

Memory limit: ``RLIMIT_DATA``, not ``RLIMIT_AS``. llvmpipe's address space is mostly reservations that never
become memory: each of its rasteriser threads gets a glibc malloc arena (64 MiB of address space) and a stack,
and LLVM, libgallium and the Python extensions map hundreds of MiB of shared code. Measured (Mesa 22.3, after
one small render, VmSize / VmData): 727 / 156 MiB with the default threads of a 2-CPU machine, 1.42 GiB / 246
MiB with ``LP_NUM_THREADS=8``, 1.80 GiB / 630 MiB with 32. So an RLIMIT_AS small enough to mean anything breaks
context creation on big machines, while RLIMIT_DATA (private writable mappings: heap, anonymous mmap, thread
stacks; Linux >= 4.7) counts what a runaway allocation actually grows. Over the limit, malloc/mmap fail: numpy
raises MemoryError, Mesa reports GL_OUT_OF_MEMORY (a 4 GiB buffer or texture), LLVM aborts ("LLVM ERROR: out of
memory").

Threads: llvmpipe starts one rasteriser thread per CPU in every worker by default; ``lp_num_threads``
sets ``LP_NUM_THREADS`` in the workers (0 = render on the calling thread; None = leave the environment as it
is). With several workers on a small machine, ``lp_num_threads = cpus // workers`` avoids oversubscription.
``environment`` sets other variables in the workers, before their preload and state, so before the GL context
of a state that makes one (e.g. ``GALLIVM_PERF``, which `grader bench` varies; a main module that makes a context
when a spawned worker imports it would make it before: another reason for the ``__main__`` guard).
``OPENBLAS_NUM_THREADS`` and ``OMP_NUM_THREADS`` default to 1 in workers (unless set): each OpenBLAS thread
reserves ~40 MiB of buffers that RLIMIT_DATA counts, one per CPU, for matrix products jobs do not need.

Infinite loops on llvmpipe: gallivm stops every shader invocation after 65535 loop iterations in total (all
loops together, nested or not: LP_MAX_TGSI_LOOP_ITERATIONS), so ``while (true) {}`` ends, with undefined
output, after ~0.7 s for a 256x256 full-screen draw. A loop with real work in its body is still effectively
endless: 65535 iterations of 32 ``sin()`` take ~6 ms per fragment, minutes for a scene. GPU drivers have no
such cap (a real hang, until the timeout or the driver's watchdog). Either way the timeout is what bounds it.

Thread safety: `run` and `map` may be called from several threads (e.g. a web server's thread pool); each
call checks out free workers for itself. `close()` kills every worker, including ones running jobs (a job in
flight comes back ``crashed``, jobs of that call not yet started raise RuntimeError); an idle one is first let
write what its jobs left to its caches (up to FLUSH_GRACE_S).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import ctypes
import fcntl
import importlib
import multiprocessing
import multiprocessing.connection
import os
import pickle
import resource
import signal
import sys
import tempfile
import threading
import time
import traceback as traceback_module
import weakref
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from multiprocessing import reduction
from typing import Any, Literal

from grader.core.errors import GraderError

__all__ = ["DEFAULT_PRELOAD", "DEFAULT_STATE", "DEFAULT_TRUSTED_TIMEOUT_S", "PHASES", "Outcome", "Phase",
           "WorkerPool", "WorkerStartError", "WorkerState", "worker_state"]

Status = Literal["ok", "timeout", "crashed", "error"]
Phase = Literal["untrusted", "trusted"]
PHASES: tuple[Phase, ...] = ("untrusted", "trusted")

#: How long a new worker may take to import and report ready (not part of any job's timeout).
START_TIMEOUT_S = 60.0
#: The default bound on a job's trusted phase (WorkerState.trusted): generous, it guards against a hang only.
DEFAULT_TRUSTED_TIMEOUT_S = 300.0
#: How long the pool lets an idle worker it stops finish its cache writes (WorkerState.flush_caches) and exit.
FLUSH_GRACE_S = 5.0
#: How much of a job's worker output `Outcome.stderr` keeps (its end).
STDERR_TAIL_BYTES = 8192
_OOM_MARKERS = ("out of memory", "cannot allocate memory", "std::bad_alloc", "memoryerror")
#: What workers import before they report ready, and their state factory, unless a pool says otherwise: the
#: grader's GL worker. Names, imported only inside the workers (this package does not depend on the engine).
DEFAULT_PRELOAD: tuple[str, ...] = ("grader.engine.render",)
DEFAULT_STATE = "grader.engine.worker:GLWorkerState"


class WorkerStartError(GraderError):
    """A sandbox worker process could not start (the message includes what it wrote to stderr)."""


@dataclass(frozen=True)
class Outcome:
    """What became of one job. `message` is a sentence for people ("" when ok)."""

    status: Status
    value: Any = None                # fn's return value when status == "ok"
    message: str = ""
    duration_s: float = 0.0          # wall clock, measured by the parent from sending the job to its end
    error_type: str | None = None    # the exception's class ("ValueError", "grader.core.errors.ShaderError")
    traceback: str | None = None     # the worker's traceback text for an exception
    stderr: str = ""                 # what the worker wrote to stdout/stderr during the job (its last 8 KB)
    pid: int | None = None           # the worker process that ran the job
    checkpoint: Any = None           # timeout / crashed: the last value the job gave WorkerState.checkpoint
    phase: Phase = "untrusted"       # the phase the job was in at its end (a timeout: which limit it hit)
    untrusted_s: float = 0.0         # seconds the job spent in its untrusted phase (what timeout_s limits)
    trusted_s: float = 0.0           # seconds in its trusted phase (what trusted_timeout_s limits)
    limit_s: float = 0.0             # the limit of the phase it ended in (timeout_s or trusted_timeout_s)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


# =============================================================================================== worker side

class WorkerState:
    """Long-lived per-worker state for jobs; see the module docstring. Get it with `worker_state()`.

    A pool's `state` factory returns one of these, or of a subclass that adds what its jobs share (the default,
    grader.engine.worker.GLWorkerState, adds a GL context and a renderer).
    """

    def __init__(self) -> None:
        self.cache: dict[Any, Any] = {}
        self.jobs_run = 0            # jobs this worker has started, including the current one
        self._conn = None
        self._limits: dict[str, float] = {}
        self._phase: Phase = "untrusted"
        self._phase_since = 0.0
        self._used: dict[str, float] = {}

    def _begin_job(self, limits: dict[str, float]) -> None:
        self._limits = limits
        self._phase, self._phase_since = "untrusted", time.monotonic()
        self._used = dict.fromkeys(PHASES, 0.0)

    @property
    def phase(self) -> Phase:
        """The phase the current job is in: ``untrusted`` (the default; charged to the pool's `timeout_s`) or
        ``trusted`` (charged to `trusted_timeout_s`)."""
        return self._phase

    def _switch(self, phase: Phase) -> Phase:
        previous = self._phase
        if phase == previous:
            return previous
        if self._conn is None:
            raise RuntimeError("phases exist only inside a job run by a grader.sandbox.WorkerPool")
        now = time.monotonic()
        self._used[previous] += now - self._phase_since
        self._phase, self._phase_since = phase, now
        # the worker's own clock (CLOCK_MONOTONIC, system-wide): a parent that reads the message late still
        # charges each phase exactly
        self._conn.send_bytes(pickle.dumps(("phase", phase, now), protocol=pickle.HIGHEST_PROTOCOL))
        return previous

    @contextlib.contextmanager
    def trusted(self) -> Iterator[None]:
        """Mark the enclosed work as the job's own, trusted code: the parent charges it to the pool's
        `trusted_timeout_s`, not to `timeout_s` (grading: references, diagnosis, images). Nests; the phase
        before is restored on exit."""
        previous = self._switch("trusted")
        try:
            yield
        finally:
            self._switch(previous)

    @contextlib.contextmanager
    def untrusted(self) -> Iterator[None]:
        """Mark the enclosed work as untrusted (charged to `timeout_s`: grading, the student's compile and
        draws), e.g. inside a `trusted` block; the phase before is restored on exit."""
        previous = self._switch("untrusted")
        try:
            yield
        finally:
            self._switch(previous)

    def used_s(self, phase: Phase) -> float:
        """Seconds the current job has spent in `phase` so far (the worker's own measure)."""
        now = time.monotonic()
        return self._used.get(phase, 0.0) + (now - self._phase_since if phase == self._phase else 0.0)

    def limit_s(self, phase: Phase) -> float:
        """The current job's limit for `phase`, seconds (the pool's timeout_s / trusted_timeout_s)."""
        return self._limits.get(phase, float("inf"))

    def checkpoint(self, value: Any) -> None:
        """Send the parent a picklable partial result of the current job: if the job then times out or
        crashes, its Outcome carries the last one (`checkpoint`), so the work done before is not lost."""
        if self._conn is None:
            raise RuntimeError("checkpoint() is only available inside a job run by a grader.sandbox.WorkerPool")
        self._conn.send_bytes(pickle.dumps(("checkpoint", value), protocol=pickle.HIGHEST_PROTOCOL))

    def flush_caches(self) -> None:
        """Called after every job's reply is sent, and before the worker exits: the values of `cache` that have a
        flush() (a cache whose writes are deferred: grader.grading.references.WorkerCache) are flushed. The pool
        lets an idle worker finish this before it stops it (`FLUSH_GRACE_S`), so nothing a job stored is lost."""
        for value in list(self.cache.values()):
            flush = getattr(value, "flush", None)
            if callable(flush):
                flush()


_state: WorkerState | None = None


def worker_state() -> WorkerState:
    """The current worker's `WorkerState`. Only inside a `WorkerPool` job (a second GL context in the
    caller's process is exactly what the pool exists to avoid), else RuntimeError."""
    if _state is None:
        raise RuntimeError("worker_state() is only available inside a job run by a grader.sandbox.pool.WorkerPool")
    return _state


@dataclass(frozen=True)
class _WorkerConfig:
    parent_pid: int
    memory_limit_bytes: int | None
    lp_num_threads: int | None
    environment: tuple[tuple[str, str], ...]
    preload: tuple[str, ...]
    state: str | Callable[[], WorkerState]


def _check_environment(environment: Mapping[str, str] | None) -> tuple[tuple[str, str], ...]:
    """`environment` as (name, value) pairs, if every name and value is a string a process environment can hold
    (a name non-empty, without "=" or NUL; a value without NUL), else ValueError."""
    pairs = tuple((environment or {}).items())
    for name, value in pairs:
        if not (isinstance(name, str) and name and "=" not in name and "\0" not in name):
            raise ValueError(f"environment: {name!r} is not a variable name")
        if not isinstance(value, str) or "\0" in value:
            raise ValueError(f"environment: the value of {name} must be a string without NUL, not {value!r}")
    return pairs


def _check_state_factory(state: Any) -> str | Callable[[], WorkerState]:
    """`state` as given, if it is a "module:name" or a callable a spawned worker can import; else ValueError."""
    if isinstance(state, str):
        module, _, name = state.partition(":")
        if not (module and name) or not all(part.isidentifier() for part in (*module.split("."), *name.split("."))):
            raise ValueError(f"state must name a factory as 'module:name' (e.g. {DEFAULT_STATE!r}), not {state!r}")
        return state
    if not callable(state):
        raise ValueError(f"state must be a 'module:name' string or a module-level callable, not {state!r}")
    try:
        pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        raise ValueError(f"state {state!r} cannot be sent to a worker: it must be importable by qualified name "
                         f"({exc})") from exc
    return state


def _make_state(state: str | Callable[[], WorkerState]) -> WorkerState:
    """Import and call the state factory in a worker (an error here ends the worker before it reports ready)."""
    if isinstance(state, str):
        module, _, name = state.partition(":")
        factory: Any = importlib.import_module(module)
        for attribute in name.split("."):
            factory = getattr(factory, attribute)
    else:
        factory = state
    made = factory()
    if not isinstance(made, WorkerState):
        raise TypeError(f"the pool's state factory {state!r} returned {type(made).__qualname__}, not a "
                        f"grader.sandbox.pool.WorkerState")
    return made


class _InheritedFd:
    """An fd passed to a spawned child under the same number (multiprocessing's own mechanism for pipes)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd

    def __reduce__(self):
        return _InheritedFd._rebuild, (reduction.DupFd(self.fd),)

    @staticmethod
    def _rebuild(dup) -> int:
        return dup.detach()


def _die_with_parent(parent_pid: int) -> None:
    """SIGKILL this process when the thread that spawned it (the pool's spawner thread) ends."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:  # PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    except (OSError, AttributeError):
        def watch() -> None:  # fallback: runs whenever the job's thread releases the GIL
            while os.getppid() == parent_pid:
                time.sleep(0.5)
            os._exit(70)
        threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(70)


def _worker_setup(log_fd: int | None, config: _WorkerConfig) -> None:
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.close(devnull)
    if log_fd is not None:
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        os.close(log_fd)
    else:
        os.dup2(2, 1)  # debugging: everything to the parent's stderr, never its stdout
    try:
        os.setpgid(0, 0)
    except OSError:
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(config.parent_pid)

    import faulthandler
    faulthandler.enable()  # a segfault in the driver leaves a Python traceback in Outcome.stderr

    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    if config.memory_limit_bytes is not None:
        _, hard = resource.getrlimit(resource.RLIMIT_DATA)
        limit = config.memory_limit_bytes if hard == resource.RLIM_INFINITY else min(hard, config.memory_limit_bytes)
        resource.setrlimit(resource.RLIMIT_DATA, (limit, limit))
    if config.lp_num_threads is not None:
        os.environ["LP_NUM_THREADS"] = str(config.lp_num_threads)
    os.environ.update(config.environment)
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(name, "1")


def _exception_name(exc: BaseException) -> str:
    cls = type(exc)
    return cls.__qualname__ if cls.__module__ == "builtins" else f"{cls.__module__}.{cls.__qualname__}"


def _run_job(data: bytes, fallback: bytes) -> bytes:
    """Run one pickled (fn, arg) and return the pickled reply; never raises."""
    try:
        try:
            fn, arg, limits = pickle.loads(data)
            assert _state is not None, "jobs run only in a worker (set by _worker_main)"
            _state.jobs_run += 1
            _state._begin_job(limits)
            value = fn(arg)
        except BaseException as exc:  # noqa: BLE001 - report everything, SystemExit included
            return pickle.dumps(("error", _exception_name(exc), str(exc), traceback_module.format_exc(),
                                 isinstance(exc, MemoryError)), protocol=pickle.HIGHEST_PROTOCOL)
        try:
            return pickle.dumps(("ok", value), protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException as exc:  # noqa: BLE001
            return pickle.dumps(("error", _exception_name(exc), f"the job's return value cannot be sent back "
                                 f"to the caller: {exc}", traceback_module.format_exc(),
                                 isinstance(exc, MemoryError)), protocol=pickle.HIGHEST_PROTOCOL)
    except BaseException:  # noqa: BLE001 - e.g. MemoryError while formatting the error itself
        return fallback


def _worker_main(conn, log_fd: int | None, config: _WorkerConfig) -> None:
    """Entry point of a worker process: set up, report ready, then run jobs until the pipe closes."""
    global _state
    started = time.perf_counter()
    _worker_setup(log_fd, config)
    for module in config.preload:  # before "ready", so no job's timeout pays for the imports
        importlib.import_module(module)
    _state = _make_state(config.state)
    _state._conn = conn
    fallback = pickle.dumps(("error", "MemoryError", "no memory left to report the job's result", "", True))
    conn.send_bytes(pickle.dumps(("ready", os.getpid(), time.perf_counter() - started)))
    while True:
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            break
        reply = _run_job(data, fallback)
        sys.stdout.flush()
        sys.stderr.flush()
        try:
            conn.send_bytes(reply)
        except OSError:
            break
        _state.flush_caches()  # after the reply: the caller does not wait for the job's cache writes
    _state.flush_caches()
    # Skip interpreter teardown: destroying a GL context at exit is slow and has nothing left to save.
    os._exit(0)


# =============================================================================================== parent side

def _format_bytes(n: int) -> str:
    """1.5 GiB, 4.0 GiB, 512 MiB."""
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return "unknown signal"


class _Worker:
    """The parent's handle on one worker process. Used by one pool call at a time (see WorkerPool._checkout)."""

    STARTING, IDLE, BUSY, DEAD = "starting", "idle", "busy", "dead"

    def __init__(self, mp_context, spawner: concurrent.futures.Executor, config: _WorkerConfig) -> None:
        self._mp = mp_context
        self._spawner = spawner
        self._config = config
        self.state = self.DEAD
        self.process: multiprocessing.process.BaseProcess | None = None
        self.conn: multiprocessing.connection.Connection | None = None
        self.pid: int | None = None
        self.log_fd: int | None = None
        self.start_deadline = 0.0
        self.startup_s: float | None = None  # the worker's own setup time (after interpreter start)
        self.spawned_at = 0.0
        self.ready_after_s: float | None = None  # from Process.start() to its ready message

    # --- lifecycle -------------------------------------------------------------------------------------

    def start(self) -> None:
        """Launch a fresh process (non-blocking; it reports ready on its pipe)."""
        self.stop()
        capture = os.environ.get("GRADER_WORKER_STDERR", "") in ("", "0")
        if capture:
            fd, path = tempfile.mkstemp(prefix="grader-worker-", suffix=".log")
            os.unlink(path)  # nothing left behind, whatever happens to either process
            fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) | os.O_APPEND)
            self.log_fd = fd
        log = _InheritedFd(self.log_fd) if self.log_fd is not None else None
        parent_conn, child_conn = self._mp.Pipe(duplex=True)
        process = self._mp.Process(target=_worker_main, name="grader-sandbox-worker", daemon=True,
                                   args=(child_conn, log, self._config))
        # Spawned from the pool's long-lived spawner thread: PR_SET_PDEATHSIG fires when the spawning *thread*
        # ends, and a caller's thread (a web server's pool thread) may end long before the pool does.
        self.spawned_at = time.monotonic()
        try:
            self._spawner.submit(process.start).result()
        except BaseException:
            parent_conn.close()
            self.stop()
            raise
        finally:
            child_conn.close()
        self.process, self.conn, self.pid = process, parent_conn, process.pid
        self.state = self.STARTING
        self.start_deadline = time.monotonic() + START_TIMEOUT_S

    def kill(self) -> None:
        """SIGKILL the worker's process group (the worker and anything a job started); does not reap."""
        process = self.process
        if process is not None and process.pid is not None and process.exitcode is None:
            # exitcode None: alive, or a zombie not yet reaped, so its pid (= its process group id) is still ours
            group = process.pid
            for kill in (lambda: os.killpg(group, signal.SIGKILL), process.kill):
                try:
                    kill()
                except (ProcessLookupError, PermissionError):
                    pass

    def stop(self) -> None:
        """Kill the worker, reap it and release its pipe and output file; idempotent. An idle worker is first let
        finish its cache writes (its pipe closed, it exits by itself) for up to FLUSH_GRACE_S."""
        if self.state == self.IDLE and self.process is not None and self.conn is not None:
            self.conn.close()
            self.conn = None
            self.process.join(FLUSH_GRACE_S)
        self.kill()
        process, self.process = self.process, None
        if process is not None:
            process.join(5.0)
            if process.exitcode is not None:
                process.close()
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        if self.log_fd is not None:
            os.close(self.log_fd)
            self.log_fd = None
        self.state = self.DEAD

    def exit_description(self) -> str:
        """'died (signal 9: SIGKILL)' or 'exited unexpectedly (exit code 3)' for a process that has ended."""
        assert self.process is not None, "a started worker"
        self.process.join(5.0)
        code = self.process.exitcode
        if code is None:
            return "stopped responding"
        if code < 0:
            return f"died (signal {-code}: {_signal_name(-code)})"
        return f"exited unexpectedly (exit code {code})"

    # --- output ---------------------------------------------------------------------------------------

    def clear_output(self) -> None:
        if self.log_fd is not None:
            os.ftruncate(self.log_fd, 0)

    def read_output(self) -> str:
        if self.log_fd is None:
            return ""
        size = os.fstat(self.log_fd).st_size
        start = max(0, size - STDERR_TAIL_BYTES)
        return os.pread(self.log_fd, size - start, start).decode("utf-8", "replace")

    # --- messages -------------------------------------------------------------------------------------

    def readable(self) -> bool:
        assert self.conn is not None, "a started worker"
        try:
            return self.conn.poll()
        except (OSError, EOFError):
            return True

    def receive(self) -> bytes | None:
        """The next message, or None if the worker died (EOF or a torn message)."""
        assert self.conn is not None, "a started worker"
        try:
            return self.conn.recv_bytes()
        except (EOFError, OSError):
            return None

    def wait_handles(self) -> tuple[multiprocessing.connection.Connection, int]:
        """What the pool waits on for a started worker: its pipe and its process's sentinel."""
        assert self.process is not None and self.conn is not None, "a started worker"
        return self.conn, self.process.sentinel

    def alive(self) -> bool:
        return self.process is not None and self.process.is_alive()

    def start_failure(self, reason: str) -> WorkerStartError:
        output = self.read_output().strip()
        self.stop()
        hint = (f"; its output:\n{output}" if output else
                "; nothing was captured: an error while the new interpreter re-imports the parent's main script "
                "goes to the parent's stderr (a script that makes a pool must guard its top-level code with "
                "`if __name__ == '__main__':`)")
        return WorkerStartError(f"a sandbox worker process could not start: {reason}{hint}")


@dataclass
class _Job:
    index: int
    data: bytes
    timeout_s: float
    trusted_timeout_s: float
    started: float = 0.0
    checkpoint: Any = None
    phase: Phase = "untrusted"
    phase_since: float = 0.0
    used: dict[str, float] = field(default_factory=lambda: dict.fromkeys(PHASES, 0.0))

    def limit(self, phase: Phase) -> float:
        return self.trusted_timeout_s if phase == "trusted" else self.timeout_s

    @property
    def deadline(self) -> float:
        """When the current phase runs out of its limit (each phase has its own budget)."""
        return self.phase_since + self.limit(self.phase) - self.used[self.phase]

    def switch(self, phase: Phase, at: float, now: float) -> None:
        """The worker reported entering `phase` at `at` (its clock, CLOCK_MONOTONIC like ours)."""
        at = min(max(at, self.phase_since), now)
        self.used[self.phase] += at - self.phase_since
        self.phase, self.phase_since = phase, at

    def spent(self, now: float) -> dict[str, float]:
        """Seconds per phase until `now`."""
        used = dict(self.used)
        used[self.phase] += max(0.0, now - self.phase_since)
        return used


def _kill_all(workers: list[_Worker], spawner: concurrent.futures.ThreadPoolExecutor) -> None:
    for w in workers:
        w.stop()
    spawner.shutdown(wait=False)


class WorkerPool:
    """A small pool of sandbox worker processes; see the module docstring.

    `workers` processes start at construction (in the background; the first job waits for its worker to be
    ready). `timeout_s` is the default limit of a job's untrusted time (all of it, unless the job marks trusted
    work: see "Phases"), `trusted_timeout_s` that of its trusted time; `memory_limit_bytes` the RLIMIT_DATA of each
    worker (None: no limit); `lp_num_threads` sets LP_NUM_THREADS in the workers (None: inherit), `environment`
    other variables (see "Threads"). `preload` names modules every worker imports before it reports ready, so that
    no job's timeout pays for them (the default, grader.engine.render, brings numpy, moderngl and the scene model:
    ~0.15 s on an idle machine, seconds on a loaded one). `state` is the factory of each worker's `WorkerState`
    (see the module docstring); with the default the GL context itself is made by the first job that asks
    `worker_state()` for it (~40 ms).
    """

    def __init__(self, workers: int = 1, *, timeout_s: float = 20.0,
                 memory_limit_bytes: int | None = 4 * 2**30, lp_num_threads: int | None = None,
                 preload: tuple[str, ...] = DEFAULT_PRELOAD,
                 state: str | Callable[[], WorkerState] = DEFAULT_STATE,
                 trusted_timeout_s: float = DEFAULT_TRUSTED_TIMEOUT_S,
                 environment: Mapping[str, str] | None = None) -> None:
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, not {workers!r}")
        self.timeout_s = self._check_timeout(timeout_s)
        self.trusted_timeout_s = self._check_timeout(trusted_timeout_s)
        if memory_limit_bytes is not None and memory_limit_bytes <= 0:
            raise ValueError(f"memory_limit_bytes must be positive or None, not {memory_limit_bytes!r}")
        if lp_num_threads is not None and (not isinstance(lp_num_threads, int) or lp_num_threads < 0):
            raise ValueError(f"lp_num_threads must be an integer >= 0 or None, not {lp_num_threads!r}")
        self.memory_limit_bytes = memory_limit_bytes
        self.lp_num_threads = lp_num_threads
        config = _WorkerConfig(parent_pid=os.getpid(), memory_limit_bytes=memory_limit_bytes,
                               lp_num_threads=lp_num_threads, environment=_check_environment(environment),
                               preload=tuple(preload),
                               state=_check_state_factory(state))
        self._spawner = concurrent.futures.ThreadPoolExecutor(max_workers=1,
                                                              thread_name_prefix="grader-sandbox-spawner")
        mp = multiprocessing.get_context("spawn")
        self._workers = [_Worker(mp, self._spawner, config) for _ in range(workers)]
        self._free: list[_Worker] = list(self._workers)
        self._cond = threading.Condition()
        self._closed = False
        self._finalizer = weakref.finalize(self, _kill_all, self._workers, self._spawner)
        try:
            for w in self._workers:
                w.start()
        except BaseException:
            self.close()
            raise

    # --- public API --------------------------------------------------------------------------------------

    @property
    def size(self) -> int:
        return len(self._workers)

    def pids(self) -> list[int]:
        """Process ids of the current worker processes (for monitoring and tests)."""
        return [w.pid for w in self._workers if w.process is not None and w.pid is not None]

    def run(self, fn: Callable[[Any], Any], arg: Any = None, *, timeout_s: float | None = None,
            trusted_timeout_s: float | None = None) -> Outcome:
        """Run `fn(arg)` in a worker and wait for its `Outcome`."""
        return self.map(fn, [arg], timeout_s=timeout_s, trusted_timeout_s=trusted_timeout_s)[0]

    def map(self, fn: Callable[[Any], Any], args: Iterable[Any], *, timeout_s: float | None = None,
            trusted_timeout_s: float | None = None) -> list[Outcome]:
        """Run `fn(arg)` for each arg, up to `workers` at a time; the outcomes in the order of `args`."""
        timeout = self.timeout_s if timeout_s is None else self._check_timeout(timeout_s)
        trusted = self.trusted_timeout_s if trusted_timeout_s is None else self._check_timeout(trusted_timeout_s)
        limits = {"untrusted": timeout, "trusted": trusted}
        jobs = deque(_Job(i, self._pack(fn, arg, limits), timeout, trusted) for i, arg in enumerate(args))
        results: list[Outcome | None] = [None] * len(jobs)
        if not jobs:
            return []
        workers = self._checkout(len(jobs))
        try:
            self._dispatch(workers, jobs, results)
        finally:
            self._checkin(workers)
        return results  # type: ignore[return-value]

    def close(self) -> None:
        """Kill every worker and reap it (no zombies); idempotent.

        Calls running in other threads at that moment end early: a job in flight comes back ``crashed``,
        jobs not yet started raise RuntimeError.
        """
        with self._cond:
            self._closed = True
            for w in self._workers:
                if w not in self._free:
                    w.kill()  # its caller sees the death, reaps it and checks it in
            self._cond.notify_all()
            self._cond.wait_for(lambda: len(self._free) == len(self._workers), timeout=10.0)
        self._finalizer()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- internals ------------------------------------------------------------------------------------------

    @staticmethod
    def _check_timeout(timeout_s) -> float:
        if not isinstance(timeout_s, (int, float)) or not 0 < timeout_s < float("inf"):
            raise ValueError(f"timeout_s must be a positive number of seconds, not {timeout_s!r}")
        return float(timeout_s)

    @staticmethod
    def _pack(fn, arg, limits: dict[str, float]) -> bytes:
        if not callable(fn):
            raise TypeError(f"fn must be a module-level function, not {fn!r}")
        try:
            return pickle.dumps((fn, arg, limits), protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, AttributeError, TypeError) as exc:
            raise TypeError(f"cannot send {getattr(fn, '__qualname__', fn)!r} and its argument to a worker: jobs "
                            f"must be module-level functions importable by qualified name with a picklable "
                            f"argument ({exc})") from exc

    def _checkout(self, wanted: int) -> list[_Worker]:
        with self._cond:
            while not self._free and not self._closed:
                self._cond.wait()
            if self._closed:
                raise RuntimeError("the WorkerPool is closed")
            taken, self._free = self._free[:wanted], self._free[wanted:]
            return taken

    def _checkin(self, workers: list[_Worker]) -> None:
        with self._cond:
            self._free.extend(workers)
            self._cond.notify_all()

    def _restart(self, worker: _Worker) -> None:
        if self._closed:
            worker.stop()
        else:
            worker.start()

    def _dispatch(self, workers: list[_Worker], jobs: deque[_Job], results: list) -> None:
        running: dict[_Worker, _Job] = {}
        try:
            for w in workers:
                if w.state == _Worker.DEAD or (w.state == _Worker.IDLE and not w.alive()):
                    self._restart(w)
            while jobs or running:
                if self._closed:
                    raise RuntimeError("the WorkerPool was closed while running jobs")
                for w in workers:
                    if jobs and w.state == _Worker.IDLE:
                        job = jobs.popleft()
                        if self._send(w, job):
                            running[w] = job
                        else:
                            jobs.appendleft(job)  # it never started: the worker was already gone
                            self._restart(w)
                waiting = [w for w in workers if w.state in (_Worker.STARTING, _Worker.BUSY)]
                deadlines = [running[w].deadline if w in running else w.start_deadline for w in waiting]
                handles = [h for w in waiting for h in w.wait_handles()]
                multiprocessing.connection.wait(handles, timeout=max(0.0, min(deadlines) - time.monotonic()))
                now = time.monotonic()
                for w in waiting:
                    if w.state == _Worker.STARTING:
                        self._poll_start(w, now)
                    else:
                        outcome = self._poll_job(w, running[w], now)
                        if outcome is not None:
                            results[running.pop(w).index] = outcome
        finally:
            for w in running:  # abandoned (an exception, KeyboardInterrupt): never let a stale reply linger
                self._restart(w)

    def _poll_start(self, w: _Worker, now: float) -> None:
        if w.readable():
            data = w.receive()
            message = pickle.loads(data) if data is not None else None
            if message is None or message[0] != "ready":
                raise w.start_failure(f"it {w.exit_description()} before reporting ready")
            _, pid, w.startup_s = message
            w.ready_after_s = now - w.spawned_at
            w.state = _Worker.IDLE
        elif not w.alive():
            raise w.start_failure(f"it {w.exit_description()} before reporting ready")
        elif now >= w.start_deadline:
            raise w.start_failure(f"it did not report ready within {START_TIMEOUT_S:.0f} s")

    def _send(self, w: _Worker, job: _Job) -> bool:
        w.clear_output()
        job.started = job.phase_since = time.monotonic()
        assert w.conn is not None, "a started worker"
        try:
            w.conn.send_bytes(job.data)
        except OSError:
            return False
        w.state = _Worker.BUSY
        return True

    def _poll_job(self, w: _Worker, job: _Job, now: float) -> Outcome | None:
        pid = w.pid
        while w.readable():  # every message first: a phase change may move the deadline
            data = w.receive()
            end = time.monotonic()
            duration = end - job.started
            if data is None:
                return self._crashed(w, job, pid)
            w.state = _Worker.IDLE
            try:
                message = pickle.loads(data)
            except Exception as exc:  # noqa: BLE001 - e.g. the value's class is not importable here
                return Outcome("error", message=f"the job's return value cannot be loaded by the caller: "
                               f"{type(exc).__name__}: {exc}", duration_s=duration,
                               error_type=_exception_name(exc), traceback=traceback_module.format_exc(),
                               stderr=w.read_output(), pid=pid, **self._spent(job, end))
            if message[0] == "checkpoint":  # a partial result; the job goes on
                w.state = _Worker.BUSY
                job.checkpoint = message[1]
                continue
            if message[0] == "phase":
                w.state = _Worker.BUSY
                job.switch(message[1], message[2], end)
                continue
            if message[0] == "ok":
                return Outcome("ok", message[1], duration_s=duration, stderr=w.read_output(), pid=pid,
                               **self._spent(job, end))
            _, error_type, text, tb, out_of_memory = message
            if out_of_memory:
                stderr = w.read_output()
                self._restart(w)  # the heap is exhausted or fragmented, the driver may be half-way through
                return Outcome("crashed", message=self._oom_message(), duration_s=duration,
                               error_type=error_type, traceback=tb, stderr=stderr, pid=pid,
                               checkpoint=job.checkpoint, **self._spent(job, end))
            return Outcome("error", message=f"{error_type}: {text}" if text else error_type,
                           duration_s=duration, error_type=error_type, traceback=tb,
                           stderr=w.read_output(), pid=pid, **self._spent(job, end))
        if not w.alive():
            return self._crashed(w, job, pid)
        now = time.monotonic()
        if now >= job.deadline:
            w.kill()
            spent = self._spent(job, now)
            stderr = w.read_output()
            w.stop()  # reaped before returning, so the duration is all the caller waited
            duration = time.monotonic() - job.started
            self._restart(w)
            if job.phase == "trusted":
                message = (f"the job's trusted work did not finish within its bound of {job.trusted_timeout_s:.1f} s "
                           f"(the program's own time was {spent['untrusted_s']:.1f} s of {job.timeout_s:.1f} s)")
            else:
                message = f"the render did not finish within {job.timeout_s:.1f} s (an infinite loop in the shader?)"
            return Outcome("timeout", message=message, duration_s=duration, stderr=stderr, pid=pid,
                           checkpoint=job.checkpoint, **spent)
        return None

    @staticmethod
    def _spent(job: _Job, now: float) -> dict[str, Any]:
        """The Outcome fields of a job's phases: the one it is in, and seconds spent in each."""
        used = job.spent(now)
        return {"phase": job.phase, "untrusted_s": used["untrusted"], "trusted_s": used["trusted"],
                "limit_s": job.limit(job.phase)}

    def _crashed(self, w: _Worker, job: _Job, pid: int | None) -> Outcome:
        how = w.exit_description()
        duration = time.monotonic() - job.started
        stderr = w.read_output()
        self._restart(w)
        if self._closed:
            message = "the worker pool was closed while rendering"
        elif any(marker in stderr.lower() for marker in _OOM_MARKERS):
            message = f"{self._oom_message()}: the worker process {how}"
        else:
            message = f"the worker process {how} while rendering"
        return Outcome("crashed", message=message, duration_s=duration, stderr=stderr, pid=pid,
                       checkpoint=job.checkpoint, **self._spent(job, time.monotonic()))

    def _oom_message(self) -> str:
        if self.memory_limit_bytes is None:
            return "ran out of memory while rendering"
        return f"ran out of memory (limit {_format_bytes(self.memory_limit_bytes)}) while rendering"
