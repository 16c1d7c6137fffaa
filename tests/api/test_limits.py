"""Limits: submissions per minute and pending submissions per student are 429s that say which limit."""

from __future__ import annotations

import socket
import time

import pytest

from ._server import INSTRUCTOR_TOKEN, Server, new_student, shaders, wait_done


@pytest.fixture(scope="module")
def strict(tmp_path_factory):
    with Server(tmp_path_factory.mktemp("limits") / "data", GRADER_WORKERS="1", GRADER_TIMEOUT_S="3",
                GRADER_MAX_PENDING_PER_STUDENT="2", GRADER_SUBMISSIONS_PER_MINUTE="4",
                GRADER_BODY_TIMEOUT_S="1") as s:
        yield s


def _post(client, **source):
    body = {"assignment": "ambient", "vertex_shader": "void main() {}", "fragment_shader": "void main() {}"}
    return client.post("/api/submissions", json={**body, **source})


def test_rate_limit(strict, unique):
    student = strict.client(new_student(strict, unique()))
    for _ in range(4):  # each one done before the next, so only the rate counts
        r = _post(student)
        assert r.status_code == 202
        wait_done(student, r.json()["id"])
    r = _post(student)
    assert r.status_code == 429
    assert "at most 4 per minute" in r.json()["detail"] and int(r.headers["retry-after"]) >= 1
    other = strict.client(new_student(strict, unique()))  # per student
    assert _post(other).status_code == 202
    assert _post(student, assignment="nope").status_code == 429  # refused before the body is read


def test_refused_posts_use_up_none_of_the_budget(strict, unique):
    student = strict.client(new_student(strict, unique()))
    for _ in range(10):  # malformed, unknown assignment, too large: each refused, none counted
        assert student.post("/api/submissions", content=b"{nope", headers={"content-type": "application/json"}
                            ).status_code == 400
        assert _post(student, assignment="nope").status_code == 422
        assert _post(student, vertex_shader="x" * 70_000).status_code == 413
    for _ in range(4):  # the whole budget is still there
        r = _post(student)
        assert r.status_code == 202, r.text
        wait_done(student, r.json()["id"])
    assert _post(student).status_code == 429


def test_pending_limit(strict, unique):
    student = strict.client(new_student(strict, unique()))
    loop = shaders("phong-shading", "infinite-loop")  # runs until the 3 s timeout: stays pending
    first, second = _post(student, **loop), _post(student, **loop)
    assert first.status_code == second.status_code == 202
    for _ in range(4):  # refused for the pending limit: the rate budget (4) is not used up by them
        r = _post(student)
        assert r.status_code == 429
        assert "2 submissions waiting" in r.json()["detail"] and "at most 2" in r.json()["detail"]
    assert strict.instructor.post("/api/submissions", json={"assignment": "ambient", **loop}).status_code == 202
    detail = wait_done(student, first.json()["id"], timeout_s=60)
    assert detail["status"] == "timeout" and "3.0 s" in detail["result"]["message"]


@pytest.mark.parametrize("path", ["/api/submissions", "/api/students"])
def test_a_body_that_stalls_halfway_is_answered_408_and_closed(strict, path):
    """Headers and half the announced body, then nothing: 408 after GRADER_BODY_TIMEOUT_S (1 s), connection
    closed; the server goes on answering."""
    head = (f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {INSTRUCTOR_TOKEN}\r\n"
            f"Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n").encode()
    with socket.create_connection(("127.0.0.1", strict.port), timeout=15) as sock:
        started = time.monotonic()
        sock.sendall(head + b'{"name": "' + b"x" * 490)
        answer = b""
        while chunk := sock.recv(65536):  # until the server closes the connection
            answer += chunk
        elapsed = time.monotonic() - started
    assert answer.startswith(b"HTTP/1.1 408"), answer
    assert b"stalled" in answer and 0.9 < elapsed < 10, (answer, elapsed)
    assert strict.client().get("/healthz").status_code == 200
