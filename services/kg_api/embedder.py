"""Query embeddings without blocking the event loop.

Where a vector comes from, cheapest first: the LRU cache; the graph (a query equal to an event's text
reuses the event's stored embedding, when the graph was embedded with the same model); the model.
Model calls run in one worker thread, one call at a time; texts that arrive while a call runs wait
and go together into the next call, so concurrent requests are micro-batched without a fixed delay.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from kg_schema.embedding import Encode
from kg_schema.lru import LruCache
from services.kg_api.metrics import Metrics
from services.web import timing

log = logging.getLogger(__name__)

StoredLookup = Callable[[Sequence[str]], Awaitable[Mapping[str, Sequence[float]]]]


class MicroBatcher:
    """Feeds a blocking `encode` from many coroutines; one call in flight, the rest queue behind it."""

    def __init__(self, encode: Encode, max_batch: int = 256, window_s: float = 0.0,
                 on_batch: Callable[[int], None] | None = None,
                 thread_init: Callable[[], None] | None = None) -> None:
        self._encode = encode
        self._max_batch = max_batch
        self._window_s = window_s
        self._on_batch = on_batch
        self._queue: list[str] = []
        # one future per distinct text: its vector and the milliseconds of the model call it was in
        self._waiting: dict[str, asyncio.Future[tuple[np.ndarray, float]]] = {}
        self._wakeup: asyncio.Event | None = None
        self._worker: asyncio.Task[None] | None = None
        self._busy = False
        # thread_init runs in the worker thread before its first call (e.g. torch's per-thread pool size).
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kg-api-embed",
                                            initializer=thread_init)

    @property
    def queued(self) -> int:
        return len(self._queue)

    @property
    def idle(self) -> bool:
        """Nothing queued and no model call running."""
        return not self._queue and not self._busy

    async def encode(self, texts: Sequence[str]) -> list[np.ndarray]:
        loop = asyncio.get_running_loop()
        futures = []
        for text in texts:
            future = self._waiting.get(text)
            if future is None:
                future = loop.create_future()
                self._waiting[text] = future
                self._queue.append(text)
            futures.append(future)
        self._ensure_worker()
        assert self._wakeup is not None
        self._wakeup.set()
        # shield: a cancelled request must not cancel a future other requests share.
        done = await asyncio.gather(*(asyncio.shield(f) for f in futures))
        timing.add("model", max((ms for _, ms in done), default=0.0))
        return [vector for vector, _ in done]

    def _ensure_worker(self) -> None:
        if self._worker is None or self._worker.done():
            self._wakeup = asyncio.Event()
            self._worker = asyncio.get_running_loop().create_task(self._run(), name="kg-api-embed-batcher")

    async def _run(self) -> None:
        assert self._wakeup is not None
        loop = asyncio.get_running_loop()
        while True:
            await self._wakeup.wait()
            self._wakeup.clear()
            # Let requests scheduled in this same loop turn enqueue too (or wait the window).
            await asyncio.sleep(self._window_s)
            while self._queue:
                batch, self._queue = self._queue[: self._max_batch], self._queue[self._max_batch:]
                self._busy = True
                try:
                    vectors, model_ms = await loop.run_in_executor(self._executor, self._timed_encode, batch)
                    rows = np.asarray(vectors, dtype=np.float32)
                    if rows.shape[0] != len(batch):
                        raise RuntimeError(f"model returned {rows.shape[0]} vectors for {len(batch)} texts")
                except Exception as exc:  # every waiter must hear of it, whatever the model raised
                    for text in batch:
                        self._settle(text, exc)
                    continue
                finally:
                    self._busy = False
                if self._on_batch is not None:
                    self._on_batch(len(batch))
                for text, row in zip(batch, rows, strict=True):
                    self._settle(text, (row, model_ms))

    def _timed_encode(self, batch: list[str]) -> tuple[Any, float]:
        start = time.perf_counter()
        vectors = self._encode(batch)
        return vectors, (time.perf_counter() - start) * 1000

    def _settle(self, text: str, outcome: tuple[np.ndarray, float] | BaseException) -> None:
        future = self._waiting.pop(text, None)
        if future is None or future.done():
            return
        if isinstance(outcome, BaseException):
            future.set_exception(outcome)
        else:
            future.set_result(outcome)

    async def close(self) -> None:
        if self._worker is not None:
            self._worker.cancel()
            await asyncio.gather(self._worker, return_exceptions=True)
            self._worker = None
        for text in list(self._waiting):
            self._settle(text, RuntimeError("the embedder was closed"))
        self._queue.clear()
        self._executor.shutdown(wait=False, cancel_futures=True)


def _discard(future: asyncio.Future[Any]) -> None:
    if not future.cancelled():
        future.exception()  # retrieved, so an unneeded guess that failed is not logged as unhandled


class Embedder:
    def __init__(self, encode: Encode, *, cache_size: int = 10_000, max_batch: int = 256,
                 window_s: float = 0.0, stored: StoredLookup | None = None,
                 metrics: Metrics | None = None, thread_init: Callable[[], None] | None = None,
                 speculate: bool = False) -> None:
        self.cache: LruCache[str, np.ndarray] = LruCache(cache_size)
        self.stored = stored
        self.speculate = speculate
        self._metrics = metrics
        on_batch = metrics.embedding_batch.observe if metrics is not None else None
        self.batcher = MicroBatcher(encode, max_batch=max_batch, window_s=window_s, on_batch=on_batch,
                                    thread_init=thread_init)

    def count_source(self, source: str, n: int) -> None:
        """Counts where query vectors came from (cache | stored | model), for /metrics."""
        if self._metrics is not None and n:
            self._metrics.embedding_source.labels(source=source).inc(n)

    async def embed(self, texts: Sequence[str]) -> list[np.ndarray]:
        """One normalised float32 vector per text, in order."""
        found: dict[str, np.ndarray] = {}
        missing: list[str] = []
        for text in dict.fromkeys(texts):
            vector = self.cache.get(text)
            if vector is None:
                missing.append(text)
            else:
                found[text] = vector
        self.count_source("cache", len(found))
        if missing and self.stored is not None:
            # An idle model would sit unused during the graph lookup: start it on the same texts at
            # once, so a text that is no event's costs max(lookup, model) rather than both. Never
            # while the model is busy: under load a wasted guess would take its time from others.
            guess = asyncio.ensure_future(self.batcher.encode(missing)) \
                if self.speculate and self.batcher.idle else None
            try:
                stored = await self.stored(missing)
            except BaseException:
                if guess is not None:
                    guess.add_done_callback(_discard)
                raise
            for text, values in stored.items():
                found[text] = np.asarray(values, dtype=np.float32)
                self.cache.put(text, found[text])
            self.count_source("stored", len(stored))
            if guess is not None:
                rest = [t for t in missing if t not in stored]
                if rest:
                    guessed = dict(zip(missing, await guess, strict=True))
                    for text in rest:
                        found[text] = guessed[text]
                        self.cache.put(text, guessed[text])
                    self.count_source("model", len(rest))
                else:
                    guess.add_done_callback(_discard)  # the graph had every one
                return [found[t] for t in texts]
            missing = [t for t in missing if t not in stored]
        if missing:
            for text, vector in zip(missing, await self.batcher.encode(missing), strict=True):
                found[text] = vector
                self.cache.put(text, vector)
            self.count_source("model", len(missing))
        return [found[t] for t in texts]

    async def close(self) -> None:
        await self.batcher.close()
