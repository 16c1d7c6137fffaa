#!/usr/bin/env python3
"""Load check for the grading service: N submissions posted at once, from this separate process, to a running
server, while rounds of R concurrent reads (the results' images, submission details, lists, as a class
opening its results) go on until all are graded; every submission must be graded (none lost, each with its
result), no read may fail or be a 5xx, and /healthz must keep answering. Prints POST latency,
time-to-result p50/p95, the reads' status counts and latency, and /healthz latency. Exit code 0 when all is
well, 1 otherwise.

    scripts/load_check.py                                  # starts `grader serve` itself (temp data folder)
    scripts/load_check.py --url http://127.0.0.1:8000 --token INSTRUCTOR_TOKEN [--count 50] [--reads 300]

Each submission comes from its own student (created through the API with the instructor token), so the
per-student limits (pending, rate) do not apply; the mix is correct ambient shaders for the `pv227` and the
`uniforms` profiles and a shader writing NaN (which is graded with diagnosis). This is a check, not a
timed test: the numbers depend on the machine and on GRADER_WORKERS.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parent.parent
STUDENTS = REPO / "tests" / "students"
FINAL = {"graded", "compile_error", "timeout", "crashed", "invalid"}
#: (source folder, profile, expected status, expected score or None for "below 100")
MIX = [("ambient/correct-pv227", "pv227", "graded", 100.0),
       ("ambient/correct-uniforms", "uniforms", "graded", 100.0),
       ("specular-phong/writes-nan", "pv227", "graded", None)]
HEALTH_EVERY_S = 0.25
HEALTH_TIMEOUT_S = 5.0


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    k = (len(ordered) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def start_server(data_dir: Path, token: str) -> tuple[subprocess.Popen, str]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "GRADER_DATA_DIR": str(data_dir), "GRADER_INSTRUCTOR_TOKEN": token}
    log = open(data_dir.parent / "server.log", "wb")
    grader = Path(sys.executable).parent / "grader"
    process = subprocess.Popen([str(grader), "serve", "--host", "127.0.0.1", "--port", str(port)], env=env,
                               stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise SystemExit(f"the server exited ({process.returncode}); see {log.name}")
        try:
            if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                return process, url
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    process.kill()
    raise SystemExit("the server did not come up within 90 s")


def _watch_health(url: str, stopped, results) -> None:
    latencies, failures, max_queued = [], [], 0
    with httpx.Client(timeout=HEALTH_TIMEOUT_S) as client:
        while not stopped.is_set():
            started = time.perf_counter()
            try:
                r = client.get(f"{url}/healthz")
                latencies.append(time.perf_counter() - started)
                if r.status_code != 200:
                    failures.append(f"HTTP {r.status_code}")
                else:
                    max_queued = max(max_queued, r.json()["queued"])
            except httpx.HTTPError as exc:
                failures.append(f"{type(exc).__name__}: {exc}")
            stopped.wait(HEALTH_EVERY_S)
    results.put((latencies, failures, max_queued))


class HealthWatch:
    """GET /healthz every HEALTH_EVERY_S until stopped, from a process of its own (in this one it would time
    the load's own contention for the GIL); records latencies and failures."""

    def __init__(self, url: str) -> None:
        context = multiprocessing.get_context("spawn")
        self._stopped, self._results = context.Event(), context.Queue()
        self._process = context.Process(target=_watch_health, args=(url, self._stopped, self._results),
                                        daemon=True)
        self.latencies: list[float] = []
        self.failures: list[str] = []
        self.max_queued = 0

    def start(self) -> None:
        self._process.start()

    def stop(self) -> None:
        self._stopped.set()
        self.latencies, self.failures, self.max_queued = self._results.get(timeout=60)
        self._process.join(10)


class ReadLoad(threading.Thread):
    """Rounds of `concurrency` GETs at once (each round on fresh connections) until stopped, each a path and
    token from `targets()`; records status counts, failures and latencies."""

    def __init__(self, url: str, concurrency: int, targets) -> None:
        super().__init__(daemon=True)
        self.url, self.concurrency, self.targets = url, concurrency, targets
        self.statuses: dict[int, int] = {}
        self.failures: list[str] = []
        self.latencies: list[float] = []
        self.rounds = 0
        self._stopped = threading.Event()

    def run(self) -> None:
        asyncio.run(self._rounds())

    async def _rounds(self) -> None:
        limits = httpx.Limits(max_connections=self.concurrency, max_keepalive_connections=self.concurrency)
        while not self._stopped.is_set() or self.rounds == 0:
            targets = self.targets()
            async with httpx.AsyncClient(base_url=self.url, timeout=60, limits=limits) as client:
                async def one(path: str, token: str) -> None:
                    started = time.perf_counter()
                    try:
                        r = await client.get(path, headers={"Authorization": f"Bearer {token}"})
                        self.latencies.append(time.perf_counter() - started)
                        self.statuses[r.status_code] = self.statuses.get(r.status_code, 0) + 1
                        if r.status_code != 200:
                            self.failures.append(f"GET {path}: HTTP {r.status_code} {r.text[:120]}")
                    except httpx.HTTPError as exc:
                        self.failures.append(f"GET {path}: {type(exc).__name__}: {exc}")

                await asyncio.gather(*(one(*targets[i % len(targets)]) for i in range(self.concurrency)))
            self.rounds += 1

    def stop(self) -> None:
        self._stopped.set()
        self.join()


def run(url: str, token: str, count: int, timeout_s: float, reads: int = 300) -> bool:
    limits = httpx.Limits(max_connections=count + 10, max_keepalive_connections=count + 10)
    admin = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=60, limits=limits)
    run_id = secrets.token_hex(3)
    print(f"load check: {count} submissions to {url} (assignment ambient)")
    students = []
    for i in range(count):
        r = admin.post("/api/students", json={"name": f"load-{run_id}-{i}"})
        r.raise_for_status()
        students.append(r.json()["token"])
    bodies = []
    for i in range(count):
        folder, profile, *_ = MIX[i % len(MIX)]
        bodies.append({"assignment": "ambient", "profile": profile,
                       "vertex_shader": (STUDENTS / folder / "vertex.glsl").read_text(),
                       "fragment_shader": (STUDENTS / folder / "fragment.glsl").read_text()})

    health = HealthWatch(url)
    health.start()
    client = httpx.Client(base_url=url, timeout=60, limits=limits)
    barrier = threading.Barrier(count)

    def post(i: int) -> tuple[int, float, float, str | None, str]:
        barrier.wait()
        started = time.monotonic()
        r = client.post("/api/submissions", json=bodies[i], headers={"Authorization": f"Bearer {students[i]}"})
        sid = r.json().get("id") if r.status_code == 202 else None
        return i, started, time.monotonic() - started, sid, f"{r.status_code} {r.text[:200]}"

    done: dict[str, tuple[float, dict]] = {}
    owners: dict[str, str] = {}  # submission id -> its student's token

    def read_targets() -> list[tuple[str, str]]:
        """What a class opening its results reads: each graded submission's images and detail, lists."""
        targets = [("/api/submissions?limit=20", owner) for owner in students[:10]]
        for sid, (_, detail) in list(done.items()):
            owner = owners[sid]
            targets.append((f"/api/submissions/{sid}", owner))
            for scene in (detail.get("result") or {}).get("scenes", []):
                targets += [(image, owner) for image in (scene.get("images") or {}).values()]
        targets += [(f"/api/submissions/{sid}", owner) for sid, owner in list(owners.items())[:20]]
        return targets

    reader = ReadLoad(url, reads, read_targets) if reads else None
    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=count) as pool:
        posted = list(pool.map(post, range(count)))
    post_wall = time.monotonic() - t0
    owners.update({sid: students[i] for i, _, _, sid, _ in posted if sid is not None})
    if reader is not None:
        reader.start()
    ok = True
    rejected = [(i, answer) for i, _, _, sid, answer in posted if sid is None]
    for i, answer in rejected:
        print(f"  POST {i} was not accepted: {answer}")
        ok = False
    pending = {sid: (i, started) for i, started, _, sid, _ in posted if sid is not None}
    deadline = time.monotonic() + timeout_s
    while pending and time.monotonic() < deadline:
        for sid, (i, started) in list(pending.items()):
            r = client.get(f"/api/submissions/{sid}", headers={"Authorization": f"Bearer {students[i]}"})
            if r.status_code == 200 and r.json()["status"] in FINAL:
                done[sid] = (time.monotonic() - started, r.json())
                del pending[sid]
        time.sleep(0.2)
    if reader is not None:
        reader.stop()  # after the round under way (and at least one round with every result there)
    health.stop()
    total_wall = time.monotonic() - t0

    for sid, (i, _) in pending.items():
        print(f"  LOST or unfinished after {timeout_s:.0f} s: {sid} (submission {i})")
        ok = False
    statuses: dict[str, int] = {}
    for sid, (_, detail) in done.items():
        i = pending.get(sid, next(p[0] for p in posted if p[3] == sid))
        _, _, want_status, want_score = MIX[i % len(MIX)]
        statuses[detail["status"]] = statuses.get(detail["status"], 0) + 1
        good = (detail["status"] == want_status and detail["result"] is not None and detail["attempts"] == 1
                and (detail["score"] == want_score if want_score is not None else detail["score"] < 100))
        if not good:
            print(f"  unexpected result for {sid}: {detail['status']} score {detail['score']} "
                  f"attempts {detail['attempts']}")
            ok = False
    listed = {item["id"] for item in admin.get("/api/submissions", params={"limit": 500}).json()["items"]}
    missing = [sid for sid in done if sid not in listed]
    if missing:
        print(f"  {len(missing)} graded submissions missing from the instructor's list")
        ok = False

    ttr = [elapsed for elapsed, _ in done.values()]
    posts = [latency for _, _, latency, _, _ in posted]
    print(f"posted:          {len(posted) - len(rejected)}/{count} accepted in {post_wall:.2f} s "
          f"(POST latency p50 {percentile(posts, .5) * 1000:.0f} ms, p95 {percentile(posts, .95) * 1000:.0f} ms)")
    print(f"graded:          {len(done)}/{count} ({', '.join(f'{k} {v}' for k, v in sorted(statuses.items()))}), "
          f"lost {len(pending)}, all within {total_wall:.1f} s ({len(done) / total_wall:.2f} per second)")
    print(f"time-to-result:  p50 {percentile(ttr, .5):.2f} s, p95 {percentile(ttr, .95):.2f} s, "
          f"max {max(ttr, default=float('nan')):.2f} s")
    if reader is not None:
        r = reader.latencies
        server_errors = sum(n for status, n in reader.statuses.items() if status >= 500)
        print(f"reads:           {sum(reader.statuses.values())} in {reader.rounds} rounds of {reads} at once "
              f"({', '.join(f'HTTP {k} {v}' for k, v in sorted(reader.statuses.items()))}), 5xx {server_errors}, "
              f"failed {len(reader.failures)}; latency p50 {percentile(r, .5) * 1000:.0f} ms, p95 "
              f"{percentile(r, .95) * 1000:.0f} ms, max {max(r, default=float('nan')) * 1000:.0f} ms")
        for failure in reader.failures[:5]:
            print(f"  read failed: {failure}")
        if reader.failures or not r:
            ok = False
    h = health.latencies
    print(f"/healthz:        {len(h)} checks, {len(health.failures)} failed, latency p50 "
          f"{percentile(h, .5) * 1000:.0f} ms, p95 {percentile(h, .95) * 1000:.0f} ms, max "
          f"{max(h, default=float('nan')) * 1000:.0f} ms; deepest queue seen {health.max_queued}")
    for failure in health.failures[:5]:
        print(f"  /healthz failed: {failure}")
    if health.failures or not h:
        ok = False
    print("OK" if ok else "FAILED")
    client.close()
    admin.close()
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", help="a running server (default: start one with a temporary data folder)")
    parser.add_argument("--token", help="the instructor token of --url's server")
    parser.add_argument("--count", type=int, default=50, help="submissions to post at once (default 50)")
    parser.add_argument("--reads", type=int, default=300, help="concurrent reads in each round while grading "
                                                               "goes on (default 300; 0: none)")
    parser.add_argument("--timeout", type=float, default=600, help="seconds to wait for all results")
    args = parser.parse_args()
    if args.url and not args.token:
        parser.error("--url needs --token (the server's instructor token)")
    if args.count < 1:
        parser.error("--count must be at least 1")
    if args.reads < 0:
        parser.error("--reads must be 0 or more")
    if args.url:
        return 0 if run(args.url.rstrip("/"), args.token, args.count, args.timeout, args.reads) else 1
    with tempfile.TemporaryDirectory(prefix="grader-load-") as tmp:
        token = secrets.token_urlsafe(24)
        process, url = start_server(Path(tmp) / "data", token)
        try:
            return 0 if run(url, token, args.count, args.timeout, args.reads) else 1
        finally:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                process.kill()


if __name__ == "__main__":
    sys.exit(main())
