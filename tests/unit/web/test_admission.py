"""The admission queue, flooded over real HTTP: `limit` requests are served at once, `queue` more wait
in order, every other one is answered at once 503 `overloaded` with Retry-After; health routes are
never queued. The served requests block on an event the test sets, so the counts do not depend on
timing; then the real services' apps show the middleware is installed from their settings."""

from __future__ import annotations

import asyncio

import httpx
import pytest
from fastapi import FastAPI

from bench.harness import serve_app_in_thread
from services.kg_api.app import create_app as create_kg_api
from services.kg_api.settings import KgApiSettings
from services.planner.app import create_app as create_planner
from services.planner.settings import PlannerSettings
from services.web.admission import (
    MIN_LIMIT,
    WINDOW,
    AdmissionConfig,
    AdmissionMiddleware,
    AdmissionQueue,
    install_admission,
)


def _blocking_app(limit: int, queue: int, max_wait_ms: float) -> tuple[FastAPI, dict[str, object]]:
    app = FastAPI()
    state: dict[str, object] = {"entered": 0}
    release: list[asyncio.Event] = []

    @app.post("/v1/work")
    async def work() -> dict[str, bool]:
        if not release:
            release.append(asyncio.Event())
        state["entered"] = int(state["entered"]) + 1  # type: ignore[call-overload]
        await release[0].wait()
        return {"ok": True}

    @app.post("/release")
    async def open_gate() -> dict[str, int]:
        release[0].set()
        return {"entered": int(state["entered"])}  # type: ignore[call-overload]

    @app.get("/healthz")
    async def health() -> dict[str, str]:
        return {"status": "ok"}

    install_admission(app, AdmissionConfig(_env_file=None, admission_limit=limit, admission_queue=queue,  # type: ignore[call-arg]
                                           admission_max_wait_ms=max_wait_ms, overload_retry_after_s=2))
    return app, state


async def _flood(url: str, n: int) -> tuple[list[httpx.Response], httpx.Response, httpx.Response, httpx.Response]:
    limits = httpx.Limits(max_connections=n + 4)
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as client:
        pending = [asyncio.ensure_future(client.post("/v1/work")) for _ in range(n)]
        # The rejected ones come back while the admitted ones still block: wait for exactly those.
        rejected = []
        while len(rejected) < n - 4:
            done, _ = await asyncio.wait([p for p in pending if p not in rejected],
                                         return_when=asyncio.FIRST_COMPLETED)
            rejected += list(done)
        health = await client.get("/healthz")  # never queued, though the queue is full
        gate = await client.post("/release")
        answers = await asyncio.gather(*pending)
        after = await client.post("/v1/work")  # places were handed back: a lone request goes in
    return list(answers), health, gate, after


def test_a_flood_gets_limit_plus_queue_served_and_every_other_request_an_early_503() -> None:
    app, _ = _blocking_app(limit=2, queue=2, max_wait_ms=600_000)
    with serve_app_in_thread(app, what="the admission app") as url:
        answers, health, gate, after = asyncio.run(_flood(url, 20))
    codes = sorted(r.status_code for r in answers)
    assert codes == [200] * 4 + [503] * 16
    for r in answers:
        if r.status_code == 503:
            assert r.headers["retry-after"] == "2"
            assert r.json()["error"]["code"] == "overloaded" and "capacity" in r.json()["error"]["message"]
    assert health.status_code == 200
    assert gate.json()["entered"] == 2  # the two queued ones were still waiting, not running
    assert after.status_code == 200


def test_a_request_that_waits_longer_than_the_max_wait_is_turned_away() -> None:
    async def scenario() -> list[bool]:
        q = AdmissionQueue(limit=1, queue=5, max_wait_s=0.01)
        assert await q.acquire()
        waited = await q.acquire()  # nobody releases: it waits its 10 ms and is turned away
        q.release()
        again = await q.acquire()  # the place was handed back, not lost with the timed-out waiter
        return [waited, again, q.active == 1, q.waiting == 0, q.rejected == 1]

    assert asyncio.run(scenario()) == [False, True, True, True, True]


def test_a_timed_out_waiter_does_not_take_up_the_queue() -> None:
    async def scenario() -> list[bool]:
        q = AdmissionQueue(limit=1, queue=1, max_wait_s=0.01)
        assert await q.acquire()
        timed_out = await q.acquire()  # its slot stays in the deque until a release passes it
        q.max_wait_s = 60
        later = asyncio.ensure_future(q.acquire())  # the queue is empty again: it may wait
        await asyncio.sleep(0)
        q.release()
        return [timed_out, await later, q.active == 1, q.rejected == 1]

    assert asyncio.run(scenario()) == [False, True, True, True]


def test_a_waiter_cancelled_while_queued_does_not_leak_its_place() -> None:
    async def scenario() -> tuple[int, int]:
        q = AdmissionQueue(limit=1, queue=5, max_wait_s=60)
        assert await q.acquire()
        waiter = asyncio.ensure_future(q.acquire())
        await asyncio.sleep(0)
        waiter.cancel()
        with pytest.raises(asyncio.CancelledError):
            await waiter
        q.release()  # no live waiter: the place is free again
        return q.active, q.waiting

    assert asyncio.run(scenario()) == (0, 0)


async def _serve(q: AdmissionQueue, served_s: float, n: int,
                 pending: list[asyncio.Future[bool]]) -> list[tuple[int, int]]:
    """n times: one more request arrives, then one served for `served_s` finishes; (limit, active) after each."""
    seen = []
    for _ in range(n):
        pending.append(asyncio.ensure_future(q.acquire()))
        await asyncio.sleep(0)
        q.release(served_s)
        await asyncio.sleep(0)
        seen.append((q.current, q.active))
    return seen


@pytest.mark.parametrize("target_s", [0.0, 0.05])
def test_with_a_target_the_limit_shrinks_while_requests_are_slower_and_grows_back_to_the_limit(target_s: float) -> None:
    async def scenario() -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
        q = AdmissionQueue(limit=8, queue=1000, max_wait_s=600, target_s=target_s)
        for _ in range(8):
            assert await q.acquire()
        pending: list[asyncio.Future[bool]] = []
        slow = await _serve(q, 0.2, WINDOW * 6, pending)
        fast = await _serve(q, 0.01, WINDOW * 12, pending)
        for future in pending:
            future.cancel()
        await asyncio.gather(*pending, return_exceptions=True)
        return slow, fast

    slow, fast = asyncio.run(scenario())
    if not target_s:  # a fixed limit: served times do not matter
        assert {limit for limit, _ in slow + fast} == {8} and all(active == 8 for _, active in slow + fast)
        return
    limits = [limit for limit, _ in slow]
    assert limits[0] == 8 and limits[-1] == MIN_LIMIT and limits == sorted(limits, reverse=True)
    assert slow[WINDOW - 1][0] == 6  # a quarter off after the first slow window
    # no more served at once than the limit, once the requests over it have finished
    assert all(active <= limit for limit, active in slow[WINDOW * 3:] + fast)
    grown = [limit for limit, _ in fast]
    assert grown == sorted(grown) and grown[-1] == 8 and fast[-1][1] == 8  # back to the limit, never past it


@pytest.mark.parametrize("limit", [0, 8])
def test_both_services_install_the_queue_from_their_settings(limit: int) -> None:
    kg = create_kg_api(KgApiSettings(_env_file=None, admission_limit=limit))  # type: ignore[call-arg]
    planner = create_planner(PlannerSettings(_env_file=None, plan_model=False, admission_limit=limit))  # type: ignore[call-arg]
    for app in (kg, planner):
        installed = [m for m in app.user_middleware if m.cls is AdmissionMiddleware]
        assert len(installed) == (1 if limit else 0)
        if limit:
            assert installed[0].kwargs["admission"].limit == limit
