"""Request limits: submissions per student per minute (in memory, per server process), request body size and
how long a request body may stall."""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from grader.service.errors import APIError

WINDOW_S = 60.0


class RateLimiter:
    """At most `per_minute` events per key in any 60-second window (a sliding log of timestamps)."""

    def __init__(self, per_minute: int, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.per_minute = per_minute
        self._clock = clock
        self._events: dict[object, deque[float]] = {}
        self._lock = threading.Lock()

    def hit(self, key: object) -> float:
        """Count one event for `key` and return its time stamp (for `forget`), or raise a 429 APIError (with
        Retry-After) if it is over the limit."""
        now = self._clock()
        with self._lock:
            events = self._events.setdefault(key, deque())
            while events and events[0] <= now - WINDOW_S:
                events.popleft()
            if len(events) >= self.per_minute:
                retry = max(1, math.ceil(events[0] + WINDOW_S - now))
                raise APIError(429, f"too many submissions: at most {self.per_minute} per minute; try again in "
                                    f"{retry} s", headers={"Retry-After": str(retry)})
            events.append(now)
            if len(self._events) > 10_000:  # forget idle keys so memory stays bounded
                for k in [k for k, v in self._events.items() if not v or v[-1] <= now - WINDOW_S]:
                    del self._events[k]
        return now

    def forget(self, key: object, stamp: float) -> None:
        """Undo one `hit` (the event it counted was refused after all: it uses up none of the budget)."""
        with self._lock:
            events = self._events.get(key)
            if events is not None and stamp in events:
                events.remove(stamp)


class BodySizeLimit:
    """ASGI middleware: a request body over `max_bytes` is answered 413 (by Content-Length, or while reading);
    one that stalls (no chunk for `stall_timeout_s` while more is announced) is answered 408 and its
    connection closed. (uvicorn's timeouts are for idle connections, not for a body that stops halfway.)"""

    def __init__(self, app: ASGIApp, max_bytes: int, stall_timeout_s: float = 30.0) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.stall_timeout_s = stall_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None:
            try:
                too_big = int(length) > self.max_bytes
            except ValueError:
                too_big = False  # the server rejects a malformed Content-Length itself
            if too_big:
                await self._reject(send)
                return
        received = 0
        body_done = False

        async def limited_receive() -> Message:
            nonlocal received, body_done
            if body_done:  # after the body, receive() waits for the disconnect: no timeout then
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), self.stall_timeout_s)
            except TimeoutError:
                raise HTTPException(408, f"the request body stalled: nothing received for "
                                         f"{self.stall_timeout_s:g} s", headers={"Connection": "close"}) from None
            if message["type"] != "http.request" or not message.get("more_body", False):
                body_done = True
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    # An HTTPException, not an APIError: FastAPI re-raises it from its own body reading
                    # (other errors there become a 400); the app's handler answers it as a 413
                    raise HTTPException(413, self._message())
            return message

        await self.app(scope, limited_receive, send)

    def _message(self) -> str:
        return f"request body over the {self.max_bytes}-byte limit"

    async def _reject(self, send: Send) -> None:
        body = json.dumps({"detail": self._message(), "field": None}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


class ReadConcurrencyLimit:
    """ASGI middleware: at most `limit` GET/HEAD requests are handled at once; the others wait (parked, costing
    nothing) in arrival order. A burst of hundreds of reads then keeps the event loop's every turn short, so
    what is exempt (`/healthz`) and the posts are answered promptly. Only reads are held back: they have no
    body, and their answers (JSON, PNGs of tens of KiB) fit the socket's buffer, so no slow client keeps a
    slot."""

    def __init__(self, app: ASGIApp, limit: int, exempt: tuple[str, ...] = ("/healthz",)) -> None:
        self.app = app
        self.exempt = exempt
        self._slots = asyncio.Semaphore(limit)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("GET", "HEAD") or scope["path"] in self.exempt:
            await self.app(scope, receive, send)
            return
        async with self._slots:
            await self.app(scope, receive, send)
