"""GET /metrics (Prometheus) on the embedded server, and the JSON log lines (GRADER_LOG_FORMAT=json)."""

from __future__ import annotations

import json
import logging
import re

from grader.service.logs import JsonFormatter

from .._server import new_student, submit, wait_done


def _value(text: str, name: str) -> float:
    match = re.search(rf"^{re.escape(name)} (\S+)$", text, re.MULTILINE)
    assert match, f"{name} not in the metrics:\n{text}"
    return float(match.group(1))


def test_metrics_count_results_latency_queue_and_workers(server, unique):
    before = server.client().get("/metrics").text
    graded_before = _value(before, 'grader_results_total{status="graded"}')
    student = server.client(new_student(server, unique()))
    sid = submit(student, "ambient", "correct-pv227")
    assert wait_done(student, sid)["status"] == "graded"
    r = server.client().get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    text = r.text
    assert _value(text, 'grader_results_total{status="graded"}') == graded_before + 1
    assert _value(text, "grader_grading_seconds_count") >= 1
    assert _value(text, "grader_time_to_result_seconds_count") >= 1
    assert 'grader_grading_seconds_bucket{le="+Inf"}' in text
    assert _value(text, 'grader_queue_depth{state="queued"}') >= 0
    assert _value(text, "grader_workers") == 2
    assert "grader_broker_up" not in text  # the embedded mode has no broker
    again = server.client().get("/metrics").text  # a result is observed once, not at every scrape
    assert _value(again, "grader_time_to_result_seconds_count") == _value(text, "grader_time_to_result_seconds_count")


def test_json_log_lines_carry_the_submission_id():
    record = logging.LogRecord("grader.service.queue", logging.INFO, __file__, 1, "graded submission %s", ("abc",),
                               None)
    record.submission_id, record.attempt, record.status = "abc", 2, "graded"
    line = json.loads(JsonFormatter().format(record))
    assert line["message"] == "graded submission abc" and line["level"] == "info"
    assert (line["submission_id"], line["attempt"], line["status"]) == ("abc", 2, "graded")
    plain = json.loads(JsonFormatter().format(logging.LogRecord("x", logging.WARNING, __file__, 1, "m", (), None)))
    assert "submission_id" not in plain and plain["logger"] == "x"
