"""Class insights for `grader batch`: how often each diagnosed mistake occurred, and who handed in the same
thing -- identical sources (after stripping comments and whitespace) and identical renders.

Pure functions over result objects (docs/results.md) and fingerprints; no GL, no files.

Fingerprints:
- source: SHA-256 of both shaders after :func:`normalise_glsl` (comments removed, whitespace runs collapsed,
  and dropped where it does not separate two words), so re-indenting or re-commenting a copy changes nothing;
- raw source: SHA-256 of the bytes as handed in (tells "byte-identical" apart from "identical once
  normalised");
- render: SHA-256 of the student's PNGs of every scene (the encoder is deterministic). Every correct solution
  renders the reference, so a cluster of full-score renders is expected and flagged `matches_reference`; the
  telling clusters are identical *wrong* images, and identical renders of different sources.
"""

from __future__ import annotations

import hashlib
import re
import statistics
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from grader.grading.result import ResultObject

_COMMENT = re.compile(r"//[^\n]*|/\*.*?(?:\*/|\Z)", re.DOTALL)
_SPACE = re.compile(r"\s+")
_AROUND_PUNCTUATION = re.compile(r" ?([^\w ]) ?")


def normalise_glsl(text: str) -> str:
    """GLSL with comments removed and whitespace reduced to single spaces between words."""
    text = _COMMENT.sub(" ", text.replace("\r\n", "\n"))
    text = _SPACE.sub(" ", text).strip()
    return _AROUND_PUNCTUATION.sub(r"\1", text)


def _text(source: str | bytes) -> str:
    return source.decode("utf-8", "replace") if isinstance(source, bytes) else source


def source_fingerprint(vertex: str | bytes, fragment: str | bytes) -> str:
    h = hashlib.sha256()
    for part in (vertex, fragment):
        h.update(normalise_glsl(_text(part)).encode())
        h.update(b"\0")
    return h.hexdigest()


def raw_fingerprint(vertex: str | bytes, fragment: str | bytes) -> str:
    h = hashlib.sha256()
    for part in (vertex, fragment):
        h.update(part if isinstance(part, bytes) else part.encode())
        h.update(b"\0")
    return h.hexdigest()


def render_fingerprint(student_pngs: Mapping[str, bytes]) -> str | None:
    """Hash of the student's PNG per scene (None without images: nothing was rendered)."""
    if not student_pngs:
        return None
    h = hashlib.sha256()
    for scene in sorted(student_pngs):
        h.update(scene.encode() + b"\0" + hashlib.sha256(student_pngs[scene]).digest())
    return h.hexdigest()


@dataclass(frozen=True)
class StudentRow:
    """What the insights need of one student."""

    student: str
    result: dict                       # the result object (to_dict; read as grader.grading.result.ResultObject)
    source: str | None = None          # source_fingerprint (None: no readable submission)
    raw_source: str | None = None      # raw_fingerprint
    render: str | None = None          # render_fingerprint


def class_insights(rows: Iterable[StudentRow]) -> dict:
    """Statuses, score statistics, mistake frequencies and clusters of identical sources / renders."""
    rows = list(rows)
    records = [ResultObject.model_validate(r.result) for r in rows]
    statuses: dict[str, int] = defaultdict(int)
    for rec in records:
        statuses[rec.status] += 1
    scores = [float(rec.score or 0.0) for rec in records]
    mistakes: dict[str, dict] = {}
    undiagnosed = []
    for r, rec in zip(rows, records, strict=True):
        seen = False
        for scene in rec.scenes:
            d = scene.diagnosis
            if d:
                entry = mistakes.setdefault(d.mistake_id, {"mistake_id": d.mistake_id, "title": d.title,
                                                           "hint": d.hint, "students": [], "scenes": 0})
                entry["scenes"] += 1
                if r.student not in entry["students"]:
                    entry["students"].append(r.student)
            elif (scene.score or 0.0) < 100:
                seen = True
        if seen:
            undiagnosed.append(r.student)
    mistake_list = sorted(mistakes.values(), key=lambda m: (-len(m["students"]), m["mistake_id"]))
    for m in mistake_list:
        m["count"] = len(m["students"])

    by_score = {r.student: score for r, score in zip(rows, scores, strict=True)}
    sources = _clusters((r.student, r.source) for r in rows)
    raw = {r.student: r.raw_source for r in rows}
    source_of = {r.student: r.source for r in rows}
    identical_sources = [{
        "students": members,
        "byte_identical": len({raw[s] for s in members}) == 1,
        "scores": [by_score[s] for s in members],
    } for members in sources]

    def matches_reference(members: list[str]) -> bool:
        return all(by_score[s] >= 100.0 for s in members)

    renders = _clusters((r.student, r.render) for r in rows)
    renders.sort(key=lambda members: (matches_reference(members), -len(members), members))
    identical_renders = [{
        "students": members,
        "scores": [by_score[s] for s in members],
        "matches_reference": matches_reference(members),
        "distinct_sources": len({source_of[s] for s in members}),
    } for members in renders]
    return {
        "students": len(rows),
        "statuses": dict(sorted(statuses.items())),
        "score": {
            "mean": round(statistics.fmean(scores), 2) if scores else None,
            "median": round(statistics.median(scores), 2) if scores else None,
            "min": min(scores, default=None), "max": max(scores, default=None),
        },
        "mistakes": mistake_list,
        "lost_points_undiagnosed": undiagnosed,
        "identical_sources": identical_sources,
        "identical_renders": identical_renders,
    }


def _clusters(pairs: Iterable[tuple[str, str | None]]) -> list[list[str]]:
    """Groups (of 2 or more) of students sharing a non-None fingerprint, largest first."""
    groups: dict[str, list[str]] = defaultdict(list)
    for student, fingerprint in pairs:
        if fingerprint is not None:
            groups[fingerprint].append(student)
    out = [sorted(g) for g in groups.values() if len(g) > 1]
    return sorted(out, key=lambda g: (-len(g), g))
