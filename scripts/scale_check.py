#!/usr/bin/env python3
"""Scale-out measurement (docs/scaling.md): for each worker count, a fresh throwaway PostgreSQL database and Redis,
one `grader serve` in scale-out mode (images in the database) and that many `grader worker` processes (one
sandboxed grading worker each, data folders of their own); then scripts/load_check.py's run: N submissions
posted at once by N students (the same corpus every time: correct ambient shaders for two profiles and one
writing NaN), every one checked graded, throughput and time-to-result p50/p95 printed.

    scripts/scale_check.py                          # 1 and 2 workers, 100 submissions each
    scripts/scale_check.py --workers 2 --count 200  # time-to-result for 200 concurrent submissions

Needs Debian's postgresql and redis-server (scripts/setup installs both). Numbers depend on the machine and
its load; docs/scaling.md says which were measured how.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))

from load_check import run  # noqa: E402

from tests.api._postgres import PostgresCluster  # noqa: E402
from tests.api._redis import RedisServer  # noqa: E402
from tests.api._server import free_port  # noqa: E402

GRADER = Path(sys.executable).parent / "grader"
TOKEN = "scale-check-instructor"


def _start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    base = {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")}
    return subprocess.Popen([str(GRADER), *args], env=base | env, stdout=open(log, "ab"), stderr=subprocess.STDOUT,
                            cwd=REPO)


def measure(cluster: PostgresCluster, workers: int, count: int, timeout_s: float) -> bool:
    redis = RedisServer().start()
    folder = Path(tempfile.mkdtemp(prefix="grader-scale-"))
    env = {"GRADER_BROKER_URL": redis.url, "GRADER_DATABASE_URL": cluster.fresh_database(f"scale_{workers}_"
                                                                                        f"{int(time.time())}"),
           "GRADER_IMAGE_STORE": "database", "GRADER_INSTRUCTOR_TOKEN": TOKEN, "GRADER_WORKERS": "1",
           "GRADER_TIMEOUT_S": "60"}
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    api = _start(["serve", "--port", str(port)], env | {"GRADER_DATA_DIR": str(folder / "api")}, folder / "api.log")
    procs = [api]
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or api.poll() is not None:
                print((folder / "api.log").read_text()[-3000:])
                return False
            time.sleep(0.2)
        for i in range(workers):
            procs.append(_start(["worker"], env | {"GRADER_DATA_DIR": str(folder / f"worker{i}")},
                                folder / f"worker{i}.log"))
        while httpx.get(f"{url}/healthz", timeout=5).json()["worker_nodes"] < workers:
            if time.monotonic() > deadline + 60:
                print("the workers did not come up")
                return False
            time.sleep(0.5)
        print(f"--- {workers} worker process(es), one sandboxed grading worker each; load average "
              f"{os.getloadavg()[0]:.1f}")
        return run(url, TOKEN, count, timeout_s, reads=0)
    finally:
        for proc in reversed(procs):
            proc.send_signal(signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
        redis.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker processes (default 1 2)")
    parser.add_argument("--count", type=int, default=100, help="submissions posted at once (default 100)")
    parser.add_argument("--timeout", type=float, default=900, help="seconds to wait for all results")
    args = parser.parse_args()
    cluster = PostgresCluster().start()
    try:
        ok = all([measure(cluster, n, args.count, args.timeout) for n in args.workers])
    finally:
        cluster.stop()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
