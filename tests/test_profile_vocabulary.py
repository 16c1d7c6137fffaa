"""Profile vocabulary beyond names -> quantities (issue 13): vec4 colours, negated and scaled quantities, light
index offsets, constants of any type, one uniform receiving several quantities (checked equal per scene), names
declared unused, and samplers the profile cannot bind. Every value is read back through real GL."""

from __future__ import annotations

import numpy as np
import pytest

from grader.engine.compiler import compile_program
from grader.engine.geometry import object_geometry
from grader.interface.binder import SharedValueError
from grader.interface.profiles import ProfileError, load_profile
from grader.spec.scene import parse_scene

BASE = """
name = "t"
attributes = { position = { name = "p" }, normal = { name = "n" } }
output = { name = "c" }
"""

VS = "#version 330 core\nin vec3 p;\nin vec3 n;\nuniform mat4 mvp;\nout vec3 nn;\n" \
     "void main() { nn = n; gl_Position = mvp * vec4(p, 1.0); }\n"

SCENE = parse_scene({
    "name": "vocab", "image": {"width": 16, "height": 16}, "global_ambient": [0.05, 0.06, 0.07],
    "lights": [{"type": "directional", "to_light": [1.0, 2.0, 2.0], "diffuse": [0.9, 0.8, 0.7],
                "specular": [0.9, 0.8, 0.7], "ambient": [0.09, 0.08, 0.07]},
               {"type": "point", "position": [1.0, 2.0, 3.0], "diffuse": [0.1, 0.2, 0.3]},
               {"type": "point", "position": [-1.0, -2.0, 4.0], "diffuse": [0.4, 0.5, 0.6]}],
    "objects": [{"name": "ball", "mesh": {"kind": "sphere", "stacks": 4, "slices": 6},
                 "material": {"ambient": [0.3, 0.2, 0.1], "diffuse": [0.3, 0.2, 0.1], "specular": [0.5, 0.5, 0.5]}}],
}, source="vocab")


def _profile(tmp_path, text):
    path = tmp_path / "course.toml"
    path.write_text(BASE + '[uniforms]\nmvp = "model_view_projection"\n' + text)
    return load_profile(path)


def _bound(gl, profile, fs, scene=SCENE):
    """Bind `scene` (frame and its first object) into a program of VS and `fs`; yields the program."""
    program, _ = compile_program(gl, VS, fs)
    binder = profile.binder(gl, program, vertex_source=VS, fragment_source=fs)
    binder.bind_scene(scene, (16, 16))
    obj = scene.objects[0]
    binder.bind_object(obj, object_geometry(obj))
    return program, binder


def _value(program, name):
    return np.asarray(program[name].value, np.float64)


def test_vec4_colours_negated_directions_and_index_offsets_read_back(gl, tmp_path):
    profile = _profile(tmp_path, """
"light.color" = "light[0].diffuse"
"light.direction" = "-light[0].direction_world"
"pointLights[{i}].position" = "light[{i}+1].position_world"
"pointLights[{i}].color" = "light[{i}+1].diffuse"
"material.diffuse" = "material.diffuse"
halfSpec = "0.5 * material.specular"
ambient = "global_ambient"
""")
    fs = """#version 330 core
struct Light { vec4 color; vec3 direction; };
struct PointLight { vec3 position; vec4 color; };
struct Material { vec4 diffuse; };
uniform Light light; uniform PointLight pointLights[3]; uniform Material material; uniform vec3 halfSpec;
uniform vec4 ambient;
in vec3 nn; out vec4 c;
void main() {
    vec4 s = light.color * material.diffuse + vec4(light.direction + halfSpec, 0.0) + ambient;
    for (int i = 0; i < 3; ++i) s += vec4(pointLights[i].position, 0.0) + pointLights[i].color;
    c = s + vec4(nn, 0.0);
}
"""
    program, binder = _bound(gl, profile, fs)
    try:
        np.testing.assert_allclose(_value(program, "light.color"), (0.9, 0.8, 0.7, 1.0), rtol=1e-6)  # alpha 1
        np.testing.assert_allclose(_value(program, "material.diffuse"), (0.3, 0.2, 0.1, 1.0), rtol=1e-6)
        np.testing.assert_allclose(_value(program, "ambient"), (0.05, 0.06, 0.07, 1.0), rtol=1e-6)
        np.testing.assert_allclose(_value(program, "light.direction"), -np.array([1, 2, 2]) / 3, rtol=1e-6)
        np.testing.assert_allclose(_value(program, "halfSpec"), (0.25, 0.25, 0.25), rtol=1e-6)
        # pointLights[i] is scene light i + 1; past the scene's lights: dark
        np.testing.assert_allclose(_value(program, "pointLights[0].position"), (1, 2, 3), rtol=1e-6)
        np.testing.assert_allclose(_value(program, "pointLights[1].position"), (-1, -2, 4), rtol=1e-6)
        np.testing.assert_allclose(_value(program, "pointLights[1].color"), (0.4, 0.5, 0.6, 1.0), rtol=1e-6)
        np.testing.assert_allclose(_value(program, "pointLights[2].color"), (0, 0, 0, 1.0))
    finally:
        binder.release()
        program.release()


def test_vec4_colours_in_a_std140_block(gl, tmp_path):
    path = tmp_path / "course.toml"
    path.write_text(BASE + """
[uniforms]
mvp = "model_view_projection"
[[blocks]]
name = "Mat"
binding = 2
members = [
    { type = "vec4", name = "ambient", quantity = "material.ambient" },
    { type = "vec4", name = "diffuse", quantity = ["material.diffuse", "material.ambient"] },
    { type = "float", name = "strength", value = 0.25 },
    { type = "vec3", name = "toSun", quantity = "-light[0].direction_eye" },
]
""")
    profile = load_profile(path)
    (block,) = profile.blocks
    assert [bl.leaf.offset for bl in block.leaves] == [0, 16, 32, 48]
    fs = """#version 330 core
layout(std140) uniform Mat { vec4 ambient; vec4 diffuse; float strength; vec3 toSun; };
in vec3 nn; out vec4 c;
void main() { c = ambient + diffuse * strength + vec4(toSun + nn, 0.0); }
"""
    program, binder = _bound(gl, profile, fs)
    try:
        data = np.frombuffer(binder.block_data["Mat"], np.float32)
        np.testing.assert_allclose(data[0:4], (0.3, 0.2, 0.1, 1.0), rtol=1e-6)
        np.testing.assert_allclose(data[4:8], (0.3, 0.2, 0.1, 1.0), rtol=1e-6)
        assert data[8] == 0.25
        view = SCENE.camera.view_matrix()
        np.testing.assert_allclose(data[12:15], -(view[:3, :3] @ (np.array([1, 2, 2]) / 3)), rtol=1e-5, atol=1e-6)
    finally:
        binder.release()
        program.release()


def test_constants_of_any_type(gl, tmp_path):
    profile = _profile(tmp_path, """
[constants]
blinn = true
ambientStrength = 0.1
shades = 4
tint = [0.5, 0.25, 1.0]
"lights[{i}].enabled" = true
""")
    fs = """#version 330 core
uniform bool blinn; uniform float ambientStrength; uniform int shades; uniform vec3 tint;
struct L { bool enabled; }; uniform L lights[2];
in vec3 nn; out vec4 c;
void main() {
    float k = (blinn ? 1.0 : 0.0) + ambientStrength + float(shades) + (lights[1].enabled ? 1.0 : 0.0);
    c = vec4(tint * k + nn, 1.0);
}
"""
    program, binder = _bound(gl, profile, fs)
    try:
        assert program["blinn"].value is True or program["blinn"].value == 1
        assert program["ambientStrength"].value == pytest.approx(0.1)
        assert program["shades"].value == 4
        np.testing.assert_allclose(_value(program, "tint"), (0.5, 0.25, 1.0))
        assert program["lights[1].enabled"].value in (True, 1)
    finally:
        binder.release()
        program.release()
    # a constant whose type does not fit the program's uniform is named
    program, _ = compile_program(gl, VS, fs.replace("uniform int shades", "uniform vec2 shades")
                                 .replace("float(shades)", "shades.x"))
    try:
        problems = profile.check(gl, program, vertex_source=VS, fragment_source=fs)
        assert any("uniform 'shades' is vec2" in p and "constant 4" in p for p in problems), problems
    finally:
        program.release()


def test_one_uniform_for_several_quantities_is_checked_against_every_scene(gl, tmp_path):
    profile = _profile(tmp_path, """
lightColor = ["light[0].diffuse", "light[0].specular"]
objectColor = ["material.diffuse", "material.ambient"]
"light.direction" = "light[0].direction_world"
""")
    fs = """#version 330 core
uniform vec3 lightColor; uniform vec3 objectColor; struct Light { vec3 direction; }; uniform Light light;
in vec3 nn; out vec4 c;
void main() { c = vec4(lightColor * objectColor * max(dot(nn, light.direction), 0.0), 1.0); }
"""
    assert profile.scene_problems(SCENE) == []
    program, binder = _bound(gl, profile, fs)
    try:
        np.testing.assert_allclose(_value(program, "lightColor"), (0.9, 0.8, 0.7), rtol=1e-6)
    finally:
        binder.release()
        program.release()
    data = SCENE.model_dump(by_alias=True, exclude_none=True)
    data["lights"][0]["specular"] = [1.0, 1.0, 1.0]
    data["objects"][0]["material"]["ambient"] = [0.1, 0.1, 0.1]
    bad = parse_scene(data, source="bad")
    problems = profile.scene_problems(bad)
    assert len(problems) == 2
    assert "scene 'vocab'" in problems[0] and "'lightColor'" in problems[0]
    assert "scene field lights[0].diffuse" in problems[0] and "scene field lights[0].specular" in problems[0]
    assert "objects[0] (ball).material.ambient" in problems[1]
    with pytest.raises(ProfileError, match="do not fit profile 't'") as info:
        profile.check_scenes([SCENE, bad])
    assert info.value.problems == problems
    # the binder refuses too, should a scene reach it unchecked
    program, _ = compile_program(gl, VS, fs)
    try:
        with profile.binder(gl, program, vertex_source=VS, fragment_source=fs) as binder, \
                pytest.raises(SharedValueError, match="lightColor"):
            binder.bind_scene(bad, (16, 16))
    finally:
        program.release()


def test_names_declared_unused_are_accepted_and_samplers_say_they_cannot_be_bound(gl, tmp_path):
    profile = _profile(tmp_path, """
"light.direction" = "light[0].direction_world"
"light.cutOff" = "unused"
""")
    # Mesa keeps every member of a struct uniform active once one is read
    fs = """#version 330 core
struct Light { vec3 direction; float cutOff; }; uniform Light light;
in vec3 nn; out vec4 c;
void main() { c = vec4(max(dot(nn, light.direction), 0.0)); }
"""
    program, binder = _bound(gl, profile, fs)
    try:
        assert "light.cutOff" in program and "light.cutOff" not in binder.uniform_values
    finally:
        binder.release()
        program.release()
    fs2 = fs.replace("uniform Light light;", "uniform Light light; uniform sampler2D tex;") \
        .replace("vec4(max(", "texture(tex, nn.xy) * vec4(max(")
    program, _ = compile_program(gl, VS, fs2)
    try:
        problems = profile.check(gl, program, vertex_source=VS, fragment_source=fs2)
        assert any(p.startswith("sampler 'tex' (sampler2D) cannot be bound") for p in problems), problems
        assert not any("did you mean" in p for p in problems)
    finally:
        program.release()


@pytest.mark.parametrize("text, field, words", [
    ('[uniforms]\nn = "-light_count"', "uniforms.n", "only float and vector quantities can be negated"),
    ('[uniforms]\nc = ["light[0].diffuse", "light[0].spot_exponent"]', "uniforms.c",
     "have no GLSL type in common"),
    ('[uniforms]\nc = []', "uniforms.c", "at least one quantity"),
    ('[uniforms]\nc = ["unused", "model"]', "uniforms.c", "'unused' stands alone"),
    ('[uniforms]\n"L[{i}].p" = "light[{i}-].position_eye"', "uniforms.L[{i}].p", "unknown quantity"),
    ('[constants]\nk = "0.1"', "constants.k", "must be a boolean or an integer or a number or an array"),
    ('[constants]\nk = [1, 2, 3, 4, 5]', "constants.k", "a constant is a bool, an int, a float, a vector"),
    ('[uniforms]\nk = "model"\n[constants]\nk = 1', "uniforms.k", "both in [uniforms] and in [constants]"),
    ('[[blocks]]\nname = "B"\nbinding = 0\nmembers = [{ type = "vec3", name = "m", value = true }]',
     "blocks[0] (B).members[0] (m).value", "type vec3 does not fit the constant True"),
])
def test_errors_name_the_field(tmp_path, text, field, words):
    path = tmp_path / "course.toml"
    path.write_text(BASE + text)
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert info.value.field == field, (info.value.field, str(info.value))
    assert words in str(info.value), str(info.value)


def test_a_name_mapped_per_glsl_type_binds_a_colour_or_a_lighting_map(gl, tmp_path):
    """LearnOpenGL's `material.diffuse` is a vec3 in "Materials" and a sampler2D in "Lighting maps"."""
    profile = _profile(tmp_path, """
"material.diffuse" = { vec3 = "material.diffuse", sampler2D = "material.diffuse_colour_map" }
""")
    colour = """#version 330 core
struct Material { vec3 diffuse; }; uniform Material material;
in vec3 nn; out vec4 c;
void main() { c = vec4(material.diffuse + nn, 1.0); }
"""
    program, binder = _bound(gl, profile, colour)
    try:
        np.testing.assert_allclose(_value(program, "material.diffuse"), (0.3, 0.2, 0.1), rtol=1e-6)
    finally:
        binder.release()
        program.release()
    mapped = colour.replace("vec3 diffuse;", "sampler2D diffuse;").replace(
        "material.diffuse + nn", "texture(material.diffuse, nn.xy).rgb")
    program, binder = _bound(gl, profile, mapped)
    try:
        (texture,) = binder.uniform_values["material.diffuse"]
        assert texture.colour == (0.3, 0.2, 0.1) and texture.spec is None  # the colour, no map: a 1x1 texture
    finally:
        binder.release()
        program.release()
    path = tmp_path / "bad.toml"
    path.write_text(BASE + '[uniforms]\n"m.d" = { vec5 = "material.diffuse" }\n')
    with pytest.raises(ProfileError, match="'vec5' is not a GLSL type") as info:
        load_profile(path)
    assert info.value.field == "uniforms.m.d.vec5"
    path.write_text(BASE + '[uniforms]\n"m.d" = { sampler2D = "material.diffuse" }\n')
    with pytest.raises(ProfileError, match="type sampler2D does not fit quantity 'material.diffuse'"):
        load_profile(path)
