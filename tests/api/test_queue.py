"""The durable queue: claims are atomic, and a SIGKILLed server's queued and running submissions are all graded
exactly once after a restart (one result row each), on SQLite and on PostgreSQL."""

from __future__ import annotations

import threading
import time
import uuid
from collections import Counter
from pathlib import Path

import pytest
from sqlalchemy import func, select

from grader.service.config import Settings
from grader.service.db import Database
from grader.service.models import ImageFile, Result, Submission
from grader.service.queue import GradingQueue
from grader.service.storage import ImageStore

from ._server import Server, new_student, submit, wait_done


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"  # a zombie is dead
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path):
    if request.param == "sqlite":
        return None, f"sqlite:///{tmp_path / 'data' / 'grader.db'}"
    url = request.getfixturevalue("postgres").fresh_database(f"q_{uuid.uuid4().hex[:12]}")
    return url, url


def test_concurrent_claims_take_each_submission_once(database_url, tmp_path):
    _, url = database_url
    db = Database(url)
    db.create_all()
    with db.write() as s:
        s.add_all(Submission(id=uuid.uuid4().hex, assignment="ambient", profile="pv227", vertex_source="",
                             fragment_source="", vertex_name="v", fragment_name="f") for _ in range(40))
    queue = GradingQueue(Settings(data_dir=tmp_path), db, ImageStore(tmp_path))  # not started: no workers
    claimed: list[str] = []
    barrier = threading.Barrier(6)

    def claim_all() -> None:
        barrier.wait()
        while (claim := queue._claim()) is not None:
            claimed.append(claim.id)

    threads = [threading.Thread(target=claim_all) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(claimed) == 40 and max(Counter(claimed).values()) == 1
    with db.session() as s:
        assert s.scalar(select(func.count()).where(Submission.status == "running")) == 40
        assert set(s.scalars(select(Submission.attempts))) == {1}
    db.dispose()


def test_sigkill_with_queued_and_running_then_restart_grades_all_exactly_once(database_url, tmp_path, unique):
    server_url, url = database_url
    data = tmp_path / "data"
    settings = {"GRADER_WORKERS": "1", "GRADER_TIMEOUT_S": "4", "GRADER_MAX_PENDING_PER_STUDENT": "10"}
    server = Server(data, database_url=server_url, **settings).start()
    try:
        token = new_student(server, unique())
        student = server.client(token)
        slow = submit(student, "ambient", "infinite-loop", source_assignment="phong-shading")  # 4 s: timeout
        quick = [submit(student, "ambient", "correct-pv227") for _ in range(3)]
        deadline = time.monotonic() + 30
        while student.get(f"/api/submissions/{slow}").json()["status"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        workers = _children(server.process.pid)
        assert workers  # the sandboxed worker processes
        server.kill()
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in workers):  # they die with the server (PR_SET_PDEATHSIG)
            assert time.monotonic() < deadline, "sandbox workers outlived the SIGKILLed server"
            time.sleep(0.05)
    finally:
        server.stop()

    db = Database(url)
    with db.session() as s:
        statuses = dict(s.execute(select(Submission.id, Submission.status)).all())
    assert statuses[slow] == "running" and all(statuses[q] == "queued" for q in quick)

    with Server(data, database_url=server_url, **settings) as restarted:
        client = restarted.client(token)
        done = {sid: wait_done(client, sid, timeout_s=90) for sid in [slow, *quick]}
        assert "requeued 1 submission" in restarted.output(tail=None)
    assert done[slow]["status"] == "timeout" and done[slow]["attempts"] == 2
    for sid in quick:
        assert done[sid]["status"] == "graded" and done[sid]["score"] == 100.0 and done[sid]["attempts"] == 1
    with db.session() as s:
        per_submission = Counter(s.scalars(select(Result.submission_id)))
        assert per_submission == Counter({sid: 1 for sid in [slow, *quick]})
        assert s.scalar(select(func.count()).where(Submission.status.in_(("queued", "running")))) == 0
        images = s.execute(select(ImageFile.submission_id, ImageFile.scene, ImageFile.kind)).all()
        assert len(images) == len(set(images)) == 3 * 2 * 3  # 3 graded x 2 scenes x 3 kinds (flip: on demand)
    db.dispose()


def test_graceful_stop_puts_the_running_submission_back_in_the_queue(tmp_path, unique):
    """SIGTERM while grading: the interrupted submission is queued again (not `crashed`), its attempt undone."""
    server = Server(tmp_path / "data", GRADER_WORKERS="1", GRADER_TIMEOUT_S="30").start()
    try:
        student = server.client(new_student(server, unique()))
        slow = submit(student, "ambient", "infinite-loop", source_assignment="phong-shading")
        deadline = time.monotonic() + 30
        while student.get(f"/api/submissions/{slow}").json()["status"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        server.stop()
    assert "Application shutdown complete" in server.output()  # (uvicorn then re-raises the SIGTERM)
    db = Database(f"sqlite:///{tmp_path / 'data' / 'grader.db'}")
    with db.session() as s:
        sub = s.get(Submission, slow)
        assert (sub.status, sub.attempts) == ("queued", 0)
        assert s.scalar(select(func.count()).select_from(Result)) == 0
    db.dispose()


def test_one_students_looping_submissions_do_not_starve_another_student(tmp_path, unique):
    """Fair order: with one worker, a student's three looping submissions (each a timeout) and then another
    student's quick one: the quick one is graded right after the first loop, before the looping student's
    second (first in, first out would make it wait for all three)."""
    server = Server(tmp_path / "data", GRADER_WORKERS="1", GRADER_TIMEOUT_S="5",
                    GRADER_MAX_PENDING_PER_STUDENT="10").start()
    try:
        looper = server.client(new_student(server, unique()))
        loops = [submit(looper, "ambient", "infinite-loop", source_assignment="phong-shading") for _ in range(3)]
        deadline = time.monotonic() + 30
        while looper.get(f"/api/submissions/{loops[0]}").json()["status"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        other = server.client(new_student(server, unique()))
        quick = wait_done(other, submit(other, "ambient", "correct-pv227"), timeout_s=60)
        assert quick["status"] == "graded" and quick["score"] == 100.0
        first, second, third = (looper.get(f"/api/submissions/{sid}").json() for sid in loops)
        assert first["status"] == "timeout"
        for later in (second, third):  # not claimed before the quick one was (claimed_at is an ISO time)
            assert later["claimed_at"] is None or later["claimed_at"] > quick["claimed_at"]
        assert second["status"] in ("queued", "running") and third["status"] == "queued"
    finally:
        server.stop()
