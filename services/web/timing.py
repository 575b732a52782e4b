"""Per-request stage timings as a `Server-Timing` header (a debug setting, off by default).

With it on, each request carries a dict of stage -> milliseconds in a context variable; code on the
request's path adds to it with `span(name)` (or `add`), and the middleware writes the dict into the
response's `Server-Timing` header (`app` = the whole request inside the ASGI app). `eventkg bench
load` collects the header into a per-stage breakdown, so where a request's time goes is measured in
the running service rather than part by part in another process. Off, `span` costs one context
variable read.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from contextvars import ContextVar

from starlette.types import ASGIApp, Message, Receive, Scope, Send

_SPANS: ContextVar[dict[str, float] | None] = ContextVar("server_timing_spans", default=None)


def add(name: str, ms: float) -> None:
    """Adds `ms` to stage `name` of the current request (nothing when timing is off)."""
    spans = _SPANS.get()
    if spans is not None:
        spans[name] = spans.get(name, 0.0) + ms


@contextmanager
def span(name: str) -> Iterator[None]:
    """Times the block into stage `name` of the current request (nothing when timing is off)."""
    if _SPANS.get() is None:
        yield
        return
    start = time.perf_counter()
    try:
        yield
    finally:
        add(name, (time.perf_counter() - start) * 1000)


def header_value(spans: dict[str, float]) -> str:
    return ", ".join(f"{name};dur={ms:.3f}" for name, ms in spans.items())


def parse_header(value: str) -> dict[str, float]:
    """`a;dur=1.5, b;dur=2` -> {a: 1.5, b: 2.0}; entries without a duration are skipped."""
    out: dict[str, float] = {}
    for entry in value.split(","):
        name, _, params = entry.strip().partition(";")
        for param in params.split(";"):
            key, _, number = param.strip().partition("=")
            if key == "dur" and name:
                with suppress(ValueError):
                    out[name] = float(number)
    return out


class ServerTimingMiddleware:
    """Outermost: starts the request's span dict and writes it into the response headers."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        spans: dict[str, float] = {}
        token = _SPANS.set(spans)
        start = time.perf_counter()

        async def send_with_timing(message: Message) -> None:
            if message["type"] == "http.response.start":
                timing = {"app": (time.perf_counter() - start) * 1000, **spans}
                headers = list(message.get("headers", []))
                headers.append((b"server-timing", header_value(timing).encode()))
                message = {**message, "headers": headers}
            await send(message)

        try:
            await self.app(scope, receive, send_with_timing)
        finally:
            _SPANS.reset(token)
