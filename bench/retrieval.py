"""`eventkg bench retrieval`: latency, throughput and recall of POST /v1/retrieve, against two references.

- service: the knowledge service over HTTP (fused mode, k similar events with their NEXT successors),
  started here as `eventkg serve kg-api` in a subprocess on a free loopback port unless `url` names a
  running one. Latency at concurrency 1; throughput with N concurrent async httpx clients.
- peer: neo4j-graphrag's VectorCypherRetriever doing the same similar+successor retrieval in-process
  (same model, wrapped as a neo4j_graphrag Embedder; same vector index and candidate count). Its
  embedder is the service's own encoder by default (`peer_embedder` "service"), so that the ratio
  compares retrieval stacks, not embedding stacks; "torch" gives it sentence-transformers on torch,
  "both" measures both pairings (`peer` and `peer_torch`).
- exact: brute-force cosine (numpy) over every event embedding read from the graph: the recall truth.
  For an exact event text the service's truth searches with that event's stored vector, as the service
  does (on a bfloat16-embedded graph it differs a little from the text's float32 embedding).

Queries are realistic planner inputs: subtask texts of a held-out split (ALFRED high_descs, R2R and
REVERIE extracted subtasks). The lead figures are over novel texts, no event's text (the model runs;
the service's stored-embedding shortcut applies only to exact event texts); the measured set adds a
share `exact_share` (default 0.5) of exact event texts (held-out subtasks equal to an event's text
first, then a sample of events), whose figures are the mix, a second row. Throughput is measured
over the novel texts and over the mix. The sample is deterministic (seeded). All traffic goes to
127.0.0.1 (or `url`) and every load loop is bounded by a request count and a time budget.
"""

from __future__ import annotations

import asyncio
import os
import sys
import time
from typing import Any

import httpx

from bench import harness as bm
from bench.retrieval_inputs import QuerySet, RetrievalBenchOptions, build_queries, held_out_texts, read_event_matrix
from bench.retrieval_peers import PEER_EMBEDDERS, exact_run, peer_run, recall_per_query, service_encoder
from bench.retrieval_profile import profile
from bench.retrieval_report import TARGETS, evaluate_targets, figures
from kg_schema.embedding import embed, load_model
from services.kg_api.settings import KgApiSettings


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

        async def levels_over(texts: list[str]) -> dict[str, Any]:
            return {str(c): (await bm.closed_loop_async(one, texts, c, opts.requests, opts.duration_s)).report()
                    for c in opts.concurrency}

        novel = qs.novel_texts()
        levels_novel = await levels_over(novel) if novel else None
        levels = await levels_over(qs.texts) if qs.mixed else None
    return {"latencies": latencies, "returned": returned, "errors": errors, "levels": levels,
            "levels_novel": levels_novel}


def service_command(port: int, workers: int) -> list[str]:
    return [sys.executable, "-m", "cli", "serve", "kg-api", "--host", "127.0.0.1", "--port", str(port),
            "--workers", str(workers), "--log-level", "warning"]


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
                           opts.warmup, opts.seed, opts.exact_share)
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
            with bm.serve_subprocess(service_command(port, opts.workers), port, env=env, ready_path="/readyz",
                                     what="kg_api") as url:
                service = asyncio.run(_service_run(url, qs, opts, api_key))
            started = True
        backend = service_encoder(settings)[1]  # what the started service resolves "auto" to, as this process does
        if len(service["returned"]) == service["errors"]:
            raise RuntimeError(f"no retrieval succeeded ({service['errors']} errors)")

        result: dict[str, Any] = {
            "endpoint": "POST /v1/retrieve", "mode": "fused", "k": opts.k, "successors": opts.successors,
            **figures(service["latencies"], qs.exact, service["levels"], service["levels_novel"],
                       recall_per_query(events, uid_index, service["returned"],
                                        events.as_stored(qs.texts, qs.exact, query_vectors), opts.k)),
            "errors": service["errors"] + sum(level["errors"] for levels in (service["levels"], service["levels_novel"])
                                              for level in (levels or {}).values()),
        }
        pairings = PEER_EMBEDDERS if opts.peer_embedder == "both" else (opts.peer_embedder,)
        for which in pairings if opts.peer else ():
            peer = peer_run(driver, settings, qs, opts, which)
            result["peer" if which == pairings[0] else f"peer_{which}"] = {
                "name": f"neo4j-graphrag {peer['version']} VectorCypherRetriever (in-process, threads)",
                "embedder": peer["embedder"], "embedder_pairing": which,
                "effective_search_ratio": peer["effective_search_ratio"],
                **figures(peer["latencies"], qs.exact, peer["levels"], peer["levels_novel"],
                           recall_per_query(events, uid_index, peer["returned"], query_vectors, opts.k))}
        exact_ms = exact_run(events, settings, qs, opts.k)
        result["exact"] = {"name": "numpy brute-force cosine over all event embeddings (embed + top-k; "
                                   "no successors)", **figures(exact_ms, qs.exact, None, None, None),
                           "recall_at_k": 1.0, "events": len(events.uids)}
        result["profile_ms"] = profile(driver, settings, qs, query_vectors, opts)
    finally:
        driver.close()
    result["queries"] = {"measured": len(qs.texts), "exact_share": opts.exact_share, "exact_text": sum(qs.exact),
                         "novel_text": len(qs.texts) - sum(qs.exact), "warmup": len(qs.warmup),
                         "split": opts.split, "datasets": [d.value for d in opts.datasets],
                         "data_dir": str(opts.data_dir), "seed": opts.seed, "sources": qs.sources}
    result["service"] = {"url": opts.url, "started": started, "workers": opts.workers if started else None,
                         "query_cache": ("kept" if opts.keep_cache else "off") if started else "as configured",
                         "vector_candidates": settings.vector_candidates if started or not opts.url else None,
                         "embedding_backend": backend if started else None,
                         "embedding_backend_setting": settings.embedding_backend if started else None,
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
    result["pass"] = evaluate_targets(result, novel=True)   # the headline: novel texts
    result["pass_mix"] = evaluate_targets(result, novel=False)
    return result


# ---- human output -----------------------------------------------------------------------------------
