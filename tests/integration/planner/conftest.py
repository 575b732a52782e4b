"""Fixtures of the planner integration tests (helpers in planner_harness.py)."""

from __future__ import annotations

from collections.abc import Iterator

import neo4j
import pytest

from services.planner.alfred.plan_model import AlfredPlanModel
from tests.conftest import Neo4jServer, reset_graph
from tests.integration.planner.planner_harness import build_graph, plan_model_from_records, serve_kg_api


@pytest.fixture(scope="package")
def kg_url(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> Iterator[str]:
    """A live kg_api over a graph the real ingest built from a slice of ALFRED and R2R train."""
    reset_graph(session_driver, neo4j_server.database)
    build_graph(session_driver, neo4j_server.database)
    with serve_kg_api(neo4j_server) as url:
        yield url


@pytest.fixture(scope="package")
def plan_model() -> AlfredPlanModel:
    # All of train (seconds): a slice of the sorted folders would hold only some task types.
    return plan_model_from_records("train")
