"""The planner app without a knowledge service: input validation (422 naming fields), 503 when kg_api
is unreachable, health and readiness. (With a live kg_api: tests/integration/planner.)"""

from __future__ import annotations

import socket

import pytest
from fastapi.testclient import TestClient

from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.app import create_app
from services.planner.settings import PlannerSettings


def _dead_url() -> str:
    with socket.socket() as s:  # a port nothing listens on once closed
        s.bind(("127.0.0.1", 0))
        return f"http://127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def client(plan_model: AlfredPlanModel):  # type: ignore[no-untyped-def]
    settings = PlannerSettings(_env_file=None, kg_api_url=_dead_url(), kg_api_retries=0,  # type: ignore[call-arg]
                               kg_api_timeout=1.0, plan_model=False)
    with TestClient(create_app(settings, plan_model=plan_model)) as c:
        yield c


def test_bad_input_is_422_naming_each_field(client: TestClient) -> None:
    r = client.post("/v1/plan/next", json={"task": "", "mode": "planX", "k": 0, "history": [{"args": []}]})
    assert r.status_code == 422
    names = {".".join(map(str, f["loc"])) for f in r.json()["error"]["fields"]}
    assert {"body.task", "body.mode", "body.k", "body.history.0.text"} <= names


def test_replan_needs_the_failed_subtask_and_reason(client: TestClient) -> None:
    r = client.post("/v1/plan/replan", json={"task": "heat an apple"})
    names = {".".join(map(str, f["loc"])) for f in r.json()["error"]["fields"]}
    assert r.status_code == 422 and {"body.failed_subtask", "body.reason"} <= names


def test_unknown_fields_are_refused(client: TestClient) -> None:
    r = client.post("/v1/plan/next", json={"task": "heat an apple", "temperature": 3})
    assert r.status_code == 422 and "temperature" in r.text


def test_knowledge_service_down_is_503_with_a_clear_message(client: TestClient) -> None:
    r = client.post("/v1/plan/next", json={"task": "Put a heated apple in the fridge.", "mode": "planS"})
    assert r.status_code == 503
    error = r.json()["error"]
    assert error["code"] == "kg_api_unavailable" and "knowledge service" in error["message"]
    assert r.headers["Retry-After"]


def test_plan_d_needs_no_knowledge_service(client: TestClient) -> None:
    r = client.post("/v1/plan/next", json={"task": "Put a heated apple in the fridge.", "mode": "planD"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["subtask"]["action"] == "GotoLocation" and body["candidates"] == [] and body["policy"] == "kg"


def test_health_and_readiness(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 503 and r.json()["checks"]["kg_api"].startswith("unreachable")
