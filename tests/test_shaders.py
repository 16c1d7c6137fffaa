"""The shader loader: includes, defines, line numbers, and programs specialised to a scene's effects."""

from __future__ import annotations

import moderngl
import pytest

from grader.engine.shaders import REFERENCE_DIR, ProgramCache, all_effects_defines, preprocess, reference_defines
from grader.spec.scene import LightingModel, builtin_scene_paths, load_scene, parse_scene

PHONG = LightingModel.parse("phong/blinn-phong")


def _uniforms(program: moderngl.Program) -> set[str]:
    return {name for name in program if isinstance(program[name], moderngl.Uniform)}


def test_defines_follow_version_and_line_numbers_are_kept(tmp_path):
    (tmp_path / "inc.glsl").write_text("float f() { return 1.0; }\n")
    (tmp_path / "main.vert").write_text("// comment\n#version 430 core\n#include \"inc.glsl\"\nvoid main() {}\n")
    src = preprocess(tmp_path / "main.vert", {"B": 2, "A": ""}).splitlines()
    assert src[:5] == ["// comment", "#version 430 core", "#define A", "#define B 2", "#line 3 0"]
    assert src[5:8] == ["#line 1 1", "float f() { return 1.0; }", "#line 4 0"]


def test_recursive_include_is_an_error(tmp_path):
    (tmp_path / "a.glsl").write_text('#version 430 core\n#include "a.glsl"\n')
    with pytest.raises(Exception, match="recursive #include"):
        preprocess(tmp_path / "a.glsl")


def test_programs_are_cached_by_files_and_defines(gl):
    cache = ProgramCache(gl)
    scene = load_scene(builtin_scene_paths()["diffuse-spheres"])
    a = cache.reference(scene, PHONG)
    assert cache.reference(scene, PHONG) is a and cache.compiles == 1
    assert cache.reference(scene, LightingModel.parse("gouraud")) is not a and cache.compiles == 2
    cache.release()


def test_scene_without_specular_compiles_no_specular_code(gl):
    cache = ProgramCache(gl)
    diffuse = load_scene(builtin_scene_paths()["diffuse-spheres"])
    ads = load_scene(builtin_scene_paths()["per-pixel-pawns"])
    assert "HAS_SPECULAR" not in dict(reference_defines(diffuse, PHONG))
    no_spec = _uniforms(cache.reference(diffuse, PHONG))
    with_spec = _uniforms(cache.reference(ads, PHONG))
    assert "u_material.shininess" not in no_spec and "u_material.specular" not in no_spec
    assert {"u_material.shininess", "u_material.specular", "u_lights[0].specular"} <= with_spec
    cache.release()


def test_one_directional_light_compiles_no_spot_or_attenuation_code(gl):
    cache = ProgramCache(gl)
    sun = load_scene(builtin_scene_paths()["per-pixel-pawns"])
    spot = load_scene(builtin_scene_paths()["spot-light-pawns"])
    sun_uniforms = _uniforms(cache.reference(sun, PHONG))
    assert not {u for u in sun_uniforms if "spot" in u or "attenuation" in u}
    assert {"u_lights[0].spot_cos_cutoff", "u_lights[0].spot_direction", "u_lights[0].attenuation"} <= _uniforms(
        cache.reference(spot, PHONG))
    everything = _uniforms(cache.get(REFERENCE_DIR / "reference.vert", REFERENCE_DIR / "reference.frag",
                                     all_effects_defines(PHONG)))
    assert len(everything) > len(sun_uniforms)
    cache.release()


def test_light_count_is_compiled_in():
    sun = {"type": "directional", "to_light": [0, 0, 1]}
    one = parse_scene({"name": "a", "objects": [{"mesh": {"kind": "sphere"}}], "lights": [sun]})
    three = parse_scene({"name": "a", "objects": [{"mesh": {"kind": "sphere"}}], "lights": [sun] * 3})
    assert dict(reference_defines(one, PHONG))["LIGHT_COUNT"] == "1"
    assert dict(reference_defines(three, PHONG))["LIGHT_COUNT"] == "3"
