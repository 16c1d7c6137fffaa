"""Scale-out mode with the real parts (docs/scaling.md): Debian's redis-server as the broker, a throwaway
PostgreSQL cluster, `grader serve` processes that only queue and `grader worker` processes with data folders of
their own (images in the database: no shared disk). Every submission is graded exactly once and its images are
served by the API, whatever dies: a worker SIGKILLed mid-grade, the API killed between commit and publish, the
broker restarted (even without its data). Leases: a second API process does not requeue running work."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
import uuid
from collections import Counter
from datetime import timedelta
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select

from grader.service.config import Settings
from grader.service.db import Database
from grader.service.migrate import prepare_database
from grader.service.models import ImageBlob, ImageFile, Result, Submission, utcnow
from grader.service.scaleout import Publisher, Sweeper, celery_app

from ._redis import RedisServer
from ._server import FINAL, GRADER, REPO, Server, new_student, submit, wait_done

#: Small leases and sweeps so that recovery takes seconds; no diagnosis or model report (cheaper grades: these
#: tests are about the queue, not the verdicts).
FAST = {"GRADER_LEASE_S": "3", "GRADER_SWEEP_S": "0.5", "GRADER_PUBLISH_GRACE_S": "1", "GRADER_TIMEOUT_S": "20",
        "GRADER_DIAGNOSE": "false", "GRADER_MATCH_MODEL": "false",
        "GRADER_IMAGE_STORE": "database", "GRADER_MAX_PENDING_PER_STUDENT": "100",
        "GRADER_SUBMISSIONS_PER_MINUTE": "1000"}


class Worker:
    """A `grader worker` subprocess with a data folder of its own."""

    def __init__(self, data_dir: Path, env: dict[str, str]) -> None:
        self.data_dir = data_dir
        self.env = {"GRADER_DATA_DIR": str(data_dir), "GRADER_WORKERS": "1", **env}
        self.log_path = data_dir.parent / f"{data_dir.name}-worker.log"
        self.process: subprocess.Popen | None = None

    def start(self) -> Worker:
        env = {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")} | self.env
        self.log = open(self.log_path, "ab")
        self.process = subprocess.Popen([str(GRADER), "worker"], env=env, stdout=self.log,
                                        stderr=subprocess.STDOUT, cwd=REPO)
        return self

    @property
    def claim_prefix(self) -> str:
        assert self.process is not None
        return f"{socket.gethostname()}:{self.process.pid}/"

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.kill()
        if self.process is not None:
            self.log.close()
            self.process = None


@pytest.fixture()
def redis():
    server = RedisServer().start()
    yield server
    server.close()


@pytest.fixture()
def pg_url(postgres):
    return postgres.fresh_database(f"s_{uuid.uuid4().hex[:12]}")


def _env(redis: RedisServer, pg_url: str, **extra: str) -> dict[str, str]:
    return {**FAST, "GRADER_BROKER_URL": redis.url, "GRADER_DATABASE_URL": pg_url, **extra}


def _wait_health(server: Server, *, nodes: int, timeout_s: float = 60) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        health = server.client().get("/healthz").json()
        if health["worker_nodes"] == nodes and health["broker"] == "ok":
            return health
        assert time.monotonic() < deadline, f"workers did not come up: {health}"
        time.sleep(0.2)


def _wait_all(client: httpx.Client, ids: list[str], timeout_s: float) -> dict[str, dict]:
    deadline = time.monotonic() + timeout_s
    done: dict[str, dict] = {}
    while len(done) < len(ids):
        for sid in ids:
            if sid not in done:
                detail = client.get(f"/api/submissions/{sid}").json()
                if detail["status"] in FINAL:
                    done[sid] = detail
        assert time.monotonic() < deadline, f"{len(ids) - len(done)} of {len(ids)} not graded in {timeout_s} s"
        time.sleep(0.2)
    return done


def _results_once(url: str, ids: list[str]) -> None:
    """Exactly one result row per submission, none pending, images in the database (none on any disk)."""
    db = Database(url)
    try:
        with db.session() as s:
            assert Counter(s.scalars(select(Result.submission_id))) == Counter({sid: 1 for sid in ids})
            assert s.scalar(select(func.count()).where(Submission.status.in_(("queued", "running")))) == 0
            paths = list(s.scalars(select(ImageFile.path)))
            assert paths and all(p.startswith("db:") for p in paths)
            assert s.scalar(select(func.count()).select_from(ImageBlob)) == len(paths)
    finally:
        db.dispose()


def test_two_workers_one_sigkilled_mid_grade_every_submission_graded_once_and_served(redis, pg_url, tmp_path,
                                                                                    unique):
    env = _env(redis, pg_url)
    with Server(tmp_path / "api", **env) as api:
        workers = [Worker(tmp_path / f"worker{i}", env).start() for i in (1, 2)]
        try:
            assert _wait_health(api, nodes=2)["workers"] == 2
            tokens = [new_student(api, unique()) for _ in range(5)]
            ids = [submit(api.client(tokens[i % 5]), "ambient", "correct-pv227") for i in range(50)]
            db = Database(pg_url)
            victim = workers[0]
            assert victim.process is not None
            deadline = time.monotonic() + 60

            def victims_running() -> int | None:
                with db.session() as s:
                    return s.scalar(select(Submission.id).where(
                        Submission.status == "running", Submission.claimed_by.startswith(victim.claim_prefix)))

            while True:  # SIGKILL the first worker while it grades one
                if victims_running() is not None:
                    # stopped first, so that it cannot finish that grade between the look and the kill (a warm
                    # worker grades this one in tens of ms); a commit already sent lands meanwhile
                    victim.process.send_signal(signal.SIGSTOP)
                    time.sleep(0.3)
                    running = victims_running()
                    if running is not None:
                        break
                    victim.process.send_signal(signal.SIGCONT)  # between two grades: again
                assert time.monotonic() < deadline, "the first worker never took a submission"
                time.sleep(0.01)
            victim.kill()
            done = _wait_all(api.instructor, ids, timeout_s=150)
            db.dispose()
            deadline = time.monotonic() + 20
            while "grader_worker_nodes 1.0" not in (metrics := api.client().get("/metrics").text):  # every 1 s here
                assert time.monotonic() < deadline, metrics
                time.sleep(0.5)
            assert 'grader_results_total{status="graded"} 50.0' in metrics
        finally:
            for worker in workers:
                worker.stop()
        assert all(d["status"] == "graded" and d["score"] == 100.0 for d in done.values())
        assert done[running]["attempts"] == 2  # the interrupted attempt, then the other worker's
        # requeued by a sweeper: the API's or the surviving worker's, whichever came first
        assert "grading lease ran out" in api.output(tail=None) + workers[1].output()
        for sid, detail in done.items():  # every submission's images, from the database through the API
            url = detail["result"]["scenes"][0]["images"]["student"]
            r = api.instructor.get(url)
            assert r.status_code == 200 and r.content.startswith(b"\x89PNG"), (sid, r.status_code)
        assert not list((tmp_path / "worker2").rglob("*.png"))  # no shared disk: nothing on the workers' own
    _results_once(pg_url, ids)


def test_api_killed_between_commit_and_publish_loses_nothing(redis, pg_url, tmp_path, unique):
    """The broker is down, so the first API commits three submissions and cannot publish them; it is SIGKILLed.
    Two new API processes start at once (neither requeues the other's work) and their sweepers publish them."""
    env = _env(redis, pg_url)
    first = Server(tmp_path / "api1", **env).start()
    try:
        token = new_student(first, unique())
        redis.stop()
        ids = [submit(first.client(token), "ambient", "correct-pv227") for _ in range(3)]
        deadline = time.monotonic() + 20
        while (health := first.client().get("/healthz").json())["broker"] != "unreachable":  # refreshed every 1 s here
            assert time.monotonic() < deadline, health
            time.sleep(0.5)
        assert health["status"] == "degraded" and health["queued"] == 3
        assert "could not publish submission" in first.output()
        first.kill()
    finally:
        first.stop()
    redis.start()
    worker = Worker(tmp_path / "worker", env).start()
    try:
        with Server(tmp_path / "api2", **env) as second, Server(tmp_path / "api3", **env) as third:
            done = _wait_all(second.client(token), ids, timeout_s=90)
            assert all(d["status"] == "graded" and d["attempts"] == 1 for d in done.values())
            assert third.client(token).get(done[ids[0]]["result"]["scenes"][0]["images"]["diff"]).status_code == 200
    finally:
        worker.stop()
    _results_once(pg_url, ids)


def test_broker_restart_without_its_data_loses_nothing(redis, pg_url, tmp_path, unique):
    """Redis SIGKILLed and started again empty (the worst case: no append-only file) while submissions wait:
    the sweeper publishes the submissions whose tasks were lost once the broker's queue is empty."""
    env = _env(redis, pg_url)
    with Server(tmp_path / "api", **env) as api:
        worker = Worker(tmp_path / "worker", env).start()
        try:
            _wait_health(api, nodes=1)
            token = new_student(api, unique())
            first = submit(api.client(token), "ambient", "correct-pv227")
            wait_done(api.client(token), first, timeout_s=60)
            worker.stop()  # the tasks of the next ones wait in the broker ...
            ids = [submit(api.client(token), "ambient", "correct-pv227") for _ in range(6)]
            assert redis.queue_length() == 6
            redis.kill_and_wipe()  # ... and are lost with it
            redis.start()
            worker = Worker(tmp_path / "worker", env).start()
            done = _wait_all(api.client(token), ids, timeout_s=90)
            # the sweeper of the API or of the worker (each process runs one) published them again
            assert "whose tasks the broker lost" in api.output(tail=None) + worker.output()
        finally:
            worker.stop()
    assert all(d["status"] == "graded" for d in done.values())
    _results_once(pg_url, [first, *ids])


def test_scale_out_keeps_fair_order_across_students(redis, pg_url, tmp_path, unique):
    """One worker, one grade at a time: a student's two looping submissions (each a timeout), then another
    student's quick one, which is graded right after the first loop, not after both (tasks claim in the fair
    order, not the broker's)."""
    env = _env(redis, pg_url, GRADER_TIMEOUT_S="5")
    with Server(tmp_path / "api", **env) as api:
        looper = api.client(new_student(api, unique()))
        other = api.client(new_student(api, unique()))
        loops = [submit(looper, "ambient", "infinite-loop", source_assignment="phong-shading") for _ in range(2)]
        quick = submit(other, "ambient", "correct-pv227")
        worker = Worker(tmp_path / "worker", env).start()
        try:
            done = {sid: wait_done(api.instructor, sid, timeout_s=90) for sid in [quick, *loops]}
        finally:
            worker.stop()
    assert [done[sid]["status"] for sid in loops] == ["timeout"] * 2 and done[quick]["status"] == "graded"
    finished = sorted(done, key=lambda sid: done[sid]["finished_at"])
    assert finished.index(quick) == 1, finished


def test_a_sweeper_requeues_only_expired_leases_and_publishes_only_what_is_unpublished(redis, pg_url):
    """Start-up of another API process requeues nothing that is still being graded: only a lease that ran out."""
    settings = Settings(broker_url=redis.url, database_url=pg_url, lease_s=3, publish_grace_s=1)
    db = Database(pg_url)
    prepare_database(db)
    now = utcnow()

    def row(sid: str, status: str, **columns) -> Submission:
        return Submission(id=sid, assignment="ambient", profile="pv227", vertex_source="", fragment_source="",
                          vertex_name="v", fragment_name="f", status=status, **columns)

    ids = {name: uuid.uuid4().hex for name in ("live", "expired", "fresh", "unpublished", "published")}
    with db.write() as s:
        s.add_all([row(ids["live"], "running", attempts=1, lease_until=now + timedelta(seconds=30)),
                   row(ids["expired"], "running", attempts=1, lease_until=now - timedelta(seconds=1)),
                   row(ids["fresh"], "queued"),  # committed just now: the API is publishing it
                   row(ids["unpublished"], "queued", created_at=now - timedelta(seconds=5)),
                   row(ids["published"], "queued", created_at=now - timedelta(seconds=5), published_at=now)])
    app = celery_app(settings)
    try:
        sweeper = Sweeper(settings, db, Publisher(app, db))
        assert sweeper.sweep() == {"requeued": 1, "published": 2, "republished": 0}
        with db.session() as s:
            status = dict(s.execute(select(Submission.id, Submission.status)).all())
            published = dict(s.execute(select(Submission.id, Submission.published_at)).all())
        assert status[ids["live"]] == "running" and status[ids["expired"]] == "queued"
        assert published[ids["expired"]] is not None and published[ids["unpublished"]] is not None
        assert published[ids["fresh"]] is None
        assert redis.queue_length() == 2
        assert sweeper.sweep() == {"requeued": 0, "published": 0, "republished": 0}  # nothing twice
    finally:
        app.close()
        db.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def any_url(request, tmp_path):
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'grader.db'}"
    return request.getfixturevalue("postgres").fresh_database(f"u_{uuid.uuid4().hex[:12]}")


def test_revision_0003_upgrades_a_0001_database_keeping_its_rows(any_url):
    """0001 -> 0003 adds submissions.lease_until and .published_at (NULL for the rows there: a running claim of an
    older server counts as expired), the index on finished_at and the image_blobs table; the rows stay."""
    from alembic import command
    from sqlalchemy import inspect, text

    from grader.service.migrate import alembic_config, migration_transaction

    db = Database(any_url)
    try:
        with migration_transaction(db) as connection:
            command.upgrade(alembic_config(connection), "0001")
            connection.execute(text(
                "INSERT INTO submissions (id, assignment, profile, vertex_source, fragment_source, vertex_name, "
                "fragment_name, status, attempts, created_at) VALUES ('a1', 'ambient', 'pv227', 'v', 'f', 'v', 'f', "
                "'running', 1, '2026-12-01 10:00:00')"))
        state = prepare_database(db)
        assert (state.before, state.after, state.action) == ("0001", "0003", "upgraded")
        with db.engine.connect() as connection:
            inspector = inspect(connection)
            columns = {c["name"]: c for c in inspector.get_columns("submissions")}
            assert columns["lease_until"]["nullable"] and columns["published_at"]["nullable"]
            assert "ix_submissions_finished" in {ix["name"] for ix in inspector.get_indexes("submissions")}
            assert {c["name"] for c in inspector.get_columns("image_blobs")} == {"path", "data"}
        with db.session() as s:
            sub = s.get(Submission, "a1")
            assert (sub.status, sub.attempts, sub.lease_until, sub.published_at) == ("running", 1, None, None)
    finally:
        db.dispose()
