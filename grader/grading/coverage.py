"""Mistake coverage of an assignment: which known mistakes (grader/mistakes.py) each of its scenes catches.

A scene *catches* a mistake when the mistake's variant render (the reference with exactly that mistake),
graded as a student's image on that scene with the assignment's model and tolerances, loses at least
`CATCH_LOSS` points. A mistake *applies* to an assignment when it applies (`Mistake.applies`) to at least one
of its scenes under the assignment's lighting model; an applicable mistake that no scene catches is a *hole*.
Hidden scenes count. `grader assignments` prints this; tests/test_coverage.py requires no holes.

Renders go through the per-process reference cache (grader.grading.references), so grading afterwards reuses them.
"""

from __future__ import annotations

from dataclasses import dataclass

from grader.grading.diagnosis import variant_frame
from grader.grading.mistakes import MISTAKES, Mistake
from grader.grading.references import closest_reference, worker_cache
from grader.imaging.compare import score_scene
from grader.spec.assignments import Assignment

CATCH_LOSS = 10.0
"""Points a mistake's variant must lose on a scene for the scene to catch it."""


@dataclass(frozen=True)
class SceneCoverage:
    name: str
    visibility: str
    weight: float
    losses: dict[str, float]  # applicable mistake id -> points its variant loses on this scene (registry order)
    applicable: tuple[str, ...] = ()  # every mistake that applies here (losses may skip some: first_catch)

    @property
    def catches(self) -> list[str]:
        return [m for m, loss in self.losses.items() if loss >= CATCH_LOSS]


@dataclass(frozen=True)
class AssignmentCoverage:
    assignment: str
    model: str
    scenes: list[SceneCoverage]

    @property
    def applicable(self) -> list[str]:
        """Mistakes that apply to at least one scene, in registry order."""
        ids = {m for s in self.scenes for m in s.applicable}
        return [m.id for m in MISTAKES if m.id in ids]

    @property
    def holes(self) -> list[str]:
        caught = {m for s in self.scenes for m in s.catches}
        return [m for m in self.applicable if m not in caught]

    def best_loss(self, mistake_id: str) -> float:
        return max((s.losses[mistake_id] for s in self.scenes if mistake_id in s.losses), default=0.0)


def variant_loss(assignment: Assignment, scene, mistake: Mistake) -> float:
    """Points `mistake`'s variant loses when graded on `scene` as `assignment` grades (0..100)."""
    cache = worker_cache()
    model, tol = assignment.lighting_model, assignment.tolerances
    size = (scene.image.width, scene.image.height)
    if len(cache.variants) > 256:
        cache.variants.clear()
    student = variant_frame(cache.renderer, scene, model, mistake, size, cache.variants)
    _, cmp = closest_reference(cache, scene, model, student, tol, with_flip=False)
    return 100.0 - score_scene(cmp.metrics, pass_fraction=tol.pass_fraction, fail_fraction=tol.fail_fraction)


def assignment_coverage(assignment: Assignment, *, first_catch: bool = False) -> AssignmentCoverage:
    """Every applicable mistake's loss on every scene of `assignment`. With `first_catch`, a mistake caught by
    a scene is not rendered on the later ones (enough to find holes, in about half the renders)."""
    model = assignment.lighting_model
    scenes, caught = [], set()
    for entry, scene in assignment.loaded_scenes:
        applicable = tuple(m.id for m in MISTAKES if m.applies(scene, model))
        losses = {}
        for m in MISTAKES:
            if m.id in applicable and not (first_catch and m.id in caught):
                losses[m.id] = variant_loss(assignment, scene, m)
                if losses[m.id] >= CATCH_LOSS:
                    caught.add(m.id)
        scenes.append(SceneCoverage(scene.name, entry.visibility, entry.weight, losses, applicable))
    return AssignmentCoverage(assignment.name, str(model), scenes)


__all__ = ["CATCH_LOSS", "SceneCoverage", "AssignmentCoverage", "variant_loss", "assignment_coverage"]
