"""Scale-out mode (GRADER_BROKER_URL set): the API only queues; `grader worker` processes on any machine that
reaches the broker (Redis), the database (PostgreSQL) and the image store grade (docs/scaling.md).

The database stays the record; the broker only carries tokens that say "a submission is waiting":

- The API commits a submission (`queued`, `published_at` NULL) and answers; a thread of its own then publishes a
  `grader.grade` task naming it and sets `published_at`. A submission committed but never published (the API
  died in between, or the broker was down) is published by the sweeper once it is GRADER_PUBLISH_GRACE_S old.
- A task does not grade the submission it names: it claims the next one in the embedded queue's fair order
  (grader.service.queue: the student whose grading started least recently first) with the same compare-and-set,
  so fair scheduling holds across all workers. Each queued submission was published once, each task takes at
  most one, so there are never fewer tokens than queued submissions; a token that finds nothing queued is a
  no-op.
- A claim holds a lease (`lease_until`), renewed by the grading process every third of GRADER_LEASE_S. The
  sweeper (in every API process and every worker, every GRADER_SWEEP_S) queues again, and publishes, every
  `running` submission whose lease ran out (its worker was SIGKILLed, lost power, lost the network): work still
  going on is never requeued, so any number of API processes can run at once.
- Tasks are acknowledged late (`task_acks_late`) and rejected back to the broker when their worker process is
  lost (`task_reject_on_worker_lost`); Redis redelivers an unacknowledged task after the visibility timeout.
  A redelivered or duplicate token can only claim a `queued` submission, and a result is stored only while the
  claim is current (`status = 'running' AND attempts = <claim>`, one result row per submission): never two
  results.
- Tokens lost with the broker (a Redis restarted without its data): when the broker's queue is empty but a
  submission has waited a whole lease since it was published, the sweeper publishes it again.

Celery runs in each `grader worker` with its `threads` pool of GRADER_WORKERS threads feeding a sandbox
WorkerPool of as many processes (grader.sandbox.pool: the time limit, memory limit and crash isolation as in
the embedded server; each sandbox process holds its own GL context). Not Celery's prefork pool: the sandbox
already isolates every grade in a process of its own, and prefork would add a third layer of processes made by
fork() (each with its own sandbox pool, so twice the processes and memory) whose deaths Celery and the sandbox
would both handle.
"""

from __future__ import annotations

import logging
import os
import queue
import socket
import threading
import time
from datetime import timedelta
from typing import Any, Literal

from celery import Celery
from sqlalchemy import exists, or_, select, update

from grader.service.config import Settings
from grader.service.db import Database
from grader.service.models import Submission, utcnow
from grader.service.queue import GradingQueue, _rowcount
from grader.service.storage import ImageStore

log = logging.getLogger("grader.service.scaleout")

TASK = "grader.grade"
QUEUE = "grader"
#: Seconds between refreshes of what /healthz and /metrics report of the broker and the workers (at most; twice
#: GRADER_SWEEP_S when that is shorter).
MONITOR_S = 5.0
#: Seconds the broker may take to answer (a publish, a ping); the sweeper takes over after that.
BROKER_TIMEOUT_S = 2.0
_SWEEP_BATCH = 200


def visibility_timeout_s(settings: Settings) -> float:
    """Seconds Redis waits for an unacknowledged task before it redelivers it: longer than a grade may take
    (the student's GRADER_TIMEOUT_S plus the grader's own GRADER_GRADER_TIMEOUT_S) plus a lease, so a running
    task is rarely delivered twice (harmless when it is)."""
    return settings.timeout_s + settings.grader_timeout_s + 2 * settings.lease_s + 30


def celery_app(settings: Settings) -> Celery:
    """The Celery app of the broker GRADER_BROKER_URL names (the API publishes on it, workers consume)."""
    app = Celery("grader", broker=settings.broker_url, set_as_current=False)
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        task_ignore_result=True,
        task_default_queue=QUEUE,
        task_serializer="json",
        accept_content=["json"],
        worker_prefetch_multiplier=1,
        worker_hijack_root_logger=False,
        worker_redirect_stdouts=False,
        broker_connection_retry_on_startup=True,
        broker_connection_timeout=BROKER_TIMEOUT_S,
        broker_transport_options={"visibility_timeout": visibility_timeout_s(settings),
                                  "socket_timeout": BROKER_TIMEOUT_S, "socket_connect_timeout": BROKER_TIMEOUT_S},
        broker_pool_limit=10,
    )
    return app


class Publisher:
    """Hands committed submissions to the broker; `published_at` records it."""

    def __init__(self, app: Celery, db: Database) -> None:
        self.app = app
        self.db = db

    def publish(self, submission_id: str) -> bool:
        """Publish a task for a committed submission; False (logged) when the broker did not take it: the
        sweeper publishes it later."""
        try:
            self.app.send_task(TASK, args=[submission_id], queue=QUEUE, retry=False)
        except Exception as err:  # noqa: BLE001 - kombu's and redis' connection errors have no common base
            log.warning("could not publish submission %s (%s); the sweeper will", submission_id, err,
                        extra={"submission_id": submission_id})
            return False
        try:
            with self.db.write() as s:
                s.execute(update(Submission).where(Submission.id == submission_id, Submission.status == "queued")
                          .values(published_at=utcnow()).execution_options(synchronize_session=False))
        except Exception:  # noqa: BLE001 - published all the same; at worst the sweeper publishes it again
            log.exception("could not record the publication of %s", submission_id,
                          extra={"submission_id": submission_id})
        return True

    def queue_length(self) -> int | None:
        """Tasks waiting in the broker's queue (not those workers hold); None when the broker does not answer."""
        try:
            with self.app.connection_for_read() as connection:
                connection.ensure_connection(max_retries=1, timeout=BROKER_TIMEOUT_S)
                channel = connection.default_channel
                try:
                    return int(channel.queue_declare(queue=QUEUE, passive=True).message_count)
                except Exception:  # noqa: BLE001 - the queue is not declared (yet, or again): nothing in it
                    return 0
        except Exception:  # noqa: BLE001
            return None


class _Background:
    """A daemon thread that runs `_run` until `stop()` (which sets `_stopping` and waits for it)."""

    thread_name = "grader-background"

    def __init__(self) -> None:
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(10)

    def _run(self) -> None:
        raise NotImplementedError


class Sweeper(_Background):
    """Every GRADER_SWEEP_S: expired leases back to the queue, never-published submissions published, tokens
    lost with the broker replaced. Every step is a compare-and-set, so sweepers in many processes agree."""

    thread_name = "grader-sweeper"

    def __init__(self, settings: Settings, db: Database, publisher: Publisher) -> None:
        self.settings = settings
        self.db = db
        self.publisher = publisher
        super().__init__()

    def _run(self) -> None:
        while not self._stopping.wait(self.settings.sweep_s):
            try:
                self.sweep()
            except Exception:  # noqa: BLE001 - e.g. the database is briefly unreachable: next round
                log.exception("sweeper round failed")

    def sweep(self) -> dict[str, int]:
        """One round; how many submissions each step handled."""
        return {"requeued": self.requeue_expired(), "published": self.publish_unpublished(),
                "republished": self.republish_lost()}

    def requeue_expired(self) -> int:
        now = utcnow()
        expired = or_(Submission.lease_until < now, Submission.lease_until.is_(None))
        with self.db.session() as s:
            ids = list(s.scalars(select(Submission.id).where(Submission.status == "running", expired)
                                 .limit(_SWEEP_BATCH)))
        requeued = 0
        for sid in ids:
            with self.db.write() as s:
                taken = _rowcount(s.execute(
                    update(Submission).where(Submission.id == sid, Submission.status == "running", expired)
                    .values(status="queued", claimed_by=None, lease_until=None, published_at=None)
                    .execution_options(synchronize_session=False)))
            if taken:
                requeued += 1
                log.warning("submission %s: its grading lease ran out (the worker is gone); queued again", sid,
                            extra={"submission_id": sid})
        return requeued

    def publish_unpublished(self) -> int:
        """Queued submissions committed GRADER_PUBLISH_GRACE_S ago or more and never published (or queued again
        since): publish them (each by one sweeper: a compare-and-set on `published_at` first)."""
        now = utcnow()
        before = now - timedelta(seconds=self.settings.publish_grace_s)
        with self.db.session() as s:
            ids = list(s.scalars(select(Submission.id).where(
                Submission.status == "queued", Submission.published_at.is_(None),
                or_(Submission.created_at < before, Submission.attempts > 0))
                .order_by(Submission.created_at).limit(_SWEEP_BATCH)))
        return self._publish_each(ids, Submission.published_at.is_(None), now)

    def republish_lost(self) -> int:
        """When the broker's queue is empty but submissions have waited a whole lease since they were
        published, their tokens were lost (a broker restarted without its data): publish them again."""
        now = utcnow()
        before = now - timedelta(seconds=self.settings.lease_s)
        stale = Submission.published_at < before
        with self.db.session() as s:
            if not s.scalar(select(exists().where(Submission.status == "queued", stale))):
                return 0
        if self.publisher.queue_length() != 0:  # tokens are waiting (or the broker is down): nothing to replace
            return 0
        with self.db.session() as s:
            ids = list(s.scalars(select(Submission.id).where(Submission.status == "queued", stale)
                                 .order_by(Submission.created_at).limit(_SWEEP_BATCH)))
        republished = self._publish_each(ids, stale, now)
        if republished:
            log.warning("republished %d submission(s) whose tasks the broker lost", republished)
        return republished

    def _publish_each(self, ids: list[str], condition: Any, now: Any) -> int:
        published = 0
        for sid in ids:
            with self.db.write() as s:
                mine = _rowcount(s.execute(update(Submission).where(Submission.id == sid,
                                                                    Submission.status == "queued", condition)
                                           .values(published_at=now).execution_options(synchronize_session=False)))
            if not mine:
                continue
            if self.publisher.publish(sid):
                published += 1
                continue
            with self.db.write() as s:  # not published after all: the next round tries again
                s.execute(update(Submission).where(Submission.id == sid, Submission.published_at == now)
                          .values(published_at=None).execution_options(synchronize_session=False))
            break  # the broker is down: no point trying the others now
        return published


class BrokerMonitor(_Background):
    """What /healthz and /metrics say of the broker and the workers, refreshed every `period_s` in a thread of
    its own (a request never waits for the broker)."""

    thread_name = "grader-broker-monitor"

    def __init__(self, app: Celery, publisher: Publisher, period_s: float = MONITOR_S) -> None:
        self.app = app
        self.publisher = publisher
        self.period_s = period_s
        self.state: dict[str, Any] = {"broker": "unknown", "worker_nodes": 0, "workers": 0, "broker_queue": None}
        super().__init__()

    def _run(self) -> None:
        while True:
            try:
                self.state = self.refresh()
            except Exception:  # noqa: BLE001
                log.exception("could not ask the broker about the workers")
            if self._stopping.wait(self.period_s):
                return

    def refresh(self) -> dict[str, Any]:
        length = self.publisher.queue_length()
        if length is None:
            return {"broker": "unreachable", "worker_nodes": 0, "workers": 0, "broker_queue": None}
        stats = self.app.control.inspect(timeout=1.0).stats() or {}
        workers = sum(int(node.get("pool", {}).get("max-concurrency", 0)) for node in stats.values())
        return {"broker": "ok", "worker_nodes": len(stats), "workers": workers, "broker_queue": length}


class ScaleOutQueue(GradingQueue):
    """The API's side in scale-out mode: publishes instead of grading (from a thread of its own, so a post's
    answer waits for its commit only, never for the broker); sweeps; watches the broker."""

    mode: Literal["embedded", "scale-out"] = "scale-out"

    def __init__(self, settings: Settings, db: Database, store: ImageStore) -> None:
        super().__init__(settings, db, store)
        self.app = celery_app(settings)
        self.publisher = Publisher(self.app, db)
        self.sweeper = Sweeper(settings, db, self.publisher)
        self.monitor = BrokerMonitor(self.app, self.publisher, min(MONITOR_S, max(1.0, 2 * settings.sweep_s)))
        self._to_publish: queue.SimpleQueue[str | None] = queue.SimpleQueue()

    def start(self) -> int:
        """No start-up recovery: other API processes and workers may be busy; expired leases are the sweeper's."""
        self.sweeper.start()
        self.monitor.start()
        thread = threading.Thread(target=self._publish_committed, name="grader-publisher", daemon=True)
        thread.start()
        self._threads.append(thread)
        return 0

    def notify(self, submission_id: str | None = None) -> None:
        """A submission was committed: publish it soon (if this process dies first, the sweeper does)."""
        if submission_id is not None:
            self._to_publish.put(submission_id)

    def _publish_committed(self) -> None:
        while True:
            sid = self._to_publish.get()
            if sid is None:
                return
            self.publisher.publish(sid)

    def status(self) -> dict[str, Any]:
        return dict(self.monitor.state)

    def stop(self, timeout_s: float = 15.0) -> None:
        self._to_publish.put(None)  # after the ones committed before the stop
        for thread in self._threads:
            thread.join(timeout_s)
        self.sweeper.stop()
        self.monitor.stop()
        self.app.close()


# --- the worker (`grader worker`) -------------------------------------------------------------------------

def run_worker(settings: Settings, db: Database, store: ImageStore, *, hostname: str | None = None) -> int:
    """Run a Celery worker of GRADER_WORKERS threads over a sandbox pool of as many processes until SIGTERM or
    SIGINT (warm shutdown: the grades in progress finish); its exit code."""
    grading = GradingQueue(settings, db, store)
    app = celery_app(settings)
    publisher = Publisher(app, db)
    grading.on_requeue = publisher.publish
    sweeper = Sweeper(settings, db, publisher)

    @app.task(name=TASK, bind=True, acks_late=True, reject_on_worker_lost=True)  # type: ignore[untyped-decorator]
    def grade_task(task: Any, submission_id: str) -> str | None:
        started = time.monotonic()
        claim = grading.grade_next()
        if claim is None:
            log.info("task for submission %s: nothing queued (graded by an earlier task)", submission_id,
                     extra={"submission_id": submission_id})
            return None
        log.info("task for submission %s took submission %s (%.2f s)", submission_id, claim.id,
                 time.monotonic() - started, extra={"submission_id": claim.id})
        return claim.id

    grading.start_pool()
    sweeper.start()
    node = hostname or f"grader-{os.getpid()}@{socket.gethostname()}"
    worker = app.Worker(hostname=node, pool="threads", concurrency=settings.workers, loglevel="INFO",
                        quiet=True, without_gossip=True, without_mingle=True, queues=[QUEUE])
    log.info("worker %s: %d sandboxed grading worker(s) on broker %s, database %s, images: %s", node,
             settings.workers, _hide_password(settings.broker_url or ""),
             db.url.render_as_string(hide_password=True), store.kind)
    try:
        worker.start()
    finally:
        sweeper.stop()
        grading.stop()
        app.close()
    return int(worker.exitcode or 0)


def _hide_password(url: str) -> str:
    scheme, sep, rest = url.partition("://")
    if "@" not in rest:
        return url
    credentials, _, host = rest.rpartition("@")
    return f"{scheme}{sep}{credentials.split(':')[0]}:***@{host}" if ":" in credentials else url

