"""Access control: a student reads only their own submissions; hidden scenes give a student one pass/fail bit
(no name, metrics, diagnosis, notes, images or scene parameters); the instructor sees everything."""

from __future__ import annotations

from ._server import new_student, submit, wait_done


def test_student_sees_only_own_submissions(server, unique):
    a_name, b_name = unique("a"), unique("b")
    a = server.client(new_student(server, a_name))
    b = server.client(new_student(server, b_name))
    a_id = submit(a, "ambient", "correct-pv227")
    b_id = submit(b, "ambient", "correct-uniforms", profile="uniforms")
    a_detail = wait_done(a, a_id)
    wait_done(b, b_id)
    image = next(s for s in a_detail["result"]["scenes"] if s["visibility"] == "visible")["images"]["student"]

    assert b.get(f"/api/submissions/{a_id}").status_code == 404  # not 403: B does not learn it exists
    assert b.get(image).status_code == 404
    assert [i["id"] for i in b.get("/api/submissions").json()["items"]] == [b_id]
    assert [i["id"] for i in b.get("/api/submissions", params={"student": a_name}).json()["items"]] == []
    assert a.get(image).status_code == 200

    everyone = server.instructor.get("/api/submissions", params={"limit": 500}).json()["items"]
    assert {a_id, b_id} <= {i["id"] for i in everyone}
    assert server.instructor.get(f"/api/submissions/{b_id}").json()["student"] == b_name
    assert server.instructor.get(image).status_code == 200


def test_hidden_scenes_give_students_one_pass_fail_bit_by_default(server, unique):
    student = server.client(new_student(server, unique()))
    sid = submit(student, "ambient", "correct-pv227")
    mine = wait_done(student, sid)["result"]
    full = server.instructor.get(f"/api/submissions/{sid}").json()["result"]

    hidden_full = [s for s in full["scenes"] if s["visibility"] == "hidden"]
    assert [s["name"] for s in hidden_full] == ["ambient-pawns"]
    assert [s["visibility"] for s in mine["scenes"]] == ["visible"]  # the default choice: pass_fail
    assert mine["hidden"] == {"view": "pass_fail", "chosen": "pass_fail", "release_at": None, "scenes": 1,
                              "pass_score": 100.0, "passed": True}
    assert hidden_full[0]["metrics"]["pixels_compared"] > 0 and set(hidden_full[0]["images"]) >= {"reference"}
    assert "ambient-pawns" not in student.get(f"/api/submissions/{sid}").text
    assert mine["score"] == full["visible"]["score"] == full["score"] == 100.0

    for kind in ("reference", "student", "diff", "flip"):
        url = f"/api/submissions/{sid}/scenes/ambient-pawns/{kind}.png"
        assert student.get(url).status_code == 404
        assert server.instructor.get(url).status_code == 200


def test_hidden_scene_parameters_are_not_in_the_assignment(server, unique):
    student = server.client(new_student(server, unique()))
    for client in (student, server.client()):  # a student, and nobody
        r = client.get("/api/assignments/ambient")
        assert r.status_code == 200
        data = r.json()
        assert [s["name"] for s in data["scenes"]] == ["ambient-spheres"]
        assert data["visible_scenes"] == 1 and data["hidden_scenes"] == 1
        assert data["conventions"] == {}  # the lecture's formulas
        assert "ambient-pawns" not in r.text and "pawn" not in r.text
    everything = server.instructor.get("/api/assignments/ambient").json()
    assert {s["name"]: s["visibility"] for s in everything["scenes"]} == {"ambient-spheres": "visible",
                                                                          "ambient-pawns": "hidden"}
    assert everything["scenes"][1]["parameters"]["objects"]


def test_only_the_instructor_manages_students(server, unique):
    student = server.client(new_student(server, unique()))
    assert student.post("/api/students", json={"name": unique()}).status_code == 403
    assert student.get("/api/students").status_code == 403
    assert server.client().get("/api/students").status_code == 401
    assert student.get("/api/me").json()["role"] == "student"
    assert server.instructor.get("/api/me").json() == {"role": "instructor", "name": None, "student_id": None}
