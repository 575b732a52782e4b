"""`eventkg bench recall`: the trade-off of the service's vector search, candidates fetched against
recall@k and latency, with and without exact re-ranking, on the configured graph.

Each query is the service's own retrieval Cypher (`queries.RETRIEVE_EVENTS`: vector search, the
ranking, NEXT successors), run in this process as the service runs it (an auto-commit read, every
row in one pull), once per configuration; the configurations of one query run back to back in a
rotating order, so that the machine's drift falls on all alike and the added cost of re-ranking is
a paired difference. Queries are novel texts (held-out subtasks that are no event's text) embedded
with the service's encoder; the truth is brute-force cosine over every stored event embedding.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import neo4j
import numpy as np

from bench import harness as bm
from bench.retrieval_inputs import EventMatrix, build_queries, held_out_texts, read_event_matrix
from bench.retrieval_peers import recall_per_query, service_encoder
from kg_schema.graph import EVENT_INDEX, Dataset
from kg_schema.paths import DEFAULT_DATA_DIR
from services.kg_api import queries
from services.kg_api.settings import KgApiSettings

RECALL_TARGET = 0.98        # recall@k on novel texts against exact search, with the service's settings
ADDED_P50_LIMIT_MS = 1.0    # what those may add to the p50 of the baseline below
# The baseline: the index alone at the candidate count the service asked for before it re-ranked.
BASELINE = (100, 0)


@dataclass(frozen=True)
class RecallBenchOptions:
    data_dir: Path = DEFAULT_DATA_DIR
    split: str = "valid_seen"
    datasets: tuple[Dataset, ...] = tuple(Dataset)
    queries: int = 400
    candidates: tuple[int, ...] = (10, 25, 50, 100, 150, 200, 400)
    rerank: tuple[int, ...] = (10,)     # re-ranked counts tried at each candidate count, besides 0 and all
    k: int = 5
    successors: int = 5
    warmup: int = 50
    seed: int = 0


@dataclass(frozen=True)
class Config:
    candidates: int  # asked of the vector index
    rerank: int      # the best of them by the index's score re-ranked by exact cosine (0: none)


def search(session: neo4j.Session, vector: np.ndarray, config: Config, k: int, successors: int,
           index: str = EVENT_INDEX) -> tuple[list[str], float]:
    """The uids of one retrieval's hits, and its milliseconds (round trip included)."""
    batch = [{"i": 0, "index": index, "k": k, "candidates": max(k, config.candidates), "vector": vector.tolist(),
              "text": None, "successors": successors}]
    t0 = time.perf_counter()
    rows = list(session.run(queries.RETRIEVE_EVENTS, queries=batch, rerank=config.rerank))
    elapsed = (time.perf_counter() - t0) * 1000
    return [h["event"]["uid"] for h in rows[0]["hits"]] if rows else [], elapsed


def trade_off(driver: neo4j.Driver, database: str, events: EventMatrix, vectors: np.ndarray,
              configs: Sequence[Config], k: int, successors: int, warmup: int) -> list[dict[str, Any]]:
    """Per configuration: recall@k against exact search, latency, and (re-ranked ones) the paired
    milliseconds re-ranking added to the same query with the same candidates."""
    uid_index = {u: i for i, u in enumerate(events.uids)}
    returned: dict[Config, list[list[str]]] = {c: [] for c in configs}
    ms: dict[Config, list[float]] = {c: [] for c in configs}
    with driver.session(database=database, default_access_mode=neo4j.READ_ACCESS, fetch_size=-1) as session:
        for vector in vectors[:warmup]:
            for config in configs:
                search(session, vector, config, k, successors)
        for n, vector in enumerate(vectors[warmup:]):
            shift = n % len(configs)
            for config in [*configs[shift:], *configs[:shift]]:
                uids, elapsed = search(session, vector, config, k, successors)
                returned[config].append(uids)
                ms[config].append(elapsed)
    measured = vectors[warmup:]
    rows = []
    for config in configs:
        row: dict[str, Any] = {"candidates": config.candidates, "rerank": config.rerank,
                               "recall_at_k": round(statistics.fmean(
                                   recall_per_query(events, uid_index, returned[config], measured, k)), 4),
                               "latency_ms": bm.summary_ms(ms[config])}
        plain = Config(config.candidates, 0)
        if config.rerank and plain in ms:
            added = [a - b for a, b in zip(ms[config], ms[plain], strict=True)]
            row["added_ms"] = {"p50": round(bm.percentile(added, 50), 3), "mean": round(statistics.fmean(added), 3)}
        rows.append(row)
    return rows


def run_recall_bench(opts: RecallBenchOptions, settings: KgApiSettings | None = None) -> dict[str, Any]:
    from kg_schema.db import open_driver

    settings = settings or KgApiSettings()
    driver = open_driver(settings)
    try:
        load_before = os.getloadavg()
        events = read_event_matrix(driver, settings.neo4j_database)
        qs = build_queries(held_out_texts(opts.data_dir, opts.split, opts.datasets), events, opts.queries,
                           opts.warmup, opts.seed, exact_share=0.0)
        encode, backend = service_encoder(settings)
        vectors = np.asarray(encode(qs.warmup + qs.texts), dtype=np.float32)
        tried = {Config(c, min(r, c)) for c in opts.candidates for r in (0, c, *opts.rerank)}
        service = Config(settings.vector_candidates, min(settings.vector_rerank, settings.vector_candidates))
        configs = sorted(tried | {Config(*BASELINE), service}, key=lambda c: (c.candidates, c.rerank))
        started = time.perf_counter()
        rows = trade_off(driver, settings.neo4j_database, events, vectors, configs, opts.k, opts.successors,
                         len(qs.warmup))
        seconds = time.perf_counter() - started
    finally:
        driver.close()
    default = next(r for r in rows if (r["candidates"], r["rerank"]) == (service.candidates, service.rerank))
    baseline = next(r for r in rows if (r["candidates"], r["rerank"]) == BASELINE)
    return {
        "what": "RETRIEVE_EVENTS in-process (vector search + ranking + NEXT successors), fused index, novel texts",
        "k": opts.k, "successors": opts.successors, "events": len(events.uids), "queries": len(qs.texts),
        "warmup": len(qs.warmup), "encoder": backend, "split": opts.split, "seed": opts.seed,
        "default": {"candidates": service.candidates, "rerank": service.rerank},
        "baseline": {"candidates": BASELINE[0], "rerank": BASELINE[1]}, "rows": rows, "seconds": round(seconds, 1),
        "targets": {"recall_at_k": RECALL_TARGET, "added_p50_ms": ADDED_P50_LIMIT_MS},
        "added_p50_ms": round(default["latency_ms"]["p50"] - baseline["latency_ms"]["p50"], 2),
        "pass": {"recall_at_k": default["recall_at_k"] >= RECALL_TARGET,
                 "added_p50_ms": default["latency_ms"]["p50"] - baseline["latency_ms"]["p50"] <= ADDED_P50_LIMIT_MS},
        "load_average": {"before": [round(x, 2) for x in load_before],
                         "after": [round(x, 2) for x in os.getloadavg()]},
    }


def format_table(result: dict[str, Any]) -> str:
    lines = [f"{result['what']}: {result['events']:,} events, {result['queries']} queries "
             f"(+{result['warmup']} warm-up), k={result['k']}, load average "
             f"{result['load_average']['before'][0]} -> {result['load_average']['after'][0]}",
             "| candidates | re-ranked | recall@k | p50 ms | p99 ms | re-ranking added, paired p50 ms |",
             "|---|---|---|---|---|---|"]
    for r in result["rows"]:
        added = r.get("added_ms", {}).get("p50")
        lines.append(f"| {r['candidates']} | {r['rerank']} | {r['recall_at_k']:.4f} | "
                     f"{r['latency_ms']['p50']} | {r['latency_ms']['p99']} | {'-' if added is None else added} |")
    verdict, default, base = result["pass"], result["default"], result["baseline"]
    lines.append(f"the service's settings ({default['candidates']} candidates, {default['rerank']} re-ranked): "
                 f"recall@k >= {result['targets']['recall_at_k']} {'yes' if verdict['recall_at_k'] else 'NO'}; "
                 f"p50 {result['added_p50_ms']:+} ms against the index alone at {base['candidates']} candidates, "
                 f"within {result['targets']['added_p50_ms']} ms {'yes' if verdict['added_p50_ms'] else 'NO'}")
    return "\n".join(lines)
