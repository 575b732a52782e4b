"""Neo4j going away under a running app: 503 with Retry-After, clients retrying, recovery without restart.

Uses its own throw-away local Neo4j (same pattern as tests/conftest.py), so stopping it disturbs no
other test.
"""

from __future__ import annotations

import asyncio
import re
import threading
from collections.abc import Iterator
from typing import Any

import httpx
import neo4j
import pytest

from kg_schema.graph import Dataset
from kg_schema.paths import PROJECT_ROOT
from services.kg_api.client import AsyncKgApiClient, KgApiClient, KgApiUnavailable, RetryPolicy
from services.kg_api.schemas import RetrieveResponse
from tests.conftest import Neo4jServer
from tests.integration.kg_api.kg_api_harness import GraphTruth, app_settings, build_graph, serve

pytestmark = pytest.mark.integration
LIB = PROJECT_ROOT / ".neo4j" / "lib"
PASSWORD = "outage-test-password"
FAST_FAIL = RetryPolicy(retries=2, backoff_s=0.01, max_backoff_s=0.01)
PATIENT = RetryPolicy(retries=2000, backoff_s=0.05, max_backoff_s=0.2)  # outlasts a Neo4j restart


@pytest.fixture(scope="module")
def own_neo4j(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, Neo4jServer]]:
    if not any(LIB.glob("neo4j-server-*.jar")):
        pytest.skip("needs the local Neo4j jars (`eventkg neo4j install`) to start and stop a server of its own")
    from services.neo4j_local.server import LocalNeo4j, free_port

    server = LocalNeo4j(home=tmp_path_factory.mktemp("outage-neo4j"), lib_dir=LIB, bolt_port=free_port(),
                        http_port=free_port(), heap="512m", pagecache="128m", browser=False)
    server.set_initial_password(PASSWORD)
    server.start(timeout=180)
    try:
        yield server, Neo4jServer(server.bolt_uri, "neo4j", PASSWORD)
    finally:
        server.stop()


def store_errors(url: str) -> float:
    text = httpx.get(url + "/metrics", timeout=10).text
    return sum(float(v) for v in re.findall(r"^kg_api_store_errors_total\{[^}]*\} (\S+)$", text, re.M))


def retrieve(url: str, text: str) -> httpx.Response:
    return httpx.post(url + "/v1/retrieve", json={"text": text, "k": 3}, timeout=30)


def test_503_with_retry_after_while_neo4j_is_down_and_recovery_when_it_is_back(
        own_neo4j: tuple[Any, Neo4jServer]) -> None:
    local, server = own_neo4j
    with neo4j.GraphDatabase.driver(server.uri, auth=(server.user, server.password)) as driver:
        build_graph(driver, server.database, limit=10, datasets=(Dataset.R2R,))
        text = GraphTruth(driver, server.database).events("r2r")[0]["text"]

    with serve(app_settings(server, retry_after_s=1)) as url:
        assert httpx.get(url + "/readyz", timeout=30).status_code == 200
        before = retrieve(url, text)
        assert before.status_code == 200 and before.json()["hits"]

        local.stop()
        for query in (text, "a text never seen, so it needs the graph's stored embeddings too"):
            r = retrieve(url, query)
            assert r.status_code == 503, r.text
            assert r.headers["Retry-After"] == "1"
            assert r.json()["error"]["code"] == "store_unavailable"
        assert httpx.get(url + "/v1/stats", timeout=30).status_code == 503
        ready = httpx.get(url + "/readyz", timeout=30)
        assert ready.status_code == 503 and ready.json()["checks"]["neo4j"] != "ok"
        assert httpx.get(url + "/healthz", timeout=30).status_code == 200  # the process itself is fine
        assert store_errors(url) >= 3

        # Clients retry 503s, then give up with the domain error.
        errors_before = store_errors(url)
        with KgApiClient(url, retry=FAST_FAIL) as kg, pytest.raises(KgApiUnavailable):
            kg.retrieve(text)
        assert store_errors(url) == errors_before + 3  # the first try and two retries

        async def async_give_up() -> None:
            async with AsyncKgApiClient(url, retry=FAST_FAIL) as kg:
                with pytest.raises(KgApiUnavailable):
                    await kg.retrieve(text)
        asyncio.run(async_give_up())
        assert store_errors(url) == errors_before + 6

        # Patient clients, started while Neo4j is down, get their answer once it is back.
        answers: dict[str, RetrieveResponse] = {}

        def sync_waiter() -> None:
            with KgApiClient(url, retry=PATIENT) as kg:
                answers["sync"] = kg.retrieve(text, k=3)

        async def async_waiter() -> None:
            async with AsyncKgApiClient(url, retry=PATIENT) as kg:
                answers["async"] = await kg.retrieve(text, k=3)

        waiters = [threading.Thread(target=sync_waiter), threading.Thread(target=asyncio.run,
                                                                          args=(async_waiter(),))]
        for w in waiters:
            w.start()
        local.start(timeout=180)
        for w in waiters:
            w.join(timeout=300)
        expected = RetrieveResponse.model_validate(before.json())
        assert answers == {"sync": expected, "async": expected}

        # The same app, never restarted, serves again.
        assert httpx.get(url + "/readyz", timeout=30).status_code == 200
        after = retrieve(url, text)
        assert after.status_code == 200 and after.json() == before.json()


def test_app_starts_while_neo4j_is_down_and_serves_once_it_is_up(own_neo4j: tuple[Any, Neo4jServer]) -> None:
    local, server = own_neo4j
    local.stop()
    with serve(app_settings(server)) as url:
        assert httpx.get(url + "/healthz", timeout=30).status_code == 200
        assert httpx.get(url + "/readyz", timeout=30).status_code == 503
        assert retrieve(url, "turn left").status_code == 503
        local.start(timeout=180)
        with KgApiClient(url, retry=PATIENT) as kg:
            assert kg.retrieve("turn left", k=2).hits
        assert httpx.get(url + "/readyz", timeout=30).status_code == 200
