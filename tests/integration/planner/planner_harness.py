"""Helpers of the planner integration tests: a graph built by the real ingest from a slice of the real
data, the real kg_api and planner apps (and a fake OpenAI-compatible chat server) served by uvicorn
on free ports, all talking real HTTP."""

from __future__ import annotations

import re
from contextlib import AbstractContextManager
from typing import Any

import neo4j
from fastapi import FastAPI, Request

from bench.harness import serve_app_in_thread
from kg_schema.graph import Dataset
from kg_schema.records import TaskRecord
from kg_schema.settings import EmbeddingConfig
from services.ingest.pipeline import ingest
from services.ingest.readers import read_dataset
from services.kg_api.app import create_app as create_kg_api
from services.kg_api.settings import KgApiSettings
from services.planner.alfred.plan_model import AlfredPlanModel, PlanExample
from services.planner.app import create_app as create_planner
from services.planner.settings import PlannerSettings
from tests.conftest import DATA_DIR, Neo4jServer

ALFRED_LIMIT = 150  # train annotations in the graph: ~50 trajectories, several task types
R2R_LIMIT = 30      # so that fused retrieval (planF) has another dataset to mix in


def build_graph(driver: neo4j.Driver, database: str) -> None:
    emb = EmbeddingConfig(_env_file=None)  # type: ignore[call-arg]
    ingest(driver, database, DATA_DIR, [Dataset.ALFRED], "train", emb, limit=ALFRED_LIMIT, progress=False)
    ingest(driver, database, DATA_DIR, [Dataset.R2R], "train", emb, limit=R2R_LIMIT, progress=False)


def example_of_record(record: TaskRecord) -> PlanExample:
    """A train record as a plan example, read directly (not through the graph): the reference the
    graph's chains are compared with."""
    return PlanExample.of(record.text, record.task_type, ((s.action, s.args) for s in record.subtasks), record.scene)


def plan_model_from_records(split: str = "train", limit: int | None = None) -> AlfredPlanModel:
    records, _ = read_dataset(Dataset.ALFRED, DATA_DIR, split, limit=limit)
    return AlfredPlanModel.build(example_of_record(r) for r in records)


def model_tables(model: AlfredPlanModel) -> tuple[Any, ...]:
    """Every count table of a plan model, for comparing two builds."""
    return (model.examples, model.vocabulary.names, dict(model.chain), dict(model.location), dict(model.fillers),
            dict(model.grounding.counts), dict(model.grounding.scene_counts), model.source_hits, dict(model.landmarks))


def kg_api_settings(server: Neo4jServer) -> KgApiSettings:
    return KgApiSettings(_env_file=None, neo4j_uri=server.uri, neo4j_user=server.user,  # type: ignore[call-arg]
                         neo4j_password=server.password, neo4j_database=server.database, api_key=None,
                         cors_origins=[])


def planner_settings(kg_url: str, **overrides: Any) -> PlannerSettings:
    values: dict[str, Any] = {"kg_api_url": kg_url, "plan_model": False, **overrides}
    return PlannerSettings(_env_file=None, **values)  # type: ignore[call-arg]


def serve(app: FastAPI, name: str) -> AbstractContextManager[str]:
    """`app` under uvicorn in a thread on a free port; yields its base URL."""
    # 180 s: kg_api's first start loads the embedding model.
    return serve_app_in_thread(app, timeout_s=180, what=name)


def serve_kg_api(server: Neo4jServer) -> Any:
    return serve(create_kg_api(kg_api_settings(server)), "kg_api")


def serve_planner(kg_url: str, plan_model: AlfredPlanModel | None, **overrides: Any) -> Any:
    return serve(create_planner(planner_settings(kg_url, **overrides), plan_model=plan_model), "planner")


_CANDIDATE = re.compile(r"^- after .*?: (\w+\([^)]*\)) \| (.*) \(seen \d+ times\)$", re.MULTILINE)


def fake_chat_app(garbage_first: int = 0) -> tuple[FastAPI, list[dict[str, Any]]]:
    """An OpenAI-compatible /v1/chat/completions that answers the first knowledge-graph candidate of
    the prompt in the asked format (DONE when the prompt lists none); its first `garbage_first`
    answers are unusable. Returns the app and the list of request bodies it received."""
    app = FastAPI()
    received: list[dict[str, Any]] = []

    @app.post("/v1/chat/completions")
    async def completions(request: Request) -> dict[str, Any]:
        body = await request.json()
        received.append(body)
        m = _CANDIDATE.search(body["messages"][-1]["content"])
        if len(received) <= garbage_first:
            content = "I would rather not say."
        else:
            content = f"SUBGOAL: {m.group(1)} | {m.group(2)}" if m else "DONE"
        return {"id": "x", "object": "chat.completion", "model": body["model"],
                "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
                             "finish_reason": "stop"}]}

    return app, received
