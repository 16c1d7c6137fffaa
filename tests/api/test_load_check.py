"""scripts/load_check.py in quick mode (a few submissions, a few reads), so the script cannot rot; the real run
posts 50 while reading 300 at a time."""

from __future__ import annotations

import subprocess
import sys

from ._server import INSTRUCTOR_TOKEN, REPO


def test_load_check_quick(server):
    done = subprocess.run([sys.executable, str(REPO / "scripts" / "load_check.py"), "--url", server.url,
                           "--token", INSTRUCTOR_TOKEN, "--count", "6", "--reads", "40", "--timeout", "120"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    assert "graded:          6/6" in out and "lost 0" in out
    assert "time-to-result:  p50" in out and "p95" in out
    assert "reads:           " in out and "5xx 0, failed 0" in out
    assert "/healthz:" in out and " 0 failed" in out and out.rstrip().endswith("OK")
