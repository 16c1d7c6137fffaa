"""Structured logs: with GRADER_LOG_FORMAT=json every line is one JSON object (`time`, `level`, `logger`,
`message`, and `submission_id`, `attempt`, `status` where the service logs about a submission), for a log
collector to index across API processes and workers. The text format (default) says the submission id in the
message."""

from __future__ import annotations

import json
import logging
from datetime import UTC, datetime

#: Record attributes (the `extra=` of a log call) copied into the JSON object.
FIELDS = ("submission_id", "attempt", "status")


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        data: dict[str, object] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        for field in FIELDS:
            if (value := getattr(record, field, None)) is not None:
                data[field] = value
        if record.exc_info:
            data["exception"] = self.formatException(record.exc_info)
        return json.dumps(data, ensure_ascii=False)
