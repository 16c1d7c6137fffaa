"""Assignment files: the eleven built-ins load; bad files name the file and the field."""

from __future__ import annotations

from datetime import UTC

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


def _with(tmp_path, extra: str):
    path = tmp_path / "mine.toml"
    path.write_text(f'title = "t"\nmodel = "flat"\n{extra}\n[[scenes]]\nscene = "ambient-spheres"\n'
                    f'[[scenes]]\nscene = "ambient-pawns"\nvisibility = "hidden"\n')
    return load_assignment(path)


def test_hidden_scene_choice_defaults_to_one_pass_fail_bit_with_no_release(tmp_path):
    a = _with(tmp_path, "")
    assert (a.hidden_view, a.hidden_release, a.hidden_pass_score, a.daily_submissions) == ("pass_fail", None, 100.0,
                                                                                           None)
    assert a.hidden_scene_count == 1


def test_hidden_release_is_a_toml_datetime_with_a_time_zone(tmp_path):
    from datetime import datetime, timedelta

    a = _with(tmp_path, 'hidden_view = "scores"\nhidden_release = 2027-01-15T00:00:00+01:00\ndaily_submissions = 5')
    assert a.hidden_release == datetime(2027, 1, 14, 23, tzinfo=UTC) and a.daily_submissions == 5
    assert not a.hidden_released(a.hidden_release - timedelta(seconds=1)) and a.hidden_released(a.hidden_release)


@pytest.mark.parametrize("extra, words", [
    ("hidden_release = 2027-01-15T00:00:00", "no time zone"),
    ("hidden_release = 2027-01-15", "a date alone"),
    ('hidden_release = "soon"', "'soon' is not a date and time"),
    ('hidden_view = "some"', "'nothing', 'pass_fail' or 'scores'"),
    ("daily_submissions = 0", "greater than or equal to 1"),
])
def test_bad_hidden_scene_settings_name_the_field(tmp_path, extra, words):
    with pytest.raises(AssignmentError) as err:
        _with(tmp_path, extra)
    assert err.value.field == extra.split(" ")[0] and words in str(err.value), str(err.value)


# --- lighting conventions (grader/spec/conventions.py) ------------------------------------------------------------

def test_conventions_default_to_the_lectures_formulas(tmp_path):
    from grader.spec.conventions import LECTURE

    a = _with(tmp_path, "")
    assert a.conventions == LECTURE and a.conventions.is_lecture and a.conventions.defines() == {}
    assert a.lighting_model.conventions == LECTURE and str(a.lighting_model) == "flat/blinn-phong"
    for name in EXPECTED:
        assert resolve_assignment(name).conventions == LECTURE, name


def test_conventions_travel_with_the_lighting_model(tmp_path):
    a = _with(tmp_path, '[conventions]\nspecular_gating = "none"\nrenormalize = "fragment"\ntwo_sided = true')
    model = a.lighting_model
    assert (model.conventions.specular_gating, model.conventions.renormalize, model.conventions.two_sided) == \
        ("none", "fragment", True)
    assert model.conventions.spot_edge == "hard"
    assert str(model) == "flat/blinn-phong, specular_gating=none, renormalize=fragment, two_sided=true"
    assert model.name == "flat/blinn-phong"
    assert set(model.conventions.defines()) == {"SPECULAR_UNGATED", "RENORMALIZE_FRAGMENT_ONLY", "TWO_SIDED"}


@pytest.mark.parametrize("table, field, words", [
    ('specular_gating = "never"', "conventions.specular_gating", "'n_dot_l' or 'none'"),
    ('spot_edge = "soft"', "conventions.spot_edge", "'hard' or 'smooth'"),
    ('renormalize = "vertex"', "conventions.renormalize", "'vertex_and_fragment' or 'fragment'"),
    ('two_sided = "yes"', "conventions.two_sided", "valid boolean"),
    ("gating = 1", "conventions.gating", "Extra inputs"),
])
def test_bad_conventions_name_the_field_and_the_choices(tmp_path, table, field, words):
    with pytest.raises(AssignmentError) as err:
        _with(tmp_path, f"[conventions]\n{table}")
    assert err.value.field == field and words in str(err.value), str(err.value)


def test_a_smooth_spot_edge_needs_an_inner_cone_in_every_spot_light(tmp_path):
    path = tmp_path / "smooth.toml"
    path.write_text('title = "t"\nmodel = "phong"\n[conventions]\nspot_edge = "smooth"\n'
                    '[[scenes]]\nscene = "spot-smooth-pawns"\n[[scenes]]\nscene = "spot-light-pawns"\n')
    with pytest.raises(AssignmentError) as err:
        load_assignment(path)
    assert err.value.field == "scenes[1].scene", str(err.value)
    assert "'spot-light-pawns'" in str(err.value) and "lights[0]" in str(err.value)
    assert "spot_inner_deg" in str(err.value)
    path.write_text(path.read_text().replace('spot-light-pawns', 'spot-smooth-floor'))
    assert load_assignment(path).lighting_model.conventions.spot_edge == "smooth"
