"""A class in the service: a CSV roster imported (added / skipped / invalid, by line and column; tokens once),
tokens revoked and reissued, students deactivated (cannot submit; their results stay), and the gradebook (best
or latest, JSON and CSV with formula-safe cells). Against a real server, on SQLite and on PostgreSQL."""

from __future__ import annotations

import csv
import io

from .._server import new_student, submit, wait_done


def _roster(prefix: str) -> str:
    return (f"id,name,email,seminar\n"
            f"{prefix}-1,{prefix} Jana Nováková,jana@example.org,A\n"
            f"{prefix}-2,\"{prefix} Novák, Petr\",,B\n"
            f"{prefix}-3,,x@example.org,B\n"
            f"{prefix}-4,{prefix} Eva,not-an-address,A\n"
            f"{prefix}-1,{prefix} Karel,,A\n")


def test_a_roster_is_imported_row_by_row_and_tokens_are_shown_once(any_server, unique):
    prefix = unique("roster")
    r = any_server.instructor.post("/api/students/import", content=_roster(prefix).encode(),
                                   headers={"content-type": "text/csv"})
    assert r.status_code == 200, r.text
    answer = r.json()
    assert [(a["line"], a["name"], a["external_id"], a["email"]) for a in answer["added"]] == [
        (2, f"{prefix} Jana Nováková", f"{prefix}-1", "jana@example.org"),
        (3, f"{prefix} Novák, Petr", f"{prefix}-2", None)]
    assert [(p["line"], p["field"]) for p in answer["invalid"]] == [(4, "name"), (5, "email"), (6, "id")]
    assert answer["invalid"][2]["detail"] == "the same id as line 2"
    assert answer["skipped"] == [] and answer["ignored_columns"] == ["seminar"]
    for added in answer["added"]:  # each token works, and signs in as that student
        me = any_server.client(added["token"]).get("/api/me").json()
        assert me == {"role": "student", "name": added["name"], "student_id": added["id"], "active": True}
    tokens = list(csv.DictReader(io.StringIO(answer["tokens_csv"])))
    assert [(t["student_id"], t["name"], t["token"]) for t in tokens] == [
        (str(a["id"]), a["name"], a["token"]) for a in answer["added"]]
    listed = {s["name"]: s for s in any_server.instructor.get("/api/students").json()}
    assert "token" not in listed[f"{prefix} Jana Nováková"]
    assert listed[f"{prefix} Jana Nováková"]["external_id"] == f"{prefix}-1"

    # the same roster again, as a file of a form: nothing added, the two rows skipped saying whose they are
    again = any_server.instructor.post("/api/students/import",
                                       files={"roster": ("class.csv", _roster(prefix).encode(), "text/csv")})
    assert again.status_code == 200, again.text
    assert again.json()["added"] == [] and [s["line"] for s in again.json()["skipped"]] == [2, 3]
    assert "exists already" in again.json()["skipped"][0]["reason"]
    assert again.json()["tokens_csv"].strip() == "student_id,external_id,name,email,token"


def test_a_file_that_is_not_a_roster_is_422_naming_the_line(any_server, unique):
    post = any_server.instructor.post
    for body, words in ((b"id,email\nx,y@z.cz\n", "line 1: the header (id, email) has no 'name' column"),
                        (b"name\nAda\nB\xe9la\n", "line 3: the roster is not UTF-8 text"),
                        (b"", "line 1: the roster is empty")):
        r = post("/api/students/import", content=body, headers={"content-type": "text/csv"})
        assert r.status_code == 422 and r.json()["detail"].startswith(words), r.text
    r = post("/api/students/import", json={"name": "x"})
    assert r.status_code == 415
    r = post("/api/students/import", files={"other": ("a.csv", b"name\nA\n", "text/csv")})
    assert r.status_code == 422 and r.json()["field"] == "roster"
    r = post("/api/students/import", content=b"name\n" + b"x" * 2**20, headers={"content-type": "text/csv"})
    assert r.status_code == 413, r.text
    r = post("/api/students/import", content=b"--nope\r\nbroken", headers={"content-type": "multipart/form-data"})
    assert r.status_code == 400, r.text
    student = any_server.client(new_student(any_server, unique("roster-outsider")))
    assert student.post("/api/students/import", content=b"name\nA\n",
                        headers={"content-type": "text/csv"}).status_code == 403


def test_a_revoked_token_stops_working_and_a_reissued_one_works(any_server, unique):
    r = any_server.instructor.post("/api/students", json={"name": unique("revoke"), "external_id": unique("uco"),
                                                          "email": "r@example.org"})
    assert r.status_code == 201, r.text
    student = r.json()
    assert (student["active"], student["has_token"]) == (True, True)
    revoked = any_server.instructor.delete(f"/api/students/{student['id']}/token")
    assert revoked.status_code == 200 and revoked.json()["has_token"] is False
    assert any_server.client(student["token"]).get("/api/me").status_code == 401
    reissued = any_server.instructor.post(f"/api/students/{student['id']}/token").json()
    assert reissued["has_token"] is True and reissued["token"] != student["token"]
    assert any_server.client(reissued["token"]).get("/api/me").json()["name"] == student["name"]
    assert any_server.client(student["token"]).get("/api/me").status_code == 401
    assert any_server.instructor.delete("/api/students/999999/token").status_code == 404
    dup = any_server.instructor.post("/api/students", json={"name": unique("other"),
                                                            "external_id": student["external_id"]})
    assert dup.status_code == 409 and dup.json()["field"] == "external_id"
    bad = any_server.instructor.post("/api/students", json={"name": unique(), "email": "nope"})
    assert bad.status_code == 422 and bad.json()["field"] == "email"


def test_gradebook_best_or_latest_and_a_deactivated_student_keeps_results_but_cannot_submit(any_server, unique):
    names = {key: unique(f"book-{key}") for key in ("ada", "bo", "cy")}
    names["ada"] = "=HYPERLINK(\"http://x\")" + names["ada"]  # a formula, as a name
    tokens = {key: new_student(any_server, name) for key, name in names.items()}
    ada, bo = any_server.client(tokens["ada"]), any_server.client(tokens["bo"])
    correct = wait_done(ada, submit(ada, "diffuse", "correct-uniforms", profile="uniforms"))
    wrong = wait_done(ada, submit(ada, "diffuse", "light-direction-reversed", profile="uniforms"))
    broken = wait_done(bo, submit(bo, "phong-shading", "compile-error"))
    assert (correct["score"], broken["status"]) == (100.0, "compile_error") and wrong["score"] < 50

    # deactivated: no more submissions (403, nothing queued), but their submissions and results stay readable
    ada_id = ada.get("/api/me").json()["student_id"]
    r = any_server.instructor.patch(f"/api/students/{ada_id}", json={"active": False})
    assert r.status_code == 200 and r.json()["active"] is False
    assert ada.get("/api/me").json()["active"] is False
    refused = ada.post("/api/submissions", json={"assignment": "ambient", "vertex_shader": "x", "fragment_shader": "y"})
    assert refused.status_code == 403 and "deactivated" in refused.json()["detail"], refused.text
    assert ada.get("/api/submissions").json()["total"] == 2
    assert ada.get(f"/api/submissions/{correct['id']}").json()["score"] == 100.0

    def rows(choice: str) -> dict:
        r = any_server.instructor.get("/api/gradebook", params={"choice": choice})
        assert r.status_code == 200, r.text
        book = r.json()
        offered = [a["name"] for a in any_server.client().get("/api/assignments").json()]
        assert book["choice"] == choice and book["assignments"] == offered  # no submission to another
        return {row["name"]: row for row in book["rows"] if row["name"] in names.values()}

    best, latest = rows("best"), rows("latest")
    assert best[names["ada"]]["active"] is False
    assert best[names["ada"]]["scores"]["diffuse"]["score"] == 100.0
    assert best[names["ada"]]["scores"]["diffuse"]["submission_id"] == correct["id"]
    assert best[names["ada"]]["scores"]["diffuse"]["submissions"] == 2
    assert latest[names["ada"]]["scores"]["diffuse"]["score"] == wrong["score"]
    assert best[names["bo"]]["scores"] == {"phong-shading": {**best[names["bo"]]["scores"]["phong-shading"],
                                                             "score": 0.0, "status": "compile_error"}}
    assert best[names["cy"]]["scores"] == {}

    r = any_server.instructor.get("/api/gradebook.csv", params={"choice": "latest"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert r.headers["content-disposition"].startswith('attachment; filename="gradebook-latest-')
    lines = list(csv.reader(io.StringIO(r.text)))
    header = lines[0]
    assert header[:5] == ["student_id", "external_id", "name", "email", "active"]
    assert header[5:] == any_server.instructor.get("/api/gradebook").json()["assignments"]
    by_name = {line[2]: dict(zip(header, line, strict=True)) for line in lines[1:]}
    assert "'" + names["ada"] in by_name  # the formula is shown as text, not run
    assert not any(cell.startswith(("=", "+", "-", "@")) for line in lines for cell in line)
    ada_row = by_name["'" + names["ada"]]
    assert (ada_row["active"], float(ada_row["diffuse"]), ada_row["ambient"]) == ("false", wrong["score"], "")
    assert float(by_name[names["bo"]]["phong-shading"]) == 0.0

    student_view = bo.get("/api/gradebook")
    assert student_view.status_code == 403
    assert any_server.instructor.get("/api/gradebook", params={"choice": "worst"}).status_code == 422
    any_server.instructor.patch(f"/api/students/{ada_id}", json={"active": True})
    assert wait_done(ada, submit(ada, "ambient", "correct-pv227"))["score"] == 100.0  # active again
