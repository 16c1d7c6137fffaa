"""Sentences for students that explain a score (the notes of a scene result)."""

from __future__ import annotations

from grader.spec.assignments import Tolerances


def _percent(fraction: float) -> str:
    return f"{100 * fraction:.1f}".rstrip("0").rstrip(".") + " %"


def scoring_rule(tol: Tolerances) -> str:
    """How the share of differing pixels becomes a scene's score (grader.imaging.compare.score_scene)."""
    return (f"Scoring: a scene scores 100 when at most {_percent(tol.pass_fraction)} of its pixels differ from the "
            f"reference by more than the tolerance, 0 when {_percent(tol.fail_fraction)} or more do, and "
            f"proportionally in between")


def scoring_note(score: float, fraction_over: float, tol: Tolerances) -> list[str]:
    """The scoring rule, for a scene that lost points: how the share of differing pixels becomes the score
    (grader.imaging.compare.score_scene), so a 0 with "only" 47 % of the pixels wrong is not a mystery."""
    if score >= 100:
        return []
    rule = f"{scoring_rule(tol)}; here {100 * fraction_over:.1f} % do"
    return [rule + (", so no points." if score <= 0 else f", so {score:.2f} points of 100.")]
