"""The coalescer of graph reads: merging, bounds, per-caller errors, cancellation (no timing)."""

from __future__ import annotations

import asyncio

import pytest

from services.kg_api.coalesce import Coalescer
from tests.unit.kg_api.async_helpers import until

pytestmark = pytest.mark.anyio


class FakeRead:
    """Doubles each item; holds every call until released; fails a call holding a 'bad' item."""

    def __init__(self) -> None:
        self.calls: list[list[object]] = []
        self.release = asyncio.Event()

    async def __call__(self, items: list[object]) -> list[object]:
        self.calls.append(list(items))
        await self.release.wait()
        if "bad" in items:
            raise ValueError("bad input")
        return [item * 2 for item in items]  # type: ignore[operator]


async def test_a_lone_call_runs_at_once_and_later_callers_join_the_next_batch() -> None:
    read = FakeRead()
    c = Coalescer(read, max_batch=64, max_in_flight=1)
    first = asyncio.create_task(c.submit([1]))
    await until(lambda: len(read.calls) == 1)
    later = [asyncio.create_task(c.submit([n, n + 10])) for n in (2, 3, 4)]
    await until(lambda: c.queued == 3)
    read.release.set()
    assert await first == [2]
    assert [await t for t in later] == [[4, 24], [6, 26], [8, 28]]
    assert read.calls == [[1], [2, 12, 3, 13, 4, 14]]
    assert c.in_flight == 0


async def test_in_flight_and_batch_size_are_bounded() -> None:
    read = FakeRead()
    c = Coalescer(read, max_batch=3, max_in_flight=2)
    tasks = [asyncio.create_task(c.submit([n])) for n in range(8)]
    await until(lambda: len(read.calls) == 2)
    assert c.in_flight == 2
    read.release.set()
    assert [await t for t in tasks] == [[2 * n] for n in range(8)]
    assert all(len(call) <= 3 for call in read.calls) and sum(map(len, read.calls)) == 8
    big = await c.submit(list(range(5)))  # one caller larger than max_batch goes alone, whole
    assert big == [0, 2, 4, 6, 8] and read.calls[-1] == [0, 1, 2, 3, 4]


async def test_one_callers_error_does_not_fail_the_others_in_its_batch() -> None:
    read = FakeRead()
    c = Coalescer(read, max_in_flight=1)
    blocker = asyncio.create_task(c.submit([0]))
    await until(lambda: len(read.calls) == 1)
    good = asyncio.create_task(c.submit([1]))
    bad = asyncio.create_task(c.submit(["bad"]))
    await until(lambda: c.queued == 2)
    read.release.set()
    assert await blocker == [0] and await good == [2]
    with pytest.raises(ValueError, match="bad input"):
        await bad
    assert [1, "bad"] in read.calls and [1] in read.calls and ["bad"] in read.calls  # merged, then alone


async def test_a_cancelled_waiter_is_dropped_and_close_fails_the_rest() -> None:
    read = FakeRead()
    c = Coalescer(read, max_in_flight=1)
    running = asyncio.create_task(c.submit([1]))
    await until(lambda: len(read.calls) == 1)
    gone = asyncio.create_task(c.submit([2]))
    kept = asyncio.create_task(c.submit([3]))
    await until(lambda: c.queued == 2)
    gone.cancel()
    await asyncio.gather(gone, return_exceptions=True)
    read.release.set()
    assert await running == [2] and await kept == [6]
    assert [2] not in read.calls and [2, 3] not in read.calls

    read.release.clear()
    stuck = asyncio.create_task(c.submit([4]))
    waiting = asyncio.create_task(c.submit([5]))
    await until(lambda: c.queued == 1)
    await c.close()
    for task in (stuck, waiting):
        with pytest.raises(RuntimeError):
            await task
    assert c.in_flight == 0


async def test_a_shared_error_reaches_every_caller_without_a_retry_each() -> None:
    class Down(Exception):
        pass

    calls: list[list[int]] = []
    gate = asyncio.Event()

    async def read(items: list[int]) -> list[int]:
        calls.append(items)
        await gate.wait()
        raise Down("store down")

    c = Coalescer(read, max_in_flight=1, shared_errors=(Down,))
    first = asyncio.create_task(c.submit([1]))
    await until(lambda: len(calls) == 1)
    rest = [asyncio.create_task(c.submit([n])) for n in (2, 3)]
    await until(lambda: c.queued == 2)
    gate.set()
    for task in (first, *rest):
        with pytest.raises(Down):
            await task
    assert calls == [[1], [2, 3]]
