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


def test_render_takes_lighting_conventions(tmp_path):
    """--convention renders a convention's reference: two-sided lighting lights the sheet that shows its back."""
    images = {}
    for name, extra in (("one", []), ("two", ["--convention", "two_sided=true"])):
        out = tmp_path / f"{name}.png"
        result = runner.invoke(app, ["render", "two-sided-planes", "--out", str(out), *extra])
        assert result.exit_code == 0, result.output
        with Image.open(out) as png:
            images[name] = np.asarray(png).astype(int)
    assert "two_sided=true" in result.output
    right = images["one"][:, 200:]  # the back sheet is on the right
    assert images["two"][:, 200:].sum() > 2 * right.sum()
    assert np.array_equal(images["two"][:, :100], images["one"][:, :100])  # the front sheet is as it was
    bad = runner.invoke(app, ["render", "two-sided-planes", "--out", str(tmp_path / "x.png"),
                              "--convention", "spot_edge=soft"])
    assert bad.exit_code == 2 and "spot_edge" in bad.output and "'hard' or 'smooth'" in bad.output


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
    assert {"compile", "scenes", "matched_model", "matched_shading", "matched_specular", "assignment"} <= set(data)
    assert data["matched_shading"] == "phong"  # the diagnosed mistake exists only per fragment
    coarse = next(s for s in data["scenes"] if s["name"] == "coarse-sphere")
    assert coarse["diagnosis"]["mistake_id"] == "no-fragment-renormalize"
    for kind, rel in coarse["images"].items():
        assert (tmp_path / rel).stat().st_size > 0, kind
    assert json.loads((tmp_path / "result.json").read_text())["score"] == data["score"]


def test_grade_reports_a_missing_shader_folder_clearly(tmp_path):
    (tmp_path / "a.vert").write_text("#version 430 core\nvoid main() {}\n")
    result = runner.invoke(app, ["grade", str(tmp_path), "--assignment", "ambient"])
    assert result.exit_code == 2 and "no fragment shader" in result.output


def test_assignments_prints_scenes_and_the_mistakes_they_catch():
    result = runner.invoke(app, ["assignments", "phong-shading", "--markdown"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    head = next(line for line in lines if line.startswith("| mistake |"))
    assert "backlit-spheres (hidden, ×1)" in head and "per-pixel-pawns (visible, ×1)" in head
    columns = [c.strip() for c in head.strip("|").split("|")]
    row = next(line for line in lines if line.startswith("| specular-not-gated |"))
    cells = dict(zip(columns, (c.strip() for c in row.strip("|").split("|")), strict=True))
    assert cells["per-pixel-pawns (visible, ×1)"].startswith("(")  # applies there, not caught
    assert float(cells["backlit-spheres (hidden, ×1)"]) >= 10
    assert "13 of 13 applicable mistakes caught" in result.output
    assert not any(line.startswith("| no-clamp-specular |") for line in lines)  # Phong specular only
    table = runner.invoke(app, ["assignments", "ambient"])
    assert table.exit_code == 0 and "global-ambient-missing" in table.output and "ambient-pawns" in table.output
    assert "2 of 2 applicable mistakes caught" in table.output


def test_assignments_help_and_bad_name():
    result = runner.invoke(app, ["assignments", "--help"])
    assert result.exit_code == 0 and "catches" in result.output
    result = runner.invoke(app, ["assignments", "no-such-assignment"])
    assert result.exit_code == 2 and "unknown assignment" in result.output and "Traceback" not in result.output


def test_grade_words_an_interface_mismatch_and_names_the_profile_it_binds_with():
    result = runner.invoke(app, ["grade", "tests/students/diffuse/correct-uniforms", "--assignment", "diffuse",
                                 "--profile", "pv227"])
    assert result.exit_code == 1, result.output  # not graded
    assert "compiles but does not match the course's interface (profile 'pv227')" in result.output
    assert "It binds with profile 'uniforms' (--profile uniforms)." in result.output
    assert "did not compile" not in result.output and "interface:" not in result.output  # listed once


def test_grade_prints_the_model_parts_and_an_interface_note():
    result = runner.invoke(app, ["grade", "tests/students/diffuse/output-renamed", "--assignment", "diffuse"])
    assert result.exit_code == 0, result.output
    assert "note: the fragment output is named 'out_color'" in result.output
    assert "gouraud/undetermined: gouraud shading, specular undetermined" in result.output


def test_messages_and_help_holding_brackets_print_as_written(tmp_path):
    # rich reads "[/SPECULAR]" as a closing markup tag: the message and --help used to end in a MarkupError
    result = runner.invoke(app, ["render", "ads-pawns", "--model", "bogus", "--out", str(tmp_path / "x.png")])
    assert result.exit_code == 2, result.output
    assert "unknown lighting model 'bogus': expected SHADING[/SPECULAR]" in result.output
    result = runner.invoke(app, ["render", "--help"])
    assert result.exit_code == 0 and "SHADING/SPECULAR" in result.output
