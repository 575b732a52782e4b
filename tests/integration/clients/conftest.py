"""Fixtures of the client tests (helpers in clients_harness.py): one small real graph for the
package, built by the project's ingest, and the live services over it."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack

import neo4j
import pytest

from services.neo4j_local.server import free_port
from tests.conftest import Neo4jServer
from tests.integration.clients.clients_harness import API_KEY, Live, write_facts
from tests.integration.kg_api.kg_api_harness import GraphTruth, app_settings, build_graph, serve
from tests.integration.planner.planner_harness import plan_model_from_records, serve_planner


@pytest.fixture(scope="package")
def clients_graph(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> GraphTruth:
    """50 train tasks per dataset (ALFRED, R2R, REVERIE) through the real ingest."""
    build_graph(session_driver, neo4j_server.database)
    return GraphTruth(session_driver, neo4j_server.database)


@pytest.fixture(scope="package")
def live(clients_graph: GraphTruth, neo4j_server: Neo4jServer,
         tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    facts = write_facts(clients_graph, tmp_path_factory.mktemp("clients") / "facts.json")
    with ExitStack() as stack:
        kg_url = stack.enter_context(serve(app_settings(neo4j_server, api_key=API_KEY)))
        # Neo4j at a port nobody listens on: every /v1 call is a 503 with Retry-After: 1.
        gone = Neo4jServer(f"bolt://127.0.0.1:{free_port()}", "neo4j", "unused")
        down_url = stack.enter_context(serve(app_settings(gone, retry_after_s=1, reuse_stored_embeddings=False)))
        planner_url = stack.enter_context(serve_planner(kg_url, plan_model_from_records("train"),
                                                        kg_api_key=API_KEY))
        # A planner whose knowledge service is gone: plans that need the graph are 503s.
        down_planner_url = stack.enter_context(serve_planner(f"http://127.0.0.1:{free_port()}", None))
        yield Live(kg_url, planner_url, down_url, down_planner_url, facts)
