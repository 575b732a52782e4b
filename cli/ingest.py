"""`eventkg ingest`: build the event knowledge graph from the datasets."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

from cli.args import datasets
from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.paths import DEFAULT_DATA_DIR

if TYPE_CHECKING:
    from services.neo4j_local.server import LocalNeo4j


def _local_server(uri: str) -> LocalNeo4j | None:
    """The locally managed server when the configured URI is it (so neo4j-admin can write its files)."""
    from services.ingest.bulk_import import interrupted
    from services.neo4j_local.project import local_server

    server = local_server()
    same = urlsplit(uri).port == server.bolt_port and urlsplit(uri).hostname in ("127.0.0.1", "localhost")
    if same and (server.running_pid() is not None or interrupted(server)):
        return server
    return None


def _ingest(args: argparse.Namespace) -> int:
    from kg_schema.db import open_driver
    from kg_schema.settings import EmbeddingConfig, Neo4jConfig
    from services.ingest.extract import make_extractor
    from services.ingest.pipeline import IMPORT_PHASES, ingest

    if not args.data.is_dir():
        raise BadInput(f"data directory not found: {args.data}")
    neo4j_cfg, emb = Neo4jConfig(), EmbeddingConfig()
    server = _local_server(neo4j_cfg.neo4j_uri) if args.method != "cypher" else None
    if server is not None:
        from services.ingest.bulk_import import interrupted

        if interrupted(server):
            print("an earlier neo4j-admin import was cut short: importing again", file=sys.stderr)
            server.stop()  # it may be down, or still stopping for that import: start it cleanly
            server.start()
    with open_driver(neo4j_cfg) as driver:
        report = ingest(driver, neo4j_cfg.neo4j_database, args.data, args.datasets, args.split, emb,
                        limit=args.limit, progress=not args.quiet, batch_size=args.batch_size,
                        extractor=make_extractor(args.extractor), method=args.method, server=server)
    for s in report.datasets:
        print(f"{s.dataset}/{s.split}: {s.tasks_read:,} tasks read ({s.tasks_written:,} written), "
              f"{s.subtasks:,} subtasks, {s.events:,} events ({s.events_embedded:,} embedded), "
              f"{s.concepts:,} concepts, NEXT {s.event_next:,} event / {s.concept_next:,} concept; "
              f"{len(s.skipped)} skipped")
        for rule, n in s.adjusted.items():
            print(f"  adjusted ({rule}): {n}")
        for line in s.skipped[:20]:
            print(f"  skipped: {line}", file=sys.stderr)
        if len(s.skipped) > 20:
            print(f"  ... and {len(s.skipped) - 20} more skipped records", file=sys.stderr)
    sec = report.seconds
    load = f"load {sec['load']:.1f} s"
    if report.method == "import":
        load += " = " + " + ".join(f"{name.replace('_', ' ')} {sec[name]:.1f}" for name in IMPORT_PHASES)
    print(f"total: {sec['total']:.1f} s (read+extract {sec['read_extract']:.1f} s, embed {sec['embed']:.1f} s, {load}) "
          f"by {report.method}; {report.written:,} nodes+relationships written, {report.load_rate:,.0f}/s of load")
    if args.json:
        rows = [s.__dict__ | {"written": s.written} for s in report.datasets]
        print(json.dumps({"method": report.method, "seconds": sec, "written": report.written,
                          "load_rate": round(report.load_rate), "datasets": rows}, indent=2))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ingest", help="build the event knowledge graph from the datasets")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="folder holding alfred/, r2r/, reverie/")
    p.add_argument("--datasets", type=datasets, default=list(Dataset), help="comma list (default all)")
    p.add_argument("--split", default="train", help="split to load (default train)")
    p.add_argument("--limit", type=int, default=None, help="at most this many source records per dataset")
    p.add_argument("--batch-size", type=int, default=2000, help="rows per write transaction")
    p.add_argument("--extractor", choices=["rule", "llm"], default="rule",
                   help="R2R/REVERIE subtask extraction: offline rules (default) or an OpenAI-compatible LLM "
                   "(EVENTKG_EXTRACT_LLM_* settings; answers cached in .cache/extract)")
    p.add_argument("--method", choices=["auto", "cypher", "import"], default="auto",
                   help="how to write: cypher (UNWIND transactions; adds to any graph), import (neo4j-admin "
                   "import into the locally managed Neo4j; replaces its empty database), auto (default: import "
                   "when the database is the local one and holds no events or tasks, else cypher)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="also print the summaries as JSON")
    p.set_defaults(handler=_ingest)
