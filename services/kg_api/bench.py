"""`eventkg bench retrieval`: latency, throughput and recall of POST /v1/retrieve, against two references.

- service: the knowledge service over HTTP (fused mode, k similar events with their NEXT successors),
  started here as `eventkg serve kg-api` in a subprocess on a free loopback port unless `url` names a
  running one. Latency at concurrency 1; throughput with N concurrent async httpx clients.
- peer: neo4j-graphrag's VectorCypherRetriever doing the same similar+successor retrieval in-process
  (same model, wrapped as a neo4j_graphrag Embedder; same vector index and candidate count).
- exact: brute-force cosine (numpy) over every event embedding read from the graph: the recall truth.

Queries are realistic planner inputs: subtask texts of a held-out split (ALFRED high_descs, R2R and
REVERIE extracted subtasks), half of them texts that are no event's text (so the model runs; the
service's stored-embedding shortcut applies only to exact event texts) and half exact event texts
(held-out subtasks equal to an event's text first, then a sample of events). Each subset's latency is
reported apart. The sample is deterministic (seeded). All traffic goes to 127.0.0.1 (or `url`) and
every load loop is bounded by a request count and a time budget.
"""

from __future__ import annotations

import asyncio
import os
import random
import sys
import threading
import time
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, LiteralString

import httpx
import neo4j
import numpy as np

from kg_schema.embedding import embed, load_model
from kg_schema.graph import EVENT_INDEX, Dataset
from kg_schema.paths import DEFAULT_DATA_DIR
from services import benchmarking as bm
from services.kg_api import queries
from services.kg_api.settings import KgApiSettings

# Every event with an embedding, for the exact search and to tell exact event texts from others.
ALL_EVENT_EMBEDDINGS: LiteralString = (
    "MATCH (e:Event) WHERE e.embedding IS NOT NULL RETURN e.uid AS uid, e.text AS text, e.embedding AS embedding"
)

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

TARGETS: dict[str, dict[str, float]] = {
    "latency_p50_ms": {"max": 15.0},
    "latency_p99_ms": {"max": 40.0},
    "throughput_qps_32": {"min": 200.0},
    "recall_at_k": {"min": 0.95},
    "throughput_vs_peer": {"min_ratio": 1.0},  # at every concurrency level
}

# A returned hit counts as found when its exact cosine reaches the k-th best exact cosine within this
# (ties: the same text in two datasets has two events with one embedding).
TIE_TOLERANCE = 1e-5


@dataclass(frozen=True)
class RetrievalBenchOptions:
    url: str | None = None                  # a running service; default: start one
    data_dir: Path = DEFAULT_DATA_DIR
    split: str = "valid_seen"               # held-out split the queries come from (each reader takes
    datasets: tuple[Dataset, ...] = tuple(Dataset)  # either spelling, valid_* or val_*)
    queries: int = 400                      # measured query texts (half exact event texts)
    k: int = 5
    successors: int = 5
    warmup: int = 200                       # untimed requests first (other texts than the measured ones)
    concurrency: tuple[int, ...] = (1, 8, 32)
    requests: int = 3000                    # most requests per throughput level
    duration_s: float = 10.0                # most seconds per throughput level
    workers: int = 1                        # uvicorn workers of the started service
    peer: bool = True
    keep_cache: bool = False                # the started service keeps its query-embedding LRU cache
    seed: int = 0
    service_env: dict[str, str] = field(default_factory=dict)  # extra EVENTKG_* for the started service


@dataclass
class QuerySet:
    texts: list[str]                        # measured, in order
    exact: list[bool]                       # texts[i] is an event's text
    warmup: list[str]
    sources: dict[str, int]


@dataclass
class EventMatrix:
    uids: list[str]
    texts: set[str]
    vectors: np.ndarray                     # (n, d) float32, rows normalised

    def top_k(self, query_vectors: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Indices (by descending cosine) and the k-th best cosine, per query row."""
        scores = query_vectors @ self.vectors.T
        k = min(k, scores.shape[1])
        part = np.argpartition(-scores, k - 1, axis=1)[:, :k]
        order = np.argsort(-np.take_along_axis(scores, part, axis=1), axis=1)
        idx = np.take_along_axis(part, order, axis=1)
        kth = np.take_along_axis(scores, idx[:, -1:], axis=1)[:, 0]
        return idx, kth


# ---- inputs -----------------------------------------------------------------------------------------

def read_event_matrix(driver: neo4j.Driver, database: str) -> EventMatrix:
    uids: list[str] = []
    texts: set[str] = set()
    rows: list[np.ndarray] = []
    with driver.session(database=database, default_access_mode=neo4j.READ_ACCESS, fetch_size=5000) as session:
        for record in session.run(ALL_EVENT_EMBEDDINGS):
            uids.append(record["uid"])
            texts.add(record["text"])
            rows.append(np.asarray(record["embedding"], dtype=np.float32))
    if not rows:
        raise RuntimeError("the graph has no event with an embedding: load one first (`eventkg ingest`)")
    vectors = np.vstack(rows)
    vectors /= np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), 1e-12)
    return EventMatrix(uids, texts, vectors)


def held_out_texts(data_dir: Path, split: str, datasets: Iterable[Dataset]) -> dict[Dataset, list[str]]:
    """Distinct subtask texts per dataset, sorted (the sample below shuffles them with a seed)."""
    from services.ingest.readers import read_dataset

    out: dict[Dataset, list[str]] = {}
    for dataset in datasets:
        records, _ = read_dataset(dataset, data_dir, split)
        texts = {s.text.strip() for r in records for s in r.subtasks if s.text.strip()}
        out[dataset] = sorted(texts)
    return out


def _interleave(groups: Sequence[Sequence[str]]) -> list[str]:
    out: list[str] = []
    for i in range(max((len(g) for g in groups), default=0)):
        out += [g[i] for g in groups if i < len(g)]
    return out


def build_queries(held_out: dict[Dataset, list[str]], events: EventMatrix, n: int, warmup: int,
                  seed: int) -> QuerySet:
    """n measured texts, alternating novel / exact-event, and `warmup` more of both kinds."""
    rng = random.Random(seed)
    novel_groups, exact_groups = [], []
    for dataset in sorted(held_out):
        shuffled = list(held_out[dataset])
        rng.shuffle(shuffled)
        novel_groups.append([t for t in shuffled if t not in events.texts])
        exact_groups.append([t for t in shuffled if t in events.texts])
    novel = _interleave(novel_groups)
    novel_set = set(novel)
    held_exact = _interleave(exact_groups)
    n_exact, n_novel = n // 2, n - n // 2
    w_exact, w_novel = warmup // 2, warmup - warmup // 2
    need_exact = n_exact + w_exact
    exact = held_exact[:need_exact]
    if len(exact) < need_exact:  # fill with a sample of the graph's own event texts
        taken = set(exact)
        pool = sorted(events.texts - taken)
        exact += rng.sample(pool, min(len(pool), need_exact - len(exact)))
    if len(novel) < n_novel + w_novel:
        # A small or unusual split: event texts behind a leading filler ("then ...") are still
        # realistic subtasks but no event's text.
        pool = sorted(events.texts)
        rng.shuffle(pool)
        for text in pool:
            if len(novel) >= n_novel + w_novel:
                break
            candidate = _perturb(text, rng)
            if candidate not in events.texts and candidate not in novel_set:
                novel.append(candidate)
                novel_set.add(candidate)
    measured_exact, measured_novel = exact[:n_exact], novel[:n_novel]
    texts: list[str] = []
    flags: list[bool] = []
    for i in range(max(len(measured_exact), len(measured_novel))):
        if i < len(measured_novel):
            texts.append(measured_novel[i])
            flags.append(False)
        if i < len(measured_exact):
            texts.append(measured_exact[i])
            flags.append(True)
    warm = _interleave([novel[n_novel:n_novel + w_novel], exact[n_exact:n_exact + w_exact]])
    held = set(held_exact)
    from_held = sum(1 for t in measured_exact if t in held)
    sources = {"novel_held_out": sum(1 for t in measured_novel if not _is_perturbed(t)),
               "novel_perturbed_event": sum(1 for t in measured_novel if _is_perturbed(t)),
               "exact_held_out": from_held, "exact_event_sample": len(measured_exact) - from_held}
    return QuerySet(texts, flags, warm, sources)


_FILLERS = ("then ", "now ", "next, ", "after that, ")


def _perturb(text: str, rng: random.Random) -> str:
    return rng.choice(_FILLERS) + text


def _is_perturbed(text: str) -> bool:
    # Only for the report's counts; a held-out text may start so too, which is harmless there.
    return text.startswith(_FILLERS)


# ---- the three retrievers ---------------------------------------------------------------------------

def _recall(events: EventMatrix, uid_index: dict[str, int], returned: Sequence[Sequence[str]],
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


def _subset_latency(latencies: Sequence[float | None], flags: Sequence[bool]) -> dict[str, Any]:
    """Latency of the successful requests (None: failed), overall and per subset."""
    pairs = [(ms, f) for ms, f in zip(latencies, flags, strict=True) if ms is not None]
    return {**bm.summary_ms([ms for ms, _ in pairs]), "exact_text": bm.summary_ms([ms for ms, f in pairs if f]),
            "novel_text": bm.summary_ms([ms for ms, f in pairs if not f])}


def _mean(values: Sequence[float]) -> float | None:
    return round(float(np.mean(values)), 4) if values else None


async def _service_run(url: str, qs: QuerySet, opts: RetrievalBenchOptions,
                       api_key: str | None = None) -> dict[str, Any]:
    pool = max(opts.concurrency) + 4
    limits = httpx.Limits(max_connections=pool, max_keepalive_connections=pool)
    headers = {"X-API-Key": api_key} if api_key else {}
    async with httpx.AsyncClient(base_url=url, timeout=30, limits=limits, headers=headers) as client:
        def body(text: str) -> dict[str, Any]:
            return {"text": text, "k": opts.k, "mode": "fused", "successors": opts.successors}

        for text in qs.warmup:
            (await client.post("/v1/retrieve", json=body(text))).raise_for_status()

        latencies: list[float | None] = []
        returned: list[list[str]] = []
        errors = 0
        for text in qs.texts:
            t0 = time.perf_counter()
            r = await client.post("/v1/retrieve", json=body(text))
            elapsed = (time.perf_counter() - t0) * 1000
            if r.status_code != 200:  # counted, and a miss for recall; not in the latency figures
                errors += 1
                latencies.append(None)
                returned.append([])
                continue
            latencies.append(elapsed)
            returned.append([h["event"]["uid"] for h in r.json()["hits"]])

        async def one(text: str) -> bool:
            r = await client.post("/v1/retrieve", json=body(text))
            return r.status_code == 200

        levels = {}
        for c in opts.concurrency:
            levels[str(c)] = (await bm.closed_loop_async(one, qs.texts, c, opts.requests, opts.duration_s)).report()
    return {"latencies": latencies, "returned": returned, "errors": errors, "levels": levels}


_thread_state = threading.local()


def _torch_threads(threads: int) -> None:
    """The service's EVENTKG_EMBEDDING_THREADS for this thread's model calls too (torch's pool size is
    per thread), so the peer and the exact search embed as the service does."""
    if threads > 0 and getattr(_thread_state, "threads", None) != threads:
        import torch

        torch.set_num_threads(threads)
        _thread_state.threads = threads


def graphrag_embedder(settings: KgApiSettings) -> Any:
    """kg_schema.embedding (the service's model) as a neo4j_graphrag Embedder."""
    from neo4j_graphrag.embeddings.base import Embedder  # a dev dependency: imported only here

    # One model call at a time, as in the service: a Hugging Face fast tokenizer shared by threads
    # fails ("Already borrowed").
    lock = threading.Lock()

    class ModelEmbedder(Embedder):
        def embed_query(self, text: str) -> list[float]:
            _torch_threads(settings.embedding_threads)
            with lock:
                vector = embed([text], settings.embedding_model, settings.embedding_device,
                               settings.embedding_batch_size)[0]
            return [float(x) for x in vector]

    return ModelEmbedder()


def _peer_run(driver: neo4j.Driver, settings: KgApiSettings, qs: QuerySet,
              opts: RetrievalBenchOptions) -> dict[str, Any]:
    import neo4j_graphrag
    from neo4j_graphrag.retrievers import VectorCypherRetriever

    # Its generic notice about the default `id` column; this retrieval_query returns its own columns.
    warnings.filterwarnings("ignore", message="The default returned 'id' field", category=DeprecationWarning)
    retriever = VectorCypherRetriever(driver, EVENT_INDEX, PEER_RETRIEVAL_QUERY, graphrag_embedder(settings),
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
    levels = {str(c): bm.closed_loop_threads(lambda t: bool(search(t)) or True, qs.texts, c, opts.requests,
                                             opts.duration_s).report()
              for c in opts.concurrency}
    return {"latencies": latencies, "returned": returned, "levels": levels,
            "version": neo4j_graphrag.__version__, "effective_search_ratio": ratio}


def _exact_run(events: EventMatrix, settings: KgApiSettings, qs: QuerySet, k: int) -> list[float]:
    """Per-query latency of the brute force: embed the text, score every event, take the top k."""
    _torch_threads(settings.embedding_threads)
    for text in qs.warmup[:10]:
        events.top_k(embed([text], settings.embedding_model, settings.embedding_device), k)
    latencies = []
    for text in qs.texts:
        t0 = time.perf_counter()
        vector = embed([text], settings.embedding_model, settings.embedding_device)
        events.top_k(vector, k)
        latencies.append((time.perf_counter() - t0) * 1000)
    return latencies


def _profile(driver: neo4j.Driver, settings: KgApiSettings, qs: QuerySet, vectors: np.ndarray,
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
                                                 "vector": vectors[i].tolist(), "successors": opts.successors}])

    from services.kg_api.app import _encoder

    _torch_threads(settings.embedding_threads)
    encode = _encoder(settings)  # what the service embeds with (its backend, threads, passes)
    encode(texts[:1])
    model = timed(lambda i: encode([texts[i]]))
    stored = timed(lambda i: read(queries.STORED_EMBEDDINGS, texts=[texts[i]]))
    retrieval = timed(cypher)
    return {"model_embed": bm.summary_ms(model), "stored_lookup_cypher": bm.summary_ms(stored),
            "retrieval_cypher": bm.summary_ms(retrieval), "vector_candidates": candidates, "queries": len(idx)}


# ---- the run ----------------------------------------------------------------------------------------

def _service_command(port: int, workers: int) -> list[str]:
    return [sys.executable, "-m", "services.cli", "serve", "kg-api", "--host", "127.0.0.1", "--port", str(port),
            "--workers", str(workers), "--log-level", "warning"]


def _figures(latencies: Sequence[float | None], flags: Sequence[bool], levels: dict[str, Any] | None,
             recall: Sequence[float] | None) -> dict[str, Any]:
    out: dict[str, Any] = {"latency_ms": _subset_latency(latencies, flags)}
    if levels is not None:
        out["throughput_qps"] = {c: level["qps"] for c, level in levels.items()}
        out["load"] = levels
    if recall is not None:
        out["recall_at_k"] = _mean(recall)
        out["recall_at_k_by_subset"] = {
            "exact_text": _mean([r for r, f in zip(recall, flags, strict=True) if f]),
            "novel_text": _mean([r for r, f in zip(recall, flags, strict=True) if not f])}
    return out


def evaluate_targets(result: dict[str, Any]) -> dict[str, bool | None]:
    lat, qps, peer = result["latency_ms"], result["throughput_qps"], result.get("peer")
    passed: dict[str, bool | None] = {
        "latency_p50_ms": lat["p50"] <= TARGETS["latency_p50_ms"]["max"],
        "latency_p99_ms": lat["p99"] <= TARGETS["latency_p99_ms"]["max"],
        "throughput_qps_32": qps["32"] >= TARGETS["throughput_qps_32"]["min"] if "32" in qps else None,
        "recall_at_k": (result["recall_at_k"] or 0.0) >= TARGETS["recall_at_k"]["min"],
        "throughput_vs_peer": (all(qps[c] >= TARGETS["throughput_vs_peer"]["min_ratio"] * peer["throughput_qps"][c]
                                   for c in qps if c in peer["throughput_qps"])
                               if peer is not None else None),
    }
    return passed


def _with_service_env(settings: KgApiSettings, env: dict[str, str]) -> KgApiSettings:
    """The settings the started service will have, so the peer and the profile use the same ones
    (e.g. EVENTKG_VECTOR_CANDIDATES)."""
    from pydantic import TypeAdapter

    update = {}
    for name, value in env.items():
        field_name = name.removeprefix("EVENTKG_").lower()
        info = KgApiSettings.model_fields.get(field_name)
        if info is not None and info.annotation is not None:
            update[field_name] = TypeAdapter(info.annotation).validate_python(value)
    return settings.model_copy(update=update) if update else settings


def run_retrieval_bench(opts: RetrievalBenchOptions, settings: KgApiSettings | None = None) -> dict[str, Any]:
    """Run every phase and return the report (see the module docstring); raises when no request succeeds."""
    from kg_schema.db import open_driver
    from services.ingest.stats import graph_stats

    settings = _with_service_env(settings or KgApiSettings(), opts.service_env)
    load_model(settings.embedding_model, settings.embedding_device)
    driver = open_driver(settings)
    try:
        stats = graph_stats(driver, settings.neo4j_database, loads=0)
        events = read_event_matrix(driver, settings.neo4j_database)
        uid_index = {u: i for i, u in enumerate(events.uids)}
        qs = build_queries(held_out_texts(opts.data_dir, opts.split, opts.datasets), events, opts.queries,
                           opts.warmup, opts.seed)
        if not qs.texts:
            raise RuntimeError("no query could be built")
        query_vectors = embed(qs.texts, settings.embedding_model, settings.embedding_device,
                              settings.embedding_batch_size)

        api_key = settings.api_key.get_secret_value() if settings.api_key is not None else None
        if opts.url:
            service = asyncio.run(_service_run(opts.url.rstrip("/"), qs, opts, api_key))
            started = False
        else:
            port = bm.free_port()
            env = bm.child_env(**{"EVENTKG_NEO4J_URI": settings.neo4j_uri, "EVENTKG_NEO4J_USER": settings.neo4j_user,
                                  "EVENTKG_NEO4J_DATABASE": settings.neo4j_database,
                                  **({"EVENTKG_NEO4J_PASSWORD": settings.neo4j_password.get_secret_value()}
                                     if settings.neo4j_password is not None else {}),
                                  **({} if opts.keep_cache else {"EVENTKG_EMBEDDING_CACHE_SIZE": "0"}),
                                  **opts.service_env})
            with bm.serve_subprocess(_service_command(port, opts.workers), port, env=env, ready_path="/readyz",
                                     what="kg_api") as url:
                service = asyncio.run(_service_run(url, qs, opts, api_key))
            started = True
        if len(service["returned"]) == service["errors"]:
            raise RuntimeError(f"no retrieval succeeded ({service['errors']} errors)")

        result: dict[str, Any] = {
            "endpoint": "POST /v1/retrieve", "mode": "fused", "k": opts.k, "successors": opts.successors,
            **_figures(service["latencies"], qs.exact, service["levels"],
                       _recall(events, uid_index, service["returned"], query_vectors, opts.k)),
            "errors": service["errors"] + sum(level["errors"] for level in service["levels"].values()),
        }
        if opts.peer:
            peer = _peer_run(driver, settings, qs, opts)
            result["peer"] = {
                "name": f"neo4j-graphrag {peer['version']} VectorCypherRetriever (in-process, threads)",
                "embedder": "kg_schema.embedding (sentence-transformers on torch) as a neo4j_graphrag Embedder",
                "effective_search_ratio": peer["effective_search_ratio"],
                **_figures(peer["latencies"], qs.exact, peer["levels"],
                           _recall(events, uid_index, peer["returned"], query_vectors, opts.k))}
        exact_ms = _exact_run(events, settings, qs, opts.k)
        result["exact"] = {"name": "numpy brute-force cosine over all event embeddings (embed + top-k; "
                                   "no successors)", **_figures(exact_ms, qs.exact, None, None),
                           "recall_at_k": 1.0, "events": len(events.uids)}
        result["profile_ms"] = _profile(driver, settings, qs, query_vectors, opts)
    finally:
        driver.close()
    result["queries"] = {"measured": len(qs.texts), "exact_text": sum(qs.exact),
                         "novel_text": len(qs.texts) - sum(qs.exact), "warmup": len(qs.warmup),
                         "split": opts.split, "datasets": [d.value for d in opts.datasets],
                         "data_dir": str(opts.data_dir), "seed": opts.seed, "sources": qs.sources}
    result["service"] = {"url": opts.url, "started": started, "workers": opts.workers if started else None,
                         "query_cache": ("kept" if opts.keep_cache else "off") if started else "as configured",
                         "vector_candidates": settings.vector_candidates if started or not opts.url else None,
                         "embedding_backend": settings.embedding_backend if started else None,
                         "embedding_threads": settings.embedding_threads if started else None,
                         "env": dict(opts.service_env) if started else {}}
    result["bounds"] = {"requests_per_level": opts.requests, "seconds_per_level": opts.duration_s,
                        "concurrency": list(opts.concurrency)}
    result["graph"] = {"nodes": stats["nodes"], "relationships": stats["relationships"],
                       "datasets": {name: {"tasks": d["tasks"], "events": d["events"]}
                                    for name, d in stats["datasets"].items()},
                       "events_with_embedding": len(events.uids)}
    result["machine"] = {"cpus": os.cpu_count(), "load_avg_1m": round(os.getloadavg()[0], 2)}
    result["targets"] = TARGETS
    result["pass"] = evaluate_targets(result)
    return result


# ---- human output -----------------------------------------------------------------------------------

def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}" if value <= 1.0 else f"{value:.1f}"
    return str(value)


def format_table(result: dict[str, Any]) -> str:
    """Markdown table: service vs peer vs exact, then the targets."""
    cols = [("service (HTTP)", result), ("neo4j-graphrag (in-process)", result.get("peer")),
            ("exact (numpy)", result.get("exact"))]
    cols = [(name, col) for name, col in cols if col is not None]

    def row(label: str, get: Any) -> str:
        cells = []
        for _, col in cols:
            try:
                cells.append(_fmt(get(col)))
            except (KeyError, TypeError):
                cells.append("-")
        return f"| {label} | " + " | ".join(cells) + " |"

    k = result["k"]
    lines = ["| | " + " | ".join(name for name, _ in cols) + " |", "|---" * (len(cols) + 1) + "|",
             row("latency p50 ms (c=1)", lambda c: c["latency_ms"]["p50"]),
             row("latency p99 ms (c=1)", lambda c: c["latency_ms"]["p99"]),
             row("  exact event texts p50 / p99", lambda c: f"{c['latency_ms']['exact_text']['p50']} / "
                                                       f"{c['latency_ms']['exact_text']['p99']}"),
             row("  novel texts p50 / p99", lambda c: f"{c['latency_ms']['novel_text']['p50']} / "
                                                 f"{c['latency_ms']['novel_text']['p99']}")]
    for level in result["throughput_qps"]:
        lines.append(row(f"throughput q/s, {level} clients", lambda c, lv=level: c["throughput_qps"][lv]))
    lines.append(row(f"recall@{k} vs exact", lambda c: c["recall_at_k"]))
    lines.append(row("  exact / novel texts", lambda c: f"{_fmt(c['recall_at_k_by_subset']['exact_text'])} / "
                                                      f"{_fmt(c['recall_at_k_by_subset']['novel_text'])}"))
    out = ["\n".join(lines), "", "| target | goal | measured | pass |", "|---|---|---|---|"]
    measured = {"latency_p50_ms": result["latency_ms"]["p50"], "latency_p99_ms": result["latency_ms"]["p99"],
                "throughput_qps_32": result["throughput_qps"].get("32"), "recall_at_k": result["recall_at_k"],
                "throughput_vs_peer": (" / ".join(f"{result['throughput_qps'][c]:.0f} vs {q:.0f}"
                                                  for c, q in result["peer"]["throughput_qps"].items()
                                                  if c in result["throughput_qps"])
                                       if result.get("peer") else None)}
    for name, goal in result["targets"].items():
        text = ", ".join(f"{key} {value:g}" for key, value in goal.items())
        passed = result["pass"][name]
        out.append(f"| {name} | {text} | {_fmt(measured[name])} | "
                   f"{'-' if passed is None else 'yes' if passed else 'NO'} |")
    p = result["profile_ms"]
    out += ["", f"profile (in-process, c=1, p50 ms): model embed {p['model_embed']['p50']}, stored-embedding "
                f"lookup {p['stored_lookup_cypher']['p50']}, retrieval Cypher {p['retrieval_cypher']['p50']} "
                f"({p['vector_candidates']} candidates)"]
    return "\n".join(out)
