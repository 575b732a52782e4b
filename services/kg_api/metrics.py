"""Prometheus metrics of one app instance (its own registry, so several apps in a process don't clash)."""

from __future__ import annotations

import time
from typing import Any

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)
from starlette.types import ASGIApp, Message, Receive, Scope, Send

_LATENCY_BUCKETS = (0.002, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
_BATCH_BUCKETS = (1, 2, 4, 8, 16, 32, 64, 128, 256, 512)


class Metrics:
    content_type = CONTENT_TYPE_LATEST

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter("kg_api_requests_total", "HTTP requests answered",
                                ["method", "route", "status"], registry=r)
        self.latency = Histogram("kg_api_request_duration_seconds", "HTTP request latency",
                                 ["method", "route"], buckets=_LATENCY_BUCKETS, registry=r)
        self.in_flight = Gauge("kg_api_requests_in_flight", "HTTP requests being served", registry=r)
        self.overloaded = Counter("kg_api_overloaded_total",
                                  "Requests answered 503 overloaded by the admission queue", registry=r)
        self.store_errors = Counter("kg_api_store_errors_total",
                                    "Requests failed because Neo4j was unavailable", ["kind"], registry=r)
        self.embedding_batch = Histogram("kg_api_embedding_batch_size", "Texts per embedding model call",
                                         buckets=_BATCH_BUCKETS, registry=r)
        self.embedding_source = Counter("kg_api_embedding_texts_total",
                                        "Query texts embedded, by where the vector came from",
                                        ["source"], registry=r)  # cache | stored | model

    def render(self) -> bytes:
        return generate_latest(self.registry)


def _route_of(scope: Scope) -> str:
    route: Any = scope.get("route")
    # The template, not the raw path, so /v1/events/{uid} is one series rather than one per uid.
    return getattr(route, "path_format", None) or getattr(route, "path", None) or "unmatched"


class MetricsMiddleware:
    """Counts and times every HTTP request (pure ASGI, so streaming and errors are counted too)."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = 500
        start = time.perf_counter()

        async def send_and_record(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        self.metrics.in_flight.inc()
        try:
            await self.app(scope, receive, send_and_record)
        finally:
            self.metrics.in_flight.dec()
            route, method = _route_of(scope), scope.get("method", "")
            self.metrics.requests.labels(method=method, route=route, status=str(status)).inc()
            self.metrics.latency.labels(method=method, route=route).observe(time.perf_counter() - start)
