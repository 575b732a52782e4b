"""With EVENTKG_API_KEY set, every /v1 operation of the document kg_api serves refuses anonymous and
wrong-key requests with 401 (in the envelope, with WWW-Authenticate), and the document says so:
the key (header or Bearer) or nothing as alternatives, and a documented 401. Without a key set,
the same requests are answered. Each operation is taken from the served document, with its examples."""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from tests.integration.contract.conftest import Services
from tests.integration.contract.contract_harness import API_KEY, Operation, operations

pytestmark = pytest.mark.integration

ANONYMOUS: dict[str, str] = {}
WRONG = [{"X-API-Key": "not-" + API_KEY}, {"Authorization": "Bearer not-" + API_KEY}, {"X-API-Key": ""},
         {"Authorization": "Basic " + API_KEY}, {"X-API-Key": API_KEY.upper()}]
RIGHT = [{"X-API-Key": API_KEY}, {"Authorization": "Bearer " + API_KEY}]


def _call(url: str, op: Operation, headers: dict[str, str]) -> httpx.Response:
    return httpx.request(op.method, url + op.path, params=op.params, json=op.body, headers=headers, timeout=60)


def _document(url: str) -> dict[str, Any]:
    return httpx.get(url + "/openapi.json", timeout=30).json()


def test_with_a_key_every_v1_operation_refuses_anonymous_and_wrong_keys(live: dict[bool, Services]) -> None:
    url = live[True].kg_url
    ops = operations(_document(url))
    assert len(ops) == 10, [str(op) for op in ops]  # GET /v1/concepts/{key}/ends is the tenth
    for op in ops:
        for headers in [ANONYMOUS, *WRONG]:
            r = _call(url, op, headers)
            assert r.status_code == 401, (str(op), headers, r.status_code, r.text[:300])
            assert r.json()["error"]["code"] == "unauthorized" and r.headers["WWW-Authenticate"] == "Bearer"
        for headers in RIGHT:
            r = _call(url, op, headers)
            assert r.status_code in (200, 404), (str(op), headers, r.status_code, r.text[:300])  # 404: an example id


def test_without_a_key_the_same_requests_are_answered(live: dict[bool, Services]) -> None:
    url = live[False].kg_url
    for op in operations(_document(url)):
        for headers in [ANONYMOUS, *WRONG]:  # a key sent to a service without one is ignored
            r = _call(url, op, headers)
            assert r.status_code in (200, 404), (str(op), headers, r.status_code, r.text[:300])


def test_the_document_declares_the_key_as_an_alternative_and_the_401(live: dict[bool, Services]) -> None:
    for keyed in (False, True):
        doc = _document(live[keyed].kg_url)
        schemes = doc["components"]["securitySchemes"]
        assert schemes["APIKeyHeader"] == {"type": "apiKey", "in": "header", "name": "X-API-Key",
                                           "description": schemes["APIKeyHeader"]["description"]}
        assert schemes["HTTPBearer"]["scheme"] == "bearer"
        for path, methods in doc["paths"].items():
            for method, spec in methods.items():
                if path.startswith("/v1/"):
                    assert spec["security"] == [{"APIKeyHeader": []}, {"HTTPBearer": []}, {}], (method, path)
                    assert "EVENTKG_API_KEY" in spec["responses"]["401"]["description"], (method, path)
                else:
                    assert "security" not in spec and "401" not in spec["responses"], (method, path)
        assert "EVENTKG_API_KEY" in doc["info"]["description"]


def test_operations_routes_need_no_key(live: dict[bool, Services]) -> None:
    for path in ("/healthz", "/readyz", "/metrics", "/openapi.json"):
        assert httpx.get(live[True].kg_url + path, timeout=30).status_code == 200, path


def test_the_planner_passes_its_configured_key_to_kg_api(live: dict[bool, Services]) -> None:
    body = {"task": "put a clean apple in the fridge", "mode": "planS", "dataset": "alfred", "policy": "kg"}
    r = httpx.post(live[True].planner_url + "/v1/plan/next", json=body, timeout=60)
    assert r.status_code == 200 and r.json()["candidates"], r.text[:500]
    ready = httpx.get(live[True].planner_url + "/readyz", timeout=30).json()
    assert ready["checks"]["kg_api"] == "ok" and ready["checks"]["plan_model"].startswith("ok"), ready
