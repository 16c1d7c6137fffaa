"""Assignments and profiles: what a submission may name."""

from __future__ import annotations

from grader.interface.profiles import builtin_profile_paths
from grader.spec.assignments import builtin_assignments


def test_list_assignments(server):
    r = server.client().get("/api/assignments")
    assert r.status_code == 200
    by_name = {a["name"]: a for a in r.json()}
    assert list(by_name) == list(builtin_assignments())
    assert by_name["ambient"]["visible_scenes"] == 1 and by_name["ambient"]["hidden_scenes"] == 1
    assert by_name["phong-shading"]["model"]


def test_assignment_detail_has_scene_parameters_and_tolerances(server):
    data = server.client().get("/api/assignments/phong-shading").json()
    assert data["tolerances"]["threshold"] > 0
    assert all(s["visibility"] == "visible" for s in data["scenes"])
    assert all(s["parameters"]["camera"]["fov_y_deg"] > 0 for s in data["scenes"])


def test_unknown_assignment_is_404_naming_the_choices(server):
    r = server.client().get("/api/assignments/nope")
    assert r.status_code == 404 and "ambient" in r.json()["detail"]


def test_profiles(server):
    r = server.client().get("/api/profiles")
    assert r.status_code == 200
    assert [p["name"] for p in r.json()] == list(builtin_profile_paths())
