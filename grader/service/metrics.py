"""Prometheus metrics (GET /metrics), in both modes, read from the database (the record every API process shares)
and from the queue's state (workers, broker):

- `grader_queue_depth{state="queued"|"running"}` (gauge)
- `grader_results_total{status}` (counter: finished submissions by status, all time)
- `grader_workers` (gauge: sandboxed grading workers; scale-out: over all `grader worker` processes) and, in
  scale-out mode, `grader_worker_nodes`, `grader_broker_up`, `grader_broker_queue_length`
- `grader_grading_seconds` (histogram: claim to result) and `grader_time_to_result_seconds` (histogram: post to
  result) of the submissions finished since this process started, wherever they were graded: each scrape reads
  the rows finished since the previous one (index on `finished_at`).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from datetime import datetime, timedelta

from prometheus_client import CollectorRegistry, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from sqlalchemy import func, select

from grader.service.models import FINAL_STATUSES, Submission, utcnow
from grader.service.queue import GradingQueue

BUCKETS = (0.25, 0.5, 1, 2, 5, 10, 20, 30, 60, 120, 300, 600, 1800)
#: Rows may commit a little after the `finished_at` their worker stamped: each scrape looks this far back and
#: skips the ids it has counted.
_OVERLAP = timedelta(seconds=60)


class ServiceMetrics(Collector):
    """The service's metrics in a registry of their own (one per app)."""

    def __init__(self, queue: GradingQueue) -> None:
        self.queue = queue
        self.registry = CollectorRegistry()
        self.grading = Histogram("grader_grading_seconds", "Seconds from a submission's claim to its result",
                                 buckets=BUCKETS, registry=self.registry)
        self.time_to_result = Histogram("grader_time_to_result_seconds",
                                        "Seconds from a submission's post to its result", buckets=BUCKETS,
                                        registry=self.registry)
        self.registry.register(self)
        self._lock = threading.Lock()
        self._started = self._since = utcnow()
        self._seen: dict[str, datetime] = {}

    def describe(self) -> list[Metric]:
        return []  # (else registering would call collect(), a database query)

    def render(self) -> bytes:
        """The text exposition format (prometheus_client.CONTENT_TYPE_LATEST)."""
        with self._lock:
            self._observe_finished()
            return generate_latest(self.registry)

    def _observe_finished(self) -> None:
        with self.queue.db.session() as s:
            rows = s.execute(select(Submission.id, Submission.created_at, Submission.claimed_at,
                                    Submission.finished_at)
                             .where(Submission.finished_at >= max(self._started, self._since - _OVERLAP),
                                    Submission.status.in_(FINAL_STATUSES))).all()
        newest = self._since
        for row in rows:
            if row.id in self._seen or row.finished_at is None or row.finished_at < self._started:
                continue
            self._seen[row.id] = row.finished_at
            newest = max(newest, row.finished_at)
            self.time_to_result.observe(max(0.0, (row.finished_at - row.created_at).total_seconds()))
            if row.claimed_at is not None:
                self.grading.observe(max(0.0, (row.finished_at - row.claimed_at).total_seconds()))
        self._since = newest
        horizon = self._since - _OVERLAP
        self._seen = {sid: at for sid, at in self._seen.items() if at >= horizon}

    def collect(self) -> Iterator[Metric]:
        counts = self.queue.counts()
        depth = GaugeMetricFamily("grader_queue_depth", "Submissions waiting (queued) and being graded (running)",
                                  labels=["state"])
        for state in ("queued", "running"):
            depth.add_metric([state], counts.get(state, 0))
        yield depth
        with self.queue.db.session() as s:
            finished = dict(s.execute(select(Submission.status, func.count()).where(
                Submission.status.in_(FINAL_STATUSES)).group_by(Submission.status)).all())
        results = CounterMetricFamily("grader_results", "Finished submissions by status", labels=["status"])
        for status in FINAL_STATUSES:
            results.add_metric([status], finished.get(status, 0))
        yield results
        info = self.queue.status()
        yield GaugeMetricFamily("grader_workers", "Sandboxed grading workers", value=info.get("workers", 0))
        if self.queue.mode == "scale-out":
            yield GaugeMetricFamily("grader_worker_nodes", "`grader worker` processes answering the broker",
                                    value=info.get("worker_nodes", 0))
            yield GaugeMetricFamily("grader_broker_up", "1 when the broker answers",
                                    value=1 if info.get("broker") == "ok" else 0)
            if info.get("broker_queue") is not None:
                yield GaugeMetricFamily("grader_broker_queue_length", "Tasks waiting in the broker",
                                        value=info["broker_queue"])
