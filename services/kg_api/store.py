"""Reads from Neo4j: the service's one async driver, its failure modes turned into domain errors."""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from typing import Any, LiteralString

import neo4j
import neo4j.exceptions as nx

from kg_schema.db import open_async_driver
from kg_schema.errors import StoreUnavailable
from services.kg_api import queries
from services.kg_api.coalesce import Coalescer
from services.kg_api.settings import KgApiSettings
from services.web import timing

_RECONNECTABLE = (nx.SessionExpired, nx.ServiceUnavailable)
# Driver failures that mean "the store cannot answer now", as opposed to a bug in a query.
_UNAVAILABLE = (nx.ServiceUnavailable, nx.SessionExpired, nx.TransientError, nx.DatabaseUnavailable,
                nx.ConnectionAcquisitionTimeoutError, nx.IncompleteCommit, OSError, TimeoutError)


def open_service_driver(settings: KgApiSettings) -> neo4j.AsyncDriver:
    """The shared async driver, with the short timeouts that make an outage a fast 503."""
    return open_async_driver(
        settings,
        connection_timeout=settings.neo4j_connection_timeout,
        connection_acquisition_timeout=settings.neo4j_acquisition_timeout,
        max_transaction_retry_time=settings.neo4j_retry_time,
        max_connection_pool_size=settings.neo4j_pool_size,
        # A pooled connection idle this long is pinged first, so one left over from before a Neo4j
        # restart is replaced instead of failing the request.
        liveness_check_timeout=5.0,
    )


def _missing_index(exc: nx.Neo4jError) -> bool:
    message = (exc.message or "").lower()
    return "index" in message and ("no such" in message or "not exist" in message or "not found" in message)


EVENT_TEXTS_TIMEOUT_S = 300.0


class GraphStore:
    def __init__(self, driver: neo4j.AsyncDriver, database: str, query_timeout_s: float = 10.0,
                 rerank: int = 0) -> None:
        self.driver = driver
        self.database = database
        self.query_timeout_s = query_timeout_s
        self.rerank = rerank  # the best this many vector candidates re-ranked by exact cosine

    async def read(self, query: LiteralString, timeout_s: float | None = None, **params: Any) -> list[dict[str, Any]]:
        """Rows of a read; `timeout_s` (default the request timeout) bounds it, a 503 past it."""
        timeout_s = timeout_s or self.query_timeout_s
        try:
            try:
                return await self._execute(query, params, timeout_s)
            except _RECONNECTABLE:
                # A pooled connection from before a Neo4j restart fails once; the second try gets a
                # fresh one, and fails just as fast when the server is really down. (The driver's own
                # retries sleep a second or more first: too slow for a 503.)
                return await self._execute(query, params, timeout_s)
        except nx.AuthError as exc:
            raise StoreUnavailable(f"Neo4j refused the credentials: {exc.message}") from exc
        except nx.ClientError as exc:
            if _missing_index(exc):
                raise StoreUnavailable(f"a vector index is missing (run `eventkg migrate`): {exc.message}") \
                    from exc
            raise
        except _UNAVAILABLE as exc:
            raise StoreUnavailable(f"Neo4j is unavailable: {exc}") from exc

    async def _execute(self, query: LiteralString, params: dict[str, Any], timeout_s: float) -> list[dict[str, Any]]:
        # An auto-commit read in a session of its own, every row in one PULL: RUN and PULL go in one
        # round trip, where execute_query's managed transaction adds a COMMIT trip and sends the
        # causal bookmarks (which a read-only service never needs) — 20% of a retrieval's Bolt
        # time (docs/benchmarks.md, "One client").
        with timing.span("bolt"):
            async with asyncio.timeout(timeout_s):
                async with self.driver.session(database=self.database, default_access_mode=neo4j.READ_ACCESS,
                                               fetch_size=-1) as session:
                    result = await session.run(query, params)
                    records = [record async for record in result]
                    summary = await result.consume()
        # Neo4j's own time (planning + running, then streaming the rows) of the round trip above.
        timing.add("neo4j", (summary.result_available_after or 0) + (summary.result_consumed_after or 0))
        with timing.span("rows"):
            return [record.data() for record in records]

    async def verify(self) -> None:
        await self.read(queries.PING)

    async def vector_indexes(self) -> list[dict[str, Any]]:
        return await self.read(queries.VECTOR_INDEXES)

    async def retrieve_events(self, batch: list[dict[str, Any]]) -> list[list[dict[str, Any]] | None]:
        """batch: [{index, candidates, k, vector | text, successors, ends}] -> hits per query, in order.

        A query given by `text` (vector None) searches with the stored embedding of the event with
        that text; None in its place when no event has it (any more). The best `rerank` candidates by
        the index's score are ranked by exact cosine (none when 0).
        """
        params = [{"text": None, **q, "i": i} for i, q in enumerate(batch)]
        rows = await self.read(queries.RETRIEVE_EVENTS, queries=params, rerank=self.rerank)
        by_i = {row["i"]: row["hits"] if row["searched"] else None for row in rows}
        return [by_i.get(i, []) for i in range(len(batch))]

    async def event_texts(self) -> set[str]:
        # 140k rows: seconds, more on a busy machine, and no request waits for it. Under the request
        # timeout it timed out at load average 7+ and was retried every 5 s, forever: a read of the
        # whole graph's texts every 15 s on the event loop, and every query a stored-embedding
        # round trip meanwhile (the texts unknown).
        return {row["text"] for row in await self.read(queries.EVENT_TEXTS,
                                                        timeout_s=max(EVENT_TEXTS_TIMEOUT_S, self.query_timeout_s))}

    async def retrieve_start(self, index: str, k: int, candidates: int,
                             vector: list[float]) -> list[dict[str, Any]]:
        return await self.read(queries.RETRIEVE_START, index=index, k=k, candidates=candidates, vector=vector,
                               rerank=self.rerank)

    async def retrieve_start_chains(self, index: str, k: int, candidates: int,
                                    vector: list[float]) -> list[dict[str, Any]]:
        return await self.read(queries.RETRIEVE_START_CHAINS, index=index, k=k, candidates=candidates,
                               vector=vector, rerank=self.rerank)

    async def task_page(self, prefix: str, after: str, limit: int) -> list[dict[str, Any]]:
        return await self.read(queries.TASK_PAGE, prefix=prefix, after=after, limit=limit)

    async def plan_page(self, prefix: str, after: str, limit: int) -> list[dict[str, Any]]:
        return await self.read(queries.PLAN_PAGE, prefix=prefix, after=after, limit=limit)

    async def latest_load(self) -> dict[str, Any] | None:
        rows = await self.read(queries.LATEST_LOAD)
        return rows[0] if rows else None

    async def stored_embeddings(self, texts: Sequence[str]) -> dict[str, list[float]]:
        rows = await self.read(queries.STORED_EMBEDDINGS, texts=list(texts))
        return {row["text"]: row["embedding"] for row in rows if row["embedding"] is not None}

    async def event(self, uid: str, limit: int) -> dict[str, Any] | None:
        rows = await self.read(queries.EVENT_DETAIL, uid=uid, limit=limit)
        return rows[0] if rows else None

    async def task(self, uid: str) -> dict[str, Any] | None:
        rows = await self.read(queries.TASK_DETAIL, uid=uid)
        return rows[0] if rows else None

    async def concept_next(self, uid: str, limit: int) -> dict[str, Any] | None:
        rows = await self.read(queries.CONCEPT_NEXT, uid=uid, limit=limit)
        return rows[0] if rows else None

    async def concept_ends(self, uid: str) -> dict[str, Any] | None:
        rows = await self.read(queries.CONCEPT_ENDS, uid=uid)
        return rows[0] if rows else None

    async def counts(self, query: LiteralString) -> dict[str, int]:
        return {row["name"]: int(row["n"]) for row in await self.read(query)}


class StoredVectors:
    """The embedder's graph lookup: stored event embeddings for query texts equal to an event's text.

    Only valid when the graph was embedded with the service's model, which the Load records say;
    decided on the first successful call (Neo4j may be down at startup). Once `refresh` has read
    the graph's event texts (at startup, then every few minutes), a text that is no event's costs no
    lookup at all, and the retriever sends an event's text to the graph in its retrieval query.
    """

    def __init__(self, store: GraphStore, model_name: str, batch_in_flight: int = 2, max_batch: int = 64) -> None:
        self.store = store
        self.model_name = model_name
        self.usable: bool | None = None
        self.texts: frozenset[str] | None = None  # None until the first refresh
        # Concurrent requests' lookups share round trips (see coalesce.py); 0 in flight: one each.
        self._lookups: Coalescer[str, list[float] | None] | None = (
            Coalescer(self._lookup, max_batch=max_batch, max_in_flight=batch_in_flight,
                      shared_errors=(StoreUnavailable,))
            if batch_in_flight > 0 else None)

    async def _check_model(self) -> bool:
        if self.usable is None:
            models = {row["model"] for row in await self.store.read(queries.STATS_LOADS) if row.get("model")}
            self.usable = not models or models == {self.model_name}
        return self.usable

    async def refresh(self) -> None:
        """Re-read the event texts (a changed graph: a new ingest, another model)."""
        self.usable = None
        self.texts = frozenset(await self.store.event_texts()) if await self._check_model() else frozenset()

    def is_event_text(self, text: str) -> bool:
        """True only when the text is known to be an event's and its embedding is reusable."""
        return bool(self.usable) and self.texts is not None and text in self.texts

    async def _lookup(self, texts: list[str]) -> list[list[float] | None]:
        found = await self.store.stored_embeddings(list(dict.fromkeys(texts)))
        return [found.get(t) for t in texts]

    async def __call__(self, texts: Sequence[str]) -> dict[str, list[float]]:
        if not await self._check_model():
            return {}
        if self.texts is not None:
            texts = [t for t in texts if t in self.texts]
            if not texts:
                return {}  # none is an event's text: no round trip
        if self._lookups is None:
            return await self.store.stored_embeddings(texts)
        vectors = await self._lookups.submit(list(texts))
        return {t: v for t, v in zip(texts, vectors, strict=True) if v is not None}

    async def close(self) -> None:
        if self._lookups is not None:
            await self._lookups.close()
