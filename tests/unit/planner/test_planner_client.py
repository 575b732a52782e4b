"""The planner's Python clients against a scripted transport: the bodies they send, the answers they
read, the retry policy and the error mapping (no sleeping for real)."""

from __future__ import annotations

import json

import httpx
import pytest

from kg_schema.errors import BadInput, StoreUnavailable
from services.planner.client import (
    AsyncPlannerClient,
    PlannerBadInput,
    PlannerClient,
    PlannerError,
    PlannerUnavailable,
    RetryPolicy,
)
from services.planner.schemas import PlanMode, PlanRequest, ReplanRequest, Subtask
from tests.unit.web.scripted_http import Script, record_sleeps, scripted

ANSWER = {"subtask": {"text": "go to the counter", "action": "GotoLocation", "args": ["countertop"]},
          "done": False, "candidates": [{"text": "go to the counter", "action": "GotoLocation",
                                         "args": ["countertop"], "score": 1.0, "count": 3, "via": "a task",
                                         "similarity": 0.9, "dataset": "alfred"}],
          "policy": "kg", "mode": "planS", "latency_ms": 2.5}


@pytest.fixture
def sleeps(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    return record_sleeps(monkeypatch)


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"


def client(script: Script, seen: list[httpx.Request], **kw: object) -> PlannerClient:
    return PlannerClient("http://planner.test", transport=httpx.MockTransport(scripted(script, seen)), **kw)  # type: ignore[arg-type]


def envelope(status: int, code: str, message: str = "m", **headers: str) -> httpx.Response:
    return httpx.Response(status, json={"error": {"code": code, "message": message}}, headers=headers)


def test_next_sends_the_request_model_and_reads_the_answer(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    with client([httpx.Response(200, json=ANSWER)], seen) as planner:
        answer = planner.next(PlanRequest(task="put a clean apple in the fridge", mode=PlanMode.PLAN_S))
    assert answer.subtask is not None and answer.subtask.args == ["countertop"]
    assert answer.candidates[0].count == 3 and answer.mode is PlanMode.PLAN_S
    assert seen[0].url.path == "/v1/plan/next" and seen[0].method == "POST"
    # Only what was set: the planner's own defaults (k, dataset, policy) apply to the rest.
    assert json.loads(seen[0].read()) == {"task": "put a clean apple in the fridge", "mode": "planS"}


def test_replan_sends_the_failure_and_a_mapping_as_given(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    failed = Subtask(text="go to the counter", action="GotoLocation", args=["countertop"])
    with client([httpx.Response(200, json=ANSWER), httpx.Response(200, json={**ANSWER, "done": True,
                                                                             "subtask": None})], seen) as planner:
        planner.replan(ReplanRequest(task="t", failed_subtask=failed, reason="r_below_threshold"))
        done = planner.replan({"task": "t", "failed_subtask": {"text": "x"}, "reason": "r_falling"})
    assert done.done and done.subtask is None
    assert seen[0].url.path == "/v1/plan/replan"
    first = json.loads(seen[0].read())
    assert first["failed_subtask"] == {"text": "go to the counter", "action": "GotoLocation", "args": ["countertop"]}
    assert json.loads(seen[1].read())["reason"] == "r_falling"


def test_a_422_is_planner_bad_input_with_the_fields_and_is_not_retried(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    bad = httpx.Response(422, json={"error": {"code": "bad_input", "message": "invalid request: body.k",
                                              "fields": [{"loc": ["body", "k"], "msg": "too big"}]}})
    with client([bad], seen) as planner, pytest.raises(PlannerBadInput) as exc:
        planner.next({"task": "t", "k": 500})
    assert isinstance(exc.value, BadInput) and exc.value.status == 422
    assert exc.value.body["error"]["fields"][0]["loc"] == ["body", "k"] and "body.k" in str(exc.value)
    assert len(seen) == 1 and sleeps == []


def test_a_503_is_retried_honouring_retry_after_then_planner_unavailable(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    down = [envelope(503, "kg_api_unavailable", "the knowledge service is unavailable", **{"Retry-After": "9"})
            for _ in range(3)]
    with client(down, seen, retry=RetryPolicy(retries=2, max_backoff_s=2.0)) as planner, \
            pytest.raises(PlannerUnavailable) as exc:
        planner.next({"task": "t"})
    assert isinstance(exc.value, StoreUnavailable) and exc.value.code == "kg_api_unavailable"
    assert len(seen) == 3 and sleeps == [2.0, 2.0]  # Retry-After 9, capped at 2


def test_an_unreachable_planner_is_planner_unavailable_after_the_retries(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    refused = httpx.ConnectError("refused")
    with client([refused, refused], seen, retry=RetryPolicy(retries=1, backoff_s=0.1)) as planner, \
            pytest.raises(PlannerUnavailable) as exc:
        planner.next({"task": "t"})
    assert "planner at http://planner.test" in str(exc.value) and exc.value.status is None
    assert len(seen) == 2 and len(sleeps) == 1


def test_a_502_is_a_planner_error_not_retried(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    with client([envelope(502, "kg_api_error")], seen) as planner, pytest.raises(PlannerError) as exc:
        planner.next({"task": "t"})
    assert not isinstance(exc.value, PlannerUnavailable | PlannerBadInput) and exc.value.code == "kg_api_error"
    assert len(seen) == 1


def test_ready_returns_the_not_ready_answer_without_retrying(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    not_ready = httpx.Response(503, json={"status": "unavailable", "checks": {"kg_api": "unreachable: x"}})
    with client([not_ready], seen) as planner:
        assert planner.ready().checks == {"kg_api": "unreachable: x"}
    assert len(seen) == 1 and seen[0].url.path == "/readyz"


def test_the_base_url_defaults_to_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EVENTKG_PLANNER_URL", "http://elsewhere:9300")
    with PlannerClient() as planner:
        assert planner.base_url == "http://elsewhere:9300"
    monkeypatch.delenv("EVENTKG_PLANNER_URL")
    with PlannerClient() as planner:
        assert planner.base_url == "http://127.0.0.1:8300"


@pytest.mark.anyio
async def test_async_client_plans_and_waits_out_an_overload(sleeps: list[float]) -> None:
    seen: list[httpx.Request] = []
    script: Script = [envelope(503, "overloaded", **{"Retry-After": "1"}), httpx.ConnectError("refused"),
                      httpx.Response(200, json=ANSWER)]
    async with AsyncPlannerClient("http://planner.test", transport=httpx.MockTransport(scripted(script, seen)),
                                  retry=RetryPolicy(retries=1, overload_wait_s=5.0)) as planner:
        answer = await planner.next(PlanRequest(task="t"))
    assert answer.subtask is not None and len(seen) == 3
    assert 1.0 <= sleeps[0] <= 1.5  # the overload's wait, from its budget; then the one retry
