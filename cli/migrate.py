"""`eventkg migrate [--status] [--rebuild-vector-indexes]`: the versioned Cypher migrations."""

from __future__ import annotations

import argparse

import neo4j

from kg_schema.db import open_driver
from kg_schema.embedding import model_dimension
from kg_schema.migrations import Migrator
from kg_schema.paths import MIGRATIONS_DIR
from kg_schema.settings import EmbeddingConfig, Neo4jConfig


def migrator(driver: neo4j.Driver, neo4j_cfg: Neo4jConfig, emb: EmbeddingConfig) -> Migrator:
    return Migrator(driver, neo4j_cfg.neo4j_database, MIGRATIONS_DIR,
                    model_dimension(emb.embedding_model, emb.embedding_device))


def _run(args: argparse.Namespace) -> int:
    neo4j_cfg, emb = Neo4jConfig(), EmbeddingConfig()
    with open_driver(neo4j_cfg) as driver:
        m = migrator(driver, neo4j_cfg, emb)
        if args.status:
            for s in m.status():
                when = f"  {s.applied_at}" if s.applied_at else ""
                print(f"V{s.version:03d}__{s.name}  {s.state}{when}")
            for idx in m.index_states():
                print(f"index {idx['name']}: {idx['state']}, dimension {idx['dimension']}")
            return 0
        if args.rebuild_vector_indexes:
            names = m.rebuild_vector_indexes(timeout=args.timeout)
            print(f"recreated {len(names)} vector indexes, ONLINE: {', '.join(names)}")
            return 0
        done = m.migrate(timeout=args.timeout)
        for f in done:
            print(f"applied {f.path.name}")
        print(f"schema up to date ({len(done)} applied now, dimension {m.dimension}, vector indexes ONLINE)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("migrate", help="apply pending schema migrations (constraints, vector indexes)")
    p.add_argument("--status", action="store_true", help="list applied and pending migrations")
    p.add_argument("--rebuild-vector-indexes", action="store_true",
                   help="drop and recreate the vector indexes of the applied migrations (after large Cypher loads: "
                   "an index grown by many writes is split into many segments, each searched apart)")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds to wait for indexes to be ONLINE")
    p.set_defaults(handler=_run)
