"""The llm policy: prompt contents, answer parsing and validation, the second ask, the fallback.

The chat endpoint is a fake OpenAI-compatible server (httpx.MockTransport) that records requests."""

from __future__ import annotations

import asyncio
import json

import httpx
import pytest

from kg_schema.graph import Dataset
from kg_schema.records import Subtask
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.policies.base import PlanContext
from services.planner.policies.kg import KgPolicy
from services.planner.policies.llm import LlmPolicy
from services.planner.policies.llm_client import ChatClient, LlmUnavailable
from services.planner.policies.parse import Unusable, parse_alfred, parse_vln
from services.planner.policies.prompt import build_messages
from services.planner.schemas import Candidate, PlanMode

VOCAB = {"apple", "fridge", "countertop", "microwave"}
CANDIDATES = [Candidate(text="go to the counter", action="GotoLocation", args=["countertop"], score=0.7, count=4,
                        via="walk to the table", similarity=0.93, dataset=Dataset.ALFRED)]


def _ctx(mode: PlanMode = PlanMode.PLAN_S, history: tuple[Subtask, ...] = (), failed: Subtask | None = None,
         dataset: Dataset = Dataset.ALFRED) -> PlanContext:
    return PlanContext(task="Put a heated apple in the fridge.", caption="a kitchen with a counter",
                       history=history, dataset=dataset, mode=mode, failed=failed,
                       reason="r_falling" if failed else None)


class FakeChat:
    """Answers the queued contents in order; status codes instead of text simulate failures."""

    def __init__(self, *answers: str | int) -> None:
        self.answers = list(answers)
        self.requests: list[dict] = []

    def handler(self, request: httpx.Request) -> httpx.Response:
        assert request.url.path.endswith("/chat/completions")
        self.requests.append(json.loads(request.content))
        answer = self.answers.pop(0)
        if isinstance(answer, int):
            return httpx.Response(answer, text="overloaded")
        return httpx.Response(200, json={"choices": [{"message": {"role": "assistant", "content": answer}}]})

    def client(self, retries: int = 0) -> ChatClient:
        return ChatClient("http://llm.test/v1", "fake-model", api_key="k", retries=retries,
                          transport=httpx.MockTransport(self.handler))


def _decide(chat: FakeChat, plan_model: AlfredPlanModel, ctx: PlanContext, retries: int = 0):  # type: ignore[no-untyped-def]
    policy = LlmPolicy(chat.client(retries), KgPolicy(plan_model), VOCAB)
    return asyncio.run(policy.decide(ctx, CANDIDATES))


@pytest.mark.parametrize("answer", [
    "SUBGOAL: PickupObject(apple) | pick up the apple",
    "Sure! Here is the next step:\n**SUBGOAL: pickupobject( Apple ) | pick up the apple**",
    "1. SUBGOAL: PickupObject('apple')",
])
def test_parse_reads_the_fixed_format_through_chat_noise(answer: str) -> None:
    step = parse_alfred(answer, VOCAB).step
    assert step is not None and step.subgoal == ("PickupObject", ("apple",))


@pytest.mark.parametrize(("answer", "why"), [
    ("", "empty"), ("I think you should get an apple.", "no line"), ("SUBGOAL: EatObject(apple)", "unknown action"),
    ("SUBGOAL: PutObject(apple)", "takes 2"), ("SUBGOAL: PickupObject(banana)", "unknown object"),
])
def test_parse_refuses_unusable_answers_with_a_reason(answer: str, why: str) -> None:
    with pytest.raises(Unusable, match=why):
        parse_alfred(answer, VOCAB)


def test_parse_done_and_vln_subtasks() -> None:
    assert parse_alfred("DONE", VOCAB).step is None
    assert parse_vln("SUBTASK: walk past the sofa").step == Subtask("walk past the sofa")


def test_prompt_holds_d_v_h_l_and_the_failure() -> None:
    failed = Subtask("go to the fridge", "GotoLocation", ("fridge",))
    history = (Subtask("go to the counter", "GotoLocation", ("countertop",)),)
    user = build_messages(_ctx(history=history, failed=failed), CANDIDATES)[1]["content"]
    for part in ("Put a heated apple in the fridge.", "a kitchen with a counter", "1. GotoLocation(countertop)",
                 "GotoLocation(countertop) | go to the counter (seen 4 times)", "GotoLocation(fridge)", "r_falling"):
        assert part in user
    plan_d = build_messages(_ctx(mode=PlanMode.PLAN_D), CANDIDATES)[1]["content"]
    assert "knowledge graph" not in plan_d


def test_a_good_answer_is_used_as_is(plan_model: AlfredPlanModel) -> None:
    chat = FakeChat("SUBGOAL: GotoLocation(countertop) | walk to the counter")
    decision = _decide(chat, plan_model, _ctx())
    assert decision.step == Subtask("walk to the counter", "GotoLocation", ("countertop",)) and not decision.fallback
    assert chat.requests[0]["model"] == "fake-model" and chat.requests[0]["temperature"] == 0


def test_an_unusable_answer_is_asked_again_with_the_reason(plan_model: AlfredPlanModel) -> None:
    chat = FakeChat("SUBGOAL: PickupObject(banana)", "SUBGOAL: PickupObject(apple) | take the apple")
    decision = _decide(chat, plan_model, _ctx())
    assert decision.step is not None and decision.step.subgoal == ("PickupObject", ("apple",))
    assert "banana" in chat.requests[1]["messages"][1]["content"]


def test_two_unusable_answers_fall_back_to_the_graph_candidate(plan_model: AlfredPlanModel) -> None:
    chat = FakeChat("no idea", "still no idea")
    decision = _decide(chat, plan_model, _ctx())
    assert decision.fallback and "unusable answer twice" in (decision.fallback_reason or "")
    assert decision.step is not None and decision.step.subgoal == ("GotoLocation", ("countertop",))


def test_repeating_the_failed_subtask_is_refused(plan_model: AlfredPlanModel) -> None:
    failed = Subtask("go to the counter", "GotoLocation", ("countertop",))
    chat = FakeChat("SUBGOAL: GotoLocation(countertop)", "SUBGOAL: GotoLocation(microwave) | go to the microwave")
    decision = _decide(chat, plan_model, _ctx(failed=failed))
    assert decision.step is not None and decision.step.subgoal == ("GotoLocation", ("microwave",))


def test_an_unreachable_endpoint_is_retried_then_falls_back(plan_model: AlfredPlanModel) -> None:
    chat = FakeChat(503, 500, 503)
    decision = _decide(chat, plan_model, _ctx(), retries=2)
    assert len(chat.requests) == 3 and decision.fallback and "HTTP 503" in (decision.fallback_reason or "")


def test_client_errors_are_not_retried() -> None:
    chat = FakeChat(400)
    with pytest.raises(LlmUnavailable, match="HTTP 400"):
        asyncio.run(chat.client(retries=3).chat([{"role": "user", "content": "hi"}]))
    assert len(chat.requests) == 1


def test_done_at_the_very_start_is_not_accepted(plan_model: AlfredPlanModel) -> None:
    chat = FakeChat("DONE", "DONE")
    assert _decide(chat, plan_model, _ctx()).fallback


