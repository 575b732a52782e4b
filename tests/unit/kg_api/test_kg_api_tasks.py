"""GET /v1/tasks (a dataset's tasks with their chains, paged) and GET /v1/plans (the same tasks as
plans) against a fake store: the contract, its 422s and 404, paging limits, and paging that visits
every task once. (Real Neo4j: tests/integration/kg_api.)"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from services.kg_api.app import create_app
from services.kg_api.deps import Runtime, get_runtime
from services.kg_api.routes import MAX_PLAN_PAGE, MAX_TASK_PAGE
from services.kg_api.schemas import PlanPage, TaskPage
from services.kg_api.settings import KgApiSettings

LOAD = {"uid": "load-1", "dataset": "alfred", "split": "train", "status": "complete",
        "finished_at": "2026-12-15T06:00:00Z"}


def _task(n: int, split: str = "train") -> dict[str, Any]:
    uid = f"alfred:{split}:pick_and_place_simple-Apple-None-Fridge-{n}/trial_T{n:04d}/ann0"
    return {"task": {"uid": uid, "dataset": "alfred", "split": split, "source_id": uid.split(":", 2)[2],
                     "text": f"put apple {n} in the fridge", "n_steps": 2, "scan": None,
                     "task_type": "pick_and_place_simple", "scene": f"FloorPlan{n}"},
            "chain": [{"i": 0, "text": "go to the counter", "action": "GotoLocation", "args": ["countertop"],
                       "event": "alfred:e:1"},
                      {"i": 1, "text": "pick up the apple", "action": "PickupObject", "args": ["apple"],
                       "event": "alfred:e:2"}]}


class FakeStore:
    """The two reads of the route, over rows held in memory, recording what it was asked."""

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        self.rows = sorted(rows, key=lambda r: r["task"]["uid"])
        self.asked: list[tuple[str, str, int]] = []

    async def task_page(self, prefix: str, after: str, limit: int) -> list[dict[str, Any]]:
        self.asked.append((prefix, after, limit))
        return [r for r in self.rows if r["task"]["uid"].startswith(prefix) and r["task"]["uid"] > after][:limit]

    async def plan_page(self, prefix: str, after: str, limit: int) -> list[dict[str, Any]]:
        """The rows PLAN_PAGE returns: the tasks' fields the plans carry, subgoals as [action, arg...]."""
        self.asked.append((prefix, after, limit))
        return [{"uid": r["task"]["uid"], "text": r["task"]["text"], "task_type": r["task"]["task_type"],
                 "scene": r["task"]["scene"], "plan": [[s["action"], *s["args"]] for s in r["chain"]]}
                for r in self.rows if r["task"]["uid"].startswith(prefix) and r["task"]["uid"] > after][:limit]

    async def latest_load(self) -> dict[str, Any] | None:
        return LOAD


@pytest.fixture
def store() -> FakeStore:
    return FakeStore([_task(n) for n in range(1, 8)] + [_task(99, split="valid_seen")])


def _client_of(store: FakeStore) -> TestClient:
    app = create_app(KgApiSettings(_env_file=None, api_key=None, cors_origins=[]))  # type: ignore[call-arg]
    runtime = Runtime(settings=app.state.settings, store=store, embedder=None, retriever=None,  # type: ignore[arg-type]
                      metrics=None, dimension=4)  # type: ignore[arg-type]

    async def fake_runtime() -> Runtime:
        return runtime

    app.dependency_overrides[get_runtime] = fake_runtime
    return TestClient(app)  # no lifespan: nothing but the fake store is used


@pytest.fixture
def client(store: FakeStore) -> Iterator[TestClient]:
    yield _client_of(store)


def test_pages_visit_every_task_of_the_split_once_in_uid_order(client: TestClient, store: FakeStore) -> None:
    seen: list[str] = []
    after: str | None = None
    pages = 0
    while True:
        params: dict[str, Any] = {"dataset": "alfred", "split": "train", "limit": 3}
        if after is not None:
            params["after"] = after
        r = client.get("/v1/tasks", params=params)
        assert r.status_code == 200, r.text
        page = TaskPage.model_validate(r.json())
        assert page.load is not None and page.load.uid == "load-1"
        seen += [t.uid for t in page.tasks]
        pages += 1
        if page.next is None:
            break
        after = page.next
    expected = [r["task"]["uid"] for r in store.rows if ":train:" in r["task"]["uid"]]
    assert seen == expected and pages == 3  # 3 + 3 + 1
    assert {prefix for prefix, _, _ in store.asked} == {"alfred:train:"}


def test_a_task_carries_its_type_scene_and_each_steps_own_subgoal(client: TestClient) -> None:
    body = client.get("/v1/tasks", params={"dataset": "alfred", "split": "valid_seen"}).json()
    (task,) = body["tasks"]
    assert task["task_type"] == "pick_and_place_simple" and task["scene"] == "FloorPlan99"
    assert [(s["i"], s["action"], s["args"]) for s in task["steps"]] == [
        (0, "GotoLocation", ["countertop"]), (1, "PickupObject", ["apple"])]
    assert body["next"] is None


@pytest.mark.parametrize(("params", "field"), [
    ({"split": "train"}, "dataset"),
    ({"dataset": "alfredo", "split": "train"}, "dataset"),
    ({"dataset": "alfred"}, "split"),
    ({"dataset": "alfred", "split": "train; MATCH (n) DETACH DELETE n"}, "split"),
    ({"dataset": "alfred", "split": "train", "limit": 0}, "limit"),
    ({"dataset": "alfred", "split": "train", "limit": "max+1"}, "limit"),
    ({"dataset": "alfred", "split": "train", "after": "x" * 2001}, "after"),
])
@pytest.mark.parametrize(("path", "largest"), [("/v1/tasks", MAX_TASK_PAGE), ("/v1/plans", MAX_PLAN_PAGE)])
def test_bad_queries_are_422_naming_the_field(client: TestClient, store: FakeStore, params: dict[str, Any],
                                              field: str, path: str, largest: int) -> None:
    if params.get("limit") == "max+1":
        params = {**params, "limit": largest + 1}
    r = client.get(path, params=params)
    assert r.status_code == 422, r.text
    error = r.json()["error"]
    named = [f["loc"][-1] for f in error.get("fields", [])] or [error["message"].split(":")[0].split(".")[-1]]
    assert field in named, error
    assert store.asked == []  # refused before the store is asked


def test_the_largest_page_is_accepted(client: TestClient, store: FakeStore) -> None:
    r = client.get("/v1/tasks", params={"dataset": "alfred", "split": "train", "limit": MAX_TASK_PAGE})
    assert r.status_code == 200 and len(r.json()["tasks"]) == 7 and r.json()["next"] is None
    assert store.asked[-1][2] == MAX_TASK_PAGE + 1  # one more than the page: whether there is a next


def test_a_split_without_tasks_is_404_but_a_page_past_the_end_is_empty(client: TestClient) -> None:
    r = client.get("/v1/tasks", params={"dataset": "alfred", "split": "valid_unseen"})
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
    assert "valid_unseen" in r.json()["error"]["message"]
    last = client.get("/v1/tasks", params={"dataset": "alfred", "split": "train", "after": "alfred:train:~"})
    assert last.status_code == 200 and last.json()["tasks"] == [] and last.json()["next"] is None


@pytest.mark.parametrize("path", ["/v1/tasks", "/v1/plans"])
def test_any_cursor_is_a_position_in_uid_order(client: TestClient, store: FakeStore, path: str) -> None:
    """Every string the schema allows is answered 200: one sorting before the split's uids gives the
    first page, one after them (another dataset's cursor, say) an empty page."""
    key = "tasks" if path == "/v1/tasks" else "plans"
    first = client.get(path, params={"dataset": "alfred", "split": "train"}).json()[key]
    for after, expected in (("", first), ("a", first), ("alfred:train", first), ("r2r:train:x", []),
                            ("\u00e9\u0000'}) MATCH (n) DETACH DELETE n //", [])):
        r = client.get(path, params={"dataset": "alfred", "split": "train", "after": after})
        assert r.status_code == 200, (after, r.text)
        assert r.json()[key] == expected and r.json()["next"] is None, after
    assert all(prefix == "alfred:train:" for prefix, _, _ in store.asked)


# --- GET /v1/plans ---

def test_plan_pages_visit_every_task_once_with_its_subgoals(client: TestClient, store: FakeStore) -> None:
    seen: list[str] = []
    after: str | None = None
    while True:
        params: dict[str, Any] = {"dataset": "alfred", "split": "train", "limit": 3}
        if after is not None:
            params["after"] = after
        r = client.get("/v1/plans", params=params)
        assert r.status_code == 200 and r.headers["content-type"] == "application/json", r.text
        page = PlanPage.model_validate(r.json())  # written without the response model: still its schema
        assert page.load is not None and page.load.uid == "load-1"
        seen += [p.uid for p in page.plans]
        assert all(p.plan == [["GotoLocation", "countertop"], ["PickupObject", "apple"]] for p in page.plans)
        if page.next is None:
            break
        after = page.next
    assert seen == [r["task"]["uid"] for r in store.rows if ":train:" in r["task"]["uid"]]


def test_the_largest_plan_page_is_accepted_and_an_empty_split_is_404(client: TestClient, store: FakeStore) -> None:
    r = client.get("/v1/plans", params={"dataset": "alfred", "split": "train", "limit": MAX_PLAN_PAGE})
    assert r.status_code == 200 and len(r.json()["plans"]) == 7 and r.json()["next"] is None
    assert store.asked[-1][2] == MAX_PLAN_PAGE + 1
    missing = client.get("/v1/plans", params={"dataset": "alfred", "split": "valid_unseen"})
    assert missing.status_code == 404 and "valid_unseen" in missing.json()["error"]["message"]
    (only,) = client.get("/v1/plans", params={"dataset": "alfred", "split": "valid_seen"}).json()["plans"]
    assert (only["task_type"], only["scene"]) == ("pick_and_place_simple", "FloorPlan99")


def test_the_hold_out_split_names_are_accepted() -> None:
    """train-fit / train-holdout (the tuning splits) carry a hyphen: the plan model must be readable from them."""
    client = _client_of(FakeStore([_task(n, split="train-fit") for n in range(1, 4)]))
    for path, key in (("/v1/plans", "plans"), ("/v1/tasks", "tasks")):
        r = client.get(path, params={"dataset": "alfred", "split": "train-fit"})
        assert r.status_code == 200, r.text
        assert len(r.json()[key]) == 3
