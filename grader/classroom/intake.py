"""Reading a class: a folder of student folders or a zip of them (extracted safely), each student's submission.

A student folder (folder name = student id) holds the two shaders under the naming rules of
grader.grading.submissions, directly or below folders that hold nothing else, or in one zip the student handed
in. A student whose files are missing, oversized or ambiguous gets a `problem` instead of a submission; nobody
else is affected. A class archive that is unsafe or over the limits is refused as a whole (:class:`BatchError`).
"""

from __future__ import annotations

import re
import stat
import tempfile
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from grader.core.errors import InputError
from grader.grading.pipeline import Submission
from grader.grading.submissions import find_shaders, load_submission

#: Zip limits. Only shader-like members (``*.vert``, ``*.frag``, ``*.vs``, ``*.fs``, ``*.glsl``) are extracted:
#: nothing else is needed, and a class archive often holds screenshots and whole projects.
MAX_ARCHIVE_MEMBERS = 50_000
MAX_SHADER_FILE_BYTES = 2**20          # one shader file (the compiler's own limit, 64 KiB, is checked later)
MAX_ARCHIVE_BYTES = 256 * 2**20        # every extracted file together
MAX_STUDENT_ZIP_BYTES = 64 * 2**20     # one student's own zip inside a class zip
SHADER_SUFFIXES = (".vert", ".frag", ".vs", ".fs", ".glsl")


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


def _member_folders(archive: Path) -> set[PurePosixPath]:
    """Every folder of an archive (directory entries, and the folders of its files), as safe_extract checked
    them; ignored ones (hidden, __MACOSX) left out."""
    folders: set[PurePosixPath] = set()
    with zipfile.ZipFile(archive) as zf:
        for name in zf.namelist():
            name = name.replace("\\", "/")
            parts = [p for p in name.split("/") if p not in ("", ".")]
            if not name.endswith("/"):
                parts = parts[:-1]
            if parts and ".." not in parts and not any(_ignored(p) for p in parts) and \
                    not re.match(r"[A-Za-z]:", parts[0]):
                folders.add(PurePosixPath(*parts))
    return folders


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
        folders = _member_folders(source)
        root, prefix = Path(tmp), PurePosixPath()
        while True:
            # the archive's folders at this level, empty ones too: a student whose folder holds no shader (only
            # a README, or nothing) is a student with a problem, as in a class folder, not silently nobody
            for folder in folders:
                if folder.parent == prefix and folder != prefix:
                    (root / folder.name).mkdir(exist_ok=True)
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

