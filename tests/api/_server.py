"""A real `grader serve` in a subprocess on a free loopback port with its own data folder, and the client
helpers the API tests share."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[2]
STUDENTS = REPO / "tests" / "students"
TERMS_CASES = REPO / "tests" / "terms_cases"
GRADER = Path(sys.executable).parent / "grader"
INSTRUCTOR_TOKEN = "instructor-secret-for-tests"
FINAL = {"graded", "compile_error", "timeout", "crashed", "invalid"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`grader serve` with GRADER_* settings from `env` (data folder and instructor token filled in)."""

    def __init__(self, data_dir: Path, *, database_url: str | None = None, **env: str) -> None:
        self.data_dir = Path(data_dir)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = self.data_dir.parent / f"{self.data_dir.name}-server.log"
        self.env = {"GRADER_DATA_DIR": str(self.data_dir), "GRADER_INSTRUCTOR_TOKEN": INSTRUCTOR_TOKEN,
                    "GRADER_WORKERS": "2", "GRADER_TIMEOUT_S": "20", **env}
        if database_url:
            self.env["GRADER_DATABASE_URL"] = database_url
        self.process: subprocess.Popen | None = None
        self._clients: dict[str | None, httpx.Client] = {}

    @property
    def instructor(self) -> httpx.Client:
        return self.client(INSTRUCTOR_TOKEN)

    def client(self, token: str | None = None) -> httpx.Client:
        """A client sending `token` (none: anonymous); one per token, closed when the server stops."""
        if token not in self._clients:
            headers = {"Authorization": f"Bearer {token}"} if token else {}
            self._clients[token] = httpx.Client(base_url=self.url, headers=headers, timeout=30)
        return self._clients[token]

    def start(self, timeout_s: float = 90) -> Server:
        env = {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")} | self.env
        self.log = open(self.log_path, "ab")
        self.process = subprocess.Popen([str(GRADER), "serve", "--host", "127.0.0.1", "--port", str(self.port)],
                                        env=env, stdout=self.log, stderr=subprocess.STDOUT, cwd=REPO)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"the server exited ({self.process.returncode}):\n{self.output()}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.kill()
        raise RuntimeError(f"the server did not answer /healthz within {timeout_s} s:\n{self.output()}")

    def output(self, tail: int | None = 5000) -> str:
        """What the server printed (its last `tail` characters; None: all of it)."""
        text = self.log_path.read_text(errors="replace")
        return text if tail is None else text[-tail:]

    def stop(self) -> None:
        for client in self._clients.values():
            client.close()
        self._clients.clear()
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.kill()
        self.log.close()

    def kill(self) -> None:
        """SIGKILL the server process (its sandboxed workers die with it)."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def shaders(assignment: str, case: str) -> dict[str, str]:
    folder = STUDENTS / assignment / case
    return {"vertex_shader": (folder / "vertex.glsl").read_text(),
            "fragment_shader": (folder / "fragment.glsl").read_text()}


def new_student(server: Server, name: str) -> str:
    """Create a student through the API; their token."""
    r = server.instructor.post("/api/students", json={"name": name})
    assert r.status_code == 201, r.text
    return r.json()["token"]


def submit(client: httpx.Client, assignment: str, case: str, *, source_assignment: str | None = None,
           profile: str | None = None) -> str:
    """POST the corpus case tests/students/<source_assignment or assignment>/<case> as JSON; its id."""
    body = {"assignment": assignment, **shaders(source_assignment or assignment, case)}
    if profile:
        body["profile"] = profile
    r = client.post("/api/submissions", json=body)
    assert r.status_code == 202, r.text
    return r.json()["id"]


def wait_done(client: httpx.Client, submission_id: str, timeout_s: float = 120) -> dict:
    """Poll until the submission has a final status; its detail."""
    deadline = time.monotonic() + timeout_s
    while True:
        r = client.get(f"/api/submissions/{submission_id}")
        assert r.status_code == 200, r.text
        detail = r.json()
        if detail["status"] in FINAL:
            return detail
        assert time.monotonic() < deadline, f"{submission_id} still {detail['status']} after {timeout_s} s"
        time.sleep(0.1)
