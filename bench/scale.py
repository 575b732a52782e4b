"""`eventkg bench scale`: how retrieval grows with the graph. The configured (real) graph is grown to
each factor with synthetic copies (bench/scale_graph.py: recombined texts with the real NEXT
structure, vectors from the real ones, every synthetic node marked) and imported into a scratch
local Neo4j of its own, whose heap and page cache are sized for the factor. Per factor: the build's
time by phase, the store's size, the memory set, then a kg_api started over it: one client's p50 /
p99 and recall@k on novel texts (held-out subtasks behind a filler word, embedded by the service; the
truth is brute-force cosine over every event of the grown graph), and `eventkg bench load` at 8 and
32 clients. Each factor is compared with the 1x of the same run.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import secrets
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import httpx
import numpy as np

from bench import harness as bm
from bench.retrieval_inputs import EventMatrix, held_out_texts
from bench.retrieval_peers import recall_per_query, service_encoder
from bench.scale_graph import (
    SYNTHETIC_LABEL,
    GrownGraph,
    SourceGraph,
    copy_loads,
    neighbourhoods,
    read_source,
    write_grown,
)
from kg_schema.errors import MigrationError
from kg_schema.graph import EVENT_INDEX, Dataset
from kg_schema.paths import DEFAULT_DATA_DIR, MIGRATIONS_DIR
from kg_schema.settings import Neo4jConfig
from services.kg_api.settings import KgApiSettings
from services.neo4j_local.server import LocalNeo4j, LocalServerError, size_mb

P99_GROWTH_LIMIT = 2.0   # p99 at the largest factor at most this times the 1x figure
RECALL_TARGET = 0.97     # recall@k at the largest factor
SEGMENTS_TARGET = 4      # the fused event index in at most this many Lucene segments, if the heap allows
COUNT_SYNTHETIC = "MATCH (n:Synthetic) RETURN count(n) AS n"
COUNT_MARKED = "MATCH (n) WHERE n.synthetic = true RETURN count(n) AS n"
INDEX_IDS = "SHOW INDEXES YIELD id, name, type WHERE type = 'VECTOR' RETURN name, id"


@dataclass(frozen=True)
class ScaleBenchOptions:
    factors: tuple[int, ...] = (1, 3, 10)
    data_dir: Path = DEFAULT_DATA_DIR
    split: str = "valid_seen"               # held-out split of the query texts
    datasets: tuple[Dataset, ...] = tuple(Dataset)
    queries: int = 300                      # one-client latency and recall
    warmup: int = 100
    clients: tuple[int, ...] = (8, 32)
    seconds: float = 20.0                   # per throughput level
    seed: int = 0                           # the synthetic copies and the query sample
    max_heap: str = "6g"                    # caps of the per-factor sizing
    max_pagecache: str = "6g"
    work_dir: Path | None = None            # where the scratch servers live (default: the temp folder)
    peer: Literal["go"] | None = None       # the throughput levels again by the Go generator
    progress: bool = True


@dataclass(frozen=True)
class Sizing:
    heap: str
    pagecache: str
    why: str


def _round_up_mb(mb: float, step: int = 256) -> int:
    return int(math.ceil(mb / step) * step)


def sizing(source: SourceGraph, factor: int, max_heap: str, max_pagecache: str) -> Sizing:
    """The heap and page cache for the grown graph. The page cache holds the whole store (each node
    carries its vector: 4 bytes a dimension, with a margin for the records and strings). The heap's
    1/32 is each vector index's population buffer (services/neo4j_local/server.py), and HNSW search
    runs once per Lucene segment, so the heap is sized for the fused event index to come out as at
    most SEGMENTS_TARGET segments, within the caps."""
    nodes = (len(source.events) + len(source.tasks)) * factor
    store_mb = nodes * (source.dimension * 4 + 700) / 2**20
    pagecache_mb = min(max(512, _round_up_mb(store_mb * 1.25)), int(size_mb(max_pagecache)))
    index_mb = len(source.events) * factor * source.dimension * 4 / 2**20
    wanted_heap_mb = 32 * index_mb / SEGMENTS_TARGET
    heap_mb = min(max(2048, _round_up_mb(wanted_heap_mb, 512)), int(size_mb(max_heap)))
    capped = " (capped)" if heap_mb < wanted_heap_mb else ""
    why = (f"page cache {pagecache_mb} MB for a store of about {store_mb:.0f} MB; heap {heap_mb} MB{capped}: "
           f"a {heap_mb / 32:.0f} MB population buffer per vector index for the fused event index's "
           f"{index_mb:.0f} MB of vectors")
    return Sizing(f"{heap_mb}m", f"{pagecache_mb}m", why)


def _say(opts: ScaleBenchOptions, message: str) -> None:
    if opts.progress:
        print(f"bench scale: {message}", file=sys.stderr, flush=True)


def _du_mb(path: Path) -> float:
    total = 0
    for root, _, files in os.walk(path):
        for name in files:
            with contextlib.suppress(OSError):  # a file removed while walking
                total += (Path(root) / name).stat().st_size
    return total / 2**20


def _segments(index_dir: Path) -> int | None:
    """Lucene segments of one vector index: its distinct segment names (`_0`, `_1`, ...)."""
    if not index_dir.is_dir():
        return None
    names = {p.name.split(".")[0].split("_")[1] for p in index_dir.rglob("_*.*") if p.name.count("_") >= 1}
    return len(names) or None


def build_grown(root: Path, source: SourceGraph, factor: int, seed: int, size: Sizing,
                start_timeout: float = 300.0) -> tuple[LocalNeo4j, Neo4jConfig, GrownGraph, dict[str, float]]:
    """A scratch server under `root` holding the source grown to `factor`, migrated (vector indexes
    ONLINE), running; and the seconds of each phase."""
    from bench.build import scratch_server
    from kg_schema.db import open_driver
    from kg_schema.migrations import Migrator
    from services.ingest.bulk_import import finish, run_import

    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    grown = write_grown(root / "import-files", source, factor, seed)
    seconds["import_files"] = time.perf_counter() - t0
    server = scratch_server(root, size.heap, size.pagecache)
    password = secrets.token_urlsafe(12)
    server.set_initial_password(password)
    t0 = time.perf_counter()
    server.start(timeout=start_timeout)
    seconds["server_first_start"] = time.perf_counter() - t0
    seconds |= run_import(server, "neo4j", grown.files, {"factor": factor, "seed": seed}, root / "import.log",
                          start_timeout=start_timeout)
    finish(server, root / "import-files")
    cfg = Neo4jConfig(neo4j_uri=server.bolt_uri, neo4j_user="neo4j", neo4j_password=password,
                      neo4j_database="neo4j")
    t0 = time.perf_counter()
    with open_driver(cfg) as driver:
        copy_loads(driver, "neo4j", source)
        Migrator(driver, "neo4j", MIGRATIONS_DIR, source.dimension).migrate(timeout=600)
    seconds["indexes"] = time.perf_counter() - t0
    seconds["total"] = sum(seconds.values())
    return server, cfg, grown, seconds


def _inspect(server: LocalNeo4j, cfg: Neo4jConfig) -> dict[str, Any]:
    from kg_schema.db import open_driver

    with open_driver(cfg) as driver:
        synthetic = driver.execute_query(COUNT_SYNTHETIC, database_="neo4j")[0][0]["n"]
        marked = driver.execute_query(COUNT_MARKED, database_="neo4j")[0][0]["n"]
        ids = {r["name"]: r["id"] for r in driver.execute_query(INDEX_IDS, database_="neo4j")[0]}
    database = server.home / "data" / "databases" / "neo4j"
    vector_dir = database / "schema" / "index" / "vector-2.0"
    return {"store_mb": round(_du_mb(database), 1), "vector_indexes_mb": round(_du_mb(vector_dir), 1),
            "fused_event_index_segments": _segments(vector_dir / str(ids.get(EVENT_INDEX, ""))),
            "synthetic_nodes": synthetic, "marked_nodes": marked}


async def _one_client(url: str, texts: list[str], warmup: list[str],
                      k: int) -> tuple[list[float | None], list[list[str]]]:
    latencies: list[float | None] = []
    returned: list[list[str]] = []
    async with httpx.AsyncClient(base_url=url, timeout=60) as client:
        for text in warmup:
            await client.post("/v1/retrieve", json={"text": text, "k": k, "mode": "fused"})
        for text in texts:
            t0 = time.perf_counter()
            r = await client.post("/v1/retrieve", json={"text": text, "k": k, "mode": "fused"})
            if r.status_code != 200:
                latencies.append(None)
                returned.append([])
                continue
            latencies.append((time.perf_counter() - t0) * 1000)
            returned.append([h["event"]["uid"] for h in r.json()["hits"]])
    return latencies, returned


def _measure(opts: ScaleBenchOptions, cfg: Neo4jConfig, grown: GrownGraph, texts: list[str], warmup: list[str],
             vectors: np.ndarray, k: int) -> dict[str, Any]:
    from bench.load import LoadOptions, run_load
    from bench.retrieval import service_command

    port = bm.free_port()
    env = bm.child_env(EVENTKG_NEO4J_URI=cfg.neo4j_uri, EVENTKG_NEO4J_USER=cfg.neo4j_user,
                       EVENTKG_NEO4J_PASSWORD=cfg.neo4j_password.get_secret_value() if cfg.neo4j_password else "",
                       EVENTKG_NEO4J_DATABASE=cfg.neo4j_database, EVENTKG_EMBEDDING_CACHE_SIZE="0")
    with bm.serve_subprocess(service_command(port, 1), port, env=env, ready_path="/readyz", what="kg_api",
                             timeout_s=600) as url:
        latencies, returned = asyncio.run(_one_client(url, texts, warmup, k))
        load = run_load(LoadOptions(url=url, clients=opts.clients, seconds=opts.seconds, data_dir=opts.data_dir,
                                    split=opts.split, datasets=opts.datasets, warmup=50, seed=opts.seed + 1,
                                    peer=opts.peer))
    matrix = EventMatrix(grown.uids, {}, grown.vectors)
    uid_index = {u: i for i, u in enumerate(grown.uids)}
    recall = recall_per_query(matrix, uid_index, returned, vectors, k)
    answered = [x for x in latencies if x is not None]
    levels = {str(level["clients"]): {"qps": level["qps"], "latency_ms": level["latency_ms"],
                                      "codes": level["codes"], "load_average": level["load_average"]}
              for level in load["levels"]}
    out: dict[str, Any] = {"latency_ms": bm.summary_ms(answered), "errors": len(latencies) - len(answered),
                           "recall_at_k": round(statistics.fmean(recall), 4), "levels": levels}
    if load.get("peer_levels"):
        out["peer_levels"] = {str(level["clients"]): {"qps": level["qps"], "latency_ms": level["latency_ms"],
                                                      "codes": level["codes"]} for level in load["peer_levels"]}
    return out


def run_scale_bench(opts: ScaleBenchOptions, settings: KgApiSettings | None = None) -> dict[str, Any]:
    from bench.load import novel_texts
    from kg_schema.db import open_driver

    settings = settings or KgApiSettings()
    k = 5
    _say(opts, f"reading the source graph at {settings.neo4j_uri}")
    with open_driver(settings) as driver:
        source = read_source(driver, settings.neo4j_database)
    rng_texts = novel_texts(held_out_texts(opts.data_dir, opts.split, opts.datasets), opts.seed)
    warmup, texts = rng_texts[:opts.warmup], rng_texts[opts.warmup:opts.warmup + opts.queries]
    encode, backend = service_encoder(settings)
    vectors = np.asarray(encode(texts), dtype=np.float32)
    factors: list[dict[str, Any]] = []
    failures: list[dict[str, Any]] = []
    for factor in opts.factors:
        size = sizing(source, factor, opts.max_heap, opts.max_pagecache)
        root = Path(tempfile.mkdtemp(prefix=f"eventkg-bench-scale-x{factor}-", dir=opts.work_dir))
        _say(opts, f"x{factor}: building in {root} (heap {size.heap}, page cache {size.pagecache})")
        load_before = [round(x, 2) for x in os.getloadavg()]
        server = None
        try:
            server, cfg, grown, seconds = build_grown(root, source, factor, opts.seed, size)
            graph = {**_inspect(server, cfg), "neighbour_cosine": neighbourhoods(grown, len(source.events), opts.seed)}
            _say(opts, f"x{factor}: built in {seconds['total']:.0f} s ({graph['store_mb']:.0f} MB); measuring")
            measured = _measure(opts, cfg, grown, texts, warmup, vectors, k)
            factors.append({"factor": factor, "events": grown.counts["events"], "tasks": grown.counts["tasks"],
                            "counts": grown.counts, "build_s": {p: round(s, 1) for p, s in seconds.items()},
                            "heap": size.heap, "pagecache": size.pagecache, "sizing": size.why, **graph, **measured,
                            "load_average": {"before": load_before,
                                             "after": [round(x, 2) for x in os.getloadavg()]}})
            del grown
            # Each factor's figures as soon as they exist: a later factor may not fit the machine.
            _say(opts, f"x{factor}: {json.dumps(factors[-1])}")
        except (RuntimeError, OSError, MemoryError, LocalServerError, MigrationError) as exc:
            failures.append({"factor": factor, "error": f"{type(exc).__name__}: {exc}"[:2000],
                             "heap": size.heap, "pagecache": size.pagecache})
            _say(opts, f"x{factor}: failed: {failures[-1]['error']}")
        finally:
            if server is not None:
                server.stop()
            shutil.rmtree(root, ignore_errors=True)
    return {"source": {"uri": settings.neo4j_uri, "events": len(source.events), "tasks": len(source.tasks)},
            "queries": len(texts), "warmup": len(warmup), "k": k, "split": opts.split, "seed": opts.seed,
            "encoder": backend, "synthetic_label": SYNTHETIC_LABEL, "factors": factors, "failed": failures,
            "targets": {"p99_growth_max": P99_GROWTH_LIMIT, "recall_at_k_min": RECALL_TARGET},
            "verdict": verdict(factors), "cpu_count": os.cpu_count()}


def verdict(factors: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The largest factor against the 1x of the same run."""
    base = next((f for f in factors if f["factor"] == 1), None)
    top = max(factors, key=lambda f: f["factor"], default=None)
    if base is None or top is None or top is base:
        return None
    growth = top["latency_ms"]["p99"] / base["latency_ms"]["p99"] if base["latency_ms"].get("p99") else None
    return {"factor": top["factor"], "p99_growth": None if growth is None else round(growth, 2),
            "p99_within_limit": growth is not None and growth <= P99_GROWTH_LIMIT,
            "recall_at_k": top["recall_at_k"], "recall_met": top["recall_at_k"] >= RECALL_TARGET}


def format_table(result: dict[str, Any]) -> str:
    lines = ["| factor | events | build s (files / import / indexes) | store MB (vector indexes) | segments | heap / "
             "page cache | p50 / p99 ms | q/s at " + " / ".join(str(c) for c in result["factors"][0]["levels"])
             + " | p99 at those | 503s | recall@k | load avg |" if result["factors"] else "no factor measured",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for f in result["factors"]:
        b, lv = f["build_s"], f["levels"]
        imported = b.get("server_stop", 0) + b.get("import_tool", 0) + b.get("server_start", 0)
        lines.append(
            f"| {f['factor']} | {f['events']:,} | {b['total']:.0f} ({b['import_files']:.0f} / {imported:.0f} / "
            f"{b['indexes']:.0f}) | {f['store_mb']:,.0f} ({f['vector_indexes_mb']:,.0f}) | "
            f"{f['fused_event_index_segments']} | {f['heap']} / {f['pagecache']} | "
            f"{f['latency_ms'].get('p50')} / {f['latency_ms'].get('p99')} | "
            + " / ".join(str(lv[c]["qps"]) for c in lv) + " | "
            + " / ".join(str(lv[c]["latency_ms"].get("p99")) for c in lv) + " | "
            + " / ".join(str(lv[c]["codes"].get("503", 0)) for c in lv) + f" | {f['recall_at_k']} | "
            f"{f['load_average']['before'][0]} -> {f['load_average']['after'][0]} |")
    lines += [f"x{f['factor']} failed (heap {f['heap']}, page cache {f['pagecache']}): {f['error']}"
              for f in result.get("failed", [])]
    v = result["verdict"]
    if v is not None:
        lines.append(f"x{v['factor']} against x1: p99 {v['p99_growth']}x (limit {P99_GROWTH_LIMIT}x: "
                     f"{'met' if v['p99_within_limit'] else 'NOT met'}), recall@k {v['recall_at_k']} (target "
                     f"{RECALL_TARGET}: {'met' if v['recall_met'] else 'NOT met'})")
    return "\n".join(lines)


def write_plot(result: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    factors = result["factors"]
    events = [f["events"] for f in factors]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes[0].plot(events, [f["latency_ms"]["p50"] for f in factors], "o-", label="p50, 1 client")
    axes[0].plot(events, [f["latency_ms"]["p99"] for f in factors], "s-", label="p99, 1 client")
    axes[0].set_ylabel("ms")
    for clients in factors[0]["levels"]:
        axes[1].plot(events, [f["levels"][clients]["qps"] for f in factors], "o-", label=f"{clients} clients")
    axes[1].set_ylabel("answers per second (2xx)")
    axes[2].plot(events, [f["recall_at_k"] for f in factors], "o-", label=f"recall@{result['k']}")
    axes[2].axhline(RECALL_TARGET, color="grey", linestyle=":", label=f"target {RECALL_TARGET}")
    axes[2].set_ylim(min(0.9, *[f["recall_at_k"] for f in factors]) - 0.01, 1.0)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("events in the graph")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle("kg_api POST /v1/retrieve as the graph grows (eventkg bench scale)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
