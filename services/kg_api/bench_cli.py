"""`eventkg bench retrieval`: see services.kg_api.bench."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kg_schema.paths import DEFAULT_DATA_DIR


def _levels(value: str) -> tuple[int, ...]:
    try:
        levels = tuple(int(part) for part in value.split(",") if part.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a comma list of integers: {value!r}") from exc
    if not levels or min(levels) < 1:
        raise argparse.ArgumentTypeError("concurrency levels must be >= 1")
    return levels


def _datasets(value: str) -> tuple:
    from kg_schema.graph import Dataset

    try:
        return tuple(Dataset(part.strip()) for part in value.split(",") if part.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"datasets are {[d.value for d in Dataset]}: {value!r}") from exc


def _assignment(value: str) -> tuple[str, str]:
    name, sep, setting = value.partition("=")
    if not sep or not name.startswith("EVENTKG_"):
        raise argparse.ArgumentTypeError(f"expected EVENTKG_NAME=value, got {value!r}")
    return name, setting


def _run(args: argparse.Namespace) -> int:
    from kg_schema.graph import Dataset
    from services.kg_api.bench import RetrievalBenchOptions, format_table, run_retrieval_bench

    opts = RetrievalBenchOptions(
        url=args.url, data_dir=args.data, split=args.split, datasets=args.datasets or tuple(Dataset),
        queries=args.queries, k=args.k, successors=args.successors, warmup=args.warmup,
        concurrency=args.concurrency, requests=args.requests, duration_s=args.duration, workers=args.workers,
        peer=not args.no_peer, keep_cache=args.keep_cache, seed=args.seed, service_env=dict(args.service_env))
    result = run_retrieval_bench(opts)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        g = result["graph"]
        sizes = ", ".join(f"{name} {d['tasks']:,} tasks / {d['events']:,} events" for name, d in g["datasets"].items())
        print(f"{result['endpoint']} ({result['mode']}, k={result['k']}, successors={result['successors']}) on "
              f"{g['events_with_embedding']:,} events ({sizes}); {result['queries']['measured']} queries "
              f"({result['queries']['novel_text']} novel, {result['queries']['exact_text']} exact event texts)\n")
        print(format_table(result))
    return 0


def register_retrieval_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser(
        "retrieval", help="kg_api /v1/retrieve latency, throughput and recall vs neo4j-graphrag and exact search")
    p.add_argument("--url", help="a running kg_api to measure (default: start one, on a free loopback port)")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR,
                   help="data root holding alfred/, r2r/, reverie/ (the queries' held-out split)")
    p.add_argument("--split", default="valid_seen",
                   help="held-out split the query subtasks come from (valid_* and val_* both work)")
    p.add_argument("--datasets", type=_datasets, help="comma list (default all)")
    p.add_argument("--queries", type=int, default=400, help="measured query texts (half exact event texts)")
    p.add_argument("--k", type=int, default=5, help="similar events per query")
    p.add_argument("--successors", type=int, default=5, help="NEXT successors per hit")
    p.add_argument("--warmup", type=int, default=200,
                   help="untimed requests first (texts not measured; they warm Neo4j's page cache and JIT)")
    p.add_argument("--concurrency", type=_levels, default=(1, 8, 32), help="throughput levels, comma list")
    p.add_argument("--requests", type=int, default=3000, help="most requests per throughput level")
    p.add_argument("--duration", type=float, default=10.0, help="most seconds per throughput level")
    p.add_argument("--workers", type=int, default=1, help="uvicorn workers of the started service")
    p.add_argument("--no-peer", action="store_true", help="skip the neo4j-graphrag peer")
    p.add_argument("--keep-cache", action="store_true",
                   help="keep the started service's query-embedding cache (default off: repeats cost the same)")
    p.add_argument("--service-env", type=_assignment, action="append", default=[], metavar="EVENTKG_NAME=VALUE",
                   help="a setting of the started service (repeatable), e.g. EVENTKG_VECTOR_CANDIDATES=50")
    p.add_argument("--seed", type=int, default=0, help="query sample seed")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.set_defaults(handler=_run)
