"""Bad input (422 naming the field), unknown ids (404), the API key, CORS, and the Python clients."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import httpx
import pytest

from kg_schema.graph import Dataset
from services.kg_api.client import (
    AsyncKgApiClient,
    KgApiBadInput,
    KgApiClient,
    KgApiNotFound,
    KgApiUnauthorized,
)
from services.kg_api.schemas import Mode, RetrieveRequest

if TYPE_CHECKING:
    from tests.integration.kg_api.conftest import AppFactory
    from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration


def fields_of(response: httpx.Response) -> list[list[Any]]:
    body = response.json()
    assert body["error"]["code"] == "bad_input"
    return [f["loc"] for f in body["error"]["fields"]]


@pytest.mark.parametrize(("path", "body", "loc"), [
    ("/v1/retrieve", {"text": "go left", "mode": "separate"}, ["body", "dataset"]),
    ("/v1/retrieve", {"text": "go left", "mode": "fused", "dataset": "r2r"}, ["body", "dataset"]),
    ("/v1/retrieve", {"text": "go left", "mode": "separate", "dataset": "habitat"}, ["body", "dataset"]),
    ("/v1/retrieve", {"text": "go left", "mode": "sideways"}, ["body", "mode"]),
    ("/v1/retrieve", {"text": "go left", "k": 0}, ["body", "k"]),
    ("/v1/retrieve", {"text": "go left", "k": 51}, ["body", "k"]),
    ("/v1/retrieve", {"text": "go left", "successors": -1}, ["body", "successors"]),
    ("/v1/retrieve", {"text": "   "}, ["body", "text"]),
    ("/v1/retrieve", {}, ["body", "text"]),
    ("/v1/retrieve", {"text": "go left", "colour": "red"}, ["body", "colour"]),
    ("/v1/retrieve/batch", {"queries": []}, ["body", "queries"]),
    ("/v1/retrieve/batch", {"queries": [{"text": "a"}] * 257}, ["body", "queries"]),
    ("/v1/retrieve/batch", {"queries": [{"text": "a"}, {"text": "b", "mode": "separate"}]},
     ["body", "queries", 1, "dataset"]),
    ("/v1/retrieve/start", {"task": "clean the mug", "mode": "separate"}, ["body", "dataset"]),
    ("/v1/retrieve/start", {"task": ""}, ["body", "task"]),
])
def test_bad_input_is_422_naming_the_field(base_url: str, path: str, body: dict[str, Any], loc: list[Any]) -> None:
    r = httpx.post(base_url + path, json=body, timeout=30)
    assert r.status_code == 422, r.text
    assert loc in fields_of(r)


def test_text_longer_than_the_setting_is_422(start_app: AppFactory, kg_graph: GraphTruth) -> None:
    with start_app(max_text_length=20) as url:
        r = httpx.post(url + "/v1/retrieve", json={"text": "x" * 21}, timeout=30)
        assert r.status_code == 422 and fields_of(r) == [["body", "text"]]
        r = httpx.post(url + "/v1/retrieve/batch", json={"queries": [{"text": "ok"}, {"text": "y" * 21}]},
                       timeout=30)
        assert r.status_code == 422 and fields_of(r) == [["body", "queries", 1, "text"]]
        r = httpx.post(url + "/v1/retrieve/start", json={"task": "z" * 21}, timeout=30)
        assert r.status_code == 422 and fields_of(r) == [["body", "task"]]
        assert httpx.post(url + "/v1/retrieve", json={"text": "x" * 20}, timeout=30).status_code == 200


@pytest.mark.parametrize("path", ["/v1/events/alfred:e:0000000000000000", "/v1/tasks/r2r:train:nope",
                                  "/v1/concepts/flying%20carpet/next?dataset=alfred"])
def test_unknown_ids_are_404(base_url: str, path: str) -> None:
    r = httpx.get(base_url + path, timeout=30)
    assert r.status_code == 404, r.text
    assert r.json()["error"]["code"] == "not_found"


def test_query_parameters_are_validated(base_url: str) -> None:
    r = httpx.get(base_url + "/v1/concepts/turn%20left/next", params={"dataset": "habitat"}, timeout=30)
    assert r.status_code == 422 and ["query", "dataset"] in fields_of(r)
    r = httpx.get(base_url + "/v1/concepts/turn%20left/next", timeout=30)
    assert r.status_code == 422 and ["query", "dataset"] in fields_of(r)
    r = httpx.get(base_url + "/v1/events/x", params={"limit": 0}, timeout=30)
    assert r.status_code == 422 and ["query", "limit"] in fields_of(r)


def test_api_key_guards_every_v1_route(start_app: AppFactory, kg_graph: GraphTruth) -> None:
    task = kg_graph.tasks("r2r", n=1)[0]["uid"]
    with start_app(api_key="s3cret-key") as url:
        calls = [("POST", "/v1/retrieve", {"text": "turn left"}),
                 ("POST", "/v1/retrieve/batch", {"queries": [{"text": "turn left"}]}),
                 ("POST", "/v1/retrieve/start", {"task": "go to the kitchen"}),
                 ("GET", f"/v1/tasks/{task}", None), ("GET", "/v1/plans?dataset=r2r&split=train", None),
                 ("GET", "/v1/stats", None)]
        for method, path, body in calls:
            assert httpx.request(method, url + path, json=body, timeout=30).status_code == 401, path
            wrong = httpx.request(method, url + path, json=body, headers={"X-API-Key": "nope"}, timeout=30)
            assert wrong.status_code == 401 and wrong.json()["error"]["code"] == "unauthorized"
            ok = httpx.request(method, url + path, json=body, headers={"X-API-Key": "s3cret-key"}, timeout=30)
            assert ok.status_code == 200, (path, ok.text)
            bearer = httpx.request(method, url + path, json=body,
                                   headers={"Authorization": "Bearer s3cret-key"}, timeout=30)
            assert bearer.status_code == 200, path
        # the key is checked before the body: no information for an unauthenticated caller
        assert httpx.post(url + "/v1/retrieve", json={}, timeout=30).status_code == 401
        for path in ("/healthz", "/readyz", "/metrics"):
            assert httpx.get(url + path, timeout=30).status_code == 200, path
        with KgApiClient(url, api_key="s3cret-key") as kg:
            assert kg.retrieve("turn left").hits
        with KgApiClient(url, api_key="wrong") as kg, pytest.raises(KgApiUnauthorized):
            kg.stats()


def test_cors_is_closed_unless_configured(base_url: str, start_app: AppFactory) -> None:
    preflight = {"Origin": "http://lab.example", "Access-Control-Request-Method": "POST"}
    r = httpx.options(base_url + "/v1/retrieve", headers=preflight, timeout=30)
    assert "access-control-allow-origin" not in r.headers
    with start_app(cors_origins=["http://lab.example"]) as url:
        r = httpx.options(url + "/v1/retrieve", headers=preflight, timeout=30)
        assert r.status_code == 200 and r.headers["access-control-allow-origin"] == "http://lab.example"
        other = httpx.options(url + "/v1/retrieve", headers={**preflight, "Origin": "http://evil.example"},
                              timeout=30)
        assert "access-control-allow-origin" not in other.headers


def test_sync_client_returns_what_the_http_api_returns(base_url: str, kg_graph: GraphTruth) -> None:
    event = kg_graph.busiest_events("alfred", n=1)[0]
    task = kg_graph.tasks("alfred", n=1)[0]
    raw = httpx.post(base_url + "/v1/retrieve", json={"text": event["text"], "k": 3, "mode": "separate",
                                                      "dataset": "alfred"}, timeout=30).json()
    with KgApiClient(base_url, timeout=30) as kg:
        assert kg.health().status == "ok"
        assert kg.ready().status == "ready"
        result = kg.retrieve(event["text"], k=3, mode="separate", dataset="alfred")
        assert result.model_dump(mode="json") == raw
        batch = kg.retrieve_batch([RetrieveRequest(text=event["text"], k=3, mode=Mode.SEPARATE, dataset=Dataset.ALFRED),
                                   {"text": "turn left", "k": 2}])
        assert [h.event.uid for h in batch[0].hits] == [h["event"]["uid"] for h in raw["hits"]]
        assert len(batch[1].hits) == 2
        start = kg.retrieve_start(task["text"], k=2, mode="separate", dataset="alfred")
        assert start.hits[0].first is not None
        detail = kg.event(event["uid"], limit=2)
        assert detail.event.uid == event["uid"] and len(detail.successors) <= 2
        steps = kg.task(task["uid"]).steps
        assert [(s.i, s.text, s.event.uid) for s in steps] == kg_graph.sequence(task["uid"])
        assert kg.concept_next(detail.event.concept or "", "alfred").concept.key == detail.event.concept
        assert kg.stats().datasets["alfred"].tasks > 0
        with pytest.raises(KgApiNotFound):
            kg.event("alfred:e:0000000000000000")
        with pytest.raises(KgApiBadInput) as bad:
            kg.retrieve("go", mode="separate")
        assert bad.value.status == 422


@pytest.mark.anyio
async def test_async_client_returns_what_the_sync_client_returns(base_url: str, kg_graph: GraphTruth) -> None:
    event = kg_graph.busiest_events("reverie", n=1)[0]
    with KgApiClient(base_url, timeout=30) as kg:
        expected = kg.retrieve(event["text"], k=4)
        expected_event = kg.event(event["uid"])
    async with AsyncKgApiClient(base_url, timeout=30) as kg:
        assert (await kg.retrieve(event["text"], k=4)) == expected
        assert (await kg.event(event["uid"])) == expected_event
        results = await kg.retrieve_batch([{"text": event["text"], "k": 4}] * 3)
        assert results == [expected] * 3
        assert (await kg.ready()).status == "ready"
        with pytest.raises(KgApiNotFound):
            await kg.task("reverie:train:nope")
