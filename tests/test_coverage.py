"""Mistake coverage (issue 10): every known mistake that applies to an assignment is caught by one of its scenes.

The matrix is built from the mistake registry (grader.grading.mistakes.MISTAKES) and the assignment files, not from a
list kept here: a mistake *applies* to an assignment when `Mistake.applies` holds for one of its scenes under
its lighting model, and a scene *catches* it when the mistake's reference variant, graded as a student's image
on that scene, loses at least grader.grading.coverage.CATCH_LOSS (10) points. Hidden scenes count. The reading is per
scene ("at least one of its scenes makes that mistake lose >= 10 points"), stricter than the weighted total.

Student-written versions of the mistakes are graded in tests/test_grading.py (MISTAKE_CASES, HOLE_CASES).
"""

from __future__ import annotations

import pytest

from grader.grading.coverage import CATCH_LOSS, assignment_coverage
from grader.grading.mistakes import MISTAKES
from grader.spec.assignments import Assignment, builtin_assignments, resolve_assignment


def _table(coverage) -> str:
    return "\n".join(f"  {s.name}: " + ", ".join(f"{m} -{loss:.0f}" for m, loss in s.losses.items())
                     for s in coverage.scenes)


@pytest.mark.parametrize("name", sorted(builtin_assignments()))
def test_every_applicable_mistake_is_caught_by_a_scene(name: str):
    coverage = assignment_coverage(resolve_assignment(name), first_catch=True)
    assert coverage.applicable, f"{name}: no known mistake applies to its scenes"
    assert not coverage.holes, (f"{name} ({coverage.model}): no scene makes {coverage.holes} lose "
                                f">= {CATCH_LOSS:g} points\n{_table(coverage)}")


def test_a_hole_is_reported():
    """The check can fail: diffuse-spheres alone (one light, no ambient, fine mesh) does not show an unclamped
    N.L, although the mistake applies under Gouraud shading (diffuse-coarse in `diffuse` is what catches it)."""
    full = resolve_assignment("diffuse")
    only = Assignment.model_validate({**full.model_dump(), "scenes": [{"scene": "diffuse-spheres"}],
                                      "base_dir": full.base_dir})
    coverage = assignment_coverage(only)
    assert coverage.holes == ["no-clamp-diffuse"]
    assert coverage.best_loss("no-clamp-diffuse") < CATCH_LOSS
    assert set(coverage.applicable) == {"flat-instead-of-gouraud", "no-clamp-diffuse", "light-direction-reversed",
                                        "directional-as-point"}


def test_the_matrix_follows_the_registry():
    """Every registry mistake applies to some built-in assignment (none is dead weight), and an assignment's
    applicable set is exactly what Mistake.applies says of its scenes."""
    seen = set()
    for name in builtin_assignments():
        a = resolve_assignment(name)
        for _, scene in a.loaded_scenes:
            seen |= {m.id for m in MISTAKES if m.applies(scene, a.lighting_model)}
    assert seen == {m.id for m in MISTAKES}
