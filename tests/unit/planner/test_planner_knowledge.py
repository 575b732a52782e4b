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
