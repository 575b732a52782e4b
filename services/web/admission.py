"""A bounded admission queue in front of a service's /v1 routes.

Without it every request that arrives is taken in at once: under more load than the CPU can serve,
all of them share it, each one slows down and latency grows without limit (the service answered
fewer requests at 32 clients than at 8, with a p99 of seconds). With it at most `limit` requests are
served at once, at most `queue` more wait in arrival order, and none waits longer than `max_wait_s`:
a request beyond that is answered at once with 503 `overloaded` and `Retry-After`, so a client
learns early that it should back off instead of timing out.

With a latency target the number served at once adapts between 2 and `limit`: a window of served
requests slower than the target (their 90th percentile, admission wait excluded) cuts it by a
quarter, one well under the target while requests were waiting raises it by one. A fixed limit
suits the machine it was sized on; on slower or shared cores the same number in flight only
queues for the CPU, and every one of them answers late.

Pure ASGI (no per-request thread or task) and single-threaded by the event loop, so the counters
need no lock. Health, readiness, metrics and the OpenAPI document are never queued.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from fastapi import FastAPI
from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict
from starlette.types import ASGIApp, Receive, Scope, Send

from kg_schema.paths import LOCAL_ENV_FILE
from services.web import timing
from services.web.errors import error_body


def limit_field(default: int, note: str = "") -> Any:
    return Field(default=default, ge=0, description="/v1 requests served at once; more wait in the admission "
                 "queue (0: no limit, every request is taken in at once)" + note)


def queue_field(default: int, note: str = "") -> Any:
    return Field(default=default, ge=0, description="/v1 requests that may wait for a place; one more is "
                 "answered 503 `overloaded` at once, with Retry-After" + note)


def max_wait_field(default: float, note: str = "") -> Any:
    return Field(default=default, ge=0, description="longest wait in the admission queue before a 503 "
                 "`overloaded` (bounds the latency a client sees under overload)" + note)


def target_field(default: float, note: str = "") -> Any:
    return Field(default=default, ge=0, description="latency target of a served /v1 request (ms, admission "
                 "wait excluded): the number served at once adapts between 2 and the admission limit to keep "
                 "the slowest tenth of requests under it (0: the limit is fixed)" + note)


class AdmissionConfig(BaseSettings):
    """The admission settings both services share (mixed into their settings classes; a service may
    give them other defaults with the field functions above)."""

    model_config = SettingsConfigDict(env_prefix="EVENTKG_", env_file=str(LOCAL_ENV_FILE),
                                      env_file_encoding="utf-8", extra="ignore")

    admission_limit: int = limit_field(16)
    admission_queue: int = queue_field(64)
    admission_max_wait_ms: float = max_wait_field(500.0)
    admission_target_ms: float = target_field(0.0)
    overload_retry_after_s: int = Field(default=1, ge=1, description="Retry-After seconds of a 503 `overloaded`")


WINDOW = 16            # served requests judged together against the latency target
SHRINK = 0.75          # the limit's cut when a window's 90th percentile is over the target
GROW_BELOW = 0.7       # the limit grows by one when it is under this share of the target
# The fewest served at once: with two, one request's model call overlaps another's graph read (kg_api);
# with one, the cores idle in turn and fewer answers come back without a shorter wait.
MIN_LIMIT = 2


class AdmissionQueue:
    """`limit` requests at once (or fewer, adapted to `target_s`), `queue` more waiting FIFO, each for
    at most `max_wait_s`."""

    def __init__(self, limit: int, queue: int, max_wait_s: float, target_s: float = 0.0) -> None:
        self.limit = limit
        self.queue = queue
        self.max_wait_s = max_wait_s
        self.target_s = target_s
        self.current = limit  # the number served at once now: `limit` unless a target adapts it
        self.active = 0
        self._waiters: deque[asyncio.Future[None]] = deque()
        self._window: list[float] = []
        self._demand = False  # a request waited or was turned away during the window
        self.rejected = 0

    @property
    def waiting(self) -> int:
        return sum(1 for slot in self._waiters if not slot.done())

    async def acquire(self) -> bool:
        """True once the request may run; False when it must be turned away (queue full, or waited too long)."""
        # Slots of waiters that timed out stay in the deque until release() passes them: they must
        # neither hold a free place back nor count against the queue's length.
        waiting = self.waiting
        if self.active < self.current and not waiting:
            self.active += 1
            return True
        self._demand = True
        if waiting >= self.queue or self.max_wait_s <= 0:
            self.rejected += 1
            return False
        slot: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.append(slot)
        try:
            # asyncio.wait, not wait_for: the slot is never cancelled under our feet, so a slot
            # handed over at the moment the wait ends is seen as granted, not lost.
            await asyncio.wait({slot}, timeout=self.max_wait_s)
        except BaseException:  # the request was cancelled while it waited (client gone)
            if slot.done() and not slot.cancelled():
                self.release()  # handed over just now: pass it on
            else:
                slot.cancel()
            raise
        if slot.done():
            return True
        slot.cancel()  # left in the deque: release() skips cancelled slots
        self.rejected += 1
        return False

    def release(self, served_s: float | None = None) -> None:
        """The request is done (served for `served_s` seconds): hand its place to the longest waiter,
        if any and the limit still allows it."""
        if served_s is not None and self.target_s > 0:
            self._observe(served_s)
        self.active -= 1
        # Under a shrunk limit no waiter goes in; under a grown one more than one may.
        while self.active < self.current and self._hand_over():
            self.active += 1

    def _hand_over(self) -> bool:
        while self._waiters:
            slot = self._waiters.popleft()
            if not slot.done():
                slot.set_result(None)
                return True
        return False

    def _observe(self, served_s: float) -> None:
        self._window.append(served_s)
        if len(self._window) < WINDOW:
            return
        slow = sorted(self._window)[int(0.9 * (len(self._window) - 1))]
        if slow > self.target_s:
            self.current = max(min(MIN_LIMIT, self.limit), min(self.current - 1, int(self.current * SHRINK)))
        elif slow < GROW_BELOW * self.target_s and self._demand:
            self.current = min(self.limit, self.current + 1)
        self._window.clear()
        self._demand = False


class AdmissionMiddleware:
    """Queues the requests whose path starts with `prefix`; the rest pass straight through."""

    def __init__(self, app: ASGIApp, admission: AdmissionQueue, retry_after_s: int, prefix: str = "/v1/",
                 on_reject: Callable[[], None] | None = None) -> None:
        self.app = app
        self.admission = admission
        self.prefix = prefix
        self.on_reject = on_reject
        self._body = json.dumps(error_body(
            "overloaded", f"the service is at capacity ({admission.limit} requests served, {admission.queue} "
            f"waiting): retry after {retry_after_s} s")).encode()
        self._headers = [(b"content-type", b"application/json"), (b"retry-after", str(retry_after_s).encode()),
                         (b"content-length", str(len(self._body)).encode())]

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not scope["path"].startswith(self.prefix):
            await self.app(scope, receive, send)
            return
        with timing.span("admission"):
            admitted = await self.admission.acquire()
        if not admitted:
            if self.on_reject is not None:
                self.on_reject()
            await send({"type": "http.response.start", "status": 503, "headers": self._headers})
            await send({"type": "http.response.body", "body": self._body})
            return
        start = time.perf_counter()
        try:
            await self.app(scope, receive, send)
        finally:
            self.admission.release(time.perf_counter() - start)


def install_admission(app: FastAPI, config: AdmissionConfig, on_reject: Callable[[], None] | None = None) -> None:
    """Adds the middleware when a limit is set (0: every request is taken in at once)."""
    if config.admission_limit > 0:
        app.add_middleware(AdmissionMiddleware, admission=AdmissionQueue(
            config.admission_limit, config.admission_queue, config.admission_max_wait_ms / 1000,
            config.admission_target_ms / 1000),
            retry_after_s=config.overload_retry_after_s, on_reject=on_reject)
