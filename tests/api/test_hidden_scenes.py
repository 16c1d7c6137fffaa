"""Hidden scenes cannot be measured through the API beyond the assignment's choice (issue 11, item 2).

A probe shader renders the `ambient` assignment correctly unless `camera.eye_position.y` exceeds a threshold;
the visible scene's eye is at y = 0, the hidden one's at y = 1.6, so thresholds 1 and 2 render the visible
scene alike and the hidden scene black or correct. Whatever a student can read about the two submissions
(every JSON field of the detail and the list, every image they may fetch) must then be the same, except the
one thing the assignment's choice shows. A real server offers copies of `ambient` with each choice
(GRADER_ASSIGNMENTS_DIR).
"""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta

import pytest

from ._server import STUDENTS, Server, new_student, wait_done

CORRECT_VS = (STUDENTS / "ambient" / "correct-pv227" / "vertex.glsl").read_text()
CORRECT_FS = (STUDENTS / "ambient" / "correct-pv227" / "fragment.glsl").read_text()
LINE = "    vs_color = material.ambient * ambient_light;"
HIDDEN_SCENE = "ambient-pawns"

CHOICES = {
    "probe-pass-fail": "",
    "probe-nothing": 'hidden_view = "nothing"',
    "probe-scores": 'hidden_view = "scores"',
    "probe-later": 'hidden_view = "scores"\nhidden_release = 2999-01-01T00:00:00Z',
    "probe-budget": "daily_submissions = 2",
}


def probe(threshold: float) -> dict[str, str]:
    assert LINE in CORRECT_VS
    vs = CORRECT_VS.replace(LINE, f"    vs_color = camera.eye_position.y > {threshold:.1f} ? vec3(0.0) : "
                                  f"material.ambient * ambient_light;")
    return {"vertex_shader": vs, "fragment_shader": CORRECT_FS}


@pytest.fixture(scope="module")
def hidden_server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("assignments")
    for name, extra in CHOICES.items():
        (folder / f"{name}.toml").write_text(
            f'title = "{name}"\nmodel = "gouraud"\n{extra}\n'
            f'[[scenes]]\nscene = "ambient-spheres"\n'
            f'[[scenes]]\nscene = "{HIDDEN_SCENE}"\nvisibility = "hidden"\n')
    with Server(tmp_path_factory.mktemp("hidden") / "data", GRADER_ASSIGNMENTS_DIR=str(folder),
                GRADER_MAX_PENDING_PER_STUDENT="100", GRADER_SUBMISSIONS_PER_MINUTE="1000") as s:
        yield s


def _post(client, assignment: str, threshold: float) -> str:
    r = client.post("/api/submissions", json={"assignment": assignment, **probe(threshold)})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _seen(client, sid: str) -> tuple[dict, dict[str, bytes]]:
    """Everything the student can read about a submission, with what must differ (its id, times, sources)
    taken out: the detail, its row in the list, and every image its detail links to."""
    detail = wait_done(client, sid)
    listed = next(i for i in client.get("/api/submissions?limit=500").json()["items"] if i["id"] == sid)
    images = {}
    for scene in detail["result"]["scenes"]:
        for kind, url in scene["images"].items():
            r = client.get(url)
            assert r.status_code == 200
            images[f"{scene['name']}/{kind}"] = r.content
    for key in ("id", "created_at", "claimed_at", "finished_at", "vertex_shader", "fragment_shader",
                "queue_position"):
        detail.pop(key)
        listed.pop(key, None)
    detail["result"]["duration_s"] = None  # wall-clock noise (of the visible scenes alone: docs/service.md)
    text = json.dumps({"detail": detail, "listed": listed}, sort_keys=True).replace(sid, "<id>")
    return json.loads(text), images


def _pair(server, assignment: str, unique):
    """The instructor's records and the student's views of probes 1.0 (hidden scene black) and 2.0."""
    student = server.client(new_student(server, unique()))
    ids = [_post(student, assignment, t) for t in (1.0, 2.0)]
    seen = [_seen(student, sid) for sid in ids]
    records = [wait_done(server.instructor, sid)["result"] for sid in ids]
    hidden = [next(s for s in r["scenes"] if s["name"] == HIDDEN_SCENE) for r in records]
    assert hidden[0]["score"] < 50 and hidden[1]["score"] == 100.0  # the probe does tell the two apart
    assert records[0]["score"] != records[1]["score"]
    for sid in ids:  # the hidden scene's images and pixel probe are never the student's, whatever the choice
        for kind in ("reference", "student", "diff", "flip", "residual"):
            assert student.get(f"/api/submissions/{sid}/scenes/{HIDDEN_SCENE}/{kind}.png").status_code == 404
        probed = student.get(f"/api/submissions/{sid}/scenes/{HIDDEN_SCENE}/probe?x=180&y=80")
        unknown = student.get(f"/api/submissions/{sid}/scenes/no-such-scene/probe?x=180&y=80")
        assert probed.status_code == unknown.status_code == 404  # as if it did not exist
        assert probed.json()["detail"] == unknown.json()["detail"].replace("no-such-scene", HIDDEN_SCENE)
    return student, seen, records


def _without(view: dict, *paths: tuple[str, ...]) -> dict:
    view = json.loads(json.dumps(view))
    for path in paths:
        node = view
        for key in path[:-1]:
            node = node[key]
        node.pop(path[-1])
    return view


def test_under_pass_fail_a_probe_learns_one_bit_and_nothing_else(hidden_server, unique):
    _, seen, records = _pair(hidden_server, "probe-pass-fail", unique)
    (black, black_images), (lit, lit_images) = seen
    assert black_images == lit_images and set(black_images) == {f"ambient-spheres/{k}" for k in
                                                               ("reference", "student", "diff", "flip")}
    bit = ("detail", "result", "hidden", "passed")
    assert black["detail"]["result"]["hidden"]["passed"] is False and lit["detail"]["result"]["hidden"]["passed"]
    assert _without(black, bit) == _without(lit, bit)
    result = lit["detail"]["result"]
    assert [s["name"] for s in result["scenes"]] == ["ambient-spheres"] and HIDDEN_SCENE not in json.dumps(lit)
    assert result["score"] == lit["detail"]["score"] == lit["listed"]["score"] == records[1]["visible"]["score"]
    assert result["hidden"] == {"view": "pass_fail", "chosen": "pass_fail", "release_at": None, "scenes": 1,
                                "pass_score": 100.0, "passed": True}
    assert result["matched_model"] == records[1]["visible"]["matched_model"] and result["visible"] is None


def test_under_nothing_two_probes_look_the_same(hidden_server, unique):
    _, ((black, black_images), (lit, lit_images)), _ = _pair(hidden_server, "probe-nothing", unique)
    assert black == lit and black_images == lit_images
    assert lit["detail"]["result"]["hidden"]["passed"] is None and lit["detail"]["result"]["scenes"][1:] == []


def test_under_scores_a_probe_learns_the_scores_and_nothing_else(hidden_server, unique):
    _, ((black, black_images), (lit, lit_images)), records = _pair(hidden_server, "probe-scores", unique)
    assert black_images == lit_images
    scenes = lit["detail"]["result"]["scenes"]
    assert scenes[1] == {"name": "hidden-1", "score": 100.0, "weight": 1.0, "visibility": "hidden",
                         "metrics": None, "diagnosis": None, "terms": None, "notes": [], "images": {}}
    assert lit["detail"]["score"] == records[1]["score"]  # the whole score: the scene scores tell it anyway
    assert black["detail"]["result"]["scenes"][1]["score"] < 50

    def masked(view):  # the scores are what this choice shows
        view = json.loads(json.dumps(view))
        view["detail"]["result"]["scenes"][1]["score"] = view["detail"]["result"]["score"] = None
        view["detail"]["score"] = view["listed"]["score"] = None
        return view

    assert masked(black) == masked(lit)


def test_before_the_release_time_the_student_sees_nothing_of_hidden_scenes(hidden_server, unique):
    _, ((black, _), (lit, _)), _ = _pair(hidden_server, "probe-later", unique)
    assert black == lit
    assert lit["detail"]["result"]["hidden"] == {"view": "nothing", "chosen": "scores",
                                                 "release_at": "2999-01-01T00:00:00Z", "scenes": 1,
                                                 "pass_score": None, "passed": None}
    info = next(a for a in hidden_server.instructor.get("/api/assignments").json() if a["name"] == "probe-later")
    assert info["hidden_view"] == "scores" and info["hidden_release"].startswith("2999-01-01T00:00:00")


def test_the_instructor_sees_every_scene_and_what_students_are_shown(hidden_server, unique):
    student = hidden_server.client(new_student(hidden_server, unique()))
    sid = _post(student, "probe-pass-fail", 1.0)
    detail = wait_done(hidden_server.instructor, sid)
    result = detail["result"]
    assert [s["name"] for s in result["scenes"]] == ["ambient-spheres", HIDDEN_SCENE]
    assert set(result["scenes"][1]["images"]) == {"reference", "student", "diff", "flip", "residual"}
    assert hidden_server.instructor.get(result["scenes"][1]["images"]["student"]).status_code == 200
    assert result["scenes"][1]["terms"]["blamed"]  # the instructor's record explains the black hidden scene
    # the pixel probe never answers for a hidden scene, not even the instructor
    r = hidden_server.instructor.get(f"/api/submissions/{sid}/scenes/{HIDDEN_SCENE}/probe?x=180&y=80")
    assert r.status_code == 403 and "visible scenes only" in r.json()["detail"]
    assert result["hidden"]["passed"] is False and result["visible"]["score"] == 100.0
    assert detail["score"] == result["score"] == 50.0


def test_a_daily_budget_refuses_with_429_naming_it_and_when_it_resets(hidden_server, unique):
    student = hidden_server.client(new_student(hidden_server, unique()))
    for _ in range(2):
        _post(student, "probe-budget", 2.0)
    r = student.post("/api/submissions", json={"assignment": "probe-budget", **probe(2.0)})
    assert r.status_code == 429
    tomorrow = (datetime.now(UTC) + timedelta(days=1)).strftime("%Y-%m-%d")
    detail = r.json()["detail"]
    assert "daily budget of 2" in detail and "'probe-budget'" in detail and f"from {tomorrow} 00:00 UTC" in detail
    assert 0 < int(r.headers["retry-after"]) <= 86400
    assert student.post("/api/submissions", json={"assignment": "probe-nothing", **probe(2.0)}).status_code == 202
    other = hidden_server.client(new_student(hidden_server, unique()))
    assert other.post("/api/submissions", json={"assignment": "probe-budget", **probe(2.0)}).status_code == 202
