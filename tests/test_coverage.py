"""Mistake coverage (issue 10): every known mistake that applies to an assignment is caught by one of its scenes.

The matrix is built from the mistake registry (grader.grading.mistakes.MISTAKES) and the assignment files, not from a
list kept here: a mistake *applies* to an assignment when `Mistake.applies` holds for one of its scenes under
its lighting model, and a scene *catches* it when the mistake's reference variant, graded as a student's image
on that scene, loses at least grader.grading.coverage.CATCH_LOSS (10) points. Hidden scenes count. The reading is per
scene ("at least one of its scenes makes that mistake lose >= 10 points"), stricter than the weighted total.

Student-written versions of the mistakes are graded in tests/test_grading.py (MISTAKE_CASES, HOLE_CASES).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from grader.grading.coverage import CATCH_LOSS, assignment_coverage
from grader.grading.mistakes import MISTAKES
from grader.spec.assignments import Assignment, builtin_assignments, load_assignment, resolve_assignment

#: Test-only assignments, one per lighting convention (grader/spec/conventions.py): the matrix holds under each.
CONVENTION_ASSIGNMENTS = Path(__file__).resolve().parent / "assignments"


def _table(coverage) -> str:
    return "\n".join(f"  {s.name}: " + ", ".join(f"{m} -{loss:.0f}" for m, loss in s.losses.items())
                     for s in coverage.scenes)


@pytest.mark.parametrize("name", sorted(builtin_assignments()))
def test_every_applicable_mistake_is_caught_by_a_scene(name: str):
    coverage = assignment_coverage(resolve_assignment(name), first_catch=True)
    assert coverage.applicable, f"{name}: no known mistake applies to its scenes"
    assert not coverage.holes, (f"{name} ({coverage.model}): no scene makes {coverage.holes} lose "
                                f">= {CATCH_LOSS:g} points\n{_table(coverage)}")


@pytest.mark.parametrize("path", sorted(CONVENTION_ASSIGNMENTS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_applicable_mistake_is_caught_under_each_convention(path: Path):
    assignment = load_assignment(path)
    assert not assignment.conventions.is_lecture, path.name
    coverage = assignment_coverage(assignment, first_catch=True)
    assert coverage.applicable and not coverage.holes, (
        f"{path.stem} ({coverage.model}): no scene makes {coverage.holes} lose >= {CATCH_LOSS:g} points\n"
        f"{_table(coverage)}")


def test_each_convention_has_its_assignment_and_its_mistakes_apply_there():
    """Every convention is used by one of the test assignments, the mistakes that are a convention do not apply
    under it, and the mistakes that exist only under one apply to its assignment."""
    assignments = [load_assignment(p) for p in sorted(CONVENTION_ASSIGNMENTS.glob("*.toml"))]
    changed = {k for a in assignments for k in a.conventions.changes()}
    assert changed == {"specular_gating", "spot_edge", "renormalize", "two_sided"}
    applicable = {}
    for a in assignments:
        ids = {m.id for _, scene in a.loaded_scenes for m in MISTAKES if m.applies(scene, a.lighting_model)}
        applicable[next(iter(a.conventions.changes()))] = ids
    assert "specular-not-gated" not in applicable["specular_gating"] and "specular-gated" in applicable[
        "specular_gating"]
    assert "no-vertex-renormalize" not in applicable["renormalize"]
    assert "no-fragment-renormalize" in applicable["renormalize"] and "vertex-renormalized" in applicable[
        "renormalize"]
    assert {"spot-angle-vs-cosine", "spot-inverted"}.isdisjoint(applicable["spot_edge"])
    assert "spot-hard-edge" in applicable["spot_edge"]
    assert "one-sided-lighting" in applicable["two_sided"]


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
    for path in CONVENTION_ASSIGNMENTS.glob("*.toml"):  # the convention-only mistakes live there
        a = load_assignment(path)
        for _, scene in a.loaded_scenes:
            seen |= {m.id for m in MISTAKES if m.applies(scene, a.lighting_model)}
    assert seen == {m.id for m in MISTAKES}
