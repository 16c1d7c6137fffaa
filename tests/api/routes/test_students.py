"""Students: created by the instructor (API), tokens shown once and stored hashed, replaceable."""

from __future__ import annotations

import hashlib
import sqlite3

from .._server import new_student


def test_create_list_and_replace_token(server, unique):
    name = unique()
    r = server.instructor.post("/api/students", json={"name": f"  {name} "})
    assert r.status_code == 201
    created = r.json()
    assert created["name"] == name and len(created["token"]) >= 40

    assert server.client(created["token"]).get("/api/me").json() == {"role": "student", "name": name,
                                                                      "student_id": created["id"], "active": True}
    listed = server.instructor.get("/api/students").json()
    assert {"id": created["id"], "name": name} in [{"id": s["id"], "name": s["name"]} for s in listed]
    assert all("token" not in s for s in listed)

    dup = server.instructor.post("/api/students", json={"name": name})
    assert dup.status_code == 409 and dup.json()["field"] == "name"

    r = server.instructor.post(f"/api/students/{created['id']}/token")
    assert r.status_code == 200
    new_token = r.json()["token"]
    assert new_token != created["token"]
    assert server.client(created["token"]).get("/api/me").status_code == 401
    assert server.client(new_token).get("/api/me").json()["name"] == name
    assert server.instructor.post("/api/students/999999/token").status_code == 404


def test_tokens_are_stored_hashed(server, unique):
    name = unique()
    token = new_student(server, name)
    with sqlite3.connect(server.data_dir / "grader.db") as db:
        (stored,) = db.execute("SELECT token_hash FROM students WHERE name = ?", (name,)).fetchone()
    assert stored == hashlib.sha256(token.encode()).hexdigest() and token not in stored


def test_bad_names_are_422(server):
    for name in ("", "   ", "a\x00b", "tab\there", "x" * 101):
        r = server.instructor.post("/api/students", json={"name": name})
        assert r.status_code == 422, (name, r.text)
        assert r.json()["field"] == "name"


def test_malformed_and_oversized_bodies_are_400_and_413(server):
    """As POST /api/submissions answers them (docs/service.md, Bad input)."""
    post = server.instructor.post
    r = post("/api/students", content=b'{"name": "x"', headers={"content-type": "application/json"})
    assert r.status_code == 400 and "not valid JSON" in r.json()["detail"], r.text
    chunks = (b" " * 100_000 for _ in range(10))  # 1 MB, no Content-Length: counted while reading
    r = post("/api/students", content=chunks, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "request body" in r.json()["detail"], r.text
    r = post("/api/students", content=b" " * 2**20 + b"{}", headers={"content-type": "application/json"})
    assert r.status_code == 413, r.text
    assert post("/api/students", json={"nom": "x"}).status_code == 422  # well-formed but wrong: still 422
