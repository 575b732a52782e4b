"""`eventkg bench retrieval` end to end on a small real graph: the service started as a subprocess, the
neo4j-graphrag peer, the exact search; tiny request counts and no timing assertions.

The graph is the package's `kg_graph` (the real ingest of a slice of the real train data): the
function-scoped `graph_db` fixture would wipe it under the other kg_api integration tests sharing it.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bench.retrieval import RetrievalBenchOptions, run_retrieval_bench
from bench.retrieval_report import TARGETS, format_table
from kg_schema.graph import Dataset
from kg_schema.paths import PROJECT_ROOT
from tests.conftest import DATA_DIR, Neo4jServer
from tests.integration.kg_api.kg_api_harness import GraphTruth, app_settings

pytestmark = pytest.mark.integration

TINY = {"queries": 16, "warmup": 4, "requests": 24, "duration_s": 5.0, "concurrency": (1, 4)}


def test_bench_reports_service_peer_and_exact_with_recall_against_the_brute_force(
        kg_graph: GraphTruth, neo4j_server: Neo4jServer) -> None:
    opts = RetrievalBenchOptions(data_dir=DATA_DIR, split="valid_seen", peer_embedder="both",
                                 **TINY)  # type: ignore[arg-type]
    result = run_retrieval_bench(opts, settings=app_settings(neo4j_server))

    assert result["endpoint"] == "POST /v1/retrieve" and result["mode"] == "fused" and result["k"] == 5
    assert result["service"]["started"] is True and result["service"]["query_cache"] == "off"
    assert result["errors"] == 0
    for figures in (result, result["peer"], result["peer_torch"]):
        assert set(figures["latency_ms"]) >= {"p50", "p99", "exact_text", "novel_text"}
        assert figures["latency_ms"]["n"] == 16
        # the mix and, leading, the novel texts alone, each at every level
        for part in (figures, figures["novel_text"]):
            assert set(part["throughput_qps"]) == {"1", "4"}
            assert all(q > 0 for q in part["throughput_qps"].values())
            assert all(level["requests"] <= 24 for level in part["load"].values())
        assert figures["novel_text"]["latency_ms"] == figures["latency_ms"]["novel_text"]
    # the pairing is stated: the peer embeds with the service's encoder, peer_torch on torch
    assert result["peer"]["embedder_pairing"] == "service" and "the service's encoder" in result["peer"]["embedder"]
    assert result["peer_torch"]["embedder_pairing"] == "torch" and "torch" in result["peer_torch"]["embedder"]
    assert result["service"]["embedding_backend"] in ("onnx", "torch")
    assert result["queries"]["exact_share"] == 0.5
    assert set(result["exact"]["latency_ms"]) >= {"p50", "p99"} and result["exact"]["recall_at_k"] == 1.0
    assert result["peer"]["name"].startswith("neo4j-graphrag")

    # Half the queries are no event's text; the other half are, and those must find themselves.
    q = result["queries"]
    assert q["measured"] == 16 and q["exact_text"] == 8 and q["novel_text"] == 8
    assert result["recall_at_k_by_subset"]["exact_text"] == 1.0
    # The peer has no stored-vector shortcut: it embeds the text and searches the index, whose scores
    # are approximate (Lucene's quantised HNSW). With the graph embedded in bfloat16 (ingest's default
    # on AMX CPUs) its float32 query is not the stored vector, and a near tie at the k-th place fell
    # the other way once (0.975: 1 of 40 hits) on this slice.
    assert result["peer"]["recall_at_k_by_subset"]["exact_text"] >= 0.95
    # A graph this small is searched all but exhaustively: both agree with the brute force.
    assert result["recall_at_k"] >= 0.9 and result["peer"]["recall_at_k"] >= 0.9
    assert result["exact"]["events"] == result["graph"]["events_with_embedding"] == \
        kg_graph.count("MATCH (e:Event) WHERE e.embedding IS NOT NULL RETURN count(e) AS n")
    assert set(result["graph"]["datasets"]) == {d.value for d in Dataset}

    assert result["targets"] == TARGETS
    assert set(result["pass"]) == set(result["pass_mix"]) == set(TARGETS)
    assert result["pass"]["recall_at_k"] is True and result["pass_mix"]["recall_at_k"] is True
    assert result["pass"]["throughput_qps_32"] is None  # not measured at 32 clients here
    assert set(result["profile_ms"]) >= {"model_embed", "stored_lookup_cypher", "retrieval_cypher"}
    table = format_table(result)
    assert "service (HTTP)" in table and "neo4j-graphrag, torch encoder" in table and "exact (numpy)" in table
    assert table.index("**novel texts**") < table.index("**mix (50% exact event texts)**")


def test_bench_cli_against_a_running_service_prints_json(
        kg_graph: GraphTruth, neo4j_server: Neo4jServer, base_url: str) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "cli", "bench", "retrieval", "--url", base_url, "--data", str(DATA_DIR),
         "--queries", "6", "--warmup", "2", "--requests", "10", "--duration", "3", "--concurrency", "1,2",
         "--no-peer", "--exact-share", "0", "--json"],
        cwd=PROJECT_ROOT, env=neo4j_server.env(), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["service"] == {**result["service"], "url": base_url, "started": False}
    assert "peer" not in result and result["pass"]["throughput_vs_peer"] is None
    # --exact-share 0: novel texts only, so the mix is the novel texts
    assert result["queries"]["exact_text"] == 0 and result["queries"]["novel_text"] == 6
    assert result["recall_at_k_by_subset"]["exact_text"] is None
    assert set(result["throughput_qps"]) == set(result["novel_text"]["throughput_qps"]) == {"1", "2"}
