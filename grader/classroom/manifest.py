"""The resumption record ``OUT/manifest.json``: what was graded with what, and whether a stored result still holds.

A student's key hashes the submission's bytes and file names, the assignment (its file and its scenes), the
interface profile (its file), the grader version, the reference shaders and the output format (:data:`FORMAT`);
a later run skips every student whose key is unchanged. A `timeout` or `crashed` result is kept only while the
timeout is not raised above the one it got.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from grader import __version__
from grader.classroom.intake import Student
from grader.classroom.output import write_atomic
from grader.engine.shaders import REFERENCE_DIR
from grader.interface.profiles import Profile
from grader.spec.assignments import Assignment, builtin_assignments

#: Layout and content of OUT; part of every student's key, so changing it regrades.
FORMAT = 2
MANIFEST = "manifest.json"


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


def load_manifest(out: Path) -> dict:
    """The manifest of `out`; an empty one when there is none or it is unreadable or of another format."""
    try:
        data = json.loads((out / MANIFEST).read_text())
    except (OSError, ValueError):
        return {"format": FORMAT, "students": {}}
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("students"), dict):
        return {"format": FORMAT, "students": {}}
    return data


def save_manifest(out: Path, manifest: dict) -> None:
    write_atomic(out / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True))


def is_fresh(entry: dict | None, key: str, timeout_s: float, folder: Path) -> bool:
    """Whether a student's stored result (manifest `entry`, files in `folder`) still holds for `key`."""
    if not entry or entry.get("key") != key or not (folder / "result.json").is_file():
        return False
    if entry.get("status") in ("timeout", "crashed"):
        return float(entry.get("timeout_s") or 0.0) >= timeout_s  # a longer limit deserves another try
    return True
