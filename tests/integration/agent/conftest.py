"""Fixtures of the navigation integration tests: a graph the real ingest builds from slices of R2R and
REVERIE train, the real kg_api and planner served over HTTP (harnesses of tests/integration/planner)."""

from __future__ import annotations

from collections.abc import Iterator

import neo4j
import pytest

from kg_schema.graph import Dataset
from kg_schema.settings import EmbeddingConfig
from services.ingest.pipeline import ingest
from tests.conftest import DATA_DIR, Neo4jServer, reset_graph
from tests.integration.planner.planner_harness import serve_kg_api, serve_planner

TRAIN_LIMIT = 60  # instructions per dataset: enough for similar subtasks with successors


@pytest.fixture(scope="package")
def nav_kg_url(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> Iterator[str]:
    reset_graph(session_driver, neo4j_server.database)
    emb = EmbeddingConfig(_env_file=None)  # type: ignore[call-arg]
    for dataset in (Dataset.R2R, Dataset.REVERIE):
        ingest(session_driver, neo4j_server.database, DATA_DIR, [dataset], "train", emb, limit=TRAIN_LIMIT,
               progress=False)
    with serve_kg_api(neo4j_server) as url:
        yield url


@pytest.fixture(scope="package")
def nav_planner_url(nav_kg_url: str) -> Iterator[str]:
    with serve_planner(nav_kg_url, None) as url:
        yield url
