"""`grader profile draft`: a profile drafted from a working program binds it (the course kits' own shaders are
drafted and graded in tests/test_course_kits.py)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

import tests.test_profiles as styles
from grader.cli.main import app
from grader.engine.compiler import compile_program
from grader.grading.submissions import find_shaders
from grader.interface.draft import draft_profile
from grader.interface.profiles import load_profile, parse_profile
from tests.test_textures import LIGHTING_MAPS_FS, LIGHTING_MAPS_VS

runner = CliRunner()


def _draft(gl, vs, fs):
    program, _ = compile_program(gl, vs, fs)
    try:
        draft = draft_profile(gl, program, name="drafted", source="test")
        profile = parse_profile(tomllib.loads(draft.text), source="draft")
        return draft, profile.check(gl, program, vertex_source=vs, fragment_source=fs)
    finally:
        program.release()


@pytest.mark.parametrize("vs, fs, unsure", [
    (styles.PV227_VS, styles.PV227_FS, 0),
    (styles.UNIFORMS_VS, styles.UNIFORMS_FS, 0),
    (styles.COOKBOOK_VS, styles.COOKBOOK_FS, 0),
    (styles.LEARNOPENGL_VS, styles.LEARNOPENGL_FS, 0),
    (LIGHTING_MAPS_VS, LIGHTING_MAPS_FS, 2),
], ids=["pv227-blocks", "uniforms", "cookbook", "learnopengl", "learnopengl-maps"])
def test_drafts_of_the_four_styles_bind_their_programs(gl, vs, fs, unsure):
    draft, problems = _draft(gl, vs, fs)
    assert problems == [], draft.text
    assert draft.unsure == unsure, draft.text


def test_the_pv227_draft_is_the_pv227_profile(gl):
    draft, _ = _draft(gl, styles.PV227_VS, styles.PV227_FS)
    drafted = parse_profile(tomllib.loads(draft.text), source="draft")
    pv227 = load_profile("pv227")
    assert {b.name: (b.binding, b.size) for b in drafted.blocks} == {b.name: (b.binding, b.size) for b in pv227.blocks}
    for ours, theirs in zip(sorted(drafted.blocks, key=lambda b: b.name), sorted(pv227.blocks, key=lambda b: b.name),
                            strict=True):
        assert [(bl.leaf.path, [r and r[0].text for r in bl.quantities]) for bl in ours.leaves] == \
               [(bl.leaf.path, [r and r[0].text for r in bl.quantities]) for bl in theirs.leaves]


def test_unsure_guesses_are_marked_and_unknown_names_are_unused(gl):
    vs = styles.LEARNOPENGL_VS
    fs = """#version 330 core
out vec4 FragColor;
in vec3 Normal;
in vec3 FragPos;
struct DirLight { vec3 direction; vec3 color; };
uniform DirLight dirLight;
uniform bool blinn;
uniform float ambientStrength;
uniform float wobble;
void main() {
    vec3 L = normalize(-dirLight.direction);
    float k = max(dot(normalize(Normal), L), 0.0) + ambientStrength + wobble;
    FragColor = vec4(dirLight.color * k * (blinn ? 1.0 : 0.5), 1.0);
}
"""
    draft, problems = _draft(gl, vs, fs)
    assert problems == [], (problems, draft.text)
    lines = {line.split(" = ")[0]: line for line in draft.text.splitlines() if " = " in line}
    assert lines['"dirLight.direction"'].startswith('"dirLight.direction" = "-light[0].direction_world"  # unsure:')
    assert lines['"dirLight.color"'].startswith('"dirLight.color" = ["light[0].diffuse", "light[0].specular"]'
                                                 '  # unsure:')
    assert lines["blinn"].startswith("blinn = true  # unsure:") and "Blinn-Phong" in lines["blinn"]
    assert lines["ambientStrength"].startswith("ambientStrength = 0.1  # unsure:")
    assert lines["wobble"].startswith('wobble = "unused"  # unsure: no quantity found')


def test_the_command_writes_a_draft_that_binds(tmp_path):
    folder = tmp_path / "template"
    folder.mkdir()
    (folder / "lighting.vert").write_text(LIGHTING_MAPS_VS)
    (folder / "lighting.frag").write_text(LIGHTING_MAPS_FS)
    out = tmp_path / "course.toml"
    result = runner.invoke(app, ["profile", "draft", str(folder), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "2 line(s) marked unsure; the draft binds the program." in result.output
    profile = load_profile(out)
    assert profile.name == "template" and profile.attribute_names == ("aPos", "aNormal", "aTexCoords")
    result = runner.invoke(app, ["profile", "draft", str(tmp_path / "nothing")])
    assert result.exit_code == 2 and "error:" in result.output


CORPUS = sorted(p for p in (Path(__file__).parent / "students").glob("*/correct-*") if p.is_dir())


@pytest.mark.parametrize("folder", CORPUS, ids=[f"{p.parent.name}/{p.name}" for p in CORPUS])
def test_drafts_of_the_corpus_bind_their_programs(gl, folder):
    """Every correct submission of the test corpus (pv227 blocks, eye-space uniforms, every convention)."""
    vertex, fragment = find_shaders(folder)
    vs, fs = vertex.read_text(), fragment.read_text()
    program, _ = compile_program(gl, vs, fs)
    try:
        draft = draft_profile(gl, program, name="drafted", source=str(folder), sources=(vs, fs))
        profile = parse_profile(tomllib.loads(draft.text), source="draft")
        assert profile.check(gl, program, vertex_source=vs, fragment_source=fs) == [], draft.text
        assert draft.unsure <= 1, draft.text
    finally:
        program.release()
