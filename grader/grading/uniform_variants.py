"""Mistake variants that differ from the reference only in uniforms: drawn with the reference program itself.

Most mistakes are a ``MISTAKE_<ID>`` hook (grader.grading.mistakes), so each variant is a program of its own, and
on llvmpipe every new program costs a compile, a link and a JIT at its first draw (~0.1-0.3 s for the lighting
programs) -- most of what a worker's first wrong submission costs. Some hooks, though, compute exactly what the
reference computes with other scene data:

- ``global-ambient-missing``: the global ambient is (0, 0, 0) (0 + x = x);
- ``specular-diffuse-colour``: each material's specular colour is its diffuse colour (the hook's one line;
  not where a material has a diffuse or specular map: the hook then uses the diffuse map);
- ``no-attenuation``: every light's attenuation is (1, 0, 0) (1 + 0 d + 0 d d = 1, 1 / 1 = 1);
- ``first-light-only``: every light after the first has black ambient, diffuse and specular (each adds 0);
- ``directional-as-point``: each directional light is a point at its ``to_light`` with attenuation (1, 0, 0)
  (``xyz - P * 1`` is ``xyz - P``, the attenuation factor is exactly 1), where the program has positional lights.

For those, `render_uniform_variant` draws the scene so changed with the *reference's* program (same defines as
the reference of the original scene), which the worker has compiled and JIT-compiled already. Every product and
sum the hook leaves out is one by 1 or one of 0 here, exact in floating point, so the image is the hook's bit
for bit: tests/test_uniform_variants.py compares both renders on every built-in scene the mistakes apply to. A
variant that needs more (a model swap, Gouraud-only extra defines, a define the program lacks) is None here and
rendered by its hook.
"""

from __future__ import annotations

from collections.abc import Callable

from grader.engine.render import Frame, Renderer, bind_scene_uniforms
from grader.engine.shaders import reference_defines
from grader.grading.mistakes import Mistake
from grader.spec.scene import LightingModel, Scene, active_light_count

Transform = Callable[[Scene, frozenset[str]], Scene | None]
"""(scene, the reference program's define names) -> the scene whose data gives the variant, or None."""


def _no_global_ambient(scene: Scene, defines: frozenset[str]) -> Scene | None:
    return scene.model_copy(update={"global_ambient": (0.0, 0.0, 0.0)})


def _specular_is_diffuse(scene: Scene, defines: frozenset[str]) -> Scene | None:
    if not {"HAS_SPECULAR", "HAS_DIFFUSE"} <= defines:
        return None  # the hook changes nothing then; nor must the data
    if any(o.material.diffuse_map or o.material.specular_map for o in scene.objects):
        return None  # lighting maps: the hook multiplies by the diffuse map, the data would sample the specular one
    objects = [o.model_copy(update={"material": o.material.model_copy(update={"specular": o.material.diffuse})})
               for o in scene.objects]
    return scene.model_copy(update={"objects": objects})


def _no_attenuation(scene: Scene, defines: frozenset[str]) -> Scene | None:
    lights = [light.model_copy(update={"attenuation": (1.0, 0.0, 0.0)}) for light in scene.lights]
    return scene.model_copy(update={"lights": lights})


def _first_light_only(scene: Scene, defines: frozenset[str]) -> Scene | None:
    black = (0.0, 0.0, 0.0)
    lights = [scene.lights[0], *(light.model_copy(update={"ambient": black, "diffuse": black, "specular": black})
                                 for light in scene.lights[1:])] if scene.lights else []
    return scene.model_copy(update={"lights": lights})


def _directional_as_point(scene: Scene, defines: frozenset[str]) -> Scene | None:
    if "HAS_POSITIONAL" not in defines:
        return None  # the reference then reads no w: the hook's program differs in more than data
    lights = [light.model_copy(update={"type": "point", "position": light.to_light, "to_light": None,
                                       "attenuation": (1.0, 0.0, 0.0)}) if light.type == "directional" else light
              for light in scene.lights]
    return scene.model_copy(update={"lights": lights})


TRANSFORMS: dict[str, Transform] = {
    "global-ambient-missing": _no_global_ambient,
    "specular-diffuse-colour": _specular_is_diffuse,
    "no-attenuation": _no_attenuation,
    "first-light-only": _first_light_only,
    "directional-as-point": _directional_as_point,
}


def uniform_variant_scene(scene: Scene, model: LightingModel, mistake: Mistake) -> Scene | None:
    """The scene data that turns the reference program of (scene, model) into `mistake`'s variant, or None when
    the variant needs its own program."""
    transform = TRANSFORMS.get(mistake.id)
    if transform is None or mistake.variant_model(model) != model or \
            mistake.variant_define_pairs(model) != mistake.define_pairs:
        return None
    changed = transform(scene, frozenset(name for name, _ in reference_defines(scene, model)))
    if changed is None or active_light_count(changed) != active_light_count(scene):
        return None
    return changed


def render_uniform_variant(renderer: Renderer, scene: Scene, model: LightingModel, mistake: Mistake,
                           size: tuple[int, int]) -> Frame | None:
    """`mistake`'s variant of `scene` drawn with the reference's own program (exactly as
    Renderer.render_reference draws, the changed scene's data bound), or None (see `uniform_variant_scene`)."""
    changed = uniform_variant_scene(scene, model, mistake)
    if changed is None:
        return None
    program = renderer.programs.reference(scene, model)
    bind_scene_uniforms(program, changed, size)
    with renderer.target(size, samples=renderer.samples, dtype=renderer.colour_dtype) as read:
        renderer.draw_objects(changed, program, renderer.reference_binder(changed))  # its lighting maps too
        (colour,), coverage = read()
    return Frame(colour, coverage)


__all__ = ["TRANSFORMS", "render_uniform_variant", "uniform_variant_scene"]
