"""Retrieval through the kg_api client: mode mapping, planD asks nothing, the evaluation's cache."""

from __future__ import annotations

import asyncio
import json

import httpx

from kg_schema.graph import Dataset
from services.kg_api.client import AsyncKgApiClient
from services.planner.knowledge import Knowledge, RetrievalQuery
from services.planner.schemas import PlanMode

EVENT = {"uid": "e", "text": "pick up the apple", "dataset": "alfred", "action": "PickupObject", "args": ["apple"]}
HIT = {"event": {**EVENT, "uid": "q", "text": "go to the counter"}, "score": 0.9,
       "successors": [{"event": EVENT, "count": 2, "probability": 1.0}]}


class FakeKgApi:
    def __init__(self) -> None:
        self.bodies: list[tuple[str, dict]] = []

    def handler(self, request: httpx.Request) -> httpx.Response:
        body = json.loads(request.content)
        self.bodies.append((request.url.path, body))
        if request.url.path == "/v1/retrieve/batch":
            return httpx.Response(200, json={"results": [{"hits": [HIT]} for _ in body["queries"]]})
        return httpx.Response(200, json={"hits": [HIT]})

    def knowledge(self, cache_size: int = 0) -> Knowledge:
        client = AsyncKgApiClient("http://kg.test", transport=httpx.MockTransport(self.handler))
        return Knowledge(client, cache_size=cache_size)


def _q(text: str, mode: PlanMode) -> RetrievalQuery:
    return RetrievalQuery(text=text, start=False, k=5, mode=mode, dataset=Dataset.ALFRED)


def test_plan_s_is_separate_on_the_dataset_plan_f_fused_plan_d_nothing() -> None:
    fake = FakeKgApi()
    knowledge = fake.knowledge()
    found = asyncio.run(knowledge.candidates(_q("go to the counter", PlanMode.PLAN_S)))
    asyncio.run(knowledge.candidates(_q("go to the counter", PlanMode.PLAN_F)))
    assert asyncio.run(knowledge.candidates(_q("go to the counter", PlanMode.PLAN_D))) == []
    assert [(b["mode"], b.get("dataset")) for _, b in fake.bodies] == [("separate", "alfred"), ("fused", None)]
    assert found[0].args == ["apple"] and found[0].via == "go to the counter"


def test_without_a_cache_every_call_asks_the_service() -> None:
    fake = FakeKgApi()
    knowledge = fake.knowledge()
    for _ in range(3):
        asyncio.run(knowledge.candidates(_q("go to the counter", PlanMode.PLAN_S)))
    assert len(fake.bodies) == 3


def test_prefetch_batches_and_the_cache_answers_afterwards() -> None:
    fake = FakeKgApi()
    knowledge = fake.knowledge(cache_size=10)
    queries = [_q(f"step {i}", PlanMode.PLAN_S) for i in range(4)]

    async def run() -> None:
        await knowledge.prefetch([*queries, queries[0]])
        for q in queries:
            await knowledge.candidates(q)

    asyncio.run(run())
    assert [path for path, _ in fake.bodies] == ["/v1/retrieve/batch"]
    assert len(fake.bodies[0][1]["queries"]) == 4


def _task(uid: str, dataset: str, steps: list[tuple[str, str | None]], score: float) -> dict:
    chain = [{"i": i, "text": t, "action": a, "args": [] if a else None, "event": f"{uid}-{i}"}
             for i, (t, a) in enumerate(steps)]
    return {"task": {"uid": uid, "dataset": dataset, "split": "train", "source_id": uid, "text": uid,
                     "n_steps": len(steps)}, "score": score, "first": None, "chain": chain}


class FakeStarts(FakeKgApi):
    def handler(self, request: httpx.Request) -> httpx.Response:
        body = json.loads(request.content)
        self.bodies.append((request.url.path, body))
        if request.url.path == "/v1/retrieve/start":
            return httpx.Response(200, json={"hits": [
                _task("r2r-task", "r2r", [("Go down the stairs", None), ("Wait on the landing", None)], 0.9),
                _task("alfred-task", "alfred", [("go to the sink", "GotoLocation")], 0.8)]})
        return httpx.Response(200, json={"hits": [HIT]})


def test_similar_navigation_tasks_come_with_their_steps_and_alfreds_with_their_subgoals() -> None:
    fake = FakeStarts()
    knowledge = fake.knowledge()
    nav = asyncio.run(knowledge.similar("stop on the landing", 5, PlanMode.PLAN_F, Dataset.R2R))
    # Fused, an ALFRED task is no route: left out of a navigation plan's similar tasks.
    assert [(p.text, p.steps, p.dataset) for p in nav] == [
        ("r2r-task", ("Go down the stairs", "Wait on the landing"), "r2r")]
    alfred = asyncio.run(knowledge.similar("wash the mug", 5, PlanMode.PLAN_F, Dataset.ALFRED))
    assert [(p.text, p.plan) for p in alfred] == [("alfred-task", (("GotoLocation", ()),))]
    assert asyncio.run(knowledge.similar("stop on the landing", 5, PlanMode.PLAN_D, Dataset.R2R)) == ()
    assert [b["chains"] for path, b in fake.bodies if path == "/v1/retrieve/start"] == [True, True]


def test_navigation_reads_similar_tasks_at_its_start_only_and_alfred_on_every_step() -> None:
    from services.planner.core import PlannerCore
    from services.planner.schemas import PlanRequest, ReplanRequest

    core = PlannerCore(FakeStarts().knowledge(), {}, chain_k=20, route_k=5)
    start = PlanRequest(task="stop on the landing", dataset="r2r", mode="planF")
    later = PlanRequest(task="stop on the landing", dataset="r2r", mode="planF", history=[{"text": "go"}],
                        last_subtask={"text": "go"})
    replan = ReplanRequest(task="stop on the landing", dataset="r2r", mode="planF", failed_subtask={"text": "go"},
                           reason="r_below_threshold")
    assert [core.similar_k(r) for r in (start, later, replan)] == [5, 0, 0]
    alfred = PlanRequest(task="wash the mug", dataset="alfred", mode="planS", history=[{"text": "go"}],
                         last_subtask={"text": "go"})
    assert core.similar_k(alfred) == 20
