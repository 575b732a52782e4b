"""The embedder's micro-batching, cache and stored-embedding reuse, with a fake model (no timing)."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Sequence

import numpy as np
import pytest

from services.kg_api.embedder import Embedder, MicroBatcher
from services.kg_api.metrics import Metrics
from tests.unit.kg_api.async_helpers import until

pytestmark = pytest.mark.anyio


def vector_of(text: str) -> np.ndarray:
    v = np.array([len(text), ord(text[0]), ord(text[-1]), 1.0], dtype=np.float32)
    return v / np.linalg.norm(v)


class FakeModel:
    """Records each call's texts; can hold the first call until released, from the test's thread."""

    def __init__(self, hold_first: bool = False, fail_on: str | None = None) -> None:
        self.calls: list[list[str]] = []
        self.threads: set[str] = set()
        self.entered = threading.Event()
        self.release = threading.Event()
        if not hold_first:
            self.release.set()
        self.fail_on = fail_on

    def __call__(self, texts: list[str]) -> np.ndarray:
        self.calls.append(list(texts))
        self.threads.add(threading.current_thread().name)
        self.entered.set()
        self.release.wait(timeout=30)
        if self.fail_on is not None and self.fail_on in texts:
            raise ValueError(f"cannot embed {self.fail_on}")
        return np.stack([vector_of(t) for t in texts])


async def test_concurrent_requests_queued_behind_a_call_go_together_into_the_next() -> None:
    model = FakeModel(hold_first=True)
    batcher = MicroBatcher(model, max_batch=64)
    first = asyncio.create_task(batcher.encode(["a"]))
    await asyncio.to_thread(model.entered.wait, 30)  # the model is busy with ["a"]
    others = [asyncio.create_task(batcher.encode([t])) for t in ("bb", "ccc", "dddd")]
    await until(lambda: batcher.queued == 3)
    model.release.set()
    results = await asyncio.gather(first, *others)
    assert model.calls == [["a"], ["bb", "ccc", "dddd"]]
    for (vec,), text in zip(results, ["a", "bb", "ccc", "dddd"], strict=True):
        np.testing.assert_allclose(vec, vector_of(text))
    assert all(name.startswith("kg-api-embed") for name in model.threads), "model must run off the loop"
    await batcher.close()


async def test_batches_are_cut_at_max_batch_and_keep_order() -> None:
    model = FakeModel()
    batcher = MicroBatcher(model, max_batch=2)
    texts = ["a", "bb", "ccc", "dddd", "eeeee"]
    vectors = await batcher.encode(texts)
    assert model.calls == [["a", "bb"], ["ccc", "dddd"], ["eeeee"]]
    for vec, text in zip(vectors, texts, strict=True):
        np.testing.assert_allclose(vec, vector_of(text))
    await batcher.close()


async def test_the_same_text_from_concurrent_requests_is_embedded_once() -> None:
    model = FakeModel(hold_first=True)
    batcher = MicroBatcher(model)
    first = asyncio.create_task(batcher.encode(["x"]))
    await asyncio.to_thread(model.entered.wait, 30)
    second = asyncio.create_task(batcher.encode(["x", "y"]))
    await until(lambda: batcher.queued == 1)
    model.release.set()
    (a,), (b, _) = await asyncio.gather(first, second)
    assert model.calls == [["x"], ["y"]]
    np.testing.assert_allclose(a, b)
    await batcher.close()


async def test_a_model_error_reaches_every_waiter_and_the_batcher_keeps_working() -> None:
    model = FakeModel(fail_on="bad")
    batcher = MicroBatcher(model)
    with pytest.raises(ValueError, match="cannot embed bad"):
        await batcher.encode(["bad", "ok"])
    (vec,) = await batcher.encode(["ok"])
    np.testing.assert_allclose(vec, vector_of("ok"))
    await batcher.close()


async def test_a_cancelled_request_does_not_cancel_a_shared_text() -> None:
    model = FakeModel(hold_first=True)
    batcher = MicroBatcher(model)
    doomed = asyncio.create_task(batcher.encode(["shared"]))
    await asyncio.to_thread(model.entered.wait, 30)
    survivor = asyncio.create_task(batcher.encode(["shared"]))
    await asyncio.sleep(0)
    doomed.cancel()
    model.release.set()
    (vec,) = await survivor
    np.testing.assert_allclose(vec, vector_of("shared"))
    assert model.calls == [["shared"]]
    await batcher.close()


async def test_cache_serves_repeated_texts_without_the_model() -> None:
    model = FakeModel()
    metrics = Metrics()
    embedder = Embedder(model, cache_size=10, metrics=metrics)
    await embedder.embed(["a", "bb"])
    vectors = await embedder.embed(["bb", "a", "bb"])
    assert model.calls == [["a", "bb"]]
    np.testing.assert_allclose(vectors[0], vector_of("bb"))
    np.testing.assert_allclose(vectors[1], vector_of("a"))
    source = metrics.embedding_source
    assert source.labels(source="model")._value.get() == 2
    assert source.labels(source="cache")._value.get() == 2  # distinct texts of the second call
    await embedder.close()


async def test_stored_embeddings_are_reused_and_cached() -> None:
    model = FakeModel()
    stored_vector = [0.0, 1.0, 0.0, 0.0]
    lookups: list[list[str]] = []

    async def stored(texts: Sequence[str]) -> dict[str, list[float]]:
        lookups.append(list(texts))
        return {t: stored_vector for t in texts if t == "pick up the apple"}

    embedder = Embedder(model, cache_size=10, stored=stored, speculate=False)
    vectors = await embedder.embed(["pick up the apple", "go left"])
    np.testing.assert_allclose(vectors[0], stored_vector)
    np.testing.assert_allclose(vectors[1], vector_of("go left"))
    assert model.calls == [["go left"]]
    await embedder.embed(["pick up the apple"])
    assert lookups == [["pick up the apple", "go left"]], "a cached text needs no lookup"
    await embedder.close()


async def test_an_idle_model_starts_during_the_lookup_and_a_busy_one_does_not() -> None:
    model = FakeModel()
    stored_vector = [0.0, 1.0, 0.0, 0.0]
    lookup_done = asyncio.Event()
    model_started_first: list[bool] = []

    async def stored(texts: Sequence[str]) -> dict[str, list[float]]:
        await asyncio.to_thread(model.entered.wait, 30)  # the guess is already running
        model_started_first.append(model.entered.is_set())
        lookup_done.set()
        return {t: stored_vector for t in texts if t == "pick up the apple"}

    embedder = Embedder(model, cache_size=0, stored=stored, speculate=True)
    vectors = await embedder.embed(["pick up the apple", "go left"])
    assert model_started_first == [True]
    np.testing.assert_allclose(vectors[0], stored_vector)  # the graph's vector wins over the guess
    np.testing.assert_allclose(vectors[1], vector_of("go left"))
    assert model.calls == [["pick up the apple", "go left"]]

    # Found in the graph: the guess is dropped, and not awaited.
    vectors = await embedder.embed(["pick up the apple"])
    np.testing.assert_allclose(vectors[0], stored_vector)
    await embedder.close()

    busy_model = FakeModel(hold_first=True)
    lookups: list[tuple[list[str], int]] = []

    async def plain(texts: Sequence[str]) -> dict[str, list[float]]:
        lookups.append((list(texts), busy.batcher.queued))  # what waits for the model meanwhile
        return {}

    busy = Embedder(busy_model, cache_size=0, stored=plain, speculate=True)
    first = asyncio.create_task(busy.batcher.encode(["x"]))
    await asyncio.to_thread(busy_model.entered.wait, 30)
    assert not busy.batcher.idle
    second = asyncio.create_task(busy.embed(["y"]))
    await until(lambda: len(lookups) == 1)
    assert lookups == [(["y"], 0)], "no guess while the model is busy"
    busy_model.release.set()
    await first
    np.testing.assert_allclose((await second)[0], vector_of("y"))
    assert busy_model.calls == [["x"], ["y"]]
    await busy.close()
