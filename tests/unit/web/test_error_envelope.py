"""Both services answer every error with the one envelope, `{"error": {"code", "message", "fields"?}}`:
unknown routes (404), wrong methods (405), bad bodies (422 naming fields), a service that has not
finished starting and one whose store or knowledge service is down (503 with Retry-After). "Starting"
apps run without their lifespans; "started" ones with Neo4j (kg_api) or kg_api (planner) on a closed
port and a fake embedding model."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from kg_schema import embedding
from services.kg_api import app as kg_api_module
from services.kg_api.app import create_app as create_kg_api
from services.kg_api.settings import KgApiSettings
from services.neo4j_local.server import free_port
from services.planner.app import create_app as create_planner
from services.planner.settings import PlannerSettings

# (service, a POST route, a valid body for it)
SERVICES = {
    "kg_api": ("/v1/retrieve", {"text": "pick up the apple", "k": 3}),
    "planner": ("/v1/plan/next", {"task": "put a clean apple in the fridge", "dataset": "alfred"}),
}


DOWN_CODE = {"kg_api": "store_unavailable", "planner": "kg_api_unavailable"}


def _app(name: str) -> FastAPI:
    closed = f"127.0.0.1:{free_port()}"  # nothing listens there
    if name == "kg_api":
        return create_kg_api(KgApiSettings(  # type: ignore[call-arg]
            _env_file=None, retry_after_s=7, neo4j_uri=f"bolt://{closed}", neo4j_password="unused",
            api_key=None, embedding_backend="torch", neo4j_connection_timeout=1.0, neo4j_retry_time=0.0))
    return create_planner(PlannerSettings(  # type: ignore[call-arg]
        _env_file=None, plan_model=False, retry_after_s=7, kg_api_url=f"http://{closed}", kg_api_retries=0,
        kg_api_timeout=1.0))


@pytest.fixture(params=sorted(SERVICES))
def service(request: pytest.FixtureRequest) -> Iterator[tuple[str, TestClient]]:
    yield request.param, TestClient(_app(request.param))  # not entered: no lifespan, the service is starting


@pytest.fixture(params=sorted(SERVICES))
def started(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[str, TestClient]]:
    monkeypatch.setattr(kg_api_module, "model_dimension", lambda *_: 4)
    monkeypatch.setattr(embedding, "embed",
                        lambda texts, **_: np.ones((len(texts), 4), dtype=np.float32) / 2)
    with TestClient(_app(request.param)) as client:
        yield request.param, client


def _error(response) -> dict:  # type: ignore[no-untyped-def]
    body = response.json()
    assert set(body) == {"error"}, body
    assert {"code", "message"} <= set(body["error"]), body
    return body["error"]


def test_unknown_route_is_404_in_the_envelope(service: tuple[str, TestClient]) -> None:
    _, client = service
    r = client.get("/v1/no-such-thing")
    assert r.status_code == 404 and _error(r)["code"] == "not_found"


def test_wrong_method_is_405_in_the_envelope(service: tuple[str, TestClient]) -> None:
    name, client = service
    r = client.get(SERVICES[name][0])
    assert r.status_code == 405 and _error(r)["code"] == "method_not_allowed"


def test_bad_body_is_422_naming_the_field(started: tuple[str, TestClient]) -> None:
    name, client = started
    r = client.post(SERVICES[name][0], json={"k": 0})
    error = _error(r)
    assert r.status_code == 422 and error["code"] == "bad_input"
    assert any(f["loc"][:1] == ["body"] for f in error["fields"]), error


@pytest.mark.parametrize("body", [b"\xa7\xdd\xb5\x1b>", b"{\"text\": ", b"not json"],
                         ids=["not-utf8", "truncated", "text"])
def test_a_body_that_is_not_json_is_422_at_the_body(started: tuple[str, TestClient], body: bytes) -> None:
    # Not UTF-8 is FastAPI's 400 otherwise, which no operation documents; malformed JSON was a 422.
    name, client = started
    r = client.post(SERVICES[name][0], content=body, headers={"Content-Type": "application/json"})
    error = _error(r)
    assert r.status_code == 422 and error["code"] == "bad_input", error
    assert [f["loc"][:1] for f in error["fields"]] == [["body"]], error


def test_a_starting_service_is_503_with_retry_after(service: tuple[str, TestClient]) -> None:
    name, client = service
    route, body = SERVICES[name]
    r = client.post(route, json=body)
    error = _error(r)
    assert r.status_code == 503 and error["code"] == "starting", error
    assert "starting" in error["message"] and "unavailable" not in error["message"]
    assert r.headers["Retry-After"] == "7"


def test_a_dependency_down_is_503_with_retry_after(started: tuple[str, TestClient]) -> None:
    name, client = started
    route, body = SERVICES[name]
    r = client.post(route, json=body)
    error = _error(r)
    assert r.status_code == 503 and error["code"] == DOWN_CODE[name], error
    assert r.headers["Retry-After"] == "7"
