"""A throwaway Redis for the scale-out tests: Debian's redis-server (scripts/setup installs it) on a free loopback
port with its own folder, append-only file on (so a restart keeps the queue, as a deployed broker's should)."""

from __future__ import annotations

import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from ._server import free_port


class RedisServer:
    def __init__(self, *, appendonly: bool = True) -> None:
        binary = shutil.which("redis-server")
        if binary is None:
            raise RuntimeError("Redis is not installed (no redis-server): run ./scripts/setup, which installs "
                               "Debian's redis-server package")
        self.binary = binary
        self.base = Path(tempfile.mkdtemp(prefix="grader-redis-"))
        self.port = free_port()
        self.appendonly = appendonly
        self.process: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self, timeout_s: float = 30) -> RedisServer:
        self.log = open(self.base / "redis.log", "ab")
        self.process = subprocess.Popen(
            [self.binary, "--port", str(self.port), "--bind", "127.0.0.1", "--dir", str(self.base),
             "--appendonly", "yes" if self.appendonly else "no", "--appendfsync", "always", "--save", "",
             "--daemonize", "no", "--protected-mode", "no"], stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"redis-server exited ({self.process.returncode}): "
                                   f"{(self.base / 'redis.log').read_text()[-2000:]}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1) as s:
                    s.sendall(b"PING\r\n")
                    if s.recv(64).startswith(b"+PONG"):
                        return self
            except OSError:
                pass
            time.sleep(0.05)
        raise RuntimeError("redis-server did not answer PING")

    def stop(self) -> None:
        """Stop it (SIGTERM: it writes its data and exits); start() again brings the same data back."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        if self.process is not None:
            self.log.close()
        self.process = None

    def kill_and_wipe(self) -> None:
        """SIGKILL it and delete its data: the next start() is an empty broker on the same port."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)
            self.log.close()
        self.process = None
        for path in self.base.iterdir():
            if path.name != "redis.log":
                shutil.rmtree(path) if path.is_dir() else path.unlink()

    def queue_length(self, queue: str = "grader") -> int:
        """Messages waiting in a Celery queue (a Redis list of that name)."""
        import redis

        client = redis.Redis(host="127.0.0.1", port=self.port)
        try:
            return int(client.llen(queue))
        finally:
            client.close()

    def close(self) -> None:
        self.stop()
        shutil.rmtree(self.base, ignore_errors=True)
