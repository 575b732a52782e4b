"""Browsing and operational routes against the real app: events, tasks, concepts, stats, health."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING
from urllib.parse import quote

import httpx
import pytest

from kg_schema.graph import Dataset, event_label, task_label, vector_index_names
from services.ingest.readers import read_all
from services.kg_api.schemas import PlanPage
from tests.conftest import DATA_DIR, EMBEDDING_DIM
from tests.integration.kg_api.kg_api_harness import LIMIT

if TYPE_CHECKING:
    from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration


def get(base_url: str, path: str, **params: str | int) -> httpx.Response:
    return httpx.get(base_url + path, params=params, timeout=30)


@pytest.mark.parametrize("dataset", [d.value for d in Dataset])
def test_event_with_its_true_successors_and_predecessors(
        base_url: str, kg_graph: GraphTruth, dataset: str) -> None:
    for event in kg_graph.busiest_events(dataset, n=2):
        r = get(base_url, f"/v1/events/{quote(event['uid'], safe='')}", limit=3)
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["event"]["uid"] == event["uid"] and body["event"]["text"] == event["text"]
        assert body["event"]["dataset"] == dataset
        expected = kg_graph.successors(event["uid"])
        assert [(s["event"]["uid"], s["count"]) for s in body["successors"]] == expected[:3]
        total = sum(n for _, n in expected)
        assert [s["probability"] for s in body["successors"]] == pytest.approx([n / total for _, n in expected[:3]])
        preds = kg_graph.predecessors(event["uid"])
        assert [(p["event"]["uid"], p["count"]) for p in body["predecessors"]] == preds[:3]
        for p in body["predecessors"]:
            assert p["probability"] == pytest.approx(p["count"] / kg_graph.out_total(p["event"]["uid"]))
        # frequency = how many steps are this event
        n_steps = kg_graph.count(f"MATCH (:Task)-[s:STEP]->(:Event {{uid: '{event['uid']}'}}) RETURN count(s) AS n")
        assert body["event"]["frequency"] == n_steps


def test_alfred_events_carry_the_structured_subgoal(base_url: str, kg_graph: GraphTruth) -> None:
    event = kg_graph.busiest_events("alfred", n=1)[0]
    body = get(base_url, f"/v1/events/{quote(event['uid'], safe='')}").json()
    assert body["event"]["action"] and isinstance(body["event"]["args"], list)
    assert body["event"]["concept"]


@pytest.mark.parametrize("dataset", [d.value for d in Dataset])
def test_task_returns_its_ordered_sequence(base_url: str, kg_graph: GraphTruth, dataset: str) -> None:
    for task in kg_graph.tasks(dataset, n=3):
        r = get(base_url, f"/v1/tasks/{quote(task['uid'], safe='')}")
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["task"]["uid"] == task["uid"] and body["task"]["text"] == task["text"]
        assert [(s["i"], s["text"], s["event"]["uid"]) for s in body["steps"]] == kg_graph.sequence(task["uid"])
        assert body["task"]["n_steps"] == len(body["steps"])
        if dataset == "alfred":
            assert body["task"]["task_type"]
        else:
            assert body["task"]["scan"]


@pytest.mark.parametrize("dataset", [d.value for d in Dataset])
def test_concept_next_is_the_conceptualised_successor_distribution(
        base_url: str, kg_graph: GraphTruth, dataset: str) -> None:
    concept = kg_graph.busiest_concept(dataset)
    r = get(base_url, f"/v1/concepts/{quote(concept['key'], safe='')}/next", dataset=dataset, limit=1000)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["concept"]["uid"] == concept["uid"] and body["concept"]["key"] == concept["key"]
    expected = kg_graph.concept_successors(concept["uid"])
    assert [(s["concept"]["uid"], s["count"]) for s in body["successors"]] == expected
    assert body["out_count"] == sum(n for _, n in expected)
    assert sum(s["probability"] for s in body["successors"]) == pytest.approx(1.0)
    cut = get(base_url, f"/v1/concepts/{quote(concept['key'], safe='')}/next", dataset=dataset, limit=1).json()
    assert [(s["concept"]["uid"], s["count"]) for s in cut["successors"]] == expected[:1]


def test_stats_counts_equal_the_graph_and_the_source_records(base_url: str, kg_graph: GraphTruth) -> None:
    r = get(base_url, "/v1/stats")
    assert r.status_code == 200, r.text
    stats = r.json()
    for label in ["Task", "Event", "Concept", "Load"] + [f(d) for d in Dataset for f in (task_label, event_label)]:
        assert stats["labels"][label] == kg_graph.count(f"MATCH (n:{label}) RETURN count(n) AS n"), label
    assert stats["relationships"]["STEP"] == kg_graph.count("MATCH ()-[r:STEP]->() RETURN count(r) AS n")
    assert stats["relationships"]["IS_A"] == kg_graph.count("MATCH ()-[r:IS_A]->() RETURN count(r) AS n")
    # NEXT: one relationship per distinct consecutive pair of STEPs, events and concepts apart.
    assert stats["relationships"]["NEXT_EVENT"] == kg_graph.count(
        "MATCH (t:Task)-[a:STEP]->(x:Event), (t)-[b:STEP]->(y:Event) WHERE b.i = a.i + 1 "
        "RETURN count(DISTINCT [x.uid, y.uid]) AS n")
    assert stats["relationships"]["NEXT_CONCEPT"] == kg_graph.count(
        "MATCH (t:Task)-[a:STEP]->(:Event)-[:IS_A]->(x), (t)-[b:STEP]->(:Event)-[:IS_A]->(y) "
        "WHERE b.i = a.i + 1 RETURN count(DISTINCT [x.uid, y.uid]) AS n")
    assert stats["model"]["dimension"] == EMBEDDING_DIM == stats["model"]["index_dimension"]
    assert stats["model"]["graph_model"] == stats["model"]["name"]
    # the provenance eval plan's leak guard reads: every Load, with its dataset and split
    assert len(stats["loads"]) == kg_graph.count("MATCH (l:Load) RETURN count(l) AS n") >= len(Dataset)
    assert {(ld["dataset"], ld["split"]) for ld in stats["loads"]} == {(d.value, "train") for d in Dataset}
    assert all(ld["uid"].startswith(f"{ld['dataset']}:train:") for ld in stats["loads"])
    for d in Dataset:
        records, _ = read_all(d, DATA_DIR, "train", limit=50)
        ds = stats["datasets"][d.value]
        assert ds["tasks"] == len({r.source_id for r in records})
        assert ds["events"] == kg_graph.count(f"MATCH (e:{event_label(d)}) RETURN count(e) AS n")
        n_actions = [s.n_actions for r in records for s in r.subtasks if s.n_actions is not None]
        assert ds["d_avg"] == pytest.approx(sum(n_actions) / len(n_actions), rel=1e-6)
        assert ds["mean_steps"] == pytest.approx(sum(len(r.subtasks) for r in records) / len(records), rel=1e-6)
    assert stats["datasets"]["alfred"]["d_avg"] > stats["datasets"]["r2r"]["d_avg"]


def test_healthz_readyz_metrics(base_url: str, kg_graph: GraphTruth) -> None:
    assert get(base_url, "/healthz").json() == {"status": "ok"}
    ready = get(base_url, "/readyz")
    assert ready.status_code == 200, ready.text
    checks = ready.json()["checks"]
    assert {f"index {name}" for name in vector_index_names()} <= set(checks)
    assert set(checks.values()) == {"ok"}
    text = kg_graph.busiest_events("r2r", n=1)[0]["text"]
    novel = "walk past the piano and wait by the second door on the left"
    for query in (text, novel, novel):
        assert httpx.post(base_url + "/v1/retrieve", json={"text": query}, timeout=30).status_code == 200
    get(base_url, "/v1/events/nope")
    metrics = get(base_url, "/metrics")
    assert metrics.status_code == 200 and metrics.headers["content-type"].startswith("text/plain")
    body = metrics.text
    assert 'kg_api_requests_total{method="POST",route="/v1/retrieve",status="200"}' in body
    assert 'kg_api_requests_total{method="GET",route="/v1/events/{uid}",status="404"}' in body
    assert "kg_api_request_duration_seconds_bucket" in body
    assert "kg_api_embedding_batch_size_bucket" in body
    # an event's own text is searched with its stored embedding (once the event texts are loaded;
    # before that it is embedded); a novel text is embedded by the model, then served from the cache
    assert re.search(r'kg_api_embedding_texts_total\{source="(stored|model)"\}', body)
    assert 'kg_api_embedding_texts_total{source="model"}' in body
    assert 'kg_api_embedding_texts_total{source="cache"}' in body


# --- GET /v1/tasks: a split's tasks with their chains (the planner's examples) ---

def _all_pages(base_url: str, dataset: str, limit: int) -> tuple[list[dict], int, set[str]]:
    tasks: list[dict] = []
    pages, loads = 0, set()
    params: dict[str, str | int] = {"dataset": dataset, "split": "train", "limit": limit}
    while True:
        r = get(base_url, "/v1/tasks", **params)
        assert r.status_code == 200, r.text
        body = r.json()
        tasks += body["tasks"]
        loads.add(body["load"]["uid"])
        pages += 1
        if body["next"] is None:
            return tasks, pages, loads
        params["after"] = body["next"]


@pytest.mark.parametrize("dataset", [d.value for d in Dataset])
def test_task_pages_hold_every_task_once_with_the_records_own_subgoals(
        base_url: str, kg_graph: GraphTruth, dataset: str) -> None:
    tasks, pages, loads = _all_pages(base_url, dataset, limit=7)
    uids = [t["uid"] for t in tasks]
    truth = kg_graph.rows("MATCH (t:Task {dataset: $d, split: 'train'}) RETURN t.uid AS uid ORDER BY uid", d=dataset)
    assert uids == [r["uid"] for r in truth] and len(set(uids)) == len(uids)
    assert pages == -(-len(uids) // 7)  # the last page says it is the last: no empty page after it
    latest = kg_graph.rows("MATCH (l:Load) RETURN l.uid AS uid ORDER BY l.started_at DESC LIMIT 1")[0]["uid"]
    assert loads == {latest}
    for t in tasks[:20]:
        assert [(s["i"], s["text"], s["event"]) for s in t["steps"]] == kg_graph.sequence(t["uid"])
    if dataset != "alfred":
        return
    # Each step carries its own record's subgoal (not its deduplicated event's), the task its type and scene.
    records = {f"{r.dataset.value}:{r.split}:{r.source_id}": r for r in read_all(Dataset.ALFRED, DATA_DIR, "train",
                                                                               limit=LIMIT)[0]}
    assert set(records) == set(uids)
    by_uid = {t["uid"]: t for t in tasks}
    for uid, record in records.items():
        task = by_uid[uid]
        assert [(s["action"], tuple(s["args"] or ())) for s in task["steps"]] == \
            [(s.action, tuple(s.args or ())) for s in record.subtasks]
        assert task["task_type"] == record.task_type and task["scene"] == record.scene
        assert task["scene"] is not None and task["scene"].startswith("FloorPlan")


def test_task_pages_refuse_bad_queries_and_an_empty_split_is_404(base_url: str, kg_graph: GraphTruth) -> None:
    assert get(base_url, "/v1/tasks", dataset="alfred", split="valid_unseen").status_code == 404
    assert get(base_url, "/v1/tasks", dataset="alfred", split="train", limit=5001).status_code == 422
    assert get(base_url, "/v1/tasks", dataset="alfred", split="train", after="x" * 2001).status_code == 422
    foreign = get(base_url, "/v1/tasks", dataset="alfred", split="train", after="r2r:train:x")  # past the split
    assert foreign.status_code == 200 and foreign.json()["tasks"] == [] and foreign.json()["next"] is None


# --- GET /v1/plans: the same tasks, light (what a plan model counts) ---

def _all_plan_pages(base_url: str, dataset: str, limit: int) -> tuple[list[dict], int]:
    plans: list[dict] = []
    pages = 0
    params: dict[str, str | int] = {"dataset": dataset, "split": "train", "limit": limit}
    while True:
        r = get(base_url, "/v1/plans", **params)
        assert r.status_code == 200, r.text
        body = PlanPage.model_validate(r.json()).model_dump()  # the served JSON holds its schema
        plans += body["plans"]
        pages += 1
        if body["next"] is None:
            return plans, pages
        params["after"] = body["next"]


@pytest.mark.parametrize("dataset", [d.value for d in Dataset])
def test_plan_pages_are_the_task_pages_subgoals(base_url: str, kg_graph: GraphTruth, dataset: str) -> None:
    tasks, _, _ = _all_pages(base_url, dataset, limit=1000)
    plans, pages = _all_plan_pages(base_url, dataset, limit=7)
    assert [p["uid"] for p in plans] == [t["uid"] for t in tasks]
    assert pages == -(-len(plans) // 7)
    for plan, task in zip(plans, tasks, strict=True):
        assert (plan["text"], plan["task_type"], plan["scene"]) == (task["text"], task["task_type"], task["scene"])
        # Steps without a subgoal (R2R, REVERIE) are left out; ALFRED's NoOp is a subgoal like another.
        assert plan["plan"] == [[s["action"], *(s["args"] or [])] for s in task["steps"] if s["action"]]
    if dataset == "alfred":
        assert all(p["plan"] for p in plans)
    else:
        assert not any(p["plan"] for p in plans)


def test_plan_pages_refuse_bad_queries_and_an_empty_split_is_404(base_url: str, kg_graph: GraphTruth) -> None:
    assert get(base_url, "/v1/plans", dataset="alfred", split="valid_unseen").status_code == 404
    assert get(base_url, "/v1/plans", dataset="alfred", split="train", limit=25001).status_code == 422
    assert get(base_url, "/v1/plans", dataset="alfred", split="train", after="x" * 2001).status_code == 422
    foreign = get(base_url, "/v1/plans", dataset="alfred", split="train", after="r2r:train:x")  # past the split
    assert foreign.status_code == 200 and foreign.json()["plans"] == [] and foreign.json()["next"] is None
    r = get(base_url, "/v1/plans", dataset="alfred", split="train", limit=25000)
    assert r.status_code == 200 and r.json()["next"] is None


def test_start_retrieval_with_chains_returns_each_similar_tasks_whole_chain(
        base_url: str, kg_graph: GraphTruth) -> None:
    body = {"task": "Put a heated apple in the fridge.", "k": 4, "mode": "separate", "dataset": "alfred",
            "chains": True}
    hits = httpx.post(base_url + "/v1/retrieve/start", json=body, timeout=30).json()["hits"]
    plain = httpx.post(base_url + "/v1/retrieve/start", json={**body, "chains": False}, timeout=30).json()["hits"]
    assert len(hits) == 4 and [h["task"]["uid"] for h in hits] == [h["task"]["uid"] for h in plain]
    for hit in hits:
        assert [(s["i"], s["text"], s["event"]) for s in hit["chain"]] == kg_graph.sequence(hit["task"]["uid"])
        assert hit["task_type"] and hit["scene"].startswith("FloorPlan")
        assert hit["first"]["event"]["uid"] == hit["chain"][0]["event"]
    assert all(h.get("chain") is None for h in plain)
