"""`eventkg bench planner`: see services.planner.bench."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kg_schema.paths import DEFAULT_DATA_DIR


def _run(args: argparse.Namespace) -> int:
    from services.planner.bench import BenchOptions, run_bench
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


def register_planner_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser("planner", help="latency of /v1/plan/next with the kg policy (kg_api call included)")
    p.add_argument("--kg-url", help="knowledge service URL (default EVENTKG_KG_API_URL)")
    p.add_argument("--planner-url", help="a running planner to measure (default: start one in-process)")
    p.add_argument("--alfred", type=Path, default=DEFAULT_DATA_DIR, help="data root the request goals come from")
    p.add_argument("--split", default="valid_seen", help="split whose goals are replayed")
    p.add_argument("--requests", type=int, default=500, help="timed requests")
    p.add_argument("--warmup", type=int, default=50, help="untimed requests first")
    p.add_argument("--concurrency", type=int, default=1, help="requests in flight")
    p.add_argument("--max-seconds", type=float, default=300.0, help="wall-clock budget of the timed requests")
    p.add_argument("--mode", default="planS", choices=["planD", "planS", "planF"])
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=_run)
