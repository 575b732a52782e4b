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
    return EventMatrix([f"e{i}" for i in range(n)], {f"event text {i}" for i in range(n)}, vectors)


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


def test_targets_and_peer_comparison() -> None:
    result = {"latency_ms": {"p50": 9.0, "p99": 41.0}, "throughput_qps": {"1": 90.0, "32": 250.0},
              "recall_at_k": 0.96, "peer": {"throughput_qps": {"1": 80.0, "32": 260.0}}}
    assert evaluate_targets(result) == {"latency_p50_ms": True, "latency_p99_ms": False, "throughput_qps_32": True,
                                        "recall_at_k": True, "throughput_vs_peer": False}
    assert set(TARGETS) == set(evaluate_targets({**result, "peer": None}))
    assert evaluate_targets({**result, "peer": None})["throughput_vs_peer"] is None


def test_closed_loop_is_bounded_by_count_and_time() -> None:
    calls: list[int] = []
    result = closed_loop_threads(lambda i: calls.append(i) or True, list(range(7)), 3, 20, 30.0)
    assert result.completed == 20 == len(calls) and result.errors == 0
    result = closed_loop_threads(lambda i: random.random() < 2, [1], 2, 10**9, 0.2)
    assert result.seconds < 5 and result.completed > 0
    failing = closed_loop_threads(lambda i: 1 / 0 > 0, [1], 2, 5, 5.0)
    assert failing.errors == 5 and failing.completed == 0
    assert percentile([3.0, 1.0, 2.0], 50) == 2.0
