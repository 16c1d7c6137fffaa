"""Assignment files: the eleven built-ins load; bad files name the file and the field."""

from __future__ import annotations

import pytest

from grader.spec.assignments import AssignmentError, builtin_assignments, load_assignment, resolve_assignment

EXPECTED = {"ambient", "diffuse", "flat", "ambient-diffuse", "specular-phong", "specular-blinn-phong",
            "phong-shading", "point-light", "spot-light", "normal-matrix", "multiple-lights"}


def test_builtin_assignments_are_the_lectures_progression():
    assert set(builtin_assignments()) == EXPECTED
    for name in EXPECTED:
        a = resolve_assignment(name)
        assert a.loaded_scenes and a.title
        assert any(entry.visibility == "hidden" for entry, _ in a.loaded_scenes), name


@pytest.mark.parametrize("body, field, words", [
    ('title = "t"\nmodel = "toon"\n[[scenes]]\nscene = "ambient-spheres"\n', "model", "unknown lighting model"),
    ('title = "t"\nmodel = "flat"\n[[scenes]]\nscene = "nowhere"\n', "scenes[0].scene", "unknown scene"),
    ('title = "t"\nmodel = "flat"\n[[scenes]]\nscene = "ambient-spheres"\nweight = 0\n', "scenes[0].weight",
     "greater than 0"),
    ('title = "t"\nmodel = "flat"\ncolour = 1\n[[scenes]]\nscene = "ambient-spheres"\n', "colour", "Extra inputs"),
    ('title = "t"\nmodel = "flat"\n', "scenes", "Field required"),
])
def test_bad_assignment_names_file_and_field(tmp_path, body, field, words):
    path = tmp_path / "mine.toml"
    path.write_text(body)
    with pytest.raises(AssignmentError) as err:
        load_assignment(path)
    assert err.value.field == field and words in str(err.value)


def test_scene_paths_are_relative_to_the_assignment(tmp_path):
    (tmp_path / "s.toml").write_text('[[objects]]\nmesh = { kind = "sphere" }\n')
    (tmp_path / "a.toml").write_text('title = "t"\nmodel = "phong"\n[[scenes]]\nscene = "s.toml"\n')
    a = load_assignment(tmp_path / "a.toml")
    assert [s.name for _, s in a.loaded_scenes] == ["s"]


def test_unknown_assignment_lists_builtins():
    with pytest.raises(AssignmentError, match="phong-shading"):
        resolve_assignment("no-such-assignment")
