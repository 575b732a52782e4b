"""Event texts kept in memory: an event's text goes to the graph as text, others skip the lookup.

A fake store stands in for Neo4j (the real round trip is covered in tests/integration/kg_api).
"""

from __future__ import annotations

from typing import Any

import pytest

from services.kg_api.embedder import Embedder
from services.kg_api.metrics import Metrics
from services.kg_api.retrieval import Retriever
from services.kg_api.schemas import RetrieveRequest
from services.kg_api.store import StoredVectors
from tests.unit.kg_api.test_kg_api_embedder import FakeModel

pytestmark = pytest.mark.anyio
STORED = [1.0, 0.0, 0.0, 0.0]


class FakeStore:
    """Events 'pick up the apple' and 'go left' (the latter deleted after the texts were read)."""

    def __init__(self) -> None:
        self.texts = {"pick up the apple", "go left"}
        self.embedded = {"pick up the apple"}
        self.searches: list[list[dict[str, Any]]] = []
        self.lookups: list[list[str]] = []

    async def read(self, query: str, **params: Any) -> list[dict[str, Any]]:
        return [{"model": "m"}]  # STATS_LOADS: the graph was embedded with the service's model

    async def event_texts(self) -> set[str]:
        return set(self.texts)

    async def stored_embeddings(self, texts: list[str]) -> dict[str, list[float]]:
        self.lookups.append(list(texts))
        return {t: STORED for t in texts if t in self.embedded}

    async def retrieve_events(self, batch: list[dict[str, Any]]) -> list[list[dict[str, Any]] | None]:
        self.searches.append(batch)
        out: list[list[dict[str, Any]] | None] = []
        for q in batch:
            if q["vector"] is None and q["text"] not in self.embedded:
                out.append(None)  # no event has that text any more
            else:
                out.append([{"event": {"uid": q["text"], "text": q["text"], "dataset": "alfred"}, "score": 1.0,
                             "successors": []}])
        return out


async def _retriever(store: FakeStore, model: FakeModel, metrics: Metrics) -> tuple[Retriever, StoredVectors]:
    stored = StoredVectors(store, "m", batch_in_flight=0)  # type: ignore[arg-type]
    await stored.refresh()
    embedder = Embedder(model, cache_size=0, stored=stored, metrics=metrics)
    return Retriever(store, embedder, 1000, batch_in_flight=0, stored=stored), stored  # type: ignore[arg-type]


async def test_an_event_text_is_searched_by_text_in_one_round_trip() -> None:
    store, model, metrics = FakeStore(), FakeModel(), Metrics()
    retriever, _ = await _retriever(store, model, metrics)
    [answer] = await retriever.retrieve([RetrieveRequest(text="pick up the apple")])
    assert answer[0]["event"]["uid"] == "pick up the apple"
    assert model.calls == [] and store.lookups == []
    assert len(store.searches) == 1 and store.searches[0][0]["vector"] is None
    assert metrics.embedding_source.labels(source="stored")._value.get() == 1
    await retriever.embedder.close()


async def test_other_texts_skip_the_lookup_and_use_the_model() -> None:
    store, model, metrics = FakeStore(), FakeModel(), Metrics()
    retriever, _ = await _retriever(store, model, metrics)
    await retriever.retrieve([RetrieveRequest(text="walk to the sofa")])
    assert model.calls == [["walk to the sofa"]]
    assert store.lookups == [], "a text that is no event's needs no lookup"
    assert store.searches[0][0]["vector"] is not None
    await retriever.embedder.close()


async def test_a_text_gone_from_the_graph_is_embedded_after_all() -> None:
    store, model, metrics = FakeStore(), FakeModel(), Metrics()
    retriever, _ = await _retriever(store, model, metrics)
    answers = await retriever.retrieve([RetrieveRequest(text="go left"), RetrieveRequest(text="pick up the apple")])
    assert [a[0]["event"]["uid"] for a in answers] == ["go left", "pick up the apple"]
    assert model.calls == [["go left"]]
    assert len(store.searches) == 2 and store.searches[1][0]["vector"] is not None
    assert metrics.embedding_source.labels(source="stored")._value.get() == 1
    await retriever.embedder.close()


async def test_before_the_first_refresh_every_text_is_looked_up() -> None:
    store, model = FakeStore(), FakeModel()
    stored = StoredVectors(store, "m", batch_in_flight=0)  # type: ignore[arg-type]
    assert not stored.is_event_text("pick up the apple")
    assert await stored(["pick up the apple", "walk"]) == {"pick up the apple": STORED}
    assert store.lookups == [["pick up the apple", "walk"]]
    await stored.refresh()
    assert stored.is_event_text("pick up the apple") and not stored.is_event_text("walk")
    assert await stored(["walk"]) == {} and len(store.lookups) == 1
    del model
