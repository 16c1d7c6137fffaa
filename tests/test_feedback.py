"""What a student and an instructor read, said once and in the words of the assignment (issue 14's friction
points): compile errors once with a hint for a missing ';', an interface mismatch once, the class report's row
naming the error, hints that fit the scene's lights, the scoring rule, a legend for --out's difference images,
the file names the page accepts, a path that does not exist."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from grader.classroom import exports
from grader.cli.main import app
from grader.engine.compiler import parse_log
from grader.grading.mistakes import get_mistake
from grader.spec.assignments import resolve_assignment
from grader.spec.scene import resolve_scene

ROOT = Path(__file__).resolve().parents[1]
CORRECT = ROOT / "tests" / "students" / "diffuse" / "correct-pv227"
REVERSED = ROOT / "tests" / "students" / "diffuse" / "light-direction-reversed"  # written for 'uniforms'
runner = CliRunner()


def _without_semicolon(tmp_path: Path) -> tuple[Path, int]:
    """The correct submission with the ';' of the statement on line 59 of vertex.glsl removed."""
    folder = tmp_path / "sub"
    shutil.copytree(CORRECT, folder)
    lines = (folder / "vertex.glsl").read_text().split("\n")
    assert lines[58].strip() == "float NdotL = max(dot(N, L), 0.0);"
    lines[58] = lines[58].rstrip().removesuffix(";")
    (folder / "vertex.glsl").write_text("\n".join(lines))
    return folder, 59


def test_a_compile_error_is_printed_once_with_a_hint_at_the_statement_before(tmp_path):
    folder, line = _without_semicolon(tmp_path)
    result = runner.invoke(app, ["grade", str(folder), "--assignment", "diffuse"])
    assert result.exit_code == 1, result.output
    out = result.output
    assert out.count("unexpected IDENTIFIER") == 1, out  # not once as the summary and again as the list
    assert f"vertex.glsl:{line + 2}:5: syntax error" in out
    assert f"the statement before it, line {line}, may be missing a ';'" in out
    assert out.count("vertex_color = NdotL") == 1  # the offending line, once


def test_the_semicolon_hint_only_where_a_statement_is_left_open():
    # Mesa counts columns with each run of blanks as one: column 2 is the first token of "    a = 2.0;"
    log = "0:3(2): error: syntax error, unexpected IDENTIFIER, expecting ',' or ';'"
    open_statement = "void main() {\n    float a = 1.0\n    a = 2.0;\n}\n"
    [d] = parse_log(log, stage="vertex", source=open_statement)
    assert d.line == 3 and "line 2, may be missing a ';'" in d.message
    closed = "void main() {\n    float a = 1.0;\n    a b;\n}\n"
    [d] = parse_log(log, stage="vertex", source=closed)
    assert "missing a ';'" not in d.message  # the line before ends its statement: no such hint
    mid_line = parse_log("0:3(4): error: syntax error, unexpected IDENTIFIER", stage="vertex", source=open_statement)
    assert "missing a ';'" not in mid_line[0].message  # not at the start of the line
    with_comment = "void main() {\n    float a = 1.0 // one\n\n    // next\n    a = 2.0;\n}\n"
    [d] = parse_log("0:5(2): error: syntax error, unexpected IDENTIFIER", stage="vertex", source=with_comment)
    assert "line 2, may be missing a ';'" in d.message  # blank and comment lines skipped


def _graded_dict(folder: Path, *args: str) -> dict:
    import json

    result = runner.invoke(app, ["grade", str(folder), "--assignment", "diffuse", "--json", *args])
    return json.loads(result.stdout)


def test_prairielearn_says_the_errors_once_in_format_errors(tmp_path):
    folder, _ = _without_semicolon(tmp_path)
    specs = exports.scene_specs(resolve_assignment("diffuse"))
    compile_error = _graded_dict(folder)
    interface = _graded_dict(REVERSED)  # compiles, but not against pv227
    assert interface["status"] == "compile_error"
    for record in (compile_error, interface):
        data = exports.prairielearn_results(record, specs)
        details = [e["message"].splitlines()[0] for e in record["compile"]["errors"]]
        text = data["message"] + "\n".join(data["format_errors"])
        for detail in details:
            assert text.count(detail) == 1, (detail, data)


def test_the_class_report_row_names_the_first_error(tmp_path):
    folder, line = _without_semicolon(tmp_path)
    record = _graded_dict(folder)
    row = exports.short_message(record)
    assert row.startswith("vertex.glsl failed to compile: vertex shader, line 61, column 5: syntax error"), row
    out = tmp_path / "class"
    (out / "ann").mkdir(parents=True)
    shutil.copytree(folder, out / "ann", dirs_exist_ok=True)
    result = runner.invoke(app, ["batch", str(out), "--assignment", "diffuse", "--out", str(tmp_path / "o"),
                                 "--workers", "1"])
    assert result.exit_code == 0, result.output
    page = (tmp_path / "o" / "report.html").read_text()
    assert ("vertex.glsl failed to compile: vertex shader, line 61, column 5: syntax error, unexpected IDENTIFIER"
            in page)


def test_a_directional_light_gets_the_directional_hint():
    m = get_mistake("light-direction-reversed")
    directional, point = resolve_scene("diffuse-spheres"), resolve_scene("point-light-side")
    assert {light.type for light in directional.lights} == {"directional"}
    assert point.lights[0].type == "point"
    assert "light.position.xyz - P" not in m.hint_for(directional) and "directional" in m.hint_for(directional)
    assert m.hint_for(point) == m.hint and "light.position.xyz - P" in m.hint


def test_the_cli_says_each_diagnosis_and_the_scoring_rule_once():
    result = runner.invoke(app, ["grade", str(REVERSED), "--assignment", "diffuse", "--profile", "uniforms"],
                           env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    out = result.output
    hint = get_mistake("light-direction-reversed").hint_for(resolve_scene("diffuse-spheres"))
    assert out.count(hint) == 1, out  # four scenes, the same diagnosis: said once, after the table
    assert out.count("Light direction reversed") == 5  # its title in each of the four rows, and with the hint
    assert out.count("Scoring: a scene scores 100 when at most 0.2 %") == 1
    assert "0 when 30 % or more do" in out


def test_scene_feedback_explains_partial_and_zero_scores():
    record = _graded_dict(REVERSED, "--profile", "uniforms")
    scene = record["scenes"][0]
    assert scene["score"] == 0
    feedback = exports.scene_feedback(scene)
    assert re.search(r"Scoring: .* here \d+\.\d % do, so no points\.", feedback), feedback
    perfect = _graded_dict(CORRECT)["scenes"][0]
    assert "Scoring:" not in exports.scene_feedback(perfect)


def test_out_writes_a_legend_and_a_guide_beside_the_images(tmp_path):
    result = runner.invoke(app, ["grade", str(CORRECT), "--assignment", "diffuse", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    from PIL import Image

    with Image.open(tmp_path / "diff-legend.png") as legend:
        assert legend.width > 200 and legend.height > 30
    guide = (tmp_path / "README.txt").read_text()
    assert "diff.png" in guide and "diff-legend.png" in guide and "4/255" in guide


@pytest.mark.parametrize("vertex, fragment", [("shader.vs", "shader.fs"), ("a.vert", "b.fs")])
def test_vs_and_fs_files_are_accepted_as_on_the_page(tmp_path, vertex, fragment):
    (tmp_path / vertex).write_text((CORRECT / "vertex.glsl").read_text())
    (tmp_path / fragment).write_text((CORRECT / "fragment.glsl").read_text())
    result = runner.invoke(app, ["grade", str(tmp_path), "--assignment", "diffuse"])
    assert result.exit_code == 0, result.output
    assert "score 100.00" in result.output


def test_a_path_that_does_not_exist_is_called_so(tmp_path):
    result = runner.invoke(app, ["grade", str(tmp_path / "nope"), "--assignment", "diffuse"])
    assert result.exit_code == 2
    assert "nope: no such file or folder" in result.output and "not a folder with" not in result.output
    (tmp_path / "vertex.glsl").write_text("x")
    result = runner.invoke(app, ["grade", str(tmp_path / "vertex.glsl"), "--assignment", "diffuse"])
    assert result.exit_code == 2 and "is a file, not a folder" in result.output


def test_pv227_position_is_vec4_in_the_profile_the_docs_and_the_message(tmp_path):
    from grader.interface.profiles import load_profile

    spec = load_profile("pv227").attributes["position"]
    assert spec.types[0] == "vec4" and spec.decl() == "layout(location = 0) in vec4 position;"
    assert "in vec4 position;" in (ROOT / "docs" / "profiles.md").read_text()
    shutil.copytree(CORRECT, tmp_path / "s")
    source = (tmp_path / "s" / "vertex.glsl").read_text()
    (tmp_path / "s" / "vertex.glsl").write_text(source.replace("in vec4 position;", "in vec2 position;")
                                                .replace("* position;", "* vec4(position, 0.0, 1.0);"))
    result = runner.invoke(app, ["grade", str(tmp_path / "s"), "--assignment", "diffuse"])
    assert "`layout(location = 0) in vec4 position;`" in result.output, result.output
