"""`eventkg kg stats|report`: inspect the graph."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _stats(args: argparse.Namespace) -> int:
    from kg_schema.db import open_driver
    from kg_schema.settings import Neo4jConfig
    from services.ingest.stats import format_stats, graph_stats

    cfg = Neo4jConfig()
    with open_driver(cfg) as driver:
        stats = graph_stats(driver, cfg.neo4j_database)
    print(json.dumps(stats, indent=2, default=str) if args.json else format_stats(stats))
    return 0


def _report(args: argparse.Namespace) -> int:
    from kg_schema.db import open_driver
    from kg_schema.settings import Neo4jConfig
    from services.ingest.report import write_plots

    cfg = Neo4jConfig()
    with open_driver(cfg) as driver:
        for path in write_plots(driver, cfg.neo4j_database, args.out):
            print(f"wrote {path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    kg = sub.add_parser("kg", help="inspect the graph")
    kg_sub = kg.add_subparsers(dest="kg_command", required=True)
    st = kg_sub.add_parser("stats", help="node, relationship, dataset and index statistics")
    st.add_argument("--json", action="store_true")
    st.set_defaults(handler=_stats)
    rp = kg_sub.add_parser("report", help="plots of the graph statistics (PNG) for docs/kg.md")
    rp.add_argument("--out", type=Path, default=Path("docs/img"))
    rp.set_defaults(handler=_report)
