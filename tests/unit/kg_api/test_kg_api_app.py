"""The app without a Neo4j to talk to (a closed port) and with a fake model: fast 503s, 401s, 422s."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from kg_schema import embedding
from kg_schema.errors import ConfigError
from services.kg_api import app as app_module
from services.kg_api.app import create_app
from services.kg_api.settings import KgApiSettings
from services.neo4j_local.server import free_port


def fake_embed(texts: list[str], **_: Any) -> np.ndarray:
    return np.ones((len(texts), 4), dtype=np.float32) / 2


@pytest.fixture(autouse=True)
def fake_model(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(app_module, "model_dimension", lambda *_: 4)
    monkeypatch.setattr(embedding, "embed", fake_embed)


def settings(**overrides: Any) -> KgApiSettings:
    base: dict[str, Any] = {"neo4j_uri": f"bolt://127.0.0.1:{free_port()}", "neo4j_password": "unused", "api_key": None,
            "cors_origins": [], "retry_after_s": 3, "embedding_backend": "torch"}  # torch's embed is faked
    return KgApiSettings(_env_file=None, **{**base, **overrides})  # type: ignore[call-arg]


@pytest.fixture
def client() -> Iterator[TestClient]:
    with TestClient(create_app(settings())) as c:
        yield c


def test_store_down_gives_503_with_retry_after(client: TestClient) -> None:
    for method, path, body in [("POST", "/v1/retrieve", {"text": "go"}),
                               ("POST", "/v1/retrieve/batch", {"queries": [{"text": "go"}]}),
                               ("POST", "/v1/retrieve/start", {"task": "go"}),
                               ("GET", "/v1/events/x", None), ("GET", "/v1/stats", None)]:
        r = client.request(method, path, json=body)
        assert r.status_code == 503, (path, r.text)
        assert r.headers["Retry-After"] == "3"
        assert r.json()["error"]["code"] == "store_unavailable"
    metrics = client.get("/metrics").text
    assert 'kg_api_store_errors_total{kind="StoreUnavailable"} 5.0' in metrics


def test_liveness_and_readiness_while_the_store_is_down(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 503 and ready.headers["Retry-After"] == "3"
    assert ready.json()["status"] == "unavailable" and ready.json()["checks"]["neo4j"] != "ok"


def test_bad_input_is_422_even_while_the_store_is_down(client: TestClient) -> None:
    r = client.post("/v1/retrieve", json={"text": "go", "mode": "separate"})
    assert r.status_code == 422
    assert r.json()["error"]["fields"][0]["loc"] == ["body", "dataset"]


def test_unknown_route_is_a_404_in_the_error_format(client: TestClient) -> None:
    r = client.get("/v2/retrieve")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"


def test_api_key_is_checked_first() -> None:
    with TestClient(create_app(settings(api_key="k"))) as c:
        assert c.post("/v1/retrieve", json={"text": "go"}).status_code == 401
        assert c.post("/v1/retrieve", json={"text": "go"}, headers={"X-API-Key": "k"}).status_code == 503
        assert c.get("/healthz").status_code == 200


def test_a_missing_password_stops_startup() -> None:
    app = create_app(settings(neo4j_password=None))
    with pytest.raises(ConfigError, match="EVENTKG_NEO4J_PASSWORD"), TestClient(app):
        pass
