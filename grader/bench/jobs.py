"""The jobs the speed floors run in sandbox workers.

Workers receive a job as a pickled reference to its function and import it by module name, so these stay at
this module path (grader.bench.jobs) and read nothing but their argument. Only public engine API: the floor
code also runs against older engines (the baseline's "before").
"""

from __future__ import annotations

import time


def raw_render_job(arg) -> tuple[float, float]:
    """In a worker: (first, warm) seconds to render and read back every scene of an assignment with a freshly
    compiled student program (the first render includes llvmpipe's JIT of it); compile and link not counted."""
    from grader.engine.compiler import compile_program
    from grader.engine.worker import gl_worker_state
    from grader.grading.pipeline import render_student

    assignment, profile, vs, fs = arg
    renderer = gl_worker_state().renderer
    program, _ = compile_program(renderer.ctx, vs, fs)
    binder = profile.binder(renderer.ctx, program, fragment_source=fs, vertex_source=vs)
    try:
        started = time.perf_counter()
        for _, scene in assignment.loaded_scenes:
            render_student(renderer, program, binder, scene, profile)
        first = time.perf_counter() - started
        started = time.perf_counter()
        for _, scene in assignment.loaded_scenes:
            render_student(renderer, program, binder, scene, profile)
        return first, time.perf_counter() - started
    finally:
        binder.release()
        program.release()


def timed_grade_job(job) -> tuple[float, float, float]:
    """In a worker: grade_job(job) -> (score, CPU seconds of the worker process, wall seconds)."""
    from grader.grading.pipeline import grade_job

    cpu, wall = time.process_time(), time.perf_counter()
    result = grade_job(job)
    return result.score, time.process_time() - cpu, time.perf_counter() - wall
