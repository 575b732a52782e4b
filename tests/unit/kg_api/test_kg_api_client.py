"""The clients' retry policy and error mapping, against a scripted transport (no sleeping for real)."""

from __future__ import annotations

import httpx
import pytest

from kg_schema.errors import BadInput, NotFound, StoreUnavailable
from services.kg_api.client import (
    AsyncKgApiClient,
    KgApiBadInput,
    KgApiClient,
    KgApiNotFound,
    KgApiUnavailable,
    RetryPolicy,
)
from tests.unit.web.scripted_http import Script, record_sleeps, scripted

OK = {"hits": [{"event": {"uid": "r2r:e:1", "text": "turn left", "dataset": "r2r"}, "score": 0.9,
                "successors": [{"event": {"uid": "r2r:e:2", "text": "go up the stairs", "dataset": "r2r"},
                                "count": 3, "probability": 0.75}]}]}


def unavailable() -> httpx.Response:
    return httpx.Response(503, json={"error": {"code": "store_unavailable", "message": "down"}},
                          headers={"Retry-After": "7"})


@pytest.fixture
def sleeps(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    return record_sleeps(monkeypatch)


def sync_client(script: Script, seen: list[httpx.Request], **kw: object) -> KgApiClient:
    return KgApiClient("http://kg.test", transport=httpx.MockTransport(scripted(script, seen)), **kw)  # type: ignore[arg-type]


def test_retries_503_honouring_retry_after_capped(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    policy = RetryPolicy(retries=3, backoff_s=0.1, max_backoff_s=5.0)
    with sync_client([unavailable(), unavailable(), httpx.Response(200, json=OK)], seen, retry=policy) as kg:
        result = kg.retrieve("turn left", k=1, mode="separate", dataset="r2r")
    assert result.hits[0].successors[0].count == 3
    assert len(seen) == 3 and sleeps == [5.0, 5.0]  # Retry-After 7, capped at 5
    assert seen[0].read() == b'{"text":"turn left","k":1,"mode":"separate","successors":5,"dataset":"r2r"}'


def test_retries_connection_errors_with_backoff_then_gives_up(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    down = httpx.ConnectError("refused")
    with sync_client([down, down, down], seen, retry=RetryPolicy(retries=2, backoff_s=0.1)) as kg, \
            pytest.raises(KgApiUnavailable) as exc:
        kg.stats()
    assert isinstance(exc.value, StoreUnavailable)
    assert len(seen) == 3 and len(sleeps) == 2
    assert 0.05 <= sleeps[0] <= 0.1 and 0.1 <= sleeps[1] <= 0.2  # doubled, with jitter


def test_a_503_that_persists_becomes_kgapiunavailable(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    with sync_client([unavailable() for _ in range(3)], seen, retry=RetryPolicy(retries=2)) as kg, \
            pytest.raises(KgApiUnavailable) as exc:
        kg.retrieve("x")
    assert exc.value.status == 503 and exc.value.code == "store_unavailable" and len(seen) == 3


def test_client_errors_are_not_retried_and_map_to_domain_errors(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    missing = httpx.Response(404, json={"error": {"code": "not_found", "message": "no event"}})
    bad = httpx.Response(422, json={"error": {"code": "bad_input", "message": "dataset", "fields": []}})
    with sync_client([missing, bad], seen) as kg:
        with pytest.raises(KgApiNotFound) as nf:
            kg.event("a/b c")
        assert isinstance(nf.value, NotFound)
        with pytest.raises(KgApiBadInput) as bi:
            kg.retrieve("go", mode="separate")
        assert isinstance(bi.value, BadInput)
    assert len(seen) == 2 and sleeps == []
    assert seen[0].url.raw_path == b"/v1/events/a%2Fb%20c?limit=20"


def test_ready_returns_the_not_ready_answer_without_retrying(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    not_ready = httpx.Response(503, json={"status": "unavailable", "checks": {"neo4j": "down"}})
    with sync_client([not_ready], seen) as kg:
        assert kg.ready().checks == {"neo4j": "down"}
    assert len(seen) == 1


def test_api_key_is_sent_as_header() -> None:
    seen: list[httpx.Request] = []
    with sync_client([httpx.Response(200, json={"status": "ok"})], seen, api_key="k1") as kg:
        kg.health()
    assert seen[0].headers["X-API-Key"] == "k1"


@pytest.mark.anyio
async def test_async_client_retries_the_same_way(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    script: Script = [httpx.ConnectError("refused"), unavailable(), httpx.Response(200, json={"results": [OK]})]
    transport = httpx.MockTransport(scripted(script, seen))
    async with AsyncKgApiClient("http://kg.test", transport=transport,
                                retry=RetryPolicy(retries=3, max_backoff_s=1.0)) as kg:
        results = await kg.retrieve_batch([{"text": "turn left"}])
    assert results[0].hits[0].event.uid == "r2r:e:1"
    assert len(seen) == 3 and sleeps[1] == 1.0


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"


def overloaded() -> httpx.Response:
    return httpx.Response(503, json={"error": {"code": "overloaded", "message": "at capacity"}},
                          headers={"Retry-After": "1"})


def test_overloaded_is_retried_beyond_the_retries_within_its_wait_budget(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    script: Script = [overloaded() for _ in range(6)] + [httpx.Response(200, json=OK)]
    with sync_client(script, seen, retry=RetryPolicy(retries=1, overload_wait_s=10.0)) as kg:
        assert kg.retrieve("turn left").hits[0].event.uid == "r2r:e:1"
    assert len(seen) == 7 and len(sleeps) == 6
    assert all(1.0 <= s <= 1.5 for s in sleeps)  # Retry-After 1, jittered upwards, never sooner


def test_overloaded_past_its_wait_budget_falls_back_to_the_retries_then_fails(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    with sync_client([overloaded() for _ in range(10)], seen,
                     retry=RetryPolicy(retries=2, overload_wait_s=2.0)) as kg, \
            pytest.raises(KgApiUnavailable) as exc:
        kg.retrieve("x")
    assert exc.value.code == "overloaded"
    assert sum(sleeps[:-2]) <= 2.0 and len(seen) == len(sleeps) + 1
    assert 1 <= len(seen) - 3 <= 2  # one or two budgeted waits (jitter), then the 2 retries, then the error


def test_a_service_passing_the_overload_back_waits_only_its_retries(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    with sync_client([overloaded() for _ in range(3)], seen,
                     retry=RetryPolicy(retries=2, overload_wait_s=0.0)) as kg, pytest.raises(KgApiUnavailable):
        kg.retrieve("x")
    assert len(seen) == 3 and sleeps == [1.0, 1.0]


@pytest.mark.anyio
async def test_async_client_waits_out_an_overload_too(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    script: Script = [*(overloaded() for _ in range(4)), httpx.Response(200, json={"results": [OK]})]
    async with AsyncKgApiClient("http://kg.test", transport=httpx.MockTransport(scripted(script, seen)),
                                retry=RetryPolicy(retries=0, overload_wait_s=60.0)) as kg:
        results = await kg.retrieve_batch([{"text": "turn left"}])
    assert results[0].hits[0].event.uid == "r2r:e:1" and len(sleeps) == 4
