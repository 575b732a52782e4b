"""The retrieval benchmark's own logic: the query sample, recall against the brute force, targets."""

from __future__ import annotations

import random

import numpy as np

from bench.harness import closed_loop_threads, percentile
from bench.retrieval_inputs import EventMatrix, build_queries
from bench.retrieval_peers import recall_per_query
from bench.retrieval_report import TARGETS, evaluate_targets
from kg_schema.graph import Dataset


def _matrix(n: int = 50, d: int = 8, seed: int = 0) -> EventMatrix:
    rng = np.random.default_rng(seed)
    vectors = rng.normal(size=(n, d)).astype(np.float32)
    vectors /= np.linalg.norm(vectors, axis=1, keepdims=True)
    return EventMatrix([f"e{i}" for i in range(n)], {f"event text {i}": i for i in range(n)}, vectors)


def test_queries_are_half_novel_half_exact_event_texts_and_deterministic() -> None:
    events = _matrix()
    held = {Dataset.ALFRED: ["event text 1", "walk to the sink", "open the fridge", "event text 2"],
            Dataset.R2R: ["turn left", "event text 3", "go up the stairs"]}
    qs = build_queries(held, events, n=10, warmup=4, seed=3)
    assert len(qs.texts) == 10 and sum(qs.exact) == 5
    for text, exact in zip(qs.texts, qs.exact, strict=True):
        assert (text in events.texts) is exact
    assert len(set(qs.texts)) == 10 and not set(qs.warmup) & set(qs.texts)
    # held-out exact texts come first; perturbed event texts fill the novel half when the split is short
    assert qs.sources == {"exact_held_out": 3, "exact_event_sample": 2, "novel_held_out": 4, "novel_perturbed_event": 1}
    again = build_queries(held, events, n=10, warmup=4, seed=3)
    assert again.texts == qs.texts and again.warmup == qs.warmup


def test_recall_is_one_for_the_brute_force_answer_and_counts_misses() -> None:
    events = _matrix()
    index = {u: i for i, u in enumerate(events.uids)}
    queries = events.vectors[:4] + 0.01
    queries /= np.linalg.norm(queries, axis=1, keepdims=True)
    idx, _ = events.top_k(queries, 5)
    truth = [[events.uids[i] for i in row] for row in idx]
    assert recall_per_query(events, index, truth, queries, 5) == [1.0] * 4
    worst = [[events.uids[i] for i in np.argsort(events.vectors @ q)[:5]] for q in queries]
    assert recall_per_query(events, index, worst, queries, 5) == [0.0] * 4
    half = [row[:3] + worst_row[:2] for row, worst_row in zip(truth, worst, strict=True)]
    assert recall_per_query(events, index, half, queries, 5) == [0.6] * 4
    assert recall_per_query(events, index, [row[:2] for row in truth], queries, 5) == [0.4] * 4  # too few hits
    assert recall_per_query(events, index, [row[:1] * 5 for row in truth], queries, 5) == [0.2] * 4  # duplicates


def test_ties_count_as_found() -> None:
    events = _matrix(n=6)
    events.vectors[5] = events.vectors[0]  # the same text in two datasets: one embedding, two events
    index = {u: i for i, u in enumerate(events.uids)}
    q = events.vectors[:1].copy()
    assert recall_per_query(events, index, [["e5"]], q, 1) == [1.0]
    assert recall_per_query(events, index, [["e0"]], q, 1) == [1.0]


def test_targets_and_peer_comparison_on_the_novel_texts_and_on_the_mix() -> None:
    novel = {"latency_ms": {"p50": 14.0, "p99": 30.0}, "throughput_qps": {"1": 60.0, "32": 150.0},
             "recall_at_k": 0.943}
    result = {"latency_ms": {"p50": 9.0, "p99": 41.0}, "throughput_qps": {"1": 90.0, "32": 250.0},
              "recall_at_k": 0.96, "novel_text": novel,
              "peer": {"throughput_qps": {"1": 80.0, "32": 260.0},
                       "novel_text": {"throughput_qps": {"1": 50.0, "32": 140.0}}}}
    assert evaluate_targets(result, novel=False) == {
        "latency_p50_ms": True, "latency_p99_ms": False, "throughput_qps_32": True, "recall_at_k": True,
        "throughput_vs_peer": False}
    # the headline: the same run judged on the novel texts alone fails recall and the 200 q/s target
    assert evaluate_targets(result) == {
        "latency_p50_ms": True, "latency_p99_ms": True, "throughput_qps_32": False, "recall_at_k": False,
        "throughput_vs_peer": True}
    assert set(TARGETS) == set(evaluate_targets({**result, "peer": None}))
    assert evaluate_targets({**result, "peer": None})["throughput_vs_peer"] is None


def test_exact_share_sets_the_mix_and_zero_measures_novel_texts_only() -> None:
    events = _matrix()
    held = {Dataset.ALFRED: [f"novel {i}" for i in range(20)] + [f"event text {i}" for i in range(20)]}
    quarter = build_queries(held, events, n=12, warmup=4, seed=1, exact_share=0.25)
    assert len(quarter.texts) == 12 and sum(quarter.exact) == 3 and quarter.mixed
    assert quarter.novel_texts() == [t for t in quarter.texts if t not in events.texts]
    novel_only = build_queries(held, events, n=12, warmup=4, seed=1, exact_share=0.0)
    assert not any(novel_only.exact) and not novel_only.mixed and len(novel_only.novel_texts()) == 12
    assert not any(t in events.texts for t in novel_only.warmup)


def test_closed_loop_is_bounded_by_count_and_time() -> None:
    calls: list[int] = []
    result = closed_loop_threads(lambda i: calls.append(i) or True, list(range(7)), 3, 20, 30.0)
    assert result.completed == 20 == len(calls) and result.errors == 0
    result = closed_loop_threads(lambda i: random.random() < 2, [1], 2, 10**9, 0.2)
    assert result.seconds < 5 and result.completed > 0
    failing = closed_loop_threads(lambda i: 1 / 0 > 0, [1], 2, 5, 5.0)
    assert failing.errors == 5 and failing.completed == 0
    assert percentile([3.0, 1.0, 2.0], 50) == 2.0


def _level(qps: float) -> dict[str, float]:
    return {"qps": qps, "errors": 0}


def test_report_leads_with_the_novel_texts_and_names_the_pairing() -> None:
    from bench.retrieval_report import figures, format_table

    flags = [False, True, False, True]
    service = figures([10.0, 5.0, 12.0, 6.0], flags, {"1": _level(100.0)}, {"1": _level(70.0)}, [0.8, 1.0, 0.9, 1.0])
    peer = figures([11.0, 11.0, 13.0, 12.0], flags, {"1": _level(60.0)}, {"1": _level(55.0)}, [0.8, 1.0, 0.9, 1.0])
    assert service["novel_text"]["throughput_qps"] == {"1": 70.0} and service["throughput_qps"] == {"1": 100.0}
    assert service["novel_text"]["recall_at_k"] == 0.85 and service["recall_at_k"] == 0.925
    result = {**service, "k": 5, "queries": {"exact_share": 0.5}, "targets": TARGETS,
              "peer": {**peer, "embedder_pairing": "service"},
              "profile_ms": {"model_embed": {"p50": 1}, "stored_lookup_cypher": {"p50": 1},
                             "retrieval_cypher": {"p50": 1}, "vector_candidates": 100}}
    result["pass"], result["pass_mix"] = evaluate_targets(result), evaluate_targets(result, novel=False)
    table = format_table(result)
    assert table.index("**novel texts**") < table.index("**mix (50% exact event texts)**")
    assert "neo4j-graphrag, service encoder" in table
    assert "| recall_at_k | min 0.95 | 0.850 | NO | 0.925 | NO |" in table


def test_the_service_truth_searches_with_the_stored_vector_of_an_exact_event_text() -> None:
    events = _matrix(n=6)
    embedded = np.ones((2, 8), dtype=np.float32) / np.sqrt(8)  # what the model gives for the two texts
    truth = events.as_stored(["event text 4", "a novel text"], [True, False], embedded)
    assert np.array_equal(truth[0], events.vectors[4]) and np.array_equal(truth[1], embedded[1])
    assert np.array_equal(embedded[0], np.ones(8, dtype=np.float32) / np.sqrt(8))  # the input is left alone
