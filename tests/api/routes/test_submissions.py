"""POST /api/submissions and what comes back: status, result object, images; bad input is a 4xx naming what
is wrong, never a 500. Against a real server, on SQLite and on PostgreSQL."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from urllib.parse import urlencode

import pytest

from grader.grading.pipeline import GradeResult

from .._server import STUDENTS, new_student, shaders, submit, wait_done

PNG = b"\x89PNG\r\n\x1a\n"


def test_correct_submission_is_graded_with_result_object_and_images(any_server, unique):
    student = any_server.client(new_student(any_server, unique()))
    r = student.post("/api/submissions", json={"assignment": "ambient", **shaders("ambient", "correct-pv227")})
    assert r.status_code == 202
    accepted = r.json()
    assert accepted["status"] == "queued" and r.headers["location"] == accepted["poll"]
    assert accepted["poll"] == f"/api/submissions/{accepted['id']}"

    detail = wait_done(student, accepted["id"])
    assert detail["status"] == "graded" and detail["score"] == 100.0 and detail["attempts"] == 1
    result = detail["result"]
    # the same object `grader grade --json` prints (docs/results.md)
    # the student view (grader.grading.visibility): `hidden` instead of the instructor's `visible`
    assert set(result) == set(GradeResult("graded", "ambient", "pv227").to_dict()) | {"hidden"}
    assert result["visible"] is None and result["hidden"]["passed"] is True
    assert result["status"] == "graded" and result["score"] == 100.0 and result["compile"]["ok"] is True
    visible = [s for s in result["scenes"] if s["visibility"] == "visible"]
    assert [s["name"] for s in visible] == ["ambient-spheres"]
    scene = visible[0]
    assert scene["score"] == 100.0 and scene["metrics"]["pixels_compared"] > 0
    # no `residual`: a scene that scores 100 has no lighting terms to explain (docs/terms.md)
    assert set(scene["images"]) == {"reference", "student", "diff", "flip"} and scene["terms"] is None
    for kind, url in scene["images"].items():
        assert url == f"/api/submissions/{accepted['id']}/scenes/ambient-spheres/{kind}.png"
        image = student.get(url)
        assert image.status_code == 200 and image.headers["content-type"] == "image/png"
        assert image.content.startswith(PNG)


def test_flip_map_is_made_on_first_request_from_the_stored_images_then_kept(any_server, unique):
    student = any_server.client(new_student(any_server, unique()))
    correct, wrong = (wait_done(student, submit(student, "diffuse", case, profile="uniforms"))
                      for case in ("correct-uniforms", "light-direction-reversed"))
    assert correct["score"] == 100.0 and wrong["score"] < 50.0
    means = {}
    for detail in (correct, wrong):
        scene = next(s for s in detail["result"]["scenes"] if s["visibility"] == "visible")
        assert scene["metrics"]["flip_mean"] is None  # not part of the grade
        flip_files = list(any_server.data_dir.glob(f"images/{detail['id']}/*/{scene['name']}/flip.png"))
        assert flip_files == []
        with ThreadPoolExecutor(4) as pool:  # first asked for by several requests at once
            answers = list(pool.map(lambda _: student.get(scene["images"]["flip"]), range(4)))
        first = answers[0]
        assert first.status_code == 200 and first.content.startswith(PNG)
        assert all(a.status_code == 200 and a.content == first.content for a in answers)
        assert len(list(any_server.data_dir.glob(f"images/{detail['id']}/*/{scene['name']}/flip.png"))) == 1
        again = student.get(scene["images"]["flip"])
        assert again.status_code == 200 and again.content == first.content
        assert again.headers["x-flip-mean"] == first.headers["x-flip-mean"]
        means[detail["id"]] = float(first.headers["x-flip-mean"])
    assert means[correct["id"]] < 0.01 < means[wrong["id"]]


def test_no_flip_map_without_a_render(any_server, unique):
    student = any_server.client(new_student(any_server, unique()))
    detail = wait_done(student, submit(student, "phong-shading", "compile-error", profile="uniforms"))
    assert detail["result"]["scenes"] == []
    scene = student.get("/api/assignments/phong-shading").json()["scenes"][0]["name"]
    r = student.get(f"/api/submissions/{detail['id']}/scenes/{scene}/flip.png")
    assert r.status_code == 404 and "flip" in r.json()["detail"]


def test_multipart_upload_with_profile_and_file_names(server, unique):
    student = server.client(new_student(server, unique()))
    folder = STUDENTS / "ambient" / "correct-uniforms"
    with open(folder / "vertex.glsl", "rb") as vs, open(folder / "fragment.glsl", "rb") as fs:
        r = student.post("/api/submissions", data={"assignment": "ambient", "profile": "uniforms"},
                         files={"vertex_shader": ("ambient.vert", vs), "fragment_shader": ("ambient.frag", fs)})
    assert r.status_code == 202, r.text
    detail = wait_done(student, r.json()["id"])
    assert detail["status"] == "graded" and detail["score"] == 100.0
    assert detail["profile"] == "uniforms" and detail["result"]["profile"] == "uniforms"
    assert (detail["vertex_name"], detail["fragment_name"]) == ("ambient.vert", "ambient.frag")


def test_compile_error_reports_the_line(any_server, unique):
    student = any_server.client(new_student(any_server, unique()))
    sid = submit(student, "phong-shading", "compile-error", profile="uniforms")
    detail = wait_done(student, sid)
    assert detail["status"] == "compile_error" and detail["score"] == 0
    errors = detail["result"]["compile"]["errors"]
    assert errors and errors[0]["stage"] == "fragment" and errors[0]["line"] == 35
    assert errors[0]["source_line"] == shaders("phong-shading", "compile-error")["fragment_shader"].splitlines()[34]


def test_pasted_form_and_missing_version_is_graded_invalid_not_refused(server, unique):
    """A plain HTML form (url-encoded, sources pasted) works; no #version is the grade's verdict, not a 4xx."""
    student = server.client(new_student(server, unique()))
    r = student.post("/api/submissions", data={"assignment": "ambient", "vertex_shader": "void main() {}",
                                                "fragment_shader": "void main() {}"})
    assert r.status_code == 202
    detail = wait_done(student, r.json()["id"])
    assert detail["status"] == "invalid" and "#version" in detail["result"]["message"]


def test_a_version_of_5000_digits_is_graded_invalid_not_crashed(server, unique):
    student = server.client(new_student(server, unique()))
    version = "#version " + "4" * 5000 + " core\nvoid main() {}\n"
    r = student.post("/api/submissions", json={"assignment": "ambient", "vertex_shader": version,
                                               "fragment_shader": version})
    assert r.status_code == 202, r.text
    detail = wait_done(student, r.json()["id"])
    assert detail["status"] == "invalid" and "is not supported" in detail["result"]["message"]
    assert len(detail["result"]["message"]) < 500


def test_instructor_may_submit_too(server):
    sid = submit(server.instructor, "ambient", "correct-pv227")
    detail = wait_done(server.instructor, sid)
    assert detail["status"] == "graded" and detail["student"] is None


def _bad(client, expected_status, **kwargs):
    r = client.post("/api/submissions", **kwargs)
    assert r.status_code == expected_status, r.text
    body = r.json()
    assert isinstance(body["detail"], str) and body["detail"]
    return body


def test_bad_input_is_a_4xx_that_names_the_problem(server, unique):
    student = server.client(new_student(server, unique()))
    good = {"assignment": "ambient", **shaders("ambient", "correct-pv227")}

    body = _bad(student, 413, json={**good, "vertex_shader": "x" * (64 * 1024 + 1)})
    assert body["field"] == "vertex_shader" and "65537 bytes" in body["detail"] and "65536" in body["detail"]

    body = _bad(student, 422, json={**good, "assignment": "ambiant"})
    assert body["field"] == "assignment" and "unknown assignment 'ambiant'" in body["detail"]
    assert "ambient" in body["detail"].split(":", 1)[1]  # says which ones exist

    body = _bad(student, 422, json={**good, "profile": "/etc/passwd"})  # never a path on the server
    assert body["field"] == "profile" and "unknown profile" in body["detail"]

    body = _bad(student, 422, json={"assignment": "ambient", "vertex_shader": good["vertex_shader"]})
    assert body["field"] == "fragment_shader" and "required" in body["detail"].lower()

    body = _bad(student, 422, json={**good, "extra": 1})
    assert body["field"] == "extra"

    bad_utf8 = good["fragment_shader"].encode()[:40] + b"\xff\xfe" + b"\nvoid main() {}\n"
    body = _bad(student, 422, data={"assignment": "ambient"},
                files={"vertex_shader": ("v.glsl", good["vertex_shader"].encode()),
                       "fragment_shader": ("f.glsl", bad_utf8)})
    assert body["field"] == "fragment_shader" and "not UTF-8" in body["detail"] and "0xff" in body["detail"]

    for text_field in ({"vertex_shader": ("v.glsl", good["vertex_shader"].encode())},  # multipart text part
                       None):  # url-encoded
        fields = {"assignment": b"ambient", "fragment_shader": bad_utf8}
        if text_field is None:
            body = _bad(student, 422, content=urlencode({**fields, "vertex_shader": good["vertex_shader"]}),
                        headers={"content-type": "application/x-www-form-urlencoded"})
        else:
            body = _bad(student, 422, data=fields, files=text_field)
        assert body["field"] == "fragment_shader" and "not UTF-8" in body["detail"] and "0xff" in body["detail"]
    body = _bad(student, 422, content=urlencode({**good, "assignment": b"amb\xe9ient"}),
                headers={"content-type": "application/x-www-form-urlencoded"})
    assert body["field"] == "assignment" and "not UTF-8" in body["detail"]
    form = {"assignment": "ambient", "vertex_shader": good["vertex_shader"],  # good UTF-8 in a text field stays
            "fragment_shader": good["fragment_shader"] + "// café ± ü\n"}
    r = student.post("/api/submissions", data=form)
    assert r.status_code == 202, r.text
    assert student.get(f"/api/submissions/{r.json()['id']}").json()["fragment_shader"] == form["fragment_shader"]

    lone_surrogate = json.dumps({**good, "vertex_shader": "#version 430 core\n\ud800"})  # valid JSON text
    body = _bad(student, 422, content=lone_surrogate, headers={"content-type": "application/json"})
    assert body["field"] == "vertex_shader" and "not UTF-8" in body["detail"]

    body = _bad(student, 422, json={**good, "vertex_shader": "#version 430 core\nvoid main() {}\0"})
    assert body["field"] == "vertex_shader" and "NUL" in body["detail"] and "line 2" in body["detail"]

    body = _bad(student, 422, data={"assignment": "ambient"}, files={"vertex_shader": ("v.glsl", b"x")})
    assert body["field"] == "fragment_shader" and "missing" in body["detail"]

    _bad(student, 400, content=b"{not json", headers={"content-type": "application/json"})
    _bad(student, 415, content=b"assignment=ambient", headers={"content-type": "text/plain"})
    body = _bad(student, 413, content=b"x" * (2 * 2**20), headers={"content-type": "application/json"})
    assert "request body" in body["detail"]
    chunks = (b"x" * 10_000 for _ in range(100))  # no Content-Length: counted while reading
    body = _bad(student, 413, content=chunks, headers={"content-type": "application/json"})
    assert "request body" in body["detail"]
    _bad(student, 400, content=b"[" * 100_000 + b"]" * 100_000, headers={"content-type": "application/json"})
    _bad(student, 422, json=[1, 2])

    body = _bad(server.client(), 401, json=good)
    assert "bearer token" in body["detail"]
    _bad(server.client("not-a-token"), 401, json=good)


@pytest.mark.parametrize("path", ["/api/submissions/nope", "/api/submissions/" + "0" * 32,
                                  "/api/submissions/%00", "/api/submissions/" + "0" * 32 + "/scenes/x/diff.png"])
def test_unknown_submission_is_404(server, path):
    r = server.instructor.get(path)
    assert r.status_code == 404 and "no submission" in r.json()["detail"]


def test_list_filters(server, unique):
    name = unique()
    student = server.client(new_student(server, name))
    graded = submit(student, "ambient", "correct-pv227")
    broken = submit(student, "phong-shading", "compile-error", profile="uniforms")
    for sid in (graded, broken):
        wait_done(student, sid)

    def ids(client, **params):
        r = client.get("/api/submissions", params=params)
        assert r.status_code == 200, r.text
        return [item["id"] for item in r.json()["items"]]

    assert ids(student) == [broken, graded]  # newest first
    assert ids(server.instructor, student=name) == [broken, graded]
    assert ids(server.instructor, student=name, status="graded") == [graded]
    assert ids(server.instructor, student=name, assignment="phong-shading") == [broken]
    assert ids(server.instructor, student=name, limit=1, offset=1) == [graded]
    page = server.instructor.get("/api/submissions", params={"student": name}).json()
    assert page["total"] == 2 and page["items"][0]["student"] == name
    assert server.instructor.get("/api/submissions", params={"status": "nope"}).status_code == 422


def test_queue_position_while_waiting(server, unique):
    student = server.client(new_student(server, unique()))
    ids = [submit(student, "ambient", "correct-pv227") for _ in range(4)]
    positions = [student.get(f"/api/submissions/{sid}").json() for sid in ids]
    queued = [d["queue_position"] for d in positions if d["status"] == "queued"]
    assert queued == sorted(queued) and all(p >= 0 for p in queued)
    assert all(d["queue_position"] is None for d in positions if d["status"] != "queued")
    for sid in ids:
        assert wait_done(student, sid)["status"] == "graded"


def test_result_json_is_plain_json(server, unique):
    """NaN output is scored, and its result is valid JSON (no NaN literals) through the API."""
    student = server.client(new_student(server, unique()))
    sid = submit(student, "ambient", "writes-nan", source_assignment="specular-phong")
    detail = wait_done(student, sid)
    assert detail["status"] == "graded" and detail["score"] < 100
    assert detail["result"]["scenes"][0]["metrics"]["nan_pixels"] > 0
    text = student.get(f"/api/submissions/{sid}").text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))


def test_concurrent_posts_are_all_accepted_and_finished(any_server):
    """More simultaneous requests than the database has pooled connections: none waits on a second one."""
    body = {"assignment": "ambient", "vertex_shader": "void main() {}", "fragment_shader": "void main() {}"}
    client = any_server.instructor
    with ThreadPoolExecutor(40) as pool:
        answers = list(pool.map(lambda _: client.post("/api/submissions", json=body), range(60)))
    assert [r.status_code for r in answers] == [202] * 60
    for r in answers:
        assert wait_done(client, r.json()["id"])["status"] == "invalid"
