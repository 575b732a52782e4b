"""The two references the service is measured against: neo4j-graphrag's VectorCypherRetriever doing the
same similar+successor retrieval in-process, and brute-force cosine over every event (the recall truth)."""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any, LiteralString

import neo4j
import numpy as np

from bench import harness as bm
from bench.retrieval_inputs import EventMatrix, QuerySet, RetrievalBenchOptions
from kg_schema.embedding import embed
from kg_schema.graph import EVENT_INDEX
from services.kg_api.settings import KgApiSettings

# The peer's retrieval_query (appended by VectorCypherRetriever after its vector search, which binds
# `node` and `score`): the hit with its NEXT successors by count, as the service returns them.
PEER_RETRIEVAL_QUERY: LiteralString = """
CALL (node) {
  MATCH (node)-[r:NEXT]->(s:Event)
  WITH r, s ORDER BY r.count DESC, s.uid
  RETURN collect({uid: s.uid, text: s.text, count: r.count, probability: r.probability}) AS successors
}
RETURN node.uid AS uid, node.text AS text, node.dataset AS dataset, score, successors[..$successors] AS successors
"""

# A returned hit counts as found when its exact cosine reaches the k-th best exact cosine within this
# (ties: the same text in two datasets has two events with one embedding).
TIE_TOLERANCE = 1e-5


def recall_per_query(events: EventMatrix, uid_index: dict[str, int], returned: Sequence[Sequence[str]],
            query_vectors: np.ndarray, k: int) -> list[float]:
    """Per query: share of the k returned hits that are a true top-k by exact cosine (ties count)."""
    _, kth = events.top_k(query_vectors, k)
    k_eff = min(k, len(events.uids))
    out = []
    for uids, q, threshold in zip(returned, query_vectors, kth, strict=True):
        rows = [uid_index[u] for u in dict.fromkeys(uids) if u in uid_index][:k_eff]
        found = sum(1 for r in rows if float(events.vectors[r] @ q) >= threshold - TIE_TOLERANCE)
        out.append(found / k_eff)
    return out


_thread_state = threading.local()


def torch_threads(threads: int) -> None:
    """The service's EVENTKG_EMBEDDING_THREADS for this thread's model calls too (torch's pool size is
    per thread), so the peer and the exact search embed as the service does."""
    if threads > 0 and getattr(_thread_state, "threads", None) != threads:
        import torch

        torch.set_num_threads(threads)
        _thread_state.threads = threads


PEER_EMBEDDERS = ("service", "torch")  # `--peer-embedder` choices besides `both`


def service_encoder(settings: KgApiSettings) -> tuple[Callable[[list[str]], Any], str]:
    """The encoder the service embeds queries with (`services.kg_api.app._encoder`: ONNX Runtime when
    available, else torch) and the backend it resolved to."""
    from kg_schema.onnx_encoder import OnnxEncoder
    from services.kg_api.app import _encoder

    torch_threads(settings.embedding_threads)
    encode = _encoder(settings)
    return encode, "onnx" if isinstance(encode, OnnxEncoder) else "torch"


def graphrag_embedder(settings: KgApiSettings, which: str = "service") -> tuple[Any, str]:
    """The service's model as a neo4j_graphrag Embedder, and a description of it: `service` embeds with
    the service's own encoder (its backend and threads), `torch` with kg_schema.embedding
    (sentence-transformers on torch). One text per call, under a lock (no micro-batching)."""
    from neo4j_graphrag.embeddings.base import Embedder  # a dev dependency: imported only here

    if which not in PEER_EMBEDDERS:
        raise ValueError(f"peer embedder is one of {PEER_EMBEDDERS}, got {which!r}")
    # One model call at a time, as in the service: a Hugging Face fast tokenizer shared by threads
    # fails ("Already borrowed").
    lock = threading.Lock()
    if which == "service":
        encode, backend = service_encoder(settings)
        described = (f"the service's encoder ({backend}, {settings.embedding_threads} thread(s)), one text per "
                     "call under a lock, no micro-batching")
    else:
        def encode(texts: list[str]) -> Any:
            return embed(texts, settings.embedding_model, settings.embedding_device, settings.embedding_batch_size)
        described = "kg_schema.embedding (sentence-transformers on torch), one text per call under a lock"

    class ModelEmbedder(Embedder):
        def embed_query(self, text: str) -> list[float]:
            torch_threads(settings.embedding_threads)
            with lock:
                vector = encode([text])[0]
            return [float(x) for x in vector]

    return ModelEmbedder(), described


def peer_run(driver: neo4j.Driver, settings: KgApiSettings, qs: QuerySet,
              opts: RetrievalBenchOptions, embedder: str = "service") -> dict[str, Any]:
    import neo4j_graphrag
    from neo4j_graphrag.retrievers import VectorCypherRetriever

    # Its generic notice about the default `id` column; this retrieval_query returns its own columns.
    warnings.filterwarnings("ignore", message="The default returned 'id' field", category=DeprecationWarning)
    model, described = graphrag_embedder(settings, embedder)
    retriever = VectorCypherRetriever(driver, EVENT_INDEX, PEER_RETRIEVAL_QUERY, model,
                                      neo4j_database=settings.neo4j_database)
    # The service asks the index for max(k, EVENTKG_VECTOR_CANDIDATES) neighbours; so does the peer.
    ratio = max(1, -(-max(opts.k, settings.vector_candidates) // opts.k))

    def search(text: str) -> list[str]:
        result = retriever.get_search_results(query_text=text, top_k=opts.k, effective_search_ratio=ratio,
                                              query_params={"successors": opts.successors})
        return [record["uid"] for record in result.records]

    for text in qs.warmup:
        search(text)
    latencies, returned = [], []
    for text in qs.texts:
        t0 = time.perf_counter()
        returned.append(search(text))
        latencies.append((time.perf_counter() - t0) * 1000)
    def levels_over(texts: list[str]) -> dict[str, Any]:
        return {str(c): bm.closed_loop_threads(lambda t: bool(search(t)) or True, texts, c, opts.requests,
                                               opts.duration_s).report()
                for c in opts.concurrency}

    novel = qs.novel_texts()
    return {"latencies": latencies, "returned": returned, "levels": levels_over(qs.texts) if qs.mixed else None,
            "levels_novel": levels_over(novel) if novel else None, "embedder": described,
            "version": neo4j_graphrag.__version__, "effective_search_ratio": ratio}


def exact_run(events: EventMatrix, settings: KgApiSettings, qs: QuerySet, k: int) -> list[float]:
    """Per-query latency of the brute force: embed the text, score every event, take the top k."""
    torch_threads(settings.embedding_threads)
    for text in qs.warmup[:10]:
        events.top_k(embed([text], settings.embedding_model, settings.embedding_device), k)
    latencies = []
    for text in qs.texts:
        t0 = time.perf_counter()
        vector = embed([text], settings.embedding_model, settings.embedding_device)
        events.top_k(vector, k)
        latencies.append((time.perf_counter() - t0) * 1000)
    return latencies
