"""The planner's Python clients against the real planner over HTTP (and its real kg_api over a real
graph): plans, re-plans, readiness and the errors, as a caller sees them."""

from __future__ import annotations

import pytest

from services.neo4j_local.server import free_port
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.client import AsyncPlannerClient, PlannerBadInput, PlannerClient, PlannerUnavailable, RetryPolicy
from services.planner.schemas import PlanMode, PlanRequest, ReplanRequest
from tests.integration.planner.planner_harness import serve_planner

pytestmark = pytest.mark.integration

TASK = "Put a heated apple in the fridge."
NO_WAIT = RetryPolicy(retries=1, backoff_s=0.01, max_backoff_s=0.05, overload_wait_s=0.0)


@pytest.fixture(scope="module")
def planner_url(kg_url: str, plan_model: AlfredPlanModel):  # type: ignore[no-untyped-def]
    with serve_planner(kg_url, plan_model) as url:
        yield url


def test_the_client_plans_a_whole_task_step_by_step(planner_url: str) -> None:
    with PlannerClient(planner_url) as planner:
        assert planner.ready().status == "ready"
        history = []
        for _ in range(30):
            answer = planner.next(PlanRequest(task=TASK, mode=PlanMode.PLAN_S, history=history))
            if answer.done:
                break
            assert answer.subtask is not None and answer.candidates and answer.policy == "kg"
            history.append(answer.subtask)
    steps = [(s.action, tuple(s.args or ())) for s in history]
    assert ("HeatObject", ("apple",)) in steps and steps[-1] == ("PutObject", ("apple", "fridge"))


def test_a_replan_never_proposes_the_failed_subtask(planner_url: str) -> None:
    with PlannerClient(planner_url) as planner:
        first = planner.next(PlanRequest(task=TASK, mode=PlanMode.PLAN_S))
        assert first.subtask is not None
        again = planner.replan(ReplanRequest(task=TASK, mode=PlanMode.PLAN_S, failed_subtask=first.subtask,
                                             reason="r_below_threshold"))
    assert again.subtask != first.subtask


def test_the_planners_422_arrives_as_bad_input_naming_the_field(planner_url: str) -> None:
    with PlannerClient(planner_url) as planner, pytest.raises(PlannerBadInput) as exc:
        planner.next({"task": TASK, "k": 500})
    assert exc.value.status == 422 and [f["loc"] for f in exc.value.body["error"]["fields"]] == [["body", "k"]]


@pytest.mark.anyio
async def test_a_planner_without_its_knowledge_service_is_unavailable_by_code() -> None:
    with serve_planner(f"http://127.0.0.1:{free_port()}", None) as url:
        async with AsyncPlannerClient(url, retry=NO_WAIT) as planner:
            ready = await planner.ready()
            assert ready.status == "unavailable" and ready.checks["kg_api"].startswith("unreachable")
            with pytest.raises(PlannerUnavailable) as exc:
                await planner.next(PlanRequest(task=TASK, mode=PlanMode.PLAN_S))
    assert exc.value.status == 503 and exc.value.code == "kg_api_unavailable"


def test_a_planner_that_is_not_there_is_unavailable() -> None:
    url = f"http://127.0.0.1:{free_port()}"
    with PlannerClient(url, retry=NO_WAIT, timeout=2.0) as planner, pytest.raises(PlannerUnavailable) as exc:
        planner.next({"task": TASK})
    assert exc.value.status is None and url in str(exc.value)


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"
