"""Job functions for tests/test_sandbox.py. Workers import them by qualified name (`_sandbox_jobs.NAME`): pytest
puts tests/ on sys.path, and spawned workers start with the parent's sys.path."""

from __future__ import annotations

import ctypes
import os
import resource
import signal
import sys
import time
from pathlib import Path

import numpy as np

from grader.engine.compiler import compile_program
from grader.engine.worker import gl_worker_state
from grader.sandbox.pool import WorkerState, worker_state
from grader.spec.scene import resolve_scene

FULLSCREEN_VS = """#version 430 core
in vec2 corner;
void main() { gl_Position = vec4(corner, 0.0, 1.0); }
"""

# A fragment shader that never ends by itself: u_step is 0 at run time, so x stays 1.0 (the compiler cannot
# know that; it is a uniform). llvmpipe caps every invocation at 65535 loop iterations in total (gallivm's
# LP_MAX_TGSI_LOOP_ITERATIONS), so an empty `while (true)` would end in well under a second; 32 sin() per
# iteration make each fragment cost ~6 ms of CPU (measured: a 64x64 draw took 25 s on one thread), so the
# 160x120 draw below runs for about a minute with llvmpipe's threads, and forever on a GPU.
HANG_FS = """#version 430 core
uniform float u_step;
out vec4 final_color;
#define STEP acc = sin(acc * 1.0001 + u_step);
#define STEP8 STEP STEP STEP STEP STEP STEP STEP STEP
void main() {
    vec4 acc = gl_FragCoord;
    float x = 1.0;
    while (x > 0.0) { STEP8 STEP8 STEP8 STEP8 x -= u_step; }
    final_color = acc;
}
"""

# The plain infinite loop a student writes; `n` counts the iterations that actually ran.
PLAIN_LOOP_FS = """#version 430 core
uniform float u_step;
out vec4 final_color;
void main() {
    float x = 1.0, n = 0.0;
    while (x > 0.0) { x -= u_step; n += 1.0; }
    final_color = vec4(n, x, 0.0, 1.0);
}
"""


def render_scene(name: str) -> dict:
    """Render a built-in scene small with the worker's warm Renderer."""
    state = worker_state()
    frame = state.renderer.render_reference(resolve_scene(name), size=(72, 32))
    return {"shape": frame.colour.shape, "coverage": float(frame.coverage.mean()),
            "max": float(frame.rgb.max()), "pid": os.getpid(), "context": id(state.ctx),
            "jobs_run": state.jobs_run, "renderer": state.ctx.info["GL_RENDERER"],
            "state": f"{type(state).__module__}.{type(state).__qualname__}"}


def render_fragment(job: tuple[str, tuple[int, int]]) -> np.ndarray:
    """Draw `fragment_source` over the whole of a float framebuffer of `size`; the RGBA image."""
    fragment_source, size = job
    state = worker_state()
    program, _ = compile_program(state.ctx, FULLSCREEN_VS, fragment_source)
    vbo = state.ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], "f4").tobytes())
    vao = state.ctx.vertex_array(program, [(vbo, "2f", "corner")])
    try:
        if "u_step" in program:
            program["u_step"].value = 0.0
        with state.renderer.target(size) as read:
            vao.render()
            (colour,), _ = read()
        return colour
    finally:
        vao.release(), vbo.release(), program.release()


def echo(value):
    return value


def identity_and_pid(value) -> tuple:
    return value, os.getpid()


def sleep_then_return(seconds: float) -> tuple[float, int]:
    time.sleep(seconds)
    return seconds, os.getpid()


def raise_value_error(text: str):
    raise ValueError(text)


def kill_self(_=None):
    os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(10)


def exit_hard(code: int):
    os._exit(code)


def segfault(_=None):
    ctypes.string_at(0)  # reads address 0


def render_then_kill_self(_=None):
    """Die in the middle of the job, with a warm context (what a driver crash mid-render looks like)."""
    render_scene("diffuse-spheres")
    os.kill(os.getpid(), signal.SIGKILL)


def allocate_gib(gib: float) -> int:
    """Allocate and touch `gib` GiB (after a render, so the context's own memory counts too)."""
    render_scene("ambient-spheres")
    block = np.ones(int(gib * 2**30), dtype=np.uint8)
    return int(block[:: 2**20].sum())


def chatter(text: str) -> str:
    print(f"stdout: {text}")
    print(f"stderr: {text}", file=sys.stderr)
    os.write(2, f"fd2: {text}\n".encode())
    return text


def process_facts(_=None) -> dict:
    state = worker_state()
    ctx = state.ctx
    return {"pid": os.getpid(), "ppid": os.getppid(), "pgid": os.getpgid(0),
            "stdin": os.readlink("/proc/self/fd/0"),
            "rlimit_data": resource.getrlimit(resource.RLIMIT_DATA),
            "rlimit_core": resource.getrlimit(resource.RLIMIT_CORE),
            "lp_num_threads": os.environ.get("LP_NUM_THREADS"),
            "threads": len(os.listdir("/proc/self/task")),
            "renderer": ctx.info["GL_RENDERER"]}


def spawn_grandchild(_=None) -> int:
    """Start a long-lived child process (left running) and hang; its pid is written to stdout."""
    import subprocess
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    print(f"grandchild {child.pid}", flush=True)
    time.sleep(60)
    return child.pid


def unpicklable_result(_=None):
    return lambda: None


def act(action: tuple[str, object]):
    """One of several behaviours, so a single map() can mix outcomes."""
    what, value = action
    return {"echo": echo, "raise": raise_value_error, "kill": kill_self, "sleep": sleep_then_return}[what](value)


class OnlyInWorkers:
    """Unpickling it in the parent fails (as for a class the caller cannot import)."""

    def __reduce__(self):
        if os.environ.get("_SANDBOX_JOBS_WORKER") == "1":
            return (_refuse, ())
        return (OnlyInWorkers, ())


def _refuse():
    raise ImportError("this class cannot be loaded here")


def unloadable_result(_=None):
    os.environ["_SANDBOX_JOBS_WORKER"] = "1"
    return OnlyInWorkers()


def checkpoints_then(job: tuple[list, float | None]):
    """Send each value of `job[0]` as a checkpoint, then sleep `job[1]` seconds and return "done" (None: kill
    the worker instead)."""
    values, seconds = job
    for value in values:
        worker_state().checkpoint(value)
    if seconds is None:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(seconds)
    return "done"


def phased(steps: list[tuple[str, float]]) -> dict:
    """Sleep through `steps` of (phase, seconds), each in its phase ("trusted" or "untrusted"); return what the
    worker measured per phase and the limits it was given."""
    state = worker_state()
    for phase, seconds in steps:
        with (state.trusted() if phase == "trusted" else state.untrusted()):
            time.sleep(seconds)
    return {"used": {p: state.used_s(p) for p in ("untrusted", "trusted")},
            "limits": {p: state.limit_s(p) for p in ("untrusted", "trusted")}, "phase": state.phase}


class TaggedState(WorkerState):
    """A state with no GL, for pools made with `state=`."""

    def __init__(self) -> None:
        super().__init__()
        self.tag = f"tagged in {os.getpid()}"
        self.seen = os.environ.get("GRADER_TEST_VARIABLE")  # what a state (and a context it makes) starts with


def tagged_state_facts(_=None) -> dict:
    state = worker_state()
    state.cache["calls"] = state.cache.get("calls", 0) + 1
    try:
        gl_worker_state()
    except TypeError as exc:
        gl = str(exc)
    return {"type": type(state).__qualname__, "tag": state.tag, "calls": state.cache["calls"],
            "jobs_run": state.jobs_run, "pid": os.getpid(), "gl_worker_state": gl, "seen": state.seen}


def not_a_state() -> dict:
    return {}


def grading_worker_facts(_=None) -> dict:
    """What a grading worker had ready before its first job (grader.grading.worker)."""
    import sys

    from grader.engine.gl import driver_settings

    state = gl_worker_state()
    return {"type": type(state).__qualname__, "context_made": state._ctx is not None,
            "imported": sorted(m for m in sys.modules if m.startswith("grader.grading.")),
            "lp_num_threads": os.environ.get("LP_NUM_THREADS"), "driver": dict(driver_settings())}


def deferred_put(job: tuple[str, str]) -> dict:
    """Store one frame named `job[1]` in a deferred store of folder `job[0]`, kept in the worker's cache (the
    worker flushes it after its reply, as a grading worker's render cache): what the folder held when the job
    returned."""
    from grader.engine.framestore import FrameStore
    from grader.engine.render import Frame

    folder, name = job
    state = worker_state()
    store = state.cache.setdefault(("deferred store", folder), FrameStore(folder, environment=("env",),
                                                                          deferred=True))
    store.put((name,), Frame(np.zeros((8, 8, 4), np.float32), np.ones((8, 8), bool)))
    return {"pending": store.pending, "on_disk": sorted(p.name for p in Path(folder).glob("*.frame"))}


class _FlushWhenReplied:
    """A cache whose flush() waits for the parent to say it has the reply (a file), then says it ran."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def flush(self) -> None:
        end = time.monotonic() + 30.0
        while not (self.folder / "replied").exists() and time.monotonic() < end:
            time.sleep(0.01)
        (self.folder / "flushed").write_text("after the reply" if (self.folder / "replied").exists() else "before")


def flush_waits_for_reply(folder: str) -> str:
    worker_state().cache["flush when replied"] = _FlushWhenReplied(Path(folder))
    return "done"
