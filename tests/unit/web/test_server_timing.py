"""The debug Server-Timing header: stages added on the request's path, nothing without the middleware."""

from __future__ import annotations

import asyncio

from fastapi import FastAPI
from fastapi.testclient import TestClient

from bench.load import stage_summary
from services.web import timing
from services.web.timing import ServerTimingMiddleware, parse_header


def _app(with_timing: bool) -> FastAPI:
    app = FastAPI()

    @app.get("/work")
    async def work() -> dict[str, int]:
        with timing.span("outer"):
            await asyncio.sleep(0.001)
            timing.add("counted", 2.5)
            timing.add("counted", 1.5)
        return {"ok": 1}

    if with_timing:
        app.add_middleware(ServerTimingMiddleware)
    return app


def test_stages_reach_the_header() -> None:
    answer = TestClient(_app(True)).get("/work")
    stages = parse_header(answer.headers["server-timing"])
    assert answer.json() == {"ok": 1}
    assert stages["counted"] == 4.0 and stages["outer"] >= 1.0 and stages["app"] >= stages["outer"]


def test_without_the_middleware_spans_are_no_ops() -> None:
    answer = TestClient(_app(False)).get("/work")
    assert answer.status_code == 200 and "server-timing" not in answer.headers


def test_parse_header_skips_entries_without_a_duration() -> None:
    assert parse_header("a;dur=1.5, b;desc=x, c;dur=oops, d;dur=2") == {"a": 1.5, "d": 2.0}


def test_stage_summary_counts_a_missing_stage_as_zero() -> None:
    summary = stage_summary([(10.0, {"app": 8.0, "embed": 5.0}), (20.0, {"app": 15.0})])
    assert summary["client"]["max"] == 20.0 and summary["outside_app"]["p50"] in (2.0, 5.0)
    assert summary["embed"]["n"] == 2 and summary["embed"]["mean"] == 2.5
