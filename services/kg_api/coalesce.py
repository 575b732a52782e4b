"""Merging concurrent graph reads into fewer round trips.

Each retrieval costs the process a Bolt transaction (driver work in Python, under the GIL) however
small it is; under concurrent load that overhead, not Neo4j, bounds throughput. A `Coalescer` runs a
batch function for the items of many concurrent callers at once: a call made while `max_in_flight`
batches are running waits and joins the next batch, so a lone request goes at once (no window, no
added latency) and a busy service sends a few larger queries instead of many small ones. Two batches
in flight keep Neo4j's cores busy (one transaction runs on one server thread).
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Sequence
from typing import Generic, TypeVar

In = TypeVar("In")
Out = TypeVar("Out")

RunBatch = Callable[[list[In]], Awaitable[list[Out]]]


class Coalescer(Generic[In, Out]):
    def __init__(self, run: RunBatch[In, Out], max_batch: int = 64, max_in_flight: int = 2,
                 shared_errors: tuple[type[Exception], ...] = ()) -> None:
        """shared_errors: failures that concern every caller alike (the store is down), given to all
        of a merged batch's callers; any other failure makes each caller's items run alone."""
        self._run = run
        self._shared_errors = shared_errors
        self._max_batch = max_batch
        self._max_in_flight = max_in_flight
        self._pending: list[tuple[list[In], asyncio.Future[list[Out]]]] = []
        self._in_flight = 0
        self._tasks: set[asyncio.Task[None]] = set()
        self._closed = False
        self._running: set[asyncio.Future[list[Out]]] = set()  # callers of the batches in flight

    @property
    def in_flight(self) -> int:
        return self._in_flight

    @property
    def queued(self) -> int:
        return len(self._pending)

    async def submit(self, items: Sequence[In]) -> list[Out]:
        """`run(items)`'s results, in order, perhaps computed in one call with other callers' items."""
        if not items:
            return []
        if self._closed:
            raise RuntimeError("the service is shutting down")
        future: asyncio.Future[list[Out]] = asyncio.get_running_loop().create_future()
        self._pending.append((list(items), future))
        self._maybe_start()
        return await future

    def _maybe_start(self) -> None:
        while self._pending and self._in_flight < self._max_in_flight and not self._closed:
            # Take whole callers, up to max_batch items (a larger single caller goes alone).
            taken: list[tuple[list[In], asyncio.Future[list[Out]]]] = []
            size = 0
            while self._pending and (not taken or size + len(self._pending[0][0]) <= self._max_batch):
                items, future = self._pending.pop(0)
                if future.done():  # its request was cancelled while it waited
                    continue
                taken.append((items, future))
                size += len(items)
            if not taken:
                return
            self._in_flight += 1
            self._running.update(future for _, future in taken)
            task = asyncio.get_running_loop().create_task(self._flush(taken))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def close(self) -> None:
        self._closed = True
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        # A task cancelled before it ever ran did not reach its `finally`: fail its callers here.
        for future in [f for _, f in self._pending] + list(self._running):
            if not future.done():
                future.set_exception(RuntimeError("the service is shutting down"))
        self._pending.clear()
        self._running.clear()
        self._in_flight = 0

    async def _flush(self, taken: list[tuple[list[In], asyncio.Future[list[Out]]]]) -> None:
        try:
            if len(taken) == 1:
                await self._settle(*taken[0])
                return
            merged = [item for items, _ in taken for item in items]
            try:
                results = await self._run(merged)
                if len(results) != len(merged):
                    raise RuntimeError(f"batch returned {len(results)} results for {len(merged)} items")
            except self._shared_errors as exc:
                for _, future in taken:
                    if not future.done():
                        future.set_exception(exc)
                return
            except Exception:
                # Each caller gets its own outcome: one caller's bad input (or its error) must not
                # fail the others that happened to share its batch.
                await asyncio.gather(*(self._settle(items, future) for items, future in taken))
                return
            start = 0
            for items, future in taken:
                if not future.done():
                    future.set_result(results[start:start + len(items)])
                start += len(items)
        finally:
            for _, future in taken:  # only when this task was cancelled: no caller may wait forever
                self._running.discard(future)
                if not future.done():
                    future.set_exception(RuntimeError("the graph read was cancelled"))
            self._in_flight -= 1
            self._maybe_start()

    async def _settle(self, items: list[In], future: asyncio.Future[list[Out]]) -> None:
        try:
            result = await self._run(items)
        except Exception as exc:
            if not future.done():
                future.set_exception(exc)
            return
        if not future.done():
            future.set_result(result)
