"""The planner over real HTTP against a live kg_api over a real graph (a slice of the real data)."""

from __future__ import annotations

import httpx
import pytest

from services.planner.alfred.plan_model import AlfredPlanModel
from tests.integration.planner.planner_harness import fake_chat_app, serve, serve_planner

pytestmark = pytest.mark.integration

TASK = "Put a heated apple in the fridge."


def _plan_to_the_end(client: httpx.Client, body: dict, limit: int = 30) -> list[dict]:
    history: list[dict] = []
    for _ in range(limit):
        r = client.post("/v1/plan/next", json={**body, "history": history})
        assert r.status_code == 200, r.text
        answer = r.json()
        if answer["done"]:
            assert answer["subtask"] is None
            return history
        history.append(answer["subtask"])
    raise AssertionError(f"no end after {limit} steps: {history}")


@pytest.fixture(scope="module")
def planner_url(kg_url: str, plan_model: AlfredPlanModel):  # type: ignore[no-untyped-def]
    with serve_planner(kg_url, plan_model) as url:
        yield url


def test_ready_when_kg_api_answers(planner_url: str) -> None:
    r = httpx.get(f"{planner_url}/readyz")
    assert r.status_code == 200 and r.json()["checks"]["kg_api"] == "ok"


def test_kg_policy_plans_a_whole_alfred_task_from_the_graph(planner_url: str) -> None:
    with httpx.Client(base_url=planner_url, timeout=30) as client:
        first = client.post("/v1/plan/next", json={"task": TASK, "mode": "planS", "policy": "kg"}).json()
        # At the start L holds the first subtasks of similar train tasks, from the knowledge service.
        assert first["candidates"] and all(c["dataset"] == "alfred" for c in first["candidates"])
        assert first["subtask"]["action"] == "GotoLocation" and first["latency_ms"] > 0
        assert first["grounding"]["task_type"] == "pick_heat_then_place_in_recep"
        plan = _plan_to_the_end(client, {"task": TASK, "mode": "planS", "policy": "kg"})
    subgoals = [(s["action"], tuple(s["args"])) for s in plan]
    assert ("HeatObject", ("apple",)) in subgoals and subgoals[-1] == ("PutObject", ("apple", "fridge"))
    assert subgoals.index(("PickupObject", ("apple",))) < subgoals.index(("HeatObject", ("apple",)))


def test_plan_s_retrieves_only_its_dataset_and_plan_f_all(planner_url: str) -> None:
    history = [{"text": "Turn around and walk to the counter.", "action": "GotoLocation", "args": ["countertop"]}]
    with httpx.Client(base_url=planner_url, timeout=30) as client:
        separate = client.post("/v1/plan/next", json={"task": TASK, "mode": "planS", "history": history}).json()
        fused = client.post("/v1/plan/next", json={"task": TASK, "mode": "planF", "history": history, "k": 20}).json()
        direct = client.post("/v1/plan/next", json={"task": TASK, "mode": "planD", "history": history}).json()
    assert separate["candidates"] and {c["dataset"] for c in separate["candidates"]} == {"alfred"}
    assert fused["candidates"] and fused["mode"] == "planF"
    assert direct["candidates"] == [] and direct["subtask"]["action"] == "PickupObject"


def test_replan_gives_a_different_subtask_for_the_same_step(planner_url: str) -> None:
    body = {"task": TASK, "mode": "planS", "history": []}
    with httpx.Client(base_url=planner_url, timeout=30) as client:
        planned = client.post("/v1/plan/next", json=body).json()["subtask"]
        r = client.post("/v1/plan/replan", json={**body, "failed_subtask": planned, "reason": "r_below_threshold"})
    assert r.status_code == 200, r.text
    again = r.json()["subtask"]
    assert again is not None and (again["action"], again["args"]) != (planned["action"], planned["args"])


def test_llm_policy_against_a_local_openai_compatible_server(kg_url: str, plan_model: AlfredPlanModel) -> None:
    app, received = fake_chat_app()
    with serve(app, "fake LLM") as llm_url, serve_planner(kg_url, plan_model, llm_base_url=f"{llm_url}/v1",
                                                             llm_model="fake") as url:
        history = [{"text": "Walk to the counter.", "action": "GotoLocation", "args": ["countertop"]}]
        r = httpx.post(f"{url}/v1/plan/next", json={"task": TASK, "mode": "planS", "policy": "llm",
                                                    "history": history, "caption": "a kitchen"}, timeout=30)
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["policy"] == "llm" and not answer["fallback"]
    top = answer["candidates"][0]
    assert (answer["subtask"]["action"], answer["subtask"]["args"]) == (top["action"], top["args"])
    prompt = received[0]["messages"][-1]["content"]
    assert TASK in prompt and "a kitchen" in prompt and "Walk to the counter." in prompt and top["text"] in prompt


def test_llm_unusable_twice_falls_back_to_the_graph(kg_url: str, plan_model: AlfredPlanModel) -> None:
    app, received = fake_chat_app(garbage_first=2)
    with serve(app, "fake LLM") as llm_url, serve_planner(kg_url, plan_model, llm_base_url=f"{llm_url}/v1") as url:
        body = {"task": TASK, "mode": "planS", "policy": "llm"}
        r = httpx.post(f"{url}/v1/plan/next", json=body, timeout=30)
        kg = httpx.post(f"{url}/v1/plan/next", json={**body, "policy": "kg"}, timeout=30)
    answer = r.json()
    assert len(received) == 2 and answer["fallback"] and "unusable" in answer["fallback_reason"]
    assert answer["subtask"] == kg.json()["subtask"]


def test_kg_api_down_is_503(plan_model: AlfredPlanModel) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        dead = f"http://127.0.0.1:{s.getsockname()[1]}"
    with serve_planner(dead, plan_model, kg_api_retries=0) as url:
        r = httpx.post(f"{url}/v1/plan/next", json={"task": TASK, "mode": "planF"}, timeout=30)
        ready = httpx.get(f"{url}/readyz")
    assert r.status_code == 503 and r.json()["error"]["code"] == "kg_api_unavailable"
    assert ready.status_code == 503


def test_a_coarse_r2r_goal_is_expanded_with_the_similar_tasks_route_steps_from_the_graph(
        kg_url: str, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from services.kg_api.client import KgApiClient
    from services.planner.knowledge import similar_plan
    from services.planner.policies.nav_route import route_steps

    config = tmp_path / "route.toml"
    config.write_text("route_k = 5\nroute_steps = 1\n")
    with KgApiClient(kg_url) as kg:
        goals = [t.text for t in kg.tasks("r2r", "train", limit=40).tasks]
        expected = {}
        for goal in goals:  # the graph's own coarse goals, as an agent would be told one
            similar = [similar_plan(h) for h in kg.retrieve_start(goal, k=5, mode="separate", dataset="r2r",
                                                                  chains=True).hits]
            route = route_steps(goal, (goal,), similar, k=5, n_steps=1)
            if route:
                expected[goal] = route
    assert expected, "no goal of the slice has a similar task's step sharing a word with it"
    goal, route = next(iter(expected.items()))
    body = {"task": goal, "dataset": "r2r", "mode": "planS", "history": []}
    with serve_planner(kg_url, None, kg_policy_config=config) as url, httpx.Client(base_url=url, timeout=30) as c:
        first = c.post("/v1/plan/next", json=body).json()["subtask"]["text"]
        assert first == ", ".join([*route, goal.strip()])
        # It stands for the goal's one piece: with it done, the plan is done.
        after = c.post("/v1/plan/next", json={**body, "history": [{"text": first}], "last_subtask": {"text": first}})
        assert after.json()["done"]
    with serve_planner(kg_url, None) as url, httpx.Client(base_url=url, timeout=30) as c:
        assert c.post("/v1/plan/next", json=body).json()["subtask"]["text"] == goal.strip()  # route_k 0: as said
