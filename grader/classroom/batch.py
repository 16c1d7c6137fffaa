"""Grade a whole class: `grader batch DIR|ZIP --assignment A --out OUT` (docs/batch.md).

DIR holds one folder per student (folder name = student id) with the two shaders under the naming rules of
grader.grading.submissions; a zip of such folders works too (extracted safely, see :func:`safe_extract`). A student
whose files are missing or ambiguous gets an `invalid` result with the reason; nobody else is affected.

Submissions grade in the sandboxed `WorkerPool` (N workers, each submission under its own wall-clock timeout),
so a looping or crashing submission costs only its own timeout. Each finished student's files are written
at once and recorded in ``OUT/manifest.json``; a later run skips every student whose key is unchanged. The key
hashes the submission's bytes and file names, the assignment (its file and its scenes), the interface profile
(its file), the grader version, the reference shaders and the output format; ``--force`` regrades anyway. A
`timeout` or `crashed` result is kept only while the timeout is not raised above the one it got.

OUT::

    manifest.json                  what was graded with what (the resumption record)
    summary.csv                    student, status, total, one column per scene
    junit.xml                      one <testsuite> per student, one <testcase> per scene
    insights.json                  mistake frequencies, identical sources and renders
    report.html                    class table (sortable), histogram, insights; links the instructor's pages
    instructor/<id>/result.json    the grade record, as `grader grade --json` prints it (every scene)
    instructor/<id>/instructor.html  the instructor's page of the student (every scene, images inline)
    instructor/<id>/<scene>/*.png  reference, student, diff (and flip with --flip) of every scene
    instructor/<id>/gradescope/results.json  (every scene's points; Gradescope hides them per `visibility`)
    students/<id>/report.html      the student's page: what the student may see (grader.grading.visibility)
    students/<id>/result.json      the student view
    students/<id>/<scene>/*.png    the visible scenes' images only
    students/<id>/prairielearn/results.json  (the student view: PrairieLearn shows everything at once)

Only students/<id>/ is meant for the student; what it shows of hidden scenes is the assignment's choice in
effect at the time of the run (a run after the assignment's `hidden_release` regrades everyone).
"""

from __future__ import annotations

import concurrent.futures
import datetime
import hashlib
import json
import os
import re
import shutil
import stat
import tempfile
import time
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Protocol

from grader import __version__
from grader.classroom import exports, insights, report
from grader.core.errors import InputError
from grader.engine.shaders import REFERENCE_DIR
from grader.grading import visibility
from grader.grading.pipeline import GradeOptions, GradeResult, Submission, grade
from grader.grading.submissions import find_shaders, load_submission
from grader.interface.profiles import Profile, load_profile
from grader.spec.assignments import Assignment, builtin_assignments, resolve_assignment

#: Layout and content of OUT; part of every student's key, so changing it regrades.
FORMAT = 2
MANIFEST = "manifest.json"

#: Zip limits. Only shader-like members (``*.vert``, ``*.frag``, ``*.glsl``) are extracted: nothing else is
#: needed, and a class archive often holds screenshots and whole projects.
MAX_ARCHIVE_MEMBERS = 50_000
MAX_SHADER_FILE_BYTES = 2**20          # one shader file (the compiler's own limit, 64 KiB, is checked later)
MAX_ARCHIVE_BYTES = 256 * 2**20        # every extracted file together
MAX_STUDENT_ZIP_BYTES = 64 * 2**20     # one student's own zip inside a class zip
SHADER_SUFFIXES = (".vert", ".frag", ".glsl")


class BatchError(InputError):
    """The class as a whole cannot be read: not a folder of student folders, an unsafe or oversized zip."""


# --- finding the students --------------------------------------------------------------------------------

@dataclass
class Student:
    """One student folder: its submission, or the reason it has none."""

    id: str
    folder: Path
    submission: Submission | None = None
    problem: InputError | None = None


def _ignored(name: str) -> bool:
    return name.startswith(".") or name == "__MACOSX"


def _natural(name: str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _load_student(folder: Path, extraction_problem: str | None = None) -> Student:
    student = Student(folder.name, folder)
    where = ""
    try:
        if extraction_problem:
            raise InputError(extraction_problem)
        with tempfile.TemporaryDirectory(prefix="grader-student-") as tmp:
            root, where = _submission_root(folder, Path(tmp))
            for path in find_shaders(root):
                size = path.stat().st_size
                if size > MAX_SHADER_FILE_BYTES:
                    raise InputError(f"{path.name} is {size} bytes, over the {MAX_SHADER_FILE_BYTES}-byte limit "
                                     f"for a shader file; not read")
            student.submission = load_submission(root)
    except InputError as err:
        # name the student's folder, not wherever the class happens to be (a zip's temporary folder)
        student.problem = InputError(f"{where}{err.detail}", file=folder.name)
    return student


def _submission_root(folder: Path, tmp: Path) -> tuple[Path, str]:
    """Where a student's shaders are: their folder, or below it through folders that hold nothing else
    (``alice/lab3/...``) and at most one zip the student handed in (``alice/lab3.zip``, extracted below `tmp`
    under the rules of :func:`safe_extract`). Also a prefix naming that path for messages ("in lab3.zip: ")."""
    root, path, unzipped = folder, PurePosixPath(), False
    while not _has_shaders(root):
        entries = [p for p in root.iterdir() if not _ignored(p.name)]
        folders = [p for p in entries if p.is_dir()]
        zips = sorted((p for p in entries if p.is_file() and p.suffix.lower() == ".zip"), key=lambda p: p.name)
        if len(folders) == 1 and not zips:
            root, path = folders[0], path / folders[0].name
        elif len(zips) == 1 and not folders and not unzipped:
            dest = tmp / "unzipped"
            dest.mkdir()
            try:
                left_out = safe_extract(zips[0], dest)
            except BatchError as err:
                raise InputError(f"{path / zips[0].name}: {err.detail}") from None
            if left_out:
                raise InputError(f"{path / zips[0].name}: " + "; ".join(left_out.values()))
            root, path, unzipped = dest, path / zips[0].name, True
        elif len(zips) > 1 and not unzipped:
            raise InputError(f"no shaders{'' if not path.parts else f' in {path}'}, and several zips "
                             f"({', '.join(z.name for z in zips)}): hand in one")
        else:
            break
    return root, (f"in {path}: " if path.parts else "")


def discover(root: Path, extraction_problems: dict[str, str] | None = None, *,
             exclude: Path | None = None) -> list[Student]:
    """Every student folder of `root`, in natural order (student2 before student10); `exclude` (the output
    folder, when it is inside `root`) is not a student."""
    if not root.is_dir():
        raise BatchError("not a folder of student folders nor a zip archive of them", file=str(root))
    skip = exclude.resolve() if exclude is not None else None
    folders = sorted((p for p in root.iterdir() if p.is_dir() and not _ignored(p.name) and p.resolve() != skip),
                     key=lambda p: _natural(p.name))
    if not folders:
        raise BatchError("no student folders: expected one folder per student (folder name = student id), each "
                         "with a vertex and a fragment shader", file=str(root))
    problems = extraction_problems or {}
    return [_load_student(folder, problems.get(folder.name)) for folder in folders]


def _member_path(name: str) -> PurePosixPath | None:
    """A zip member's path made relative and checked; None for directories and ignored entries."""
    name = name.replace("\\", "/")
    if name.endswith("/"):
        return None
    if name.startswith("/") or re.match(r"[A-Za-z]:", name):
        raise BatchError(f"unsafe archive: member '{name}' has an absolute path; nothing was extracted")
    parts = [p for p in name.split("/") if p not in ("", ".")]
    if ".." in parts:
        raise BatchError(f"unsafe archive: member '{name}' points outside the archive ('..'); nothing was "
                         f"extracted")
    if not parts or any(_ignored(p) for p in parts):
        return None
    return PurePosixPath(*parts)


def safe_extract(archive: Path, dest: Path, *, max_members: int = MAX_ARCHIVE_MEMBERS,
                 max_file_bytes: int = MAX_SHADER_FILE_BYTES, max_total_bytes: int = MAX_ARCHIVE_BYTES,
                 nested_zips: bool = False) -> dict[PurePosixPath, str]:
    """Extract an archive's shader files (and with `nested_zips` its zips, for a class archive of students'
    own zips) below `dest`; returns the members left out, with why.

    Refused as a whole (BatchError): an unreadable archive, more than `max_members` entries, any member with
    an absolute path or a `..` component, extracted files adding up to more than `max_total_bytes`, a member
    that decompresses to more than it declares. Left out (and reported for its student): a shader file over
    `max_file_bytes`, a zip over MAX_STUDENT_ZIP_BYTES, symbolic links. Ignored: other files, hidden files,
    `__MACOSX/`. Only regular files are written, each created anew (a repeated member name is refused).
    """
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise BatchError(f"not a readable zip archive ({exc})", file=str(archive)) from None
    left_out: dict[PurePosixPath, str] = {}
    with zf:
        infos = zf.infolist()
        if len(infos) > max_members:
            raise BatchError(f"the archive has {len(infos)} entries, over the limit of {max_members}",
                             file=str(archive))
        planned = []
        for info in infos:
            rel = _member_path(info.filename)
            suffix = rel.suffix.lower() if rel is not None else ""
            if rel is None or not (suffix in SHADER_SUFFIXES or (nested_zips and suffix == ".zip")):
                continue
            limit, what = (MAX_STUDENT_ZIP_BYTES, "a student's zip") if suffix == ".zip" else \
                (max_file_bytes, "a shader file")
            if stat.S_ISLNK(info.external_attr >> 16):
                left_out[rel] = f"{rel.name} is a symbolic link; not extracted"
            elif info.file_size > limit:
                left_out[rel] = (f"{rel.name} is {info.file_size} bytes, over the {limit}-byte limit for {what}; "
                                 f"not extracted")
            else:
                planned.append((info, rel, limit))
        total = sum(info.file_size for info, _, _ in planned)
        if total > max_total_bytes:
            raise BatchError(f"the archive's files to extract add up to {total} bytes, over the limit of "
                             f"{max_total_bytes}", file=str(archive))
        written = 0
        for info, rel, limit in planned:
            target = dest.joinpath(*rel.parts)
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(target, "xb") as dst:
                    size = 0
                    while chunk := src.read(65536):
                        size += len(chunk)
                        written += len(chunk)
                        if size > info.file_size or size > limit or written > max_total_bytes:
                            raise BatchError(f"unsafe archive: member '{info.filename}' decompresses to more "
                                             f"than its declared {info.file_size} bytes", file=str(archive))
                        dst.write(chunk)
            except FileExistsError:
                raise BatchError(f"the archive holds '{rel}' twice", file=str(archive)) from None
            except (zipfile.BadZipFile, OSError, RuntimeError, NotImplementedError, EOFError) as exc:
                raise BatchError(f"cannot extract '{info.filename}': {exc}", file=str(archive)) from None
    return left_out


def _has_shaders(folder: Path) -> bool:
    return any(p.is_file() and p.suffix.lower() in SHADER_SUFFIXES for p in folder.iterdir())


@contextmanager
def open_class(source: Path, *, exclude: Path | None = None) -> Iterator[list[Student]]:
    """The students of a folder or a zip (extracted to a temporary folder that lives as long as the block).

    A zip whose root holds a single folder of student folders (``class.zip: class/alice/...``) is entered.
    """
    source = Path(source)
    if not source.is_file():
        yield discover(source, exclude=exclude)
        return
    if not zipfile.is_zipfile(source):
        raise BatchError("not a folder of student folders nor a zip archive of them", file=str(source))
    with tempfile.TemporaryDirectory(prefix="grader-batch-") as tmp:
        left_out = safe_extract(source, Path(tmp), nested_zips=True)
        root, prefix = Path(tmp), PurePosixPath()
        while True:
            entries = [p for p in root.iterdir() if not _ignored(p.name)]
            if len(entries) != 1 or not entries[0].is_dir() or _has_shaders(entries[0]):
                break
            root, prefix = entries[0], prefix / entries[0].name
        problems: dict[str, str] = {}
        for rel, reason in left_out.items():
            inside = rel.relative_to(prefix) if rel.is_relative_to(prefix) else None
            if inside is not None and len(inside.parts) >= 2:
                problems[inside.parts[0]] = "; ".join(filter(None, (problems.get(inside.parts[0]), reason)))
        yield discover(root, problems)


# --- what a result depends on ----------------------------------------------------------------------------

def _sha(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(hashlib.sha256(p).digest())
    return h.hexdigest()


def _assignment_file(ref: str | Path) -> Path | None:
    """The file `resolve_assignment(ref)` reads."""
    path = builtin_assignments().get(str(ref)) or Path(ref)
    return path if path.is_file() else None


def context_digests(assignment_ref: str | Path, assignment: Assignment, profile: Profile) -> dict[str, str]:
    """Digests of everything besides the submission that a result depends on."""
    path = _assignment_file(assignment_ref)
    assignment_bytes = path.read_bytes() if path else assignment.model_dump_json().encode()
    scenes = [scene.model_dump_json().encode() for _, scene in assignment.loaded_scenes]
    profile_bytes = Path(profile.path).read_bytes() if profile.path else \
        json.dumps(profile.raw, sort_keys=True, default=str).encode()
    reference = [part for p in sorted(REFERENCE_DIR.rglob("*")) if p.is_file()
                 for part in (p.relative_to(REFERENCE_DIR).as_posix().encode(), p.read_bytes())]
    return {"assignment": _sha(assignment_bytes, *scenes), "profile": _sha(profile_bytes),
            "grader_version": __version__, "reference_shaders": _sha(*reference), "format": str(FORMAT)}


def student_key(student: Student, context: dict[str, str]) -> str:
    """What decides whether a stored result is still valid for this student."""
    if student.submission is not None:
        s = student.submission
        own = {"submission": s.digest(), "files": [s.vertex_name, s.fragment_name]}
    else:
        own = {"problem": str(student.problem)}
    return hashlib.sha256(json.dumps({"student": own, "context": context}, sort_keys=True).encode()).hexdigest()


def _load_manifest(out: Path) -> dict:
    try:
        data = json.loads((out / MANIFEST).read_text())
    except (OSError, ValueError):
        return {"format": FORMAT, "students": {}}
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("students"), dict):
        return {"format": FORMAT, "students": {}}
    return data


def _write_atomic(path: Path, data: bytes | str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


def _is_fresh(entry: dict | None, key: str, timeout_s: float, folder: Path) -> bool:
    if not entry or entry.get("key") != key or not (folder / "result.json").is_file():
        return False
    if entry.get("status") in ("timeout", "crashed"):
        return float(entry.get("timeout_s") or 0.0) >= timeout_s  # a longer limit deserves another try
    return True


# --- progress --------------------------------------------------------------------------------------------

class Progress(Protocol):
    def start(self, total: int, skipped: int) -> None: ...
    def advance(self, student: str, result: dict) -> None: ...
    def stop(self) -> None: ...


class NoProgress:
    def start(self, total: int, skipped: int) -> None:
        pass

    def advance(self, student: str, result: dict) -> None:
        pass

    def stop(self) -> None:
        pass


class RichProgress:
    """A rich progress bar: done / total, counts per status, rate and ETA (on `console`, e.g. stderr)."""

    def __init__(self, console) -> None:
        self.console = console
        self._progress = None
        self._task = None
        self._counts: dict[str, int] = {}
        self._skipped = 0

    def start(self, total: int, skipped: int) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            ProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.progress import Progress as RichBar
        from rich.text import Text

        class Rate(ProgressColumn):
            def render(self, task) -> Text:
                speed = task.finished_speed or task.speed or (
                    task.completed / task.elapsed if task.completed and task.elapsed else None)
                if not speed:
                    return Text("-- /min", style="progress.data.speed")
                return Text(f"{speed * 60:.1f} /min", style="progress.data.speed")

        self._skipped = skipped
        self._progress = RichBar(TextColumn("[bold]grading[/]"), BarColumn(bar_width=24), MofNCompleteColumn(),
                                 Rate(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                 TextColumn("{task.description}"), console=self.console, transient=False)
        self._progress.start()
        self._task = self._progress.add_task(self._description(), total=total)

    _SHORT = {"graded": "ok", "compile_error": "compile", "timeout": "timeout", "crashed": "crash",
              "invalid": "invalid"}

    def _description(self) -> str:
        parts = [f"{n} {self._SHORT.get(status, status)}" for status, n in sorted(self._counts.items())]
        if self._skipped:
            parts.append(f"{self._skipped} unchanged")
        return ", ".join(parts)

    def advance(self, student: str, result: dict) -> None:
        self._counts[result["status"]] = self._counts.get(result["status"], 0) + 1
        self._progress.update(self._task, advance=1, description=self._description())

    def stop(self) -> None:
        if self._progress is not None:
            self._progress.stop()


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
    return GradeResult("invalid", assignment.name, profile.name, message=str(err),
                       errors=[{"stage": "source", "file": err.file, "line": None, "column": None,
                                "message": err.detail, "source_line": None}])


def _sources(submission: Submission | None) -> dict[str, str]:
    if submission is None:
        return {}
    decode = (lambda s: s.decode("utf-8", "replace") if isinstance(s, bytes) else s)
    return {submission.vertex_name: decode(submission.vertex_source),
            submission.fragment_name: decode(submission.fragment_source)}


def _replace_folder(final: Path, tmp: Path) -> None:
    if final.exists():
        old = final.with_name(f".{final.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(final)


def _write_student(out: Path, student: Student, result: GradeResult, assignment: Assignment,
                   specs: list[exports.SceneSpec], now: datetime.datetime) -> dict:
    """Every per-student file: the instructor's folder (the grade record, every scene) and the student's folder
    (the student view at `now`), each written to a temporary folder that then replaces the old one."""
    folders = {}
    for kind in ("instructor", "students"):
        parent = out / kind
        parent.mkdir(parents=True, exist_ok=True)
        tmp = parent / f".{student.id}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        folders[kind] = tmp
    staff, own = folders["instructor"], folders["students"]
    sources = _sources(student.submission)

    data = result.to_dict(result.write_images(staff))
    (staff / "result.json").write_text(json.dumps(data, indent=2))
    (staff / "gradescope").mkdir()
    (staff / "gradescope" / "results.json").write_text(
        json.dumps(exports.gradescope_results(data, specs, assignment), indent=2))
    hidden = visibility.hidden_block(data, assignment, now)
    (staff / "instructor.html").write_text(report.student_page_html(
        student=student.id, result=data, specs=specs, images=result.images, sources=sources, instructor=True,
        hidden=hidden))

    visible_names = {s.name for s in specs if s.visibility == "visible"}
    images = {name: kinds for name, kinds in result.images.items() if name in visible_names}
    view = visibility.student_result(result.to_dict(result.write_images(own, visible_names)), assignment, now)
    own_specs = exports.student_specs(specs, view["hidden"]["view"] if view["hidden"] else "nothing")
    (own / "result.json").write_text(json.dumps(view, indent=2))
    (own / "prairielearn").mkdir()
    (own / "prairielearn" / "results.json").write_text(
        json.dumps(exports.prairielearn_results(view, own_specs, images)))
    (own / "report.html").write_text(report.student_page_html(
        student=student.id, result=view, specs=own_specs, images=images, sources=sources))

    _replace_folder(out / "instructor" / student.id, staff)
    _replace_folder(out / "students" / student.id, own)
    return data


def _student_pngs(folder: Path, result: dict) -> dict[str, bytes]:
    out = {}
    for scene in result.get("scenes", []):
        rel = scene.get("images", {}).get("student")
        if rel and (folder / rel).is_file():
            out[scene["name"]] = (folder / rel).read_bytes()
    return out


def run_batch(source: str | Path, assignment_ref: str | Path, out: str | Path, *, profile_ref: str | Path = "pv227",
              workers: int | None = None, timeout_s: float = 60.0, force: bool = False, flip: bool = False,
              progress: Progress | None = None) -> BatchReport:
    """Grade every student of `source` (folder or zip) into `out`; see the module docstring."""
    from grader.sandbox.pool import WorkerPool

    started = time.perf_counter()
    progress = progress or NoProgress()
    assignment = resolve_assignment(assignment_ref)
    profile = load_profile(profile_ref)
    specs = exports.scene_specs(assignment)
    now = datetime.datetime.now(datetime.timezone.utc)
    # FLIP maps or not; hidden scenes released or not (the student's files differ)
    context = {**context_digests(assignment_ref, assignment, profile), "flip": str(flip),
               "hidden_released": str(assignment.hidden_released(now))}
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise BatchError(f"--workers must be at least 1, not {workers}")
    out = Path(out)
    staff_dir = out / "instructor"
    manifest = _load_manifest(out)
    report_ = BatchReport(out, assignment, profile.name, specs)
    fresh_results: dict[str, dict] = {}

    def record(student: Student, key: str, result: GradeResult) -> None:
        data = _write_student(out, student, result, assignment, specs, now)
        fresh_results[student.id] = data
        manifest["students"][student.id] = {
            "key": key, "status": data["status"], "score": data["score"], "timeout_s": timeout_s,
            "graded_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
        manifest["context"] = context
        _write_atomic(out / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True))
        report_.graded.append(student.id)
        progress.advance(student.id, data)

    with open_class(Path(source), exclude=out) as students:
        staff_dir.mkdir(parents=True, exist_ok=True)
        todo: list[tuple[Student, str]] = []
        for st in students:
            key = student_key(st, context)
            if not force and _is_fresh(manifest["students"].get(st.id), key, timeout_s, staff_dir / st.id):
                report_.skipped.append(st.id)
            else:
                todo.append((st, key))
        progress.start(len(todo), len(report_.skipped))
        try:
            for st, key in todo:
                if st.submission is None:
                    record(st, key, _invalid(st, assignment, profile))
            gradable = [(st, key) for st, key in todo if st.submission is not None]
            if gradable:
                n = min(workers, len(gradable))
                threads = max(1, (os.cpu_count() or 1) // n)
                with WorkerPool(n, timeout_s=timeout_s, lp_num_threads=threads) as pool, \
                        concurrent.futures.ThreadPoolExecutor(n, thread_name_prefix="grader-batch") as executor:
                    futures = {executor.submit(grade, st.submission, assignment, profile, pool=pool,
                                               options=GradeOptions(flip=flip), timeout_s=timeout_s): (st, key)
                               for st, key in gradable}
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
                render=insights.render_fingerprint(_student_pngs(folder, data))))

    report_.insights = insights.class_insights(rows)
    _write_class_outputs(report_)
    report_.duration_s = time.perf_counter() - started
    return report_


def _write_class_outputs(r: BatchReport) -> None:
    out = r.out
    _write_atomic(out / "summary.csv", exports.summary_csv(r.results, r.specs))
    _write_atomic(out / "junit.xml", exports.junit_xml(r.results, r.specs, name=f"grader batch: {r.assignment.name}"))
    _write_atomic(out / "insights.json", json.dumps(r.insights, indent=2))
    generated = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    _write_atomic(out / "report.html", report.class_report_html(
        assignment=r.assignment, profile=r.profile, specs=r.specs, results=r.results, insights=r.insights,
        generated=generated, version=__version__))


def print_summary(r: BatchReport, console) -> None:
    """The final table: students per status with their mean score, then where the outputs are."""
    from rich.table import Table

    table = Table("status", "students", "mean score", title=f"{r.assignment.name} ({r.profile})")
    by_status: dict[str, list[float]] = {}
    for _, data in r.results:
        by_status.setdefault(data["status"], []).append(float(data["score"]))
    for status in ("graded", "compile_error", "timeout", "crashed", "invalid"):
        if status in by_status:
            scores = by_status[status]
            table.add_row(status, str(len(scores)), f"{sum(scores) / len(scores):.2f}")
    sc = r.insights.get("score", {})
    table.add_section()
    table.add_row("all", str(len(r.results)), f"{sc['mean']:.2f}" if sc.get("mean") is not None else "-")
    console.print(table)
    console.print(f"graded {len(r.graded)}, unchanged {len(r.skipped)} (skipped) in {r.duration_s:.1f} s",
                  highlight=False)
    mistakes = r.insights.get("mistakes", [])
    if mistakes:
        console.print("most frequent mistakes: " + ", ".join(f"{m['mistake_id']} ({m['count']})"
                                                              for m in mistakes[:5]), highlight=False)
    copies = [c for c in r.insights.get("identical_sources", [])]
    if copies:
        console.print(f"identical sources: {len(copies)} group(s), e.g. " + ", ".join(copies[0]["students"]),
                      highlight=False)
    console.print(f"report: {r.out / 'report.html'}  summary: {r.out / 'summary.csv'}  "
                  f"junit: {r.out / 'junit.xml'}", highlight=False)
