"""Fixtures of the contract tests (helpers in contract_harness.py): one small real graph for the
package, built by the project's ingest, and the live services over it: kg_api with no API key and
with one, and a planner in front of each (the second with the key configured)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass

import neo4j
import pytest

from services.neo4j_local.server import free_port
from services.planner.app import create_app as create_planner
from tests.conftest import Neo4jServer
from tests.integration.contract.contract_harness import API_KEY, plant_sentinel
from tests.integration.kg_api.kg_api_harness import GraphTruth, app_settings, build_graph, serve
from tests.integration.planner.planner_harness import planner_settings
from tests.integration.planner.planner_harness import serve as serve_named

TASKS_PER_DATASET = 20  # enough for successors, chains and every dataset's index; quick to build


@dataclass(frozen=True)
class Services:
    kg_url: str
    planner_url: str


@pytest.fixture(scope="package")
def contract_graph(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> GraphTruth:
    build_graph(session_driver, neo4j_server.database, limit=TASKS_PER_DATASET)
    plant_sentinel(session_driver, neo4j_server.database)
    return GraphTruth(session_driver, neo4j_server.database)


@pytest.fixture(scope="package")
def live(contract_graph: GraphTruth, neo4j_server: Neo4jServer) -> Iterator[dict[bool, Services]]:
    """{keyed: Services}: False with no API key anywhere, True with EVENTKG_API_KEY set on kg_api and
    the planner configured with it. The planners build their ALFRED plan model from the graph."""
    with ExitStack() as stack:
        live: dict[bool, Services] = {}
        for keyed in (False, True):
            kg_url = stack.enter_context(serve(app_settings(neo4j_server, api_key=API_KEY if keyed else None)))
            # The llm policy's endpoint on a closed port: it falls back to the graph at once, the
            # same way every time (a local LLM another job runs would make the answers vary).
            settings = planner_settings(kg_url, plan_model=True, kg_api_key=API_KEY if keyed else None,
                                        llm_base_url=f"http://127.0.0.1:{free_port()}/v1", llm_retries=0)
            planner_url = stack.enter_context(serve_named(create_planner(settings), "planner"))
            live[keyed] = Services(kg_url, planner_url)
        yield live
