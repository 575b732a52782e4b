"""The retrieval contract (paper eq. 5-6): embed, vector search, NEXT successors (docs/architecture.md)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kg_schema.errors import StoreUnavailable
from kg_schema.graph import event_index, task_index
from services.kg_api.coalesce import Coalescer
from services.kg_api.embedder import Embedder
from services.kg_api.schemas import (
    Mode,
    RetrieveRequest,
    StartRequest,
    StartResponse,
)
from services.kg_api.store import GraphStore, StoredVectors
from services.web import timing
from services.web.errors import InvalidField

Hits = list[dict[str, Any]]  # one retrieval's hits, each {event, score, successors}


class Retriever:
    def __init__(self, store: GraphStore, embedder: Embedder, max_text_length: int,
                 vector_candidates: int = 100, batch_in_flight: int = 2, max_batch: int = 64,
                 stored: StoredVectors | None = None) -> None:
        self.store = store
        self.embedder = embedder
        self.stored = stored
        self.max_text_length = max_text_length
        self.vector_candidates = vector_candidates
        # Concurrent retrievals share graph round trips (see coalesce.py); 0 in flight: one each.
        self._events: Coalescer[dict[str, Any], list[dict[str, Any]] | None] | None = (
            Coalescer(store.retrieve_events, max_batch=max_batch, max_in_flight=batch_in_flight,
                      shared_errors=(StoreUnavailable,))
            if batch_in_flight > 0 else None)

    async def close(self) -> None:
        if self._events is not None:
            await self._events.close()

    def _check_length(self, text: str, loc: tuple[str | int, ...]) -> None:
        # A runtime setting, so it is checked here rather than in the (static) request schema.
        if len(text) > self.max_text_length:
            raise InvalidField(loc, f"text is {len(text)} characters; at most {self.max_text_length} allowed")

    async def retrieve(self, requests: Sequence[RetrieveRequest], batched: bool = False) -> list[Hits]:
        """Per request its hits, as the graph's rows: already of the shape of `RetrieveResponse.hits`
        (the query's map projections are its fields), so the routes write them out without a
        validation pass."""
        for n, request in enumerate(requests):
            self._check_length(request.text, ("body", "queries", n, "text") if batched else ("body", "text"))
        # An event's text goes to the graph as text (its stored embedding is searched with, in the
        # same round trip); every other text is embedded first (cache, then model).
        by_text = [self.stored is not None and self.embedder.cache.get(r.text) is None
                   and self.stored.is_event_text(r.text) for r in requests]
        to_embed = [r.text for r, t in zip(requests, by_text, strict=True) if not t]
        with timing.span("embed"):
            vectors = dict(zip(to_embed, await self.embedder.embed(to_embed), strict=True))
        hits = await self._search([self._query(r, None if t else vectors[r.text])
                                   for r, t in zip(requests, by_text, strict=True)])
        missed = [n for n, h in enumerate(hits) if h is None]
        if missed:  # event texts no longer in the graph: embed them after all
            again = await self.embedder.embed([requests[n].text for n in missed])
            retried = await self._search([self._query(requests[n], v) for n, v in zip(missed, again, strict=True)])
            for n, h in zip(missed, retried, strict=True):
                hits[n] = h
        self.embedder.count_source("stored", sum(by_text) - len(missed))
        return [h or [] for h in hits]

    def _query(self, request: RetrieveRequest, vector: np.ndarray | None) -> dict[str, Any]:
        return {"index": event_index(request.dataset if request.mode == Mode.SEPARATE else None), "k": request.k,
                "candidates": max(request.k, self.vector_candidates),
                "vector": None if vector is None else vector.tolist(), "text": request.text,
                "successors": request.successors, "ends": request.ends}

    async def _search(self, batch: list[dict[str, Any]]) -> list[list[dict[str, Any]] | None]:
        with timing.span("graph"):
            return await (self._events.submit(batch) if self._events is not None else self.store.retrieve_events(batch))

    async def start(self, request: StartRequest) -> StartResponse:
        self._check_length(request.task, ("body", "task"))
        (vector,) = await self.embedder.embed([request.task])
        index = task_index(request.dataset if request.mode == Mode.SEPARATE else None)
        read = self.store.retrieve_start_chains if request.chains else self.store.retrieve_start
        rows = await read(index, request.k, max(request.k, self.vector_candidates), vector.tolist())
        return StartResponse.model_validate({"hits": rows})
