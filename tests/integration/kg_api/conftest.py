"""Fixtures of the kg_api integration tests (helpers in kg_api_harness.py)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager

import neo4j
import pytest

from tests.conftest import Neo4jServer
from tests.integration.kg_api.kg_api_harness import GraphTruth, app_settings, build_graph, serve


@pytest.fixture(scope="package")
def kg_graph(session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> GraphTruth:
    build_graph(session_driver, neo4j_server.database)
    return GraphTruth(session_driver, neo4j_server.database)


AppFactory = Callable[..., AbstractContextManager[str]]


@pytest.fixture(scope="package")
def start_app(neo4j_server: Neo4jServer) -> AppFactory:
    """start_app(**settings overrides) -> context manager yielding a running app's base URL."""
    return lambda **overrides: serve(app_settings(neo4j_server, **overrides))


@pytest.fixture(scope="package")
def base_url(kg_graph: GraphTruth, start_app: AppFactory) -> Iterator[str]:
    with start_app() as url:
        yield url


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"
