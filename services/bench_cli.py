"""`eventkg bench ...`: benchmarks; each area adds its own subcommand here."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from services.ingest.bench_build import register_build_bench
    from services.kg_api.bench_cli import register_retrieval_bench
    from services.planner.bench_cli import register_planner_bench

    p = sub.add_parser("bench", help="benchmarks (build, planner, retrieval)")
    bench_sub = p.add_subparsers(dest="bench_command", required=True)
    register_build_bench(bench_sub)
    register_planner_bench(bench_sub)
    register_retrieval_bench(bench_sub)
