"""`eventkg bench scale` on the package's small real graph: the synthetic copies are the same for a
seed and every synthetic node is marked (in the import files and in the imported graph), and the
command runs end to end (scratch servers, neo4j-admin import, the vector indexes, a kg_api, the load
levels); tiny counts, no timing assertions."""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from bench.scale import ScaleBenchOptions, format_table, run_scale_bench
from bench.scale_graph import SYNTHETIC_LABEL, SourceGraph, read_source, write_grown
from services.ingest.bulk_import import ARRAY_DELIMITER
from services.ingest.normalize import normalise_text
from tests.conftest import DATA_DIR
from tests.integration.kg_api.kg_api_harness import app_settings

if TYPE_CHECKING:
    import neo4j

    from tests.conftest import Neo4jServer
    from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration
csv.field_size_limit(2**30)


@pytest.fixture(scope="module")
def source(kg_graph: GraphTruth, session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> SourceGraph:
    return read_source(session_driver, neo4j_server.database)


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.csv"))}


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def test_the_synthetic_copies_are_the_same_for_a_seed_and_differ_for_another(source: SourceGraph,
                                                                             tmp_path: Path) -> None:
    a = write_grown(tmp_path / "a", source, 3, seed=5)
    b = write_grown(tmp_path / "b", source, 3, seed=5)
    c = write_grown(tmp_path / "c", source, 3, seed=6)
    assert _digests(tmp_path / "a") == _digests(tmp_path / "b")
    assert np.array_equal(a.vectors, b.vectors) and a.uids == b.uids and a.texts == b.texts
    assert _digests(tmp_path / "a")["events.csv"] != _digests(tmp_path / "c")["events.csv"]
    assert not np.array_equal(a.vectors, c.vectors)
    # A copy does not depend on how many follow it.
    two = write_grown(tmp_path / "two", source, 2, seed=5)
    n = len(source.events)
    assert np.array_equal(two.vectors, a.vectors[:2 * n]) and two.uids == a.uids[:2 * n]


def test_every_synthetic_node_is_marked_and_keeps_the_real_structure(source: SourceGraph, tmp_path: Path) -> None:
    factor = 3
    grown = write_grown(tmp_path, source, factor, seed=1)
    real_events = {e["uid"]: e for e in source.events}
    real_tasks = {t["uid"] for t in source.tasks}
    events = _rows(tmp_path / "events.csv")
    tasks = _rows(tmp_path / "tasks.csv")
    assert len(events) == factor * len(source.events) and len(tasks) == factor * len(source.tasks)
    for rows, real in ((events, set(real_events)), (tasks, real_tasks)):
        for row in rows:
            uid = next(v for k, v in row.items() if k.startswith("uid:"))
            labels = row[":LABEL"].split(ARRAY_DELIMITER)
            synthetic = uid not in real
            assert (SYNTHETIC_LABEL in labels) is synthetic, uid
            assert row["synthetic:boolean"] == ("true" if synthetic else ""), uid
            assert (row["synthetic_of"] in real) if synthetic else row["synthetic_of"] == "", uid
    assert sum(SYNTHETIC_LABEL in r[":LABEL"] for r in events) == grown.counts["synthetic_events"] \
        == (factor - 1) * len(source.events)
    # Events stay unique per dataset on normalised text; a synthetic one keeps its source's dataset and concept.
    norms = [(r["dataset"], normalise_text(r["text"])) for r in events]
    assert len(set(norms)) == len(norms)
    for r in events:
        if r["synthetic_of"]:
            src = real_events[r["synthetic_of"]]
            assert (r["dataset"], r["concept"]) == (src["dataset"], src["concept"] or "")
    # Each copy repeats the real NEXT relationships; vectors are unit length and none is a real one's.
    assert len(_rows(tmp_path / "event_next.csv")) == factor * len(source.event_next)
    assert np.allclose(np.linalg.norm(grown.vectors, axis=1), 1.0, atol=1e-5)
    n = len(source.events)
    assert (np.abs(grown.vectors[n:2 * n] - source.event_vectors).max(axis=1) > 1e-4).all()


def test_bench_scale_end_to_end(kg_graph: GraphTruth, neo4j_server: Neo4jServer, tmp_path: Path) -> None:
    opts = ScaleBenchOptions(factors=(1, 2), data_dir=DATA_DIR, queries=12, warmup=2, clients=(2,), seconds=2.0,
                             seed=3, max_heap="1g", max_pagecache="512m", work_dir=tmp_path, progress=False)
    result = run_scale_bench(opts, settings=app_settings(neo4j_server))
    source = result["source"]
    assert [f["factor"] for f in result["factors"]] == [1, 2]
    for f in result["factors"]:
        assert f["events"] == f["factor"] * source["events"] and f["tasks"] == f["factor"] * source["tasks"]
        # In the imported graph too: every synthetic node labelled, every labelled one marked.
        expected = (f["factor"] - 1) * (source["events"] + source["tasks"])
        assert f["synthetic_nodes"] == f["marked_nodes"] == expected
        assert f["store_mb"] > 0 and f["build_s"]["total"] > 0 and f["errors"] == 0
        assert 0.0 <= f["recall_at_k"] <= 1.0 and f["latency_ms"]["n"] == 12
        expected_keys = {"real_among_real"} | ({"real_in_grown", "synthetic_in_grown"} if f["factor"] > 1 else set())
        assert set(f["neighbour_cosine"]) == expected_keys
        level: dict[str, Any] = f["levels"]["2"]
        assert level["qps"] > 0 and level["codes"].get("200", 0) > 0
    assert result["verdict"]["factor"] == 2
    assert "x2 against x1" in format_table(result)
    assert not list(tmp_path.iterdir())  # the scratch servers are gone
