"""The plan model from kg_api's GET /v1/plans (a fake kg_api over HTTP): the same model as from the
examples themselves, rebuilt when the graph's latest load changes and only then, kept when kg_api is
down, and read again when a load ran while the pages were read; /readyz names the load."""

from __future__ import annotations

import asyncio
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from services.kg_api.client import AsyncKgApiClient, RetryPolicy
from services.planner.alfred.plan_model import AlfredPlanModel, PlanExample
from services.planner.alfred.source import GraphChanged, fetch_examples, load_plan_model
from services.planner.app import PlanKnowledge, chat_client, create_app
from services.planner.policies.kg import KgPolicy
from services.planner.settings import PlannerSettings, PolicyName
from tests.unit.planner.conftest import EXAMPLES


def _load(uid: str) -> dict[str, Any]:
    return {"uid": uid, "dataset": "alfred", "split": "train", "status": "complete", "finished_at": "2026-12-15"}


def _chain(n: int, ex: PlanExample) -> dict[str, Any]:
    uid = f"alfred:train:task-{n:03d}/trial/ann0"
    # A NoOp step is not part of a plan; the example has none.
    return {"uid": uid, "text": ex.text, "task_type": ex.task_type, "scene": ex.scene,
            "plan": [*([a, *args] for a, args in ex.plan), ["NoOp"]]}


class FakeKgApi:
    """GET /v1/plans over the given examples, paged; `load` is what the latest Load is."""

    def __init__(self, examples: list[PlanExample], load: str = "load-1") -> None:
        self.examples, self.load = examples, load
        self.down = False
        self.pages = 0
        self.change_after_first_page: str | None = None  # the load the graph has after the next page

    def handler(self, request: httpx.Request) -> httpx.Response:
        if self.down:
            raise httpx.ConnectError("down", request=request)
        if request.url.path == "/readyz":
            return httpx.Response(200, json={"status": "ready", "checks": {}})
        assert request.url.path == "/v1/plans", request.url.path
        params = request.url.params
        rows = [_chain(n, ex) for n, ex in enumerate(self.examples)]
        after, limit = params.get("after"), int(params["limit"])
        rows = [r for r in rows if after is None or r["uid"] > after][:limit]
        more = len([r for r in (_chain(n, ex) for n, ex in enumerate(self.examples))
                    if after is None or r["uid"] > after]) > limit
        body = {"plans": rows, "next": rows[-1]["uid"] if more else None, "load": _load(self.load)}
        self.pages += 1
        if self.change_after_first_page:  # a load finishes right after this page
            self.load, self.change_after_first_page = self.change_after_first_page, None
        return httpx.Response(200, json=body)

    def client(self) -> AsyncKgApiClient:
        return AsyncKgApiClient("http://kg.test", transport=httpx.MockTransport(self.handler),
                                retry=RetryPolicy(retries=0))


def _tables(model: AlfredPlanModel) -> tuple[Any, ...]:
    return (model.examples, model.vocabulary.names, dict(model.chain), dict(model.location), dict(model.fillers),
            dict(model.grounding.counts), dict(model.grounding.scene_counts), model.source_hits)


def test_the_model_from_kg_api_equals_the_model_from_the_examples() -> None:
    fake = FakeKgApi(EXAMPLES)
    loaded = asyncio.run(load_plan_model(fake.client(), "train", page_size=2))
    assert fake.pages == 3  # 6 examples, 2 a page (the last page has no next)
    assert _tables(loaded.model) == _tables(AlfredPlanModel.build(EXAMPLES))
    assert loaded.load is not None and loaded.load.uid == "load-1"
    assert "6 train plans from load load-1" in loaded.describe()


def test_a_load_during_the_read_is_noticed() -> None:
    fake = FakeKgApi(EXAMPLES)
    fake.change_after_first_page = "load-2"
    with pytest.raises(GraphChanged, match="load-1 -> load-2"):
        asyncio.run(fetch_examples(fake.client(), "train", page_size=2))
    fake.change_after_first_page = "load-3"
    loaded = asyncio.run(load_plan_model(fake.client(), "train", page_size=2))  # read again, consistent
    assert loaded.load is not None and loaded.load.uid == "load-3" and loaded.model.examples == 6


def _knowledge(fake: FakeKgApi) -> PlanKnowledge:
    settings = PlannerSettings(_env_file=None)  # type: ignore[call-arg]
    knowledge = PlanKnowledge(settings, fake.client(), chat_client(settings))
    knowledge.use(None)
    return knowledge


def _policy_model(knowledge: PlanKnowledge) -> AlfredPlanModel | None:
    assert knowledge.core is not None
    kg = knowledge.core.policies[PolicyName.KG]
    assert isinstance(kg, KgPolicy)
    return kg.plan_model


def test_a_changed_load_rebuilds_the_model_and_only_then() -> None:
    fake = FakeKgApi(EXAMPLES[:4])
    knowledge = _knowledge(fake)

    async def run() -> None:
        assert await knowledge.refresh()  # no model yet: built
        first = _policy_model(knowledge)
        assert first is not None and first.examples == 4 and knowledge.load_uid == "load-1"
        assert not await knowledge.refresh()  # same load: kept
        assert _policy_model(knowledge) is first
        fake.examples, fake.load = EXAMPLES, "load-2"  # the graph grew
        assert await knowledge.refresh()
        second = _policy_model(knowledge)
        assert second is not None and second is not first and second.examples == 6
        assert knowledge.load_uid == "load-2" and "load-2" in knowledge.status
        fake.down = True  # kg_api down: nothing changes
        assert not await knowledge.refresh()
        assert _policy_model(knowledge) is second and knowledge.load_uid == "load-2"

    asyncio.run(run())


def test_kg_api_down_at_start_leaves_no_model_and_a_later_refresh_builds_it() -> None:
    fake = FakeKgApi(EXAMPLES)
    fake.down = True
    knowledge = _knowledge(fake)

    async def run() -> None:
        await knowledge.load()
        assert _policy_model(knowledge) is None and knowledge.status.startswith("unavailable")
        fake.down = False
        assert await knowledge.refresh()
        model = _policy_model(knowledge)
        assert model is not None and model.examples == 6

    asyncio.run(run())


def test_readyz_names_the_load_the_knowledge_came_from(monkeypatch: pytest.MonkeyPatch) -> None:
    fake = FakeKgApi(EXAMPLES)
    monkeypatch.setattr("services.planner.app.kg_client", lambda settings: fake.client())
    settings = PlannerSettings(_env_file=None, knowledge_refresh_s=0)  # type: ignore[call-arg]
    with TestClient(create_app(settings)) as client:
        body = client.get("/readyz").json()
    assert body["checks"]["knowledge_load"] == "load-1"
    assert body["checks"]["plan_model"].startswith("ok (6 train plans from load load-1")
