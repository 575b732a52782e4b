"""What events and concepts end near, over HTTP against the real app: the graph's ENDS_NEAR and
durations equal the steps' recorded end objects, and the steps' equal the readers'."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any
from urllib.parse import quote

import httpx
import pytest

from kg_schema.graph import Dataset, task_uid
from services.ingest.readers import read_dataset
from tests.conftest import DATA_DIR
from tests.integration.kg_api.kg_api_harness import LIMIT

if TYPE_CHECKING:
    from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration


def _check(ends: dict[str, Any], truth: dict[str, Any]) -> None:
    assert ends["known"] == truth["known"] > 0
    assert [(o["name"], o["count"]) for o in ends["objects"]] == [(n, c) for n, c, _ in truth["objects"]]
    assert [o["share"] for o in ends["objects"]] == pytest.approx([s for _, _, s in truth["objects"]])
    assert ends["duration_counts"] == truth["duration_counts"]
    assert ends["duration_mean"] == pytest.approx(truth["duration_mean"])
    assert ends["source"]


@pytest.mark.parametrize("dataset", [d.value for d in Dataset])
def test_steps_carry_the_readers_end_objects(kg_graph: GraphTruth, dataset: str) -> None:
    records, _ = read_dataset(Dataset(dataset), DATA_DIR, "train", limit=LIMIT)
    for rec in list(records)[:20]:
        stored = kg_graph.rows("MATCH (:Task {uid: $uid})-[s:STEP]->() RETURN s.end_objects AS ends ORDER BY s.i",
                               uid=task_uid(Dataset(dataset), "train", rec.source_id))
        assert [r["ends"] for r in stored] == [list(s.end_objects or ()) for s in rec.subtasks]


@pytest.mark.parametrize("dataset", [d.value for d in Dataset])
def test_concept_ends_are_its_events_steps_ends(base_url: str, kg_graph: GraphTruth, dataset: str) -> None:
    concept = kg_graph.busiest_concept(dataset)
    r = httpx.get(f"{base_url}/v1/concepts/{quote(concept['key'], safe='')}/ends", params={"dataset": dataset},
                  timeout=30)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["concept"]["uid"] == concept["uid"] and body["ends"]["concept"] == concept["key"]
    _check(body["ends"], kg_graph.ends(concept["uid"]))


@pytest.mark.parametrize("dataset", [d.value for d in Dataset])
def test_an_events_detail_holds_its_own_ends(base_url: str, kg_graph: GraphTruth, dataset: str) -> None:
    event = kg_graph.busiest_events(dataset, n=1)[0]
    body = httpx.get(f"{base_url}/v1/events/{quote(event['uid'], safe='')}", timeout=30).json()
    _check(body["ends"], kg_graph.ends(event["uid"], of="event"))


def test_retrieval_returns_each_hits_concept_ends_when_asked(base_url: str, kg_graph: GraphTruth) -> None:
    plain = httpx.post(f"{base_url}/v1/retrieve", json={"text": "walk into the kitchen", "k": 5}, timeout=60).json()
    assert plain["hits"] and all(h["ends"] is None for h in plain["hits"])
    asked = httpx.post(f"{base_url}/v1/retrieve", json={"text": "walk into the kitchen", "k": 5, "ends": True},
                       timeout=60).json()
    assert [h["event"]["uid"] for h in asked["hits"]] == [h["event"]["uid"] for h in plain["hits"]]
    for hit in asked["hits"]:
        (concept,) = kg_graph.rows("MATCH (:Event {uid: $uid})-[:IS_A]->(c:Concept) RETURN c.uid AS uid, c.key AS key",
                                   uid=hit["event"]["uid"])
        assert hit["ends"]["concept"] == concept["key"]
        _check(hit["ends"], kg_graph.ends(concept["uid"]))
    batch = httpx.post(f"{base_url}/v1/retrieve/batch", json={"queries": [
        {"text": "walk into the kitchen", "k": 5, "ends": True}, {"text": "pick up the apple", "k": 2}]},
        timeout=60).json()
    assert batch["results"][0]["hits"] == asked["hits"]
    assert all(h["ends"] is None for h in batch["results"][1]["hits"])


def test_unknown_concepts_are_404_and_bad_values_422(base_url: str, kg_graph: GraphTruth) -> None:
    r = httpx.get(f"{base_url}/v1/concepts/{quote('no such concept', safe='')}/ends", params={"dataset": "r2r"},
                  timeout=30)
    assert r.status_code == 404 and "no such concept" in r.text
    r = httpx.get(f"{base_url}/v1/concepts/x/ends", params={"dataset": "nope"}, timeout=30)
    assert r.status_code == 422 and "dataset" in r.text
    r = httpx.post(f"{base_url}/v1/retrieve", json={"text": "walk", "ends": "maybe"}, timeout=30)
    assert r.status_code == 422 and "ends" in r.text
