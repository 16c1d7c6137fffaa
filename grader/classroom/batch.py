"""Grade a whole class: `grader batch DIR|ZIP --assignment A --out OUT` (docs/batch.md).

DIR holds one folder per student (folder name = student id) with the two shaders under the naming rules of
grader.grading.submissions; a zip of such folders works too (extracted safely, see
:func:`grader.classroom.intake.safe_extract`). A student
whose files are missing or ambiguous gets an `invalid` result with the reason; nobody else is affected.

Submissions grade in the sandboxed `WorkerPool` (N workers, each submission's own program -- compile, link,
draws -- under the time limit; the grader's own work under its bound), so a looping or crashing submission costs
only its own timeout. Each finished student's files are written
at once and recorded in ``OUT/manifest.json``; a later run skips every student whose key is unchanged. The key
hashes the submission's bytes and file names, the assignment (its file and its scenes), the interface profile
(its file), the grader version, the reference shaders and the output format; ``--force`` regrades anyway. A
`timeout` or `crashed` result is kept only while the timeout is not raised above the one it got.

Modules: :mod:`grader.classroom.intake` reads the class (folder or zip, safely), :mod:`~grader.classroom.manifest`
keeps the resumption record, :mod:`~grader.classroom.output` writes OUT (its docstring shows the layout), this
module runs the grading; the terminal output (progress bar, summary table) is `grader.cli.batch_ui`'s.
"""

from __future__ import annotations

import concurrent.futures
import datetime
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from grader.classroom import exports, insights
from grader.classroom.intake import BatchError, Student, open_class
from grader.classroom.manifest import context_digests, is_fresh, load_manifest, save_manifest, student_key
from grader.classroom.output import student_pngs, write_class_outputs, write_student
from grader.grading.pipeline import GradeOptions, GradeResult, grade
from grader.interface.profiles import Profile, load_profile
from grader.spec.assignments import Assignment, resolve_assignment


class Progress(Protocol):
    """What `run_batch` tells of its progress (grader.cli.batch_ui draws it): `start` with the number of students
    to grade and of unchanged ones, `advance` with each finished student's grade record, `stop` at the end."""

    def start(self, total: int, skipped: int) -> None: ...
    def advance(self, student: str, result: dict) -> None: ...
    def stop(self) -> None: ...


class NoProgress:
    """Tells nobody."""

    def start(self, total: int, skipped: int) -> None:
        pass

    def advance(self, student: str, result: dict) -> None:
        pass

    def stop(self) -> None:
        pass


# --- the run ---------------------------------------------------------------------------------------------

@dataclass
class BatchReport:
    """What a run did. `results` covers every current student (graded now or earlier), in class order."""

    out: Path
    assignment: Assignment
    profile: str
    specs: list[exports.SceneSpec]
    results: list[tuple[str, dict]] = field(default_factory=list)
    graded: list[str] = field(default_factory=list)      # graded (or found invalid) in this run
    skipped: list[str] = field(default_factory=list)     # unchanged since an earlier run
    insights: dict = field(default_factory=dict)
    duration_s: float = 0.0


def _invalid(student: Student, assignment: Assignment, profile: Profile) -> GradeResult:
    err = student.problem
    assert err is not None, "a student without a submission has a problem"
    return GradeResult("invalid", assignment.name, profile.name, message=str(err),
                       errors=[{"stage": "source", "file": err.file, "line": None, "column": None,
                                "message": err.detail, "source_line": None}])


def run_batch(source: str | Path, assignment_ref: str | Path, out: str | Path, *, profile_ref: str | Path = "pv227",
              workers: int | None = None, timeout_s: float = 60.0, force: bool = False, flip: bool = False,
              progress: Progress | None = None, grader_timeout_s: float = 300.0) -> BatchReport:
    """Grade every student of `source` (folder or zip) into `out`; see the module docstring."""
    from grader.grading.worker import grading_pool

    started = time.perf_counter()
    progress = progress or NoProgress()
    assignment = resolve_assignment(assignment_ref)
    profile = load_profile(profile_ref)
    specs = exports.scene_specs(assignment)
    now = datetime.datetime.now(datetime.UTC)
    # FLIP maps or not; hidden scenes released or not (the student's files differ)
    context = {**context_digests(assignment_ref, assignment, profile), "flip": str(flip),
               "hidden_released": str(assignment.hidden_released(now))}
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise BatchError(f"--workers must be at least 1, not {workers}")
    out = Path(out)
    staff_dir = out / "instructor"
    manifest = load_manifest(out)
    report_ = BatchReport(out, assignment, profile.name, specs)
    fresh_results: dict[str, dict] = {}

    def record(student: Student, key: str, result: GradeResult) -> None:
        data = write_student(out, student, result, assignment, specs, now)
        fresh_results[student.id] = data
        manifest["students"][student.id] = {
            "key": key, "status": data["status"], "score": data["score"], "timeout_s": timeout_s,
            "graded_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
        manifest["context"] = context
        save_manifest(out, manifest)
        report_.graded.append(student.id)
        progress.advance(student.id, data)

    with open_class(Path(source), exclude=out) as students:
        staff_dir.mkdir(parents=True, exist_ok=True)
        todo: list[tuple[Student, str]] = []
        for st in students:
            key = student_key(st, context)
            if not force and is_fresh(manifest["students"].get(st.id), key, timeout_s, staff_dir / st.id):
                report_.skipped.append(st.id)
            else:
                todo.append((st, key))
        progress.start(len(todo), len(report_.skipped))
        try:
            for st, key in todo:
                if st.submission is None:
                    record(st, key, _invalid(st, assignment, profile))
            gradable = [(st, st.submission, key) for st, key in todo if st.submission is not None]
            if gradable:
                n = min(workers, len(gradable))
                with grading_pool(n, timeout_s=timeout_s, trusted_timeout_s=grader_timeout_s) as pool, \
                        concurrent.futures.ThreadPoolExecutor(n, thread_name_prefix="grader-batch") as executor:
                    futures = {executor.submit(grade, sub, assignment, profile, pool=pool,
                                               options=GradeOptions(flip=flip), timeout_s=timeout_s): (st, key)
                               for st, sub, key in gradable}
                    try:
                        for future in concurrent.futures.as_completed(futures):
                            st, key = futures[future]
                            record(st, key, future.result())
                    except BaseException:
                        for f in futures:
                            f.cancel()
                        pool.close()  # jobs in flight end now; their results are not recorded
                        raise
        finally:
            progress.stop()

        rows = []
        for st in students:
            folder = staff_dir / st.id
            data = fresh_results.get(st.id)
            if data is None:
                data = json.loads((folder / "result.json").read_text())
            report_.results.append((st.id, data))
            sub = st.submission
            rows.append(insights.StudentRow(
                st.id, data,
                source=insights.source_fingerprint(sub.vertex_source, sub.fragment_source) if sub else None,
                raw_source=insights.raw_fingerprint(sub.vertex_source, sub.fragment_source) if sub else None,
                render=insights.render_fingerprint(student_pngs(folder, data))))

    report_.insights = insights.class_insights(rows)
    write_class_outputs(out, assignment=assignment, profile=profile.name, specs=specs, results=report_.results,
                        insights=report_.insights)
    report_.duration_s = time.perf_counter() - started
    return report_

