"""`eventkg bench build|retrieval|planner|planner-startup`: the benchmarks (package `bench`), each printing its figures
against its targets or a peer measured in the same run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cli.args import datasets, positive_ints, setting_assignment
from kg_schema.graph import Dataset
from kg_schema.paths import DEFAULT_DATA_DIR


def _methods(value: str) -> tuple[str, ...]:
    methods = [m.strip() for m in value.split(",") if m.strip()]
    if not methods or set(methods) - {"import", "cypher"}:
        raise argparse.ArgumentTypeError(f"methods are a comma list of import, cypher: {value!r}")
    return tuple("import" if m == "import" else "cypher" for m in methods)


def _backends(value: str) -> tuple[str, ...]:
    backends = tuple(b.strip() for b in value.split(",") if b.strip())
    if not backends or set(backends) - {"torch", "onnx", "bf16"}:
        raise argparse.ArgumentTypeError(f"a comma list of torch, onnx, bf16: {value!r}")
    return backends


def _share(value: str) -> float:
    try:
        share = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a number in [0, 1], got {value!r}") from None
    if not 0.0 <= share <= 1.0:
        raise argparse.ArgumentTypeError(f"a number in [0, 1], got {value!r}")
    return share


def _positive_float(value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a number > 0, got {value!r}") from None
    if number <= 0:
        raise argparse.ArgumentTypeError(f"a number > 0, got {value!r}")
    return number


def _build(args: argparse.Namespace) -> int:
    from bench.build import BuildBenchOptions, format_table, run_build_bench
    from kg_schema.errors import BadInput

    if not args.data.is_dir():
        raise BadInput(f"data directory not found: {args.data}")
    result = run_build_bench(BuildBenchOptions(args.data, args.datasets, args.split, args.limit, args.methods,
                                               args.extractor, progress=not args.quiet))
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


def _retrieval(args: argparse.Namespace) -> int:
    from bench.retrieval import RetrievalBenchOptions, run_retrieval_bench
    from bench.retrieval_report import format_table

    opts = RetrievalBenchOptions(
        url=args.url, data_dir=args.data, split=args.split, datasets=args.datasets or tuple(Dataset),
        queries=args.queries, k=args.k, successors=args.successors, warmup=args.warmup,
        concurrency=args.concurrency, requests=args.requests, duration_s=args.duration, workers=args.workers,
        peer=not args.no_peer, keep_cache=args.keep_cache, seed=args.seed, service_env=dict(args.service_env),
        exact_share=args.exact_share, peer_embedder=args.peer_embedder)
    result = run_retrieval_bench(opts)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        g = result["graph"]
        sizes = ", ".join(f"{name} {d['tasks']:,} tasks / {d['events']:,} events" for name, d in g["datasets"].items())
        print(f"{result['endpoint']} ({result['mode']}, k={result['k']}, successors={result['successors']}) on "
              f"{g['events_with_embedding']:,} events ({sizes}); {result['queries']['measured']} queries "
              f"({result['queries']['novel_text']} novel, {result['queries']['exact_text']} exact event texts); "
              f"service encoder {result['service']['embedding_backend'] or 'as configured'}, peer encoder "
              f"{result['peer']['embedder'] if result.get('peer') else '-'}\n")
        print(format_table(result))
    return 0


def _recall(args: argparse.Namespace) -> int:
    from bench.recall import RecallBenchOptions, format_table, run_recall_bench

    opts = RecallBenchOptions(data_dir=args.data, split=args.split, datasets=args.datasets or tuple(Dataset),
                              queries=args.queries, candidates=args.candidates, rerank=args.rerank, k=args.k,
                              warmup=args.warmup,
                              seed=args.seed)
    result = run_recall_bench(opts)
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


def _scale(args: argparse.Namespace) -> int:
    from bench.scale import ScaleBenchOptions, format_table, run_scale_bench, write_plot

    opts = ScaleBenchOptions(factors=args.factors, data_dir=args.data, split=args.split,
                             datasets=args.datasets or tuple(Dataset), queries=args.queries, warmup=args.warmup,
                             clients=args.clients, seconds=args.seconds, seed=args.seed, max_heap=args.max_heap,
                             max_pagecache=args.max_pagecache, work_dir=args.work_dir, peer=args.peer,
                             progress=not args.quiet)
    result = run_scale_bench(opts)
    if args.plot is not None and result["factors"]:
        result["plot"] = str(write_plot(result, args.plot))
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


def _planner(args: argparse.Namespace) -> int:
    from bench.planner import BenchOptions, run_bench
    from services.planner.settings import get_settings

    opts = BenchOptions(kg_url=args.kg_url or get_settings().kg_api_url, alfred_dir=args.alfred, split=args.split,
                        requests=args.requests, warmup=args.warmup, concurrency=args.concurrency, mode=args.mode,
                        planner_url=args.planner_url, max_seconds=args.max_seconds)
    result = run_bench(opts)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{result['endpoint']} ({result['policy']}, {result['mode']}): {result['requests']} requests, "
              f"p50 {result['p50_ms']} ms, p99 {result['p99_ms']} ms, {result['throughput_rps']} req/s")
    return 0


def _planner_startup(args: argparse.Namespace) -> int:
    from bench.startup import StartupOptions, run_startup_bench
    from services.planner.settings import get_settings

    opts = StartupOptions(kg_url=args.kg_url or get_settings().kg_api_url, runs=args.runs, limit_s=args.limit_s)
    result = run_startup_bench(opts)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for i, run in enumerate(result["runs"], 1):
            print(f"run {i}: {run['seconds']:.1f} s to /readyz 200 (load average {run['load_average_before']} -> "
                  f"{run['load_average_after']}); plan model: {run['plan_model']}")
        verdict = "within" if result["within_limit"] else "OVER"
        print(f"worst {result['worst_s']:.1f} s, median {result['median_s']:.1f} s: {verdict} the "
              f"{result['limit_s']:.0f} s limit")
    return 0 if result["within_limit"] else 1


def _embed(args: argparse.Namespace) -> int:
    from bench.embed import EmbedBenchOptions, run_embed_bench

    result = run_embed_bench(EmbedBenchOptions(args.data, tuple(args.datasets), args.split, args.texts,
                                               args.backends, args.rounds, batch_sizes=tuple(args.batch_sizes)))
    print(json.dumps(result, indent=2))
    return 0


def _load(args: argparse.Namespace) -> int:
    from bench.load import LoadOptions, format_table, run_load

    opts = LoadOptions(url=args.url, clients=args.clients, seconds=args.seconds, mix=args.mix, data_dir=args.data,
                       split=args.split, datasets=tuple(args.datasets or Dataset), max_requests=args.max_requests,
                       warmup=args.warmup, timeout_s=args.timeout, api_key=args.api_key, seed=args.seed,
                       honour_retry_after=not args.no_retry_after, watch_pids=tuple(args.watch_pid or ()),
                       peer=args.peer)
    result = run_load(opts)
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks (build, retrieval, recall, scale, planner, load)")
    benches = p.add_subparsers(dest="bench_command", required=True)

    bd = benches.add_parser("build", help="the full graph build by phase, into scratch local Neo4j servers")
    bd.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="folder holding alfred/, r2r/, reverie/")
    bd.add_argument("--datasets", type=datasets, default=list(Dataset), help="comma list (default all)")
    bd.add_argument("--split", default="train")
    bd.add_argument("--limit", type=int, default=None, help="at most this many source records per dataset")
    bd.add_argument("--methods", type=_methods, default=("import",),
                    help="load methods to build with, one scratch server each: import, cypher (default import)")
    bd.add_argument("--extractor", choices=["rule", "llm"], default="rule")
    bd.add_argument("--quiet", action="store_true", help="no progress bars")
    bd.add_argument("--json", action="store_true")
    bd.set_defaults(handler=_build)

    em = benches.add_parser("embed", help="ingest's embedding phase alone, torch against onnx in one run")
    em.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="folder holding alfred/, r2r/, reverie/")
    em.add_argument("--datasets", type=datasets, default=list(Dataset), help="comma list (default all)")
    em.add_argument("--split", default="train")
    em.add_argument("--texts", type=int, default=4000, help="texts sampled (subtasks and coarse instructions)")
    em.add_argument("--backends", type=_backends, default=("torch", "onnx"),
                    help="comma list of torch, onnx, bf16 (torch under bfloat16 autocast), alternated each round; "
                    "the first is the reference the vectors and top-5 neighbours are compared with")
    em.add_argument("--rounds", type=int, default=2)
    em.add_argument("--batch-sizes", type=lambda v: [int(x) for x in v.split(",") if x], default=[],
                    help="comma list of texts per forward pass, each backend at each (default: the configured one)")
    em.set_defaults(handler=_embed)

    rt = benches.add_parser(
        "retrieval", help="kg_api /v1/retrieve latency, throughput and recall vs neo4j-graphrag and exact search")
    rt.add_argument("--url", help="a running kg_api to measure (default: start one, on a free loopback port)")
    rt.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR,
                    help="data root holding alfred/, r2r/, reverie/ (the queries' held-out split)")
    rt.add_argument("--split", default="valid_seen",
                    help="held-out split the query subtasks come from (valid_* and val_* both work)")
    rt.add_argument("--datasets", type=datasets, help="comma list (default all)")
    rt.add_argument("--queries", type=int, default=400,
                    help="measured query texts (--exact-share of them exact event texts)")
    rt.add_argument("--exact-share", type=_share, default=0.5,
                    help="share of exact event texts in the measured mix (default 0.5; 0: novel texts only); "
                    "the novel-text figures lead either way")
    rt.add_argument("--peer-embedder", choices=["service", "torch", "both"], default="service",
                    help="the peer's query encoder: the service's own (default: the ratio compares retrieval, "
                    "not embedding stacks), sentence-transformers on torch, or both pairings")
    rt.add_argument("--k", type=int, default=5, help="similar events per query")
    rt.add_argument("--successors", type=int, default=5, help="NEXT successors per hit")
    rt.add_argument("--warmup", type=int, default=200,
                    help="untimed requests first (texts not measured; they warm Neo4j's page cache and JIT)")
    rt.add_argument("--concurrency", type=positive_ints, default=(1, 8, 32), help="throughput levels, comma list")
    rt.add_argument("--requests", type=int, default=3000, help="most requests per throughput level")
    rt.add_argument("--duration", type=float, default=10.0, help="most seconds per throughput level")
    rt.add_argument("--workers", type=int, default=1, help="uvicorn workers of the started service")
    rt.add_argument("--no-peer", action="store_true", help="skip the neo4j-graphrag peer")
    rt.add_argument("--keep-cache", action="store_true",
                    help="keep the started service's query-embedding cache (default off: repeats cost the same)")
    rt.add_argument("--service-env", type=setting_assignment, action="append", default=[], metavar="EVENTKG_NAME=VALUE",
                    help="a setting of the started service (repeatable), e.g. EVENTKG_VECTOR_CANDIDATES=50")
    rt.add_argument("--seed", type=int, default=0, help="query sample seed")
    rt.add_argument("--json", action="store_true", help="print the whole report as JSON")
    rt.set_defaults(handler=_retrieval)

    rc = benches.add_parser(
        "recall", help="candidates fetched from the vector index against recall@k and latency, with and without "
        "exact re-ranking (the service's retrieval Cypher in-process, novel texts, exact search as the truth)")
    rc.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="data root the query subtasks come from")
    rc.add_argument("--split", default="valid_seen", help="held-out split of the query subtasks")
    rc.add_argument("--datasets", type=datasets, help="comma list (default all)")
    rc.add_argument("--queries", type=int, default=400, help="measured novel query texts")
    rc.add_argument("--candidates", type=positive_ints, default=(10, 25, 50, 100, 150, 200, 400),
                    help="candidate counts asked of the index, comma list")
    rc.add_argument("--rerank", type=positive_ints, default=(10,),
                    help="at each candidate count, how many of the best by the index's score are re-ranked by "
                    "exact cosine, comma list (default 10; none and all of them are always measured)")
    rc.add_argument("--k", type=int, default=5, help="similar events per query")
    rc.add_argument("--warmup", type=int, default=50, help="untimed queries first (other texts)")
    rc.add_argument("--seed", type=int, default=0, help="query sample seed")
    rc.add_argument("--json", action="store_true")
    rc.set_defaults(handler=_recall)

    sc = benches.add_parser(
        "scale", help="the configured graph grown to each factor with marked synthetic events and tasks, each in a "
        "scratch local Neo4j sized for it: build time, store size, retrieval p50/p99, q/s and recall@5")
    sc.add_argument("--factors", type=positive_ints, default=(1, 3, 10),
                    help="graph sizes as multiples of the configured graph, comma list (1: the real graph alone)")
    sc.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="data root the query subtasks come from")
    sc.add_argument("--split", default="valid_seen", help="held-out split of the query subtasks")
    sc.add_argument("--datasets", type=datasets, help="comma list of the query texts' datasets (default all)")
    sc.add_argument("--queries", type=int, default=300, help="novel texts for the one-client latency and recall")
    sc.add_argument("--warmup", type=int, default=100, help="untimed one-client requests first")
    sc.add_argument("--clients", type=positive_ints, default=(8, 32), help="throughput levels (eventkg bench load)")
    sc.add_argument("--seconds", type=_positive_float, default=20.0, help="seconds per throughput level")
    sc.add_argument("--seed", type=int, default=0, help="seed of the synthetic copies and the query sample")
    sc.add_argument("--max-heap", default="6g", help="cap of the heap sized per factor (JVM size, e.g. 6g)")
    sc.add_argument("--max-pagecache", default="6g", help="cap of the page cache sized per factor")
    sc.add_argument("--work-dir", type=Path, help="folder for the scratch servers (default: the temp folder)")
    sc.add_argument("--peer", choices=["go"], help="each throughput level again by the Go load generator")
    sc.add_argument("--plot", type=Path, help="also write the figure (PNG) there, e.g. docs/img/scale.png")
    sc.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    sc.add_argument("--json", action="store_true")
    sc.set_defaults(handler=_scale)

    pl = benches.add_parser("planner", help="latency of /v1/plan/next with the kg policy (kg_api call included)")
    pl.add_argument("--kg-url", help="knowledge service URL (default EVENTKG_KG_API_URL)")
    pl.add_argument("--planner-url", help="a running planner to measure (default: start one in-process)")
    pl.add_argument("--alfred", type=Path, default=DEFAULT_DATA_DIR, help="data root the request goals come from")
    pl.add_argument("--split", default="valid_seen", help="split whose goals are replayed")
    pl.add_argument("--requests", type=int, default=500, help="timed requests")
    pl.add_argument("--warmup", type=int, default=50, help="untimed requests first")
    pl.add_argument("--concurrency", type=int, default=1, help="requests in flight")
    pl.add_argument("--max-seconds", type=float, default=300.0, help="wall-clock budget of the timed requests")
    pl.add_argument("--mode", default="planS", choices=["planD", "planS", "planF"])
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(handler=_planner)

    ps = benches.add_parser("planner-startup", help="seconds from starting the planner to /readyz with its "
                            "plan model built from the graph, against a limit")
    ps.add_argument("--kg-url", help="a running kg_api over the graph (default EVENTKG_KG_API_URL)")
    ps.add_argument("--runs", type=int, default=3, help="fresh planner processes, one after the other")
    ps.add_argument("--limit-s", type=float, default=30.0, help="the start-up limit compared against (exit 1 over it)")
    ps.add_argument("--json", action="store_true")
    ps.set_defaults(handler=_planner_startup)

    ld = benches.add_parser("load", help="closed-loop load on a running kg_api or planner: q/s, latency, status codes")
    ld.add_argument("--url", required=True, help="the running service (kg_api or planner)")
    ld.add_argument("--clients", type=positive_ints, default=(50,),
                    help="concurrent clients; a comma list runs one level after the other (default 50)")
    ld.add_argument("--seconds", type=_positive_float, default=60.0, help="seconds per level (default 60)")
    ld.add_argument("--mix", choices=["retrieve", "start", "plan"],
                    help="what is sent (default: retrieve with novel texts to kg_api, plan/next to the planner)")
    ld.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="data root the request texts come from")
    ld.add_argument("--split", default="valid_seen", help="held-out split of the request texts")
    ld.add_argument("--datasets", type=datasets, help="comma list for the retrieve and start mixes (default all)")
    ld.add_argument("--max-requests", type=int, default=10_000_000, help="most requests per level")
    ld.add_argument("--warmup", type=int, default=50, help="untimed requests before the first level")
    ld.add_argument("--timeout", type=_positive_float, default=30.0, help="seconds per request before it is an error")
    ld.add_argument("--api-key", help="the service's API key, when it has one")
    ld.add_argument("--no-retry-after", action="store_true",
                    help="a client answered 503/429 sends its next request at once (default: it waits its Retry-After)")
    ld.add_argument("--seed", type=int, help="order of the requests (default: a new one each run, so that a "
                    "service's query cache has not seen them)")
    ld.add_argument("--watch-pid", type=int, action="append", metavar="PID",
                    help="also report this process's CPU per level (the service's worker, Neo4j); repeatable")
    ld.add_argument("--peer", choices=["go"],
                    help="run every level again, right after, by the Go generator of bench/loadgen (needs go): "
                    "how much of a figure is this generator's own CPU on the shared cores")
    ld.add_argument("--json", action="store_true")
    ld.set_defaults(handler=_load)
