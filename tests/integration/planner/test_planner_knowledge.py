"""The planner's knowledge comes from the graph over kg_api, against a real kg_api over a
real Neo4j built by the real ingest from a slice of ALFRED (and R2R) train:
- the plan model built from kg_api's GET /v1/tasks equals the one built from the same records read
  directly from the dataset files (same tables, same plans);
- `eventkg serve planner` starts with no dataset setting, directory or mount, its /readyz names the
  load its knowledge came from, and when a new load grows the graph it rebuilds from it."""

from __future__ import annotations

import asyncio
import sys
import time
from typing import Any

import httpx
import neo4j
import pytest

from bench.harness import child_env, serve_subprocess
from kg_schema.graph import Dataset
from kg_schema.paths import PROJECT_ROOT
from kg_schema.settings import EmbeddingConfig
from services.ingest.pipeline import ingest
from services.kg_api.client import AsyncKgApiClient
from services.neo4j_local.server import free_port
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.source import load_plan_model
from tests.conftest import DATA_DIR, Neo4jServer
from tests.integration.planner.planner_harness import ALFRED_LIMIT, model_tables, plan_model_from_records

pytestmark = pytest.mark.integration


def _rollout(model: AlfredPlanModel, goal: str, scene: str | None) -> list[Any]:
    frame, history = model.ground(goal, scene), []
    for _ in range(20):
        proposals = model.propose(frame, history, scene)
        if not proposals or proposals[0].subgoal is None:
            break
        history.append(proposals[0].subgoal)
    return history


def _graph_tasks(driver: neo4j.Driver, database: str) -> int:
    rows = driver.execute_query("MATCH (t:AlfredTask {split: 'train'}) RETURN count(t) AS n", database_=database)[0]
    return int(rows[0]["n"])


def _latest_load(driver: neo4j.Driver, database: str) -> str:
    rows = driver.execute_query("MATCH (l:Load) RETURN l.uid AS uid ORDER BY l.started_at DESC LIMIT 1",
                                database_=database)[0]
    return str(rows[0]["uid"])


def test_the_plan_model_from_kg_api_equals_the_one_from_the_records(kg_url: str) -> None:
    async def from_graph() -> AlfredPlanModel:
        async with AsyncKgApiClient(kg_url, timeout=60) as client:
            return (await load_plan_model(client, "train", page_size=40)).model  # several pages

    graph = asyncio.run(from_graph())
    records = plan_model_from_records("train", limit=ALFRED_LIMIT)
    assert graph.examples == ALFRED_LIMIT
    assert model_tables(graph) == model_tables(records)
    goals = ["Put a heated apple in the fridge.", "Place a clean knife on the counter.",
             "Put two pencils in the drawer.", "Look at the alarm clock under the lamp."]
    for goal in goals:
        for scene in (None, "FloorPlan1"):
            assert _rollout(graph, goal, scene) == _rollout(records, goal, scene), (goal, scene)


def _ready(url: str) -> dict[str, Any]:
    body: dict[str, Any] = httpx.get(f"{url}/readyz", timeout=10).json()
    return body


def test_the_planner_starts_from_kg_api_alone_and_follows_a_new_load(
        kg_url: str, session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> None:
    port = free_port()
    # No dataset setting exists any more; the data variables point nowhere, so nothing could be read.
    env = child_env(EVENTKG_KG_API_URL=kg_url, EVENTKG_KNOWLEDGE_REFRESH_S="0.5", EVENTKG_PLAN_MODEL="true",
                    EVENTKG_ALFRED_DATA_DIR="/nonexistent", EVENTKG_DATA_DIR="/nonexistent",
                    EVENTKG_TEST_DATA="/nonexistent", PYTHONPATH=str(PROJECT_ROOT))
    argv = [sys.executable, "-m", "cli", "serve", "planner", "--port", str(port)]
    with serve_subprocess(argv, port, env=env, ready_path="/readyz", timeout_s=180, what="planner") as url:
        checks = _ready(url)["checks"]
        before = _latest_load(session_driver, neo4j_server.database)
        n_before = _graph_tasks(session_driver, neo4j_server.database)
        assert checks["knowledge_load"] == before
        assert checks["plan_model"].startswith(f"ok ({n_before} train plans from load {before}")
        answer = httpx.post(f"{url}/v1/plan/next", timeout=30,
                            json={"task": "Put a heated apple in the fridge.", "mode": "planS"}).json()
        assert answer["subtask"]["action"] == "GotoLocation"
        assert answer["grounding"]["task_type"] == "pick_heat_then_place_in_recep"

        # The graph grows: a load of more ALFRED train tasks (the same ingest, a larger slice).
        emb = EmbeddingConfig(_env_file=None)  # type: ignore[call-arg]
        ingest(session_driver, neo4j_server.database, DATA_DIR, [Dataset.ALFRED], "train", emb,
               limit=ALFRED_LIMIT + 20, progress=False)
        after = _latest_load(session_driver, neo4j_server.database)
        n_after = _graph_tasks(session_driver, neo4j_server.database)
        assert after != before and n_after > n_before
        # The planner may have seen the load while it ran (and rebuilt then); once it is complete the
        # model is rebuilt from the grown graph.
        expected = f"ok ({n_after} train plans from load {after} (complete"
        deadline = time.monotonic() + 120  # a bound on the wait, not a measured duration
        while not _ready(url)["checks"]["plan_model"].startswith(expected):
            assert time.monotonic() < deadline, _ready(url)
            time.sleep(0.5)
        assert _ready(url)["checks"]["knowledge_load"] == after
