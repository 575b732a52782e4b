"""Fixtures of the planner integration tests (helpers in planner_harness.py)."""

from __future__ import annotations

from collections.abc import Iterator

import neo4j
import pytest

from kg_schema.db import run_autocommit
from kg_schema.errors import MigrationError
from kg_schema.migrations import Migrator
from kg_schema.paths import MIGRATIONS_DIR
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.source import load_plan_model
from tests.conftest import DATA_DIR, EMBEDDING_DIM, Neo4jServer, wipe
from tests.integration.planner.planner_harness import build_graph, serve_kg_api


def _clean_graph(driver: neo4j.Driver, database: str) -> None:
    """What the `graph_db` fixture does, at package scope: no data, the schema applied."""
    migrator = Migrator(driver, database, MIGRATIONS_DIR, EMBEDDING_DIM)
    run_autocommit(driver, database, "MATCH (n) WHERE NOT n:SchemaMigration "
                   "CALL (n) { DETACH DELETE n } IN TRANSACTIONS OF 10000 ROWS")
    try:
        migrator.migrate(timeout=120)
    except MigrationError:  # a migration test left a doctored history behind
        wipe(driver, database, schema=True)
        migrator.migrate(timeout=120)


@pytest.fixture(scope="package")
def kg_url(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> Iterator[str]:
    """A live kg_api over a graph the real ingest built from a slice of ALFRED and R2R train."""
    _clean_graph(session_driver, neo4j_server.database)
    build_graph(session_driver, neo4j_server.database)
    with serve_kg_api(neo4j_server) as url:
        yield url


@pytest.fixture(scope="package")
def plan_model() -> AlfredPlanModel:
    # All of train (seconds): a slice of the sorted folders would hold only some task types.
    return load_plan_model(DATA_DIR, "train")
