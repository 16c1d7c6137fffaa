"""Scene textures (lighting maps): their texels and the filtering rule, scene-file errors, and sampler quantities
bound through a profile into a LearnOpenGL-style lighting-maps program graded against the reference (real GL).
The reference-vs-oracle agreement on textured scenes is tests/test_reference.py's (built-in textured scenes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from grader.core.errors import SceneError
from grader.engine.textures import sample, texels
from grader.grading.pipeline import GradeOptions, grade
from grader.grading.submissions import load_submission
from grader.imaging.images import save_png
from grader.interface.profiles import ProfileError, load_profile
from grader.spec.assignments import load_assignment
from grader.spec.scene import SCENES_DIR, CheckerTexture, load_scene, parse_scene

LIGHTING_MAPS_VS = """#version 330 core
layout (location = 0) in vec3 aPos;
layout (location = 1) in vec3 aNormal;
layout (location = 2) in vec2 aTexCoords;
out vec3 FragPos;
out vec3 Normal;
out vec2 TexCoords;
uniform mat4 model;
uniform mat4 view;
uniform mat4 projection;
void main()
{
    FragPos = vec3(model * vec4(aPos, 1.0));
    Normal = mat3(transpose(inverse(model))) * aNormal;
    TexCoords = aTexCoords;
    gl_Position = projection * view * vec4(FragPos, 1.0);
}
"""

LIGHTING_MAPS_FS = """#version 330 core
out vec4 FragColor;
struct Material { sampler2D diffuse; sampler2D specular; float shininess; };
struct Light {
    vec3 position; vec3 ambient; vec3 diffuse; vec3 specular; float constant; float linear; float quadratic;
};
in vec3 FragPos;
in vec3 Normal;
in vec2 TexCoords;
uniform vec3 viewPos;
uniform Material material;
uniform Light light;
void main()
{
    vec3 texel = texture(material.diffuse, TexCoords).rgb;
    vec3 ambient = light.ambient * texel;
    vec3 norm = normalize(Normal);
    vec3 lightDir = normalize(light.position - FragPos);
    float diff = max(dot(norm, lightDir), 0.0);
    vec3 diffuse = light.diffuse * diff * texel;
    vec3 viewDir = normalize(viewPos - FragPos);
    vec3 reflectDir = reflect(-lightDir, norm);
    float spec = diff > 0.0 ? pow(max(dot(viewDir, reflectDir), 0.0), material.shininess) : 0.0;
    vec3 specular = light.specular * spec * texture(material.specular, TexCoords).rgb;
    float distance = length(light.position - FragPos);
    float attenuation = 1.0 / (light.constant + light.linear * distance + light.quadratic * (distance * distance));
    FragColor = vec4((ambient + diffuse + specular) * attenuation, 1.0);
}
"""

PROFILE = """
name = "maps"
description = "LearnOpenGL lighting maps"
[attributes]
position = { name = "aPos", location = 0, type = "vec3" }
normal = { name = "aNormal", location = 1 }
texcoord = { name = "aTexCoords", location = 2 }
[output]
name = "FragColor"
[uniforms]
model = "model"
view = "view"
projection = "projection"
viewPos = "eye_position_world"
"light.position" = "light[0].position_world"
"light.ambient" = "light[0].ambient"
"light.diffuse" = "light[0].diffuse"
"light.specular" = "light[0].specular"
"light.constant" = "light[0].attenuation_constant"
"light.linear" = "light[0].attenuation_linear"
"light.quadratic" = "light[0].attenuation_quadratic"
"material.diffuse" = ["material.diffuse_colour_map", "material.ambient_colour_map"]
"material.specular" = "material.specular_colour_map"
"material.shininess" = "material.shininess"
"""


def test_checker_texels_and_the_bilinear_repeating_rule():
    spec = CheckerTexture(kind="checker", squares=2, texels=2, colours=((1.0, 1.0, 1.0), (0.0, 0.0, 0.0)))
    t = texels(spec)
    assert t.shape == (4, 4, 3)
    assert t[0, 0, 0] == 1.0 and t[0, 2, 0] == 0.0 and t[2, 2, 0] == 1.0  # the first colour at (0, 0)
    # at a texel centre: that texel; halfway between two: their mean; across the edge of [0, 1]: wrapped
    centres = np.array([[(i + 0.5) / 4, (j + 0.5) / 4] for j in range(4) for i in range(4)])
    np.testing.assert_array_equal(sample(t, centres), t.reshape(-1, 3))
    np.testing.assert_allclose(sample(t, [[0.5, 0.125]]), [[0.5, 0.5, 0.5]])
    np.testing.assert_allclose(sample(t, [[0.0, 0.125]]), sample(t, [[1.0, 0.125]]))
    np.testing.assert_allclose(sample(t, [[0.0, 0.125]]), [[0.5, 0.5, 0.5]])  # texel 0 (white) and 3 (black)
    np.testing.assert_allclose(texels(spec, (0.5, 1.0, 0.0))[0, 0], [0.5, 1.0, 0.0])


def _write_scene(folder: Path, body: str) -> Path:
    path = folder / "scene.toml"
    path.write_text('name = "s"\n[[lights]]\ntype = "directional"\nto_light = [0, 0, 1]\n' + body)
    return path


def test_png_textures_live_beside_the_scene_file(tmp_path):
    (tmp_path / "maps").mkdir()
    image = np.zeros((2, 3, 3), np.uint8)
    image[0] = 255  # the top row
    save_png(tmp_path / "maps" / "top.png", image)
    path = _write_scene(tmp_path, '[textures.top]\nkind = "png"\nfile = "maps/top.png"\n'
                        '[[objects]]\nmesh = { kind = "plane" }\nmaterial = { diffuse_map = "top" }\n')
    scene = load_scene(path)
    assert scene.textured and scene.textures["top"].file == str((tmp_path / "maps" / "top.png").resolve())
    t = texels(scene.textures["top"])
    assert t.shape == (2, 3, 3) and np.all(t[1] == 1.0) and np.all(t[0] == 0.0)  # row 0 of the PNG is v = 1
    assert len(scene.textures["top"].digest) == 64


@pytest.mark.parametrize("body, words", [
    ('[[objects]]\nmesh = { kind = "plane" }\nmaterial = { diffuse_map = "wood" }\n',
     "objects[0].material.diffuse_map: no texture 'wood' in [textures] (the scene's textures: none)"),
    ('[textures.wood]\nkind = "png"\nfile = "wood.png"\n[[objects]]\nmesh = { kind = "plane" }\n',
     "textures.wood: no such PNG file"),
    ('[textures.wood]\nkind = "png"\nfile = "bad.png"\n[[objects]]\nmesh = { kind = "plane" }\n',
     "not a PNG image"),
    ('[textures.c]\nkind = "checker"\nsquares = 0\n[[objects]]\nmesh = { kind = "plane" }\n',
     "textures.c.squares"),
    ('[textures.c]\nkind = "marble"\n[[objects]]\nmesh = { kind = "plane" }\n', "textures.c"),
])
def test_texture_errors_name_the_field(tmp_path, body, words):
    (tmp_path / "bad.png").write_text("not a png")
    with pytest.raises(SceneError) as info:
        load_scene(_write_scene(tmp_path, body))
    assert words in str(info.value), str(info.value)


def _grade(tmp_path, fs: str, scene: str = "lighting-maps", model: str = "phong/phong"):
    folder = tmp_path / "student"
    folder.mkdir(exist_ok=True)
    (folder / "lighting.vert").write_text(LIGHTING_MAPS_VS)
    (folder / "lighting.frag").write_text(fs)
    (tmp_path / "maps.toml").write_text(PROFILE)
    (tmp_path / "maps-assignment.toml").write_text(f'title = "maps"\nmodel = "{model}"\n[[scenes]]\n'
                                                   f'scene = "{scene}"\n')
    assignment = load_assignment(tmp_path / "maps-assignment.toml")
    return grade(load_submission(folder), assignment, load_profile(tmp_path / "maps.toml"),
                 options=GradeOptions(images=False, match_model=False))


def test_a_lighting_maps_program_binds_its_samplers_and_matches_the_reference(tmp_path):
    result = _grade(tmp_path, LIGHTING_MAPS_FS)
    assert result.status == "graded" and result.score >= 99, (result.message, result.errors)
    # the specular map ignored (the whole surface shiny): points lost
    shiny = LIGHTING_MAPS_FS.replace("spec * texture(material.specular, TexCoords).rgb", "spec * vec3(1.0)")
    assert shiny != LIGHTING_MAPS_FS
    assert _grade(tmp_path, shiny).score < 90


def test_a_scene_whose_colours_differ_where_the_profile_shares_a_sampler_is_an_instructors_error(tmp_path):
    # textured-checker's ball has ambient colour 1 and diffuse 0.9: one sampler cannot carry both
    result = _grade(tmp_path, LIGHTING_MAPS_FS, scene="textured-checker")
    assert result.status == "invalid" and "an instructor's error" in result.message
    (error,) = result.errors
    assert error["stage"] == "profile"
    assert "scene 'textured-checker'" in error["message"] and "'material.diffuse'" in error["message"]
    assert "objects[0] (ball).material.diffuse and diffuse_map" in error["message"]
    # the profile's own check over every shared name says the same
    with pytest.raises(ProfileError, match="objects\\[0\\] \\(ball\\).material.diffuse and diffuse_map"):
        load_profile(tmp_path / "maps.toml").check_scenes([load_scene(SCENES_DIR / "textured-checker.toml")])


def test_scene_files_in_a_string_resolve_pngs_from_the_working_folder(tmp_path, monkeypatch):
    save_png(tmp_path / "one.png", np.full((1, 1, 3), 128, np.uint8))
    monkeypatch.chdir(tmp_path)
    scene = parse_scene({"name": "s", "textures": {"one": {"kind": "png", "file": "one.png"}},
                         "objects": [{"mesh": {"kind": "sphere"}, "material": {"specular_map": "one"}}]}, source="s")
    np.testing.assert_allclose(texels(scene.textures["one"]), 128 / 255)
