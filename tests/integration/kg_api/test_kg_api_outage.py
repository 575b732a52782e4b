"""Neo4j going away under a running app: 503 with Retry-After, clients retrying, recovery without restart.

Uses its own throw-away local Neo4j (same pattern as tests/conftest.py), so stopping it disturbs no
other test.
"""

from __future__ import annotations

import asyncio
import re
import threading
import time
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


def test_neo4j_stopped_and_restarted_under_load_answers_only_200_or_503(
        own_neo4j: tuple[Any, Neo4jServer]) -> None:
    """Eight clients keep asking while Neo4j stops and comes back: no 500, no dropped connection."""
    local, server = own_neo4j
    if local.running_pid() is None:
        local.start(timeout=180)
    with neo4j.GraphDatabase.driver(server.uri, auth=(server.user, server.password)) as driver:
        build_graph(driver, server.database, limit=10, datasets=(Dataset.R2R,))
        texts = [e["text"] for e in GraphTruth(driver, server.database).events("r2r")[:4]]
    texts += ["walk past the sofa and wait by the stairs", "turn around and leave the kitchen"]

    phase = {"name": "up"}
    seen: list[tuple[str, int, str | None]] = []  # (phase, status, Retry-After)
    failures: list[str] = []
    stop = threading.Event()

    def client(offset: int) -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            i = offset
            while not stop.is_set():
                i += 1
                try:
                    r = http.post("/v1/retrieve", json={"text": texts[i % len(texts)], "k": 3})
                except httpx.HTTPError as exc:  # the service itself must never drop a request
                    failures.append(f"{phase['name']}: {type(exc).__name__}: {exc}")
                    continue
                seen.append((phase["name"], r.status_code, r.headers.get("Retry-After")))

    with serve(app_settings(server, retry_after_s=1)) as url:
        assert httpx.get(url + "/readyz", timeout=30).status_code == 200
        workers = [threading.Thread(target=client, args=(n,)) for n in range(8)]
        for w in workers:
            w.start()
        try:
            wait_for(lambda: sum(1 for p, s, _ in seen if p == "up" and s == 200) >= 20, "answers before the stop")
            phase["name"] = "stopping"
            local.stop()
            phase["name"] = "down"
            wait_for(lambda: sum(1 for p, s, _ in seen if p == "down") >= 20, "answers while down")
            phase["name"] = "starting"
            local.start(timeout=180)
            phase["name"] = "back"
            wait_for(lambda: sum(1 for p, s, _ in seen if p == "back" and s == 200) >= 20, "answers once back")
        finally:
            stop.set()
            for w in workers:
                w.join(timeout=120)

    assert not failures, failures[:5]
    codes = {s for _, s, _ in seen}
    assert codes <= {200, 503}, codes
    assert all(retry == "1" for _, s, retry in seen if s == 503)
    assert any(p == "down" and s == 503 for p, s, _ in seen)  # the outage was seen, and said so


def wait_for(condition: Any, what: str, timeout_s: float = 240) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)
