"""The command line: commands work on built-in data and turn library errors into one-line messages."""

from __future__ import annotations

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from grader.cli.main import app

runner = CliRunner()


def test_scenes_lists_builtins_with_effects():
    result = runner.invoke(app, ["scenes"])
    assert result.exit_code == 0, result.output
    assert "spot-light-pawns" in result.output and "spot" in result.output


def test_render_writes_a_png_a_person_can_look_at(tmp_path):
    out = tmp_path / "spheres.png"
    result = runner.invoke(app, ["render", "specular-spheres", "--model", "phong/phong", "--out", str(out)])
    assert result.exit_code == 0, result.output
    with Image.open(out) as png:
        image = np.asarray(png)
    assert image.shape[:2] == (160, 360)
    assert image.max() == 255 and image[0, 0].max() == 0  # a highlight, and a black background


def test_render_accepts_a_path(tmp_path):
    scene = tmp_path / "mine.toml"
    scene.write_text('image = { width = 32, height = 24 }\n[[objects]]\nmesh = { kind = "cube" }\n'
                     '[[lights]]\ntype = "directional"\nto_light = [0, 0, 1]\n')
    result = runner.invoke(app, ["render", str(scene), "--out", str(tmp_path / "m.png")])
    assert result.exit_code == 0, result.output
    with Image.open(tmp_path / "m.png") as png:
        assert png.size == (32, 24)


def test_bad_input_is_a_message_not_a_traceback(tmp_path):
    scene = tmp_path / "bad.toml"
    scene.write_text('[[objects]]\nmesh = { kind = "sphere", stacks = 1 }\n')
    result = runner.invoke(app, ["render", str(scene), "--out", str(tmp_path / "x.png")])
    assert result.exit_code == 2
    assert "objects[0].mesh.stacks" in result.output and "Traceback" not in result.output
    result = runner.invoke(app, ["render", "no-such-scene", "--out", str(tmp_path / "x.png")])
    assert result.exit_code == 2 and "unknown scene" in result.output


def test_grade_prints_the_json_result_and_writes_images(tmp_path):
    import json

    result = runner.invoke(app, ["grade", "tests/students/phong-shading/no-fragment-renormalize",
                                 "--assignment", "phong-shading", "--json", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["status"] == "graded" and data["score"] < 90
    assert {"compile", "scenes", "matched_model", "assignment"} <= set(data)
    coarse = next(s for s in data["scenes"] if s["name"] == "coarse-sphere")
    assert coarse["diagnosis"]["mistake_id"] == "no-fragment-renormalize"
    for kind, rel in coarse["images"].items():
        assert (tmp_path / rel).stat().st_size > 0, kind
    assert json.loads((tmp_path / "result.json").read_text())["score"] == data["score"]


def test_grade_reports_a_missing_shader_folder_clearly(tmp_path):
    (tmp_path / "a.vert").write_text("#version 430 core\nvoid main() {}\n")
    result = runner.invoke(app, ["grade", str(tmp_path), "--assignment", "ambient"])
    assert result.exit_code == 2 and "no fragment shader" in result.output


def test_messages_and_help_holding_brackets_print_as_written(tmp_path):
    # rich reads "[/SPECULAR]" as a closing markup tag: the message and --help used to end in a MarkupError
    result = runner.invoke(app, ["render", "ads-pawns", "--model", "bogus", "--out", str(tmp_path / "x.png")])
    assert result.exit_code == 2, result.output
    assert "unknown lighting model 'bogus': expected SHADING[/SPECULAR]" in result.output
    result = runner.invoke(app, ["render", "--help"])
    assert result.exit_code == 0 and "SHADING/SPECULAR" in result.output
