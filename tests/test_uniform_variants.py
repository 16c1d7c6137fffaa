"""Variants drawn with the reference's own program and other uniforms (grader.grading.uniform_variants) are the
hook's images bit for bit, on every built-in scene and assignment model they apply to."""

from __future__ import annotations

import numpy as np
import pytest

from grader.grading.mistakes import MISTAKES_BY_ID, render_mistake
from grader.grading.uniform_variants import TRANSFORMS, render_uniform_variant, uniform_variant_scene
from grader.spec.assignments import builtin_assignments, resolve_assignment
from grader.spec.scene import builtin_scene_paths, resolve_scene

QUICK = "multiple-lights"
TEXTURED = [name for name in builtin_scene_paths() if resolve_scene(name).textured]


def _cases(quick: bool) -> list[tuple[str, str, str]]:
    """(scene, model, mistake id) for every pairing where the mistake applies and shares the program."""
    pairs: dict[tuple[str, str], None] = {}
    for name in builtin_assignments():
        if quick != (name == QUICK):
            continue
        a = resolve_assignment(name)
        for entry, _ in a.loaded_scenes:
            pairs[(entry.scene, str(a.lighting_model))] = None
    if not quick:
        for name in builtin_scene_paths():
            pairs[(name, str(resolve_scene(name).default_model))] = None
    out = []
    for scene_name, model_text in pairs:
        scene = resolve_scene(scene_name)
        model = type(scene.default_model).parse(model_text)
        for mistake_id in TRANSFORMS:
            mistake = MISTAKES_BY_ID[mistake_id]
            if mistake.applies(scene, model) and uniform_variant_scene(scene, model, mistake) is not None:
                out.append((scene_name, model_text, mistake_id))
    return sorted(out)


def _same(renderer, scene_name: str, model_text: str, mistake_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Asserts the two renders are equal; returns (the variant's colour, the reference's)."""
    scene = resolve_scene(scene_name)
    model = type(scene.default_model).parse(model_text)
    mistake = MISTAKES_BY_ID[mistake_id]
    size = (scene.image.width // 2, scene.image.height // 2)  # the size does not matter to the program
    if scene.textured:  # another scene's lighting maps left bound: the variant must bind its own
        renderer.render_reference(resolve_scene(next(n for n in TEXTURED if n != scene_name)), size=(8, 8))
    shared = render_uniform_variant(renderer, scene, model, mistake, size)
    hooked = render_mistake(renderer, scene, model, mistake, size=size)
    assert shared is not None
    assert np.array_equal(shared.coverage, hooked.coverage)
    assert np.array_equal(shared.colour, hooked.colour, equal_nan=True), \
        f"{mistake_id} on {scene_name} ({model_text}): largest difference " \
        f"{np.nanmax(np.abs(shared.colour - hooked.colour))}"
    return shared.colour, renderer.render_reference(scene, model, size=size).colour


def test_every_transform_applies_somewhere_in_the_quick_set():
    assert {m for _, _, m in _cases(quick=True)} == set(TRANSFORMS)


@pytest.mark.parametrize("case", _cases(quick=True), ids="/".join)
def test_shared_program_variant_is_the_hooks_image(renderer, case):
    variant, reference = _same(renderer, *case)
    assert not np.array_equal(variant, reference), "on these scenes every variant changes the image"


@pytest.mark.slow
@pytest.mark.parametrize("case", _cases(quick=False), ids="/".join)
def test_shared_program_variant_is_the_hooks_image_everywhere(renderer, case):
    _same(renderer, *case)


def test_variants_that_need_their_own_program_are_not_shared():
    scene = resolve_scene("diffuse-spheres")  # directional lights only: no positional code to reuse
    model = scene.default_model
    assert uniform_variant_scene(scene, model, MISTAKES_BY_ID["directional-as-point"]) is None
    assert uniform_variant_scene(scene, model, MISTAKES_BY_ID["light-direction-reversed"]) is None  # a hook only
    textured = resolve_scene("textured-checker")  # the hook colours the highlight by the diffuse map
    assert uniform_variant_scene(textured, textured.default_model, MISTAKES_BY_ID["specular-diffuse-colour"]) is None
