"""The durable grading queue: submissions wait in the database; grading threads in the server process claim
them one at a time and grade them in the engine's sandboxed workers (grader.sandbox.pool.WorkerPool), never in a
request or the event loop.

Life of a submission: `queued` (committed by the POST before it answers) -> `running` (claimed by a
compare-and-set UPDATE: `status` from queued to running, `attempts` + 1, `claimed_at`, `claimed_by`) -> one
of the engine's statuses. The images are written to disk first; then one transaction inserts the result row
(unique per submission) and the image rows and flips the status, conditional on the claim still being the
current one (`status = 'running' AND attempts = <this claim>`). So a result is never visible half-written,
and a submission never gets two results.

Fair order: the next submission claimed is the oldest queued one of the student whose grading started least
recently (never graded first; the instructor's own submissions count as one more student), so one student's
slow or looping submissions take at most one worker each time round and cannot starve the others. The rule is
computed from existing columns (each student's latest `claimed_at`); it only picks which queued row the
compare-and-set tries first, so it changes none of the guarantees above or below.

Recovery: at start, every `running` submission (its server died, was SIGKILLed or stopped mid-grading) goes
back to `queued` and is graded again; a stale claim that comes back after that cannot store its result (its
attempt number is no longer current). A submission started `max_attempts` times without finishing is given
up as `crashed`. One server process per database in this (embedded) mode: a second one would requeue the first
one's running work at its start (no result would be stored twice, but work would be repeated).

Leases: a claim also sets `lease_until` (now + GRADER_LEASE_S), and the process renews it every third of that
while it grades (`_heartbeat`). The embedded server does not need them (it requeues everything at start); the
scale-out mode (grader.service.scaleout: Celery workers on other machines, several API processes) requeues
exactly the running submissions whose lease ran out, so nobody requeues work that is still going on.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, Literal, overload

from sqlalchemy import CursorResult, func, select, update
from sqlalchemy import Result as SQLResult
from sqlalchemy.exc import IntegrityError

from grader.grading.pipeline import GradeOptions, GradeResult, grade
from grader.grading.pipeline import Submission as EngineSubmission
from grader.grading.worker import grading_pool
from grader.sandbox.pool import WorkerPool, WorkerStartError
from grader.service import catalog
from grader.service.config import Settings
from grader.service.db import Database
from grader.service.models import ImageFile, Result, Submission, utcnow
from grader.service.storage import ImageStore

log = logging.getLogger("grader.service.queue")

#: Seconds an idle grading thread sleeps before looking at the queue again (a new submission wakes it at once).
POLL_S = 1.0
_CLAIM_BATCH = 8
#: Oldest queued submissions the fair order chooses among (each student has at most
#: GRADER_MAX_PENDING_PER_STUDENT of them, so this covers hundreds of students).
_CANDIDATES = 500
_NEVER = datetime.min.replace(tzinfo=UTC)


@dataclass(frozen=True)
class Claim:
    id: str
    attempt: int
    assignment: str
    profile: str
    vertex_source: str
    fragment_source: str
    vertex_name: str
    fragment_name: str


class _Superseded(Exception):
    """The claim is no longer the current one (the submission was requeued and claimed again)."""


@overload
def finite(value: dict[str, Any]) -> dict[str, Any]: ...
@overload
def finite(value: object) -> object: ...
def finite(value: object) -> object:
    """The result object with non-finite floats as None (JSON has no NaN; PostgreSQL's JSON refuses it)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def _rowcount(result: SQLResult[Any]) -> int:
    """Rows an UPDATE matched (Session.execute is typed as returning a Result; an UPDATE's is a CursorResult)."""
    if not isinstance(result, CursorResult):
        raise TypeError(f"expected the CursorResult of an UPDATE, got {type(result).__name__}")
    return result.rowcount


class GradingQueue:
    """`settings.workers` grading threads over a WorkerPool of as many sandboxed worker processes."""

    #: The mode /healthz reports.
    mode: Literal["embedded", "scale-out"] = "embedded"

    def __init__(self, settings: Settings, db: Database, store: ImageStore) -> None:
        self.settings = settings
        self.db = db
        self.store = store
        self.instance = f"{socket.gethostname()}:{os.getpid()}"
        self.options = GradeOptions(images=True, diagnose=settings.diagnose, match_model=settings.match_model)
        self.pool: WorkerPool | None = None
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._threads: list[threading.Thread] = []
        self._claiming = threading.Lock()  # this process's grading threads choose one at a time
        self._active: dict[str, int] = {}  # submission id -> attempt, claims this process is grading
        self._active_lock = threading.Lock()
        #: Called with a submission's id when it goes back to the queue (scale-out: publish it again).
        self.on_requeue: Callable[[str], object] = lambda _sid: self._wake.set()

    # --- lifecycle --------------------------------------------------------------------------------------

    def recover(self) -> int:
        """Put every `running` submission back in the queue (left by a server that is gone); how many.
        Images an interrupted attempt wrote (no row points at them: the result never committed) are removed."""
        with self.db.write() as s:
            ids = list(s.scalars(select(Submission.id).where(Submission.status == "running")))
            s.execute(update(Submission).where(Submission.id.in_(ids))
                      .values(status="queued", claimed_by=None, lease_until=None)
                      .execution_options(synchronize_session=False))
        for sid in ids:
            self.store.remove(sid)
        return len(ids)

    def start(self) -> int:
        """Recover, start the worker processes and the grading threads; returns how many were requeued."""
        requeued = self.recover()
        if requeued:
            log.warning("requeued %d submission(s) that were being graded when the server last stopped", requeued)
        self.start_pool()
        for i in range(self.settings.workers):
            thread = threading.Thread(target=self._run, name=f"grader-queue-{i}", daemon=True)
            thread.start()
            self._threads.append(thread)
        return requeued

    def start_pool(self) -> None:
        """Start the sandboxed worker processes and the lease heartbeat (what grading needs, without threads
        that take from the queue on their own: a Celery worker's tasks call `grade_next`)."""
        workers = self.settings.workers
        self.pool = grading_pool(workers, timeout_s=self.settings.timeout_s,
                                 trusted_timeout_s=self.settings.grader_timeout_s,
                                 memory_limit_bytes=self.settings.worker_memory_mb * 2**20)
        thread = threading.Thread(target=self._heartbeat, name="grader-lease-heartbeat", daemon=True)
        thread.start()
        self._threads.append(thread)

    def notify(self, submission_id: str | None = None) -> None:
        """A submission was committed: wake an idle grading thread."""
        self._wake.set()

    def status(self) -> dict[str, Any]:
        """What /healthz reports beside the queue counts."""
        return {"workers": self.settings.workers}

    def grade_next(self) -> Claim | None:
        """Claim the next submission in fair order and grade it to the end (stored, or given back to the queue);
        None when nothing is queued."""
        claim = self._claim()
        if claim is not None:
            self._process(claim)
        return claim

    def stop(self, timeout_s: float = 15.0) -> None:
        """Stop the threads and the workers; submissions being graded go back to `queued`."""
        self._stopping.set()
        self._wake.set()
        if self.pool is not None:
            self.pool.close()  # jobs in flight come back `crashed`: requeued, not stored (see _process)
        deadline = time.monotonic() + timeout_s
        for thread in self._threads:
            thread.join(max(0.0, deadline - time.monotonic()))

    def counts(self) -> dict[str, int]:
        """How many submissions are queued and running."""
        with self.db.session() as s:
            rows = s.execute(select(Submission.status, func.count()).where(
                Submission.status.in_(("queued", "running"))).group_by(Submission.status)).all()
        return {"queued": 0, "running": 0, **{status: n for status, n in rows}}

    # --- grading threads ----------------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                claim = self._claim()
            except Exception:  # noqa: BLE001 - e.g. the database is briefly unreachable
                log.exception("could not take a submission from the queue")
                self._stopping.wait(POLL_S)
                continue
            if claim is None:
                self._wake.wait(POLL_S)
                self._wake.clear()
                continue
            self._process(claim)

    def _claim(self) -> Claim | None:
        with self._claiming:
            for sid in self._fair_order():
                with self.db.write() as s:
                    taken = _rowcount(s.execute(
                        update(Submission).where(Submission.id == sid, Submission.status == "queued")
                        .values(status="running", attempts=Submission.attempts + 1, claimed_at=utcnow(),
                                claimed_by=f"{self.instance}/{threading.current_thread().name}",
                                lease_until=self._lease_end())
                        .execution_options(synchronize_session=False)))
                    if taken == 1:
                        sub = s.get(Submission, sid)
                        if sub is None:  # cannot happen: this transaction has just updated the row
                            raise RuntimeError(f"claimed submission {sid} is not in the database")
                        with self._active_lock:
                            self._active[sub.id] = sub.attempts
                        log.info("claimed submission %s (attempt %d)", sub.id, sub.attempts,
                                 extra={"submission_id": sub.id, "attempt": sub.attempts})
                        return Claim(sub.id, sub.attempts, sub.assignment, sub.profile, sub.vertex_source,
                                     sub.fragment_source, sub.vertex_name, sub.fragment_name)
        return None

    def _fair_order(self) -> list[str]:
        """Queued submission ids to try claiming, best first: by when their student's grading last started
        (never: first), then oldest first; at most _CLAIM_BATCH of them."""
        with self.db.session() as s:
            queued = s.execute(select(Submission.id, Submission.student_id, Submission.created_at)
                               .where(Submission.status == "queued")
                               .order_by(Submission.created_at, Submission.id).limit(_CANDIDATES)).all()
            if not queued:
                return []
            students = {row.student_id for row in queued}
            last = dict(s.execute(select(Submission.student_id, func.max(Submission.claimed_at))
                                  .where(Submission.student_id.in_(students - {None}))
                                  .group_by(Submission.student_id)).all())
            if None in students:
                last[None] = s.scalar(select(func.max(Submission.claimed_at)).where(Submission.student_id.is_(None)))
        ranked = sorted(queued, key=lambda row: (last.get(row.student_id) or _NEVER, row.created_at, row.id))
        return [row.id for row in ranked[:_CLAIM_BATCH]]

    def _lease_end(self) -> datetime:
        return utcnow() + timedelta(seconds=self.settings.lease_s)

    def _heartbeat(self) -> None:
        """Renew the leases of the claims this process is grading, every third of GRADER_LEASE_S."""
        while not self._stopping.wait(self.settings.lease_s / 3):
            with self._active_lock:
                active = list(self._active.items())
            for sid, attempt in active:
                try:
                    with self.db.write() as s:
                        s.execute(update(Submission).where(Submission.id == sid, Submission.status == "running",
                                                           Submission.attempts == attempt)
                                  .values(lease_until=self._lease_end())
                                  .execution_options(synchronize_session=False))
                except Exception:  # noqa: BLE001 - the next round tries again; the lease is 3 rounds long
                    log.exception("could not renew the lease of submission %s", sid, extra={"submission_id": sid})

    def _process(self, claim: Claim) -> None:
        try:
            self._process_claim(claim)
        finally:
            with self._active_lock:
                if self._active.get(claim.id) == claim.attempt:
                    del self._active[claim.id]

    def _process_claim(self, claim: Claim) -> None:
        try:
            if claim.attempt > self.settings.max_attempts:
                result = GradeResult("crashed", claim.assignment, claim.profile, compile_ok=True,
                                     message=f"grading was started {claim.attempt - 1} times and never finished "
                                             f"(the server stopped each time); giving up")
            else:
                result = self._grade(claim)
        except WorkerStartError:
            log.exception("a grading worker could not start; %s goes back to the queue", claim.id)
            self._requeue(claim)
            self._stopping.wait(5.0)
            return
        except Exception:  # noqa: BLE001 - a bug, or the pool closed under us while stopping
            if self._stopping.is_set():
                self._requeue(claim)
                return
            log.exception("internal error while grading %s", claim.id)
            result = GradeResult("crashed", claim.assignment, claim.profile, compile_ok=True,
                                 message="internal error while grading (the instructor can find it in the log)")
        if self._stopping.is_set() and result.status == "crashed":
            self._requeue(claim)  # the server is stopping: the pool killed the worker, the submission is fine
            return
        for attempt in range(3):
            try:
                self._store(claim, result)
                log.info("graded submission %s: %s in %.2f s", claim.id, result.status, result.duration_s or 0.0,
                         extra={"submission_id": claim.id, "attempt": claim.attempt, "status": result.status})
                return
            except _Superseded:
                log.warning("%s was claimed again while attempt %d graded it; dropped that result",
                            claim.id, claim.attempt, extra={"submission_id": claim.id, "attempt": claim.attempt})
                return
            except Exception:  # noqa: BLE001
                log.exception("could not store the result of %s (try %d of 3)", claim.id, attempt + 1)
                self._stopping.wait(1.0 + attempt)
        self._requeue(claim)

    def _grade(self, claim: Claim) -> GradeResult:
        assignment, profile = catalog.assignment(claim.assignment), catalog.profile(claim.profile)
        if assignment is None or profile is None:
            missing = f"assignment '{claim.assignment}'" if assignment is None else f"profile '{claim.profile}'"
            return GradeResult("invalid", claim.assignment, claim.profile,
                               message=f"the {missing} no longer exists on this server")
        submission = EngineSubmission(claim.vertex_source, claim.fragment_source, vertex_name=claim.vertex_name,
                                      fragment_name=claim.fragment_name)
        return grade(submission, assignment, profile, pool=self.pool, options=self.options,
                     timeout_s=self.settings.timeout_s)

    def _store(self, claim: Claim, result: GradeResult) -> None:
        stored = self.store.write(claim.id, claim.attempt, result.images)
        paths: dict[str, dict[str, str]] = {}
        for image in stored:
            paths.setdefault(image.scene, {})[image.kind] = image.result_path
        data = finite(result.to_dict(paths))
        try:
            with self.db.write() as s:
                s.add(Result(submission_id=claim.id, attempt=claim.attempt, data=data))
                s.add_all(ImageFile(submission_id=claim.id, scene=i.scene, kind=i.kind, path=i.path,
                                    size_bytes=i.size_bytes) for i in stored)
                s.add_all(self.store.blobs(stored))
                s.flush()  # the result and its images first ...
                flipped = _rowcount(s.execute(  # ... then the status, in the same transaction, if the claim is current
                    update(Submission).where(Submission.id == claim.id, Submission.status == "running",
                                             Submission.attempts == claim.attempt)
                    .values(status=result.status, score=data["score"], finished_at=utcnow(), lease_until=None)
                    .execution_options(synchronize_session=False)))
                if flipped != 1:
                    raise _Superseded
        except IntegrityError:
            raise _Superseded from None  # a result exists already

    def _requeue(self, claim: Claim) -> None:
        """Give a claimed submission back to the queue; the interrupted attempt does not count."""
        try:
            with self.db.write() as s:
                s.execute(update(Submission).where(Submission.id == claim.id, Submission.status == "running",
                                                   Submission.attempts == claim.attempt)
                          .values(status="queued", claimed_by=None, attempts=Submission.attempts - 1,
                                  lease_until=None, published_at=None)
                          .execution_options(synchronize_session=False))
        except Exception:  # noqa: BLE001 - it stays `running`; the next start (or its lease) requeues it
            log.exception("could not requeue %s", claim.id, extra={"submission_id": claim.id})
            return
        self.on_requeue(claim.id)
