"""Where a kg_api request's time goes: each part timed alone in this process at concurrency 1."""

from __future__ import annotations

import time
from typing import Any, LiteralString

import neo4j
import numpy as np

from bench import harness as bm
from bench.retrieval_inputs import QuerySet, RetrievalBenchOptions
from bench.retrieval_peers import torch_threads
from kg_schema.graph import EVENT_INDEX
from services.kg_api import queries
from services.kg_api.settings import KgApiSettings


def profile(driver: neo4j.Driver, settings: KgApiSettings, qs: QuerySet, vectors: np.ndarray,
             opts: RetrievalBenchOptions, n: int = 100) -> dict[str, Any]:
    """Where a request's time goes, each part timed alone in this process at concurrency 1: the model
    call for one text (with the service's encoder), the stored-embedding lookup, and the retrieval
    Cypher (vector search + NEXT)."""
    texts, idx = qs.texts[:n], list(range(min(n, len(qs.texts))))
    candidates = max(opts.k, settings.vector_candidates)

    def timed(fn: Any) -> list[float]:
        out = []
        for i in idx:
            t0 = time.perf_counter()
            fn(i)
            out.append((time.perf_counter() - t0) * 1000)
        return out

    def read(query: LiteralString, **params: Any) -> None:
        driver.execute_query(query, params, database_=settings.neo4j_database, routing_=neo4j.RoutingControl.READ)

    def cypher(i: int) -> None:
        read(queries.RETRIEVE_EVENTS, queries=[{"i": 0, "index": EVENT_INDEX, "k": opts.k, "candidates": candidates,
                                                 "vector": vectors[i].tolist(), "successors": opts.successors}],
             rerank=settings.vector_rerank)

    from services.kg_api.app import _encoder

    torch_threads(settings.embedding_threads)
    encode = _encoder(settings)  # what the service embeds with (its backend, threads, passes)
    encode(texts[:1])
    model = timed(lambda i: encode([texts[i]]))
    stored = timed(lambda i: read(queries.STORED_EMBEDDINGS, texts=[texts[i]]))
    retrieval = timed(cypher)
    return {"model_embed": bm.summary_ms(model), "stored_lookup_cypher": bm.summary_ms(stored),
            "retrieval_cypher": bm.summary_ms(retrieval), "vector_candidates": candidates, "queries": len(idx)}
