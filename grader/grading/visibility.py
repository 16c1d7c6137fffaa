"""What a student may see of a result: the grade record (the engine's result object, docs/results.md) is the
instructor's; the student view is computed from it under the assignment's choice for the hidden scenes.

The choice (`hidden_view` in the assignment file), in effect from `hidden_release` on (before it: `nothing`):

- ``nothing``: no hidden scene appears; `score` is the weighted mean of the visible scenes.
- ``pass_fail`` (the default): as `nothing`, plus one bit for all hidden scenes together: ``hidden.passed`` is
  true when every hidden scene scores at least the assignment's `hidden_pass_score` (default 100: each matches
  its reference within the assignment's tolerances).
- ``scores``: each hidden scene's score and weight under an anonymous name (``hidden-1``, ...), nothing else
  of it (no metrics, diagnosis, notes or images); `score` is then the whole result's score.

In every case `matched_model` and `duration_s` are those of the visible scenes (the result's ``visible``
block, computed by the engine before any hidden scene is graded), and `timing` is left out when there are hidden
scenes (the student's program's time includes its hidden draws); the compile diagnostics and `message`
come from compiling and linking, which no scene takes part in.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

__all__ = ["hidden_block", "hidden_passed", "student_result", "student_score"]


def _now(now: datetime | None) -> datetime:
    return now if now is not None else datetime.now(UTC)


def hidden_passed(result: dict, pass_score: float) -> bool | None:
    """The pass/fail bit: every hidden scene of a graded result scored at least `pass_score` (None: not graded,
    or no hidden scene)."""
    hidden = [s for s in result.get("scenes", []) if s.get("visibility") == "hidden"]
    if result.get("status") != "graded" or not hidden:
        return None
    return all((s.get("score") or 0.0) >= pass_score for s in hidden)


def hidden_block(result: dict, assignment, now: datetime | None = None) -> dict | None:
    """What the student is told about the hidden scenes (`assignment` a grader.spec.assignments.Assignment, or None
    when it no longer exists: nothing is shown); None when the assignment has no hidden scene.

    Keys: `view` (the choice in effect now), `chosen` (the assignment's choice), `release_at` (ISO 8601 or
    null), `scenes` (how many), `pass_score` (under pass_fail) and `passed` (under pass_fail, for a graded
    submission; else null)."""
    if assignment is None:
        count = sum(s.get("visibility") == "hidden" for s in result.get("scenes", []))
        chosen, release, pass_score, released = "nothing", None, None, False
    else:
        count = assignment.hidden_scene_count
        chosen, release, pass_score = assignment.hidden_view, assignment.hidden_release, assignment.hidden_pass_score
        released = assignment.hidden_released(_now(now))
    if not count:
        return None
    view = chosen if released else "nothing"
    block: dict[str, Any] = {"view": view, "chosen": chosen,
                             "release_at": release.isoformat() if release is not None else None,
                             "scenes": count, "pass_score": pass_score if view == "pass_fail" else None,
                             "passed": None}
    if view == "pass_fail" and pass_score is not None:
        block["passed"] = hidden_passed(result, pass_score)
    return block


#: The model report's fields: a student sees them as computed over the visible scenes.
MODEL_KEYS = ("matched_model", "matched_shading", "matched_specular")


def _visible(result: dict) -> dict:
    """The result's `visible` block, or one computed from its scenes (a record stored before it existed: no
    matched model, the duration of the whole grade)."""
    visible = result.get("visible")
    if isinstance(visible, dict):
        return visible
    scenes = [s for s in result.get("scenes", []) if s.get("visibility") != "hidden"]
    weight = sum(s["weight"] for s in scenes)
    score = round(sum(s["score"] * s["weight"] for s in scenes) / weight, 2) if weight else 0.0
    hidden = len(scenes) != len(result.get("scenes", []))
    return {"score": score if hidden else result.get("score", 0.0),
            **{key: None if hidden else result.get(key) for key in MODEL_KEYS},
            "duration_s": result.get("duration_s")}


def student_result(result: dict, assignment, now: datetime | None = None) -> dict:
    """The student view of a grade record: the same fields (`visible` left out, `hidden` added, see
    hidden_block), the visible scenes unchanged, the hidden ones as the choice in effect allows."""
    hidden = hidden_block(result, assignment, now)
    visible = _visible(result)
    view = hidden["view"] if hidden else "nothing"
    scenes, n = [], 0
    for scene in result.get("scenes", []):
        if scene.get("visibility") != "hidden":
            scenes.append(scene)
        elif view == "scores":
            n += 1
            scenes.append({"name": f"hidden-{n}", "score": scene.get("score"), "weight": scene.get("weight"),
                           "visibility": "hidden", "metrics": None, "diagnosis": None, "notes": [],
                           "images": {}})
    out = {k: v for k, v in result.items() if k != "visible"}
    out.update(scenes=scenes, duration_s=visible.get("duration_s"), hidden=hidden,
               timing=None if hidden else result.get("timing"),  # the student's time includes the hidden draws
               **{key: visible.get(key) for key in MODEL_KEYS})
    out["score"] = result.get("score") if view == "scores" else visible.get("score")
    return out


def student_score(result: dict, assignment, now: datetime | None = None) -> float | None:
    """The score a student sees (student_result's), without building the rest."""
    hidden = hidden_block(result, assignment, now)
    if hidden and hidden["view"] == "scores":
        return result.get("score")
    return _visible(result).get("score")
