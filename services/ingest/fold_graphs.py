"""The two train-fit fold graphs that cross-fit a learned model's graph features (docs/navigation.md,
"Graph features"): `train-fit-a` and `train-fit-b` (kg_schema.splits), each in its own local Neo4j
under `root/<fold>/` (Community Edition serves one database per server), on the project's jars.

`fold_graph` opens (or creates) one; `build_fold` starts it, applies the migrations and ingests the
fold's datasets that it does not hold complete yet, so a second run only starts the servers. A build
cut short is loaded again by the next run, and the ingest converges to the same graph.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from pathlib import Path

import neo4j

from kg_schema.db import open_driver
from kg_schema.embedding import model_dimension
from kg_schema.graph import Dataset
from kg_schema.migrations import Migrator
from kg_schema.paths import MIGRATIONS_DIR
from kg_schema.settings import EmbeddingConfig, LocalNeo4jConfig, Neo4jConfig
from kg_schema.splits import TRAIN_FIT_FOLDS
from services.ingest.pipeline import BuildReport, ingest
from services.neo4j_local.project import local_server
from services.neo4j_local.server import LocalNeo4j, free_port

COMPLETE_LOADS = "MATCH (l:Load {split: $split, status: 'complete'}) RETURN collect(DISTINCT l.dataset) AS datasets"


@dataclass
class FoldGraph:
    fold: str
    server: LocalNeo4j
    password: str

    def config(self) -> Neo4jConfig:
        return Neo4jConfig(neo4j_uri=self.server.bolt_uri, neo4j_user="neo4j", neo4j_password=self.password,
                           neo4j_database="neo4j")

    def env(self) -> dict[str, str]:
        """The settings a service needs to serve this graph (they override `.env`)."""
        return {"EVENTKG_NEO4J_URI": self.server.bolt_uri, "EVENTKG_NEO4J_USER": "neo4j",
                "EVENTKG_NEO4J_PASSWORD": self.password, "EVENTKG_NEO4J_DATABASE": "neo4j"}


def fold_graph(root: Path, fold: str, heap: str = "2g", pagecache: str = "1g") -> FoldGraph:
    """The fold's server under `root/<fold>/` (created on first use, on free ports each time)."""
    if fold not in TRAIN_FIT_FOLDS:
        raise ValueError(f"fold must be one of {', '.join(TRAIN_FIT_FOLDS)}, got {fold!r}")
    home = Path(root) / fold / "neo4j"
    created = not home.exists()
    home.mkdir(parents=True, exist_ok=True)
    lib = home / "lib"
    if not lib.exists():
        lib.symlink_to(local_server(LocalNeo4jConfig()).lib_dir.resolve())
    secret = Path(root) / fold / "password"
    if not secret.is_file():
        secret.write_text(secrets.token_urlsafe(18))
    password = secret.read_text().strip()
    server = LocalNeo4j(home=home, lib_dir=lib, bolt_port=free_port(), http_port=free_port(), heap=heap,
                        pagecache=pagecache, browser=False)
    if created:
        server.set_initial_password(password)
    return FoldGraph(fold, server, password)


def build_fold(graph: FoldGraph, data_dir: Path, datasets: list[Dataset], emb: EmbeddingConfig,
               limit: int | None = None, progress: bool = True, start_timeout: float = 180.0) -> BuildReport | None:
    """Start the fold's server, migrate, and ingest the datasets it holds no complete load of
    (None: it held them all)."""
    graph.server.start(timeout=start_timeout)
    with open_driver(graph.config()) as driver:
        Migrator(driver, "neo4j", MIGRATIONS_DIR, model_dimension(emb.embedding_model, emb.embedding_device)
                 ).migrate(timeout=300)
        missing = [d for d in datasets if str(d) not in _complete(driver, graph.fold)]
        if not missing:
            return None
        return ingest(driver, "neo4j", data_dir, missing, graph.fold, emb, limit=limit, progress=progress,
                      method="auto", server=graph.server)


def _complete(driver: neo4j.Driver, fold: str) -> set[str]:
    records = driver.execute_query(COMPLETE_LOADS, split=fold, database_="neo4j").records
    return {str(d) for d in records[0]["datasets"]}
