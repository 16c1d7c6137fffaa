"""A class opening its results at once: hundreds of concurrent reads of images, submissions and lists against
a real server on SQLite. None may be a 5xx or time out, /healthz must answer within 1 s throughout, and a
submission posted during the load must be graded."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import threading
import time

import httpx

from ._server import Server, new_student, shaders, submit, wait_done

CONCURRENT = 300
ROUNDS = 3


#: /healthz polled every 0.1 s from a process of its own (a thread beside the 300-connection client would
#: measure the client's own contention for the GIL), until the stop file exists; prints the latencies.
_HEALTH_WATCH = """
import json, os, sys, time
import httpx
url, stop = sys.argv[1], sys.argv[2]
latencies, failures = [], []
with httpx.Client(timeout=10) as client:
    while not os.path.exists(stop):
        started = time.perf_counter()
        try:
            status = client.get(url + "/healthz").status_code
            if status != 200:
                failures.append(status)
        except httpx.HTTPError as exc:
            failures.append(repr(exc))
        latencies.append(time.perf_counter() - started)
        time.sleep(0.1)
print(json.dumps({"latencies": latencies, "failures": failures}))
"""


async def _reads(url: str, token: str, paths: list[str]) -> list[int | str]:
    limits = httpx.Limits(max_connections=CONCURRENT, max_keepalive_connections=CONCURRENT)
    statuses = []
    for _ in range(ROUNDS):  # each round: CONCURRENT requests in flight at once, each on its own connection
        # (a client per round: no connection idles past the server's keep-alive timeout and is reused)
        async with httpx.AsyncClient(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=30,
                                     limits=limits) as client:
            async def one(path: str) -> int | str:
                try:
                    return (await client.get(path)).status_code
                except httpx.HTTPError as exc:
                    return repr(exc)

            statuses += await asyncio.gather(*(one(paths[i % len(paths)]) for i in range(CONCURRENT)))
    return statuses


def test_hundreds_of_concurrent_reads_no_5xx_health_answers_and_grading_goes_on(tmp_path):
    with Server(tmp_path / "data", GRADER_MAX_PENDING_PER_STUDENT="10") as server:
        token = new_student(server, "reader")
        student = server.client(token)
        sid = submit(student, "ambient", "correct-pv227")
        scene = wait_done(student, sid)["result"]["scenes"][0]["name"]
        base = f"/api/submissions/{sid}"
        paths = [f"{base}/scenes/{scene}/student.png", f"{base}/scenes/{scene}/reference.png",
                 f"{base}/scenes/{scene}/diff.png", f"{base}/scenes/{scene}/flip.png", base,
                 "/api/submissions?limit=20", "/api/me"]
        other = server.client(new_student(server, "writer"))

        stop = tmp_path / "stop-health-watch"
        health = subprocess.Popen([sys.executable, "-c", _HEALTH_WATCH, server.url, str(stop)],
                                  stdout=subprocess.PIPE, text=True)
        posted: list[str] = []

        def post_during_load() -> None:
            time.sleep(0.5)
            r = other.post("/api/submissions", json={"assignment": "ambient", **shaders("ambient", "correct-pv227")})
            posted.append(r.json()["id"] if r.status_code == 202 else f"{r.status_code} {r.text}")

        poster = threading.Thread(target=post_during_load)
        poster.start()
        started = time.monotonic()
        statuses = asyncio.run(_reads(server.url, token, paths))
        elapsed = time.monotonic() - started
        poster.join()
        graded = wait_done(other, posted[0], timeout_s=60) if len(posted[0]) == 32 else None
        stop.touch()
        watched = json.loads(health.communicate(timeout=30)[0])
        latencies, failures = watched["latencies"], watched["failures"]

        counts: dict = {}
        for status in statuses:
            counts[status] = counts.get(status, 0) + 1
        assert counts == {200: CONCURRENT * ROUNDS}, (counts, server.output())
        assert graded is not None and graded["status"] == "graded" and graded["score"] == 100.0, posted
        assert not failures and len(latencies) >= 5, failures
        print(f"{CONCURRENT * ROUNDS} reads in {elapsed:.1f} s; /healthz: {len(latencies)} checks, max "
              f"{max(latencies) * 1000:.0f} ms")
        assert max(latencies) < 1.0, (sorted(latencies)[-5:], elapsed)
        assert "QueuePool limit" not in server.output(None)
