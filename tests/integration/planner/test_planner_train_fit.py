"""The tuning split end to end (docs/evaluation.md, "Hold-out"): a slice of ALFRED `train-fit` loaded
by the real ingest into the real Neo4j next to the package's train slice, read back over kg_api's
GET /v1/plans?split=train-fit, and the plan model the evaluation builds from it (`--train-split
train-fit`) equal to the one built from the same records read directly."""

from __future__ import annotations

import asyncio
from typing import Any

import httpx
import neo4j
import pytest

from kg_schema.graph import Dataset, task_uid
from kg_schema.settings import EmbeddingConfig
from kg_schema.splits import TRAIN_FIT, alfred_carved_split
from services.ingest.pipeline import ingest
from services.ingest.readers import read_dataset
from services.kg_api.client import AsyncKgApiClient
from services.kg_api.schemas import PlanPage
from services.planner.alfred.source import load_plan_model
from tests.conftest import DATA_DIR, Neo4jServer
from tests.integration.planner.planner_harness import model_tables, plan_model_from_records

pytestmark = pytest.mark.integration
FIT_LIMIT = 60  # train-fit annotations: a few trajectories of several task types


@pytest.fixture(scope="module")
def fit_url(kg_url: str, session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> str:
    """The package's graph with a train-fit load added (the train tasks are left as they are)."""
    emb = EmbeddingConfig(_env_file=None)  # type: ignore[call-arg]
    ingest(session_driver, neo4j_server.database, DATA_DIR, [Dataset.ALFRED], "train-fit", emb,
           limit=FIT_LIMIT, progress=False)
    return kg_url


def _pages(url: str, split: str, limit: int) -> list[dict[str, Any]]:
    plans: list[dict[str, Any]] = []
    params: dict[str, Any] = {"dataset": "alfred", "split": split, "limit": limit}
    while True:
        r = httpx.get(f"{url}/v1/plans", params=params, timeout=30)
        assert r.status_code == 200, r.text
        page = PlanPage.model_validate(r.json())
        plans += [p.model_dump() for p in page.plans]
        assert page.load is not None and page.load.split == "train-fit"  # the latest load is the one just made
        if page.next is None:
            return plans
        params["after"] = page.next


def test_plans_of_the_train_fit_split_are_its_records_and_nothing_else(fit_url: str) -> None:
    records, _ = read_dataset(Dataset.ALFRED, DATA_DIR, "train-fit", limit=FIT_LIMIT)
    by_uid = {task_uid(Dataset.ALFRED, "train-fit", r.source_id): r for r in records}
    plans = _pages(fit_url, "train-fit", limit=7)  # several pages
    assert [p["uid"] for p in plans] == sorted(by_uid)
    for plan in plans:
        record = by_uid[plan["uid"]]
        assert alfred_carved_split(record.source_id.rsplit("/", 1)[0]) == TRAIN_FIT  # <task folder>/<trial folder>
        assert (plan["text"], plan["task_type"], plan["scene"]) == (record.text, record.task_type, record.scene)
        assert plan["plan"] == [[s.action, *(s.args or ())] for s in record.subtasks if s.action]
    # The hold-out was never loaded, and the train split is still the package's own.
    assert httpx.get(f"{fit_url}/v1/plans", params={"dataset": "alfred", "split": "train-holdout"},
                     timeout=30).status_code == 404
    train = httpx.get(f"{fit_url}/v1/plans", params={"dataset": "alfred", "split": "train", "limit": 1000},
                      timeout=30).json()["plans"]
    assert train and all(p["uid"].startswith("alfred:train:") for p in train)


def test_the_train_fit_plan_model_from_kg_api_equals_the_one_from_its_records(fit_url: str) -> None:
    async def from_graph() -> Any:
        async with AsyncKgApiClient(fit_url, timeout=60) as client:
            return await load_plan_model(client, "train-fit", page_size=16)

    loaded = asyncio.run(from_graph())
    assert loaded.split == "train-fit" and loaded.load is not None and loaded.load.split == "train-fit"
    assert loaded.model.examples == FIT_LIMIT
    assert model_tables(loaded.model) == model_tables(plan_model_from_records("train-fit", limit=FIT_LIMIT))
