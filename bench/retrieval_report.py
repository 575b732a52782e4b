"""The retrieval benchmark's figures, its targets and their check, and the Markdown table it prints."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from bench import harness as bm

TARGETS: dict[str, dict[str, float]] = {
    "latency_p50_ms": {"max": 15.0},
    "latency_p99_ms": {"max": 40.0},
    "throughput_qps_32": {"min": 200.0},
    "recall_at_k": {"min": 0.95},
    "throughput_vs_peer": {"min_ratio": 1.0},  # at every concurrency level
}

def subset_latency(latencies: Sequence[float | None], flags: Sequence[bool]) -> dict[str, Any]:
    """Latency of the successful requests (None: failed), overall and per subset."""
    pairs = [(ms, f) for ms, f in zip(latencies, flags, strict=True) if ms is not None]
    return {**bm.summary_ms([ms for ms, _ in pairs]), "exact_text": bm.summary_ms([ms for ms, f in pairs if f]),
            "novel_text": bm.summary_ms([ms for ms, f in pairs if not f])}


def mean_or_none(values: Sequence[float]) -> float | None:
    return round(float(np.mean(values)), 4) if values else None


def figures(latencies: Sequence[float | None], flags: Sequence[bool], levels: dict[str, Any] | None,
             recall: Sequence[float] | None) -> dict[str, Any]:
    out: dict[str, Any] = {"latency_ms": subset_latency(latencies, flags)}
    if levels is not None:
        out["throughput_qps"] = {c: level["qps"] for c, level in levels.items()}
        out["load"] = levels
    if recall is not None:
        out["recall_at_k"] = mean_or_none(recall)
        out["recall_at_k_by_subset"] = {
            "exact_text": mean_or_none([r for r, f in zip(recall, flags, strict=True) if f]),
            "novel_text": mean_or_none([r for r, f in zip(recall, flags, strict=True) if not f])}
    return out


def evaluate_targets(result: dict[str, Any]) -> dict[str, bool | None]:
    lat, qps, peer = result["latency_ms"], result["throughput_qps"], result.get("peer")
    passed: dict[str, bool | None] = {
        "latency_p50_ms": lat["p50"] <= TARGETS["latency_p50_ms"]["max"],
        "latency_p99_ms": lat["p99"] <= TARGETS["latency_p99_ms"]["max"],
        "throughput_qps_32": qps["32"] >= TARGETS["throughput_qps_32"]["min"] if "32" in qps else None,
        "recall_at_k": (result["recall_at_k"] or 0.0) >= TARGETS["recall_at_k"]["min"],
        "throughput_vs_peer": (all(qps[c] >= TARGETS["throughput_vs_peer"]["min_ratio"] * peer["throughput_qps"][c]
                                   for c in qps if c in peer["throughput_qps"])
                               if peer is not None else None),
    }
    return passed


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}" if value <= 1.0 else f"{value:.1f}"
    return str(value)


def format_table(result: dict[str, Any]) -> str:
    """Markdown table: service vs peer vs exact, then the targets."""
    cols = [("service (HTTP)", result), ("neo4j-graphrag (in-process)", result.get("peer")),
            ("exact (numpy)", result.get("exact"))]
    cols = [(name, col) for name, col in cols if col is not None]

    def row(label: str, get: Any) -> str:
        cells = []
        for _, col in cols:
            try:
                cells.append(_fmt(get(col)))
            except (KeyError, TypeError):
                cells.append("-")
        return f"| {label} | " + " | ".join(cells) + " |"

    k = result["k"]
    lines = ["| | " + " | ".join(name for name, _ in cols) + " |", "|---" * (len(cols) + 1) + "|",
             row("latency p50 ms (c=1)", lambda c: c["latency_ms"]["p50"]),
             row("latency p99 ms (c=1)", lambda c: c["latency_ms"]["p99"]),
             row("  exact event texts p50 / p99", lambda c: f"{c['latency_ms']['exact_text']['p50']} / "
                                                       f"{c['latency_ms']['exact_text']['p99']}"),
             row("  novel texts p50 / p99", lambda c: f"{c['latency_ms']['novel_text']['p50']} / "
                                                 f"{c['latency_ms']['novel_text']['p99']}")]
    for level in result["throughput_qps"]:
        lines.append(row(f"throughput q/s, {level} clients", lambda c, lv=level: c["throughput_qps"][lv]))
    lines.append(row(f"recall@{k} vs exact", lambda c: c["recall_at_k"]))
    lines.append(row("  exact / novel texts", lambda c: f"{_fmt(c['recall_at_k_by_subset']['exact_text'])} / "
                                                      f"{_fmt(c['recall_at_k_by_subset']['novel_text'])}"))
    out = ["\n".join(lines), "", "| target | goal | measured | pass |", "|---|---|---|---|"]
    measured = {"latency_p50_ms": result["latency_ms"]["p50"], "latency_p99_ms": result["latency_ms"]["p99"],
                "throughput_qps_32": result["throughput_qps"].get("32"), "recall_at_k": result["recall_at_k"],
                "throughput_vs_peer": (" / ".join(f"{result['throughput_qps'][c]:.0f} vs {q:.0f}"
                                                  for c, q in result["peer"]["throughput_qps"].items()
                                                  if c in result["throughput_qps"])
                                       if result.get("peer") else None)}
    for name, goal in result["targets"].items():
        text = ", ".join(f"{key} {value:g}" for key, value in goal.items())
        passed = result["pass"][name]
        out.append(f"| {name} | {text} | {_fmt(measured[name])} | "
                   f"{'-' if passed is None else 'yes' if passed else 'NO'} |")
    p = result["profile_ms"]
    out += ["", f"profile (in-process, c=1, p50 ms): model embed {p['model_embed']['p50']}, stored-embedding "
                f"lookup {p['stored_lookup_cypher']['p50']}, retrieval Cypher {p['retrieval_cypher']['p50']} "
                f"({p['vector_candidates']} candidates)"]
    return "\n".join(out)
