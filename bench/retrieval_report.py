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
            levels_novel: dict[str, Any] | None, recall: Sequence[float] | None) -> dict[str, Any]:
    """`novel_text` leads: latency, throughput and recall over the texts that are no event's text; the
    top-level `latency_ms`, `throughput_qps` and `recall_at_k` are the measured mix (see `exact_share`)."""
    lat = subset_latency(latencies, flags)
    out: dict[str, Any] = {"novel_text": {"latency_ms": lat["novel_text"]}, "latency_ms": lat}
    if levels_novel is not None:
        out["novel_text"]["throughput_qps"] = {c: level["qps"] for c, level in levels_novel.items()}
        out["novel_text"]["load"] = levels_novel
    mix = levels if levels is not None else levels_novel  # one kind only: the mix is that kind
    if mix is not None:
        out["throughput_qps"] = {c: level["qps"] for c, level in mix.items()}
        out["load"] = mix
    if recall is not None:
        out["recall_at_k"] = mean_or_none(recall)
        out["recall_at_k_by_subset"] = {
            "exact_text": mean_or_none([r for r, f in zip(recall, flags, strict=True) if f]),
            "novel_text": mean_or_none([r for r, f in zip(recall, flags, strict=True) if not f])}
        out["novel_text"]["recall_at_k"] = out["recall_at_k_by_subset"]["novel_text"]
    return out


def measured_for_targets(col: dict[str, Any], novel: bool) -> dict[str, Any]:
    """latency (p50, p99), throughput and recall of one column, over the novel texts or the mix."""
    part = col.get("novel_text", {}) if novel else col
    return {"latency": part.get("latency_ms") or {}, "qps": part.get("throughput_qps") or {},
            "recall": part.get("recall_at_k")}


def evaluate_targets(result: dict[str, Any], novel: bool = True) -> dict[str, bool | None]:
    """Each target on the novel-text figures (`novel`, the headline) or on the measured mix."""
    m = measured_for_targets(result, novel)
    lat, qps = m["latency"], m["qps"]
    peer = measured_for_targets(result["peer"], novel) if result.get("peer") else None

    def at_most(value: Any, bound: float) -> bool | None:
        return None if value is None else value <= bound

    passed: dict[str, bool | None] = {
        "latency_p50_ms": at_most(lat.get("p50"), TARGETS["latency_p50_ms"]["max"]),
        "latency_p99_ms": at_most(lat.get("p99"), TARGETS["latency_p99_ms"]["max"]),
        "throughput_qps_32": qps["32"] >= TARGETS["throughput_qps_32"]["min"] if "32" in qps else None,
        "recall_at_k": None if m["recall"] is None else m["recall"] >= TARGETS["recall_at_k"]["min"],
        "throughput_vs_peer": (all(qps[c] >= TARGETS["throughput_vs_peer"]["min_ratio"] * peer["qps"][c]
                                   for c in qps if c in peer["qps"])
                               if peer is not None and qps and peer["qps"] else None),
    }
    return passed


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}" if value <= 1.0 else f"{value:.1f}"
    return str(value)


def format_table(result: dict[str, Any]) -> str:
    """Markdown table: service vs peer(s) vs exact, novel texts first, then the mix; then the targets
    on the novel texts and on the mix."""
    cols = [("service (HTTP)", result),
            *((f"neo4j-graphrag, {col['embedder_pairing']} encoder (in-process)", col)
              for key in ("peer", "peer_service", "peer_torch") if (col := result.get(key)) is not None),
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
    share = result.get("queries", {}).get("exact_share", 0.5)
    mix = f"mix ({share:.0%} exact event texts)"
    lines = ["| | " + " | ".join(name for name, _ in cols) + " |", "|---" * (len(cols) + 1) + "|",
             row("**novel texts** latency p50 / p99 ms (c=1)",
                 lambda c: f"{c['latency_ms']['novel_text']['p50']} / {c['latency_ms']['novel_text']['p99']}")]
    for level in result.get("novel_text", {}).get("throughput_qps", {}):
        lines.append(row(f"&nbsp;&nbsp;throughput q/s, {level} clients",
                         lambda c, lv=level: c["novel_text"]["throughput_qps"][lv]))
    lines += [row(f"&nbsp;&nbsp;recall@{k} vs exact", lambda c: c["recall_at_k_by_subset"]["novel_text"]),
              row(f"**{mix}** latency p50 / p99 ms (c=1)",
                  lambda c: f"{c['latency_ms']['p50']} / {c['latency_ms']['p99']}"),
              row("&nbsp;&nbsp;exact event texts alone p50 / p99",
                  lambda c: f"{c['latency_ms']['exact_text']['p50']} / {c['latency_ms']['exact_text']['p99']}")]
    for level in result.get("throughput_qps", {}):
        lines.append(row(f"&nbsp;&nbsp;throughput q/s, {level} clients", lambda c, lv=level: c["throughput_qps"][lv]))
    lines.append(row(f"&nbsp;&nbsp;recall@{k} vs exact (exact texts alone)",
                     lambda c: f"{_fmt(c['recall_at_k'])} ({_fmt(c['recall_at_k_by_subset']['exact_text'])})"))
    out = ["\n".join(lines), "", "| target | goal | novel texts | pass | mix | pass |",
           "|---|---|---|---|---|---|"]

    def measured(novel: bool) -> dict[str, Any]:
        m = measured_for_targets(result, novel)
        peer = measured_for_targets(result["peer"], novel) if result.get("peer") else None
        return {"latency_p50_ms": m["latency"].get("p50"), "latency_p99_ms": m["latency"].get("p99"),
                "throughput_qps_32": m["qps"].get("32"), "recall_at_k": m["recall"],
                "throughput_vs_peer": (" / ".join(f"{m['qps'][c]:.0f} vs {q:.0f}" for c, q in peer["qps"].items()
                                                  if c in m["qps"]) if peer else None)}

    def verdict(passed: bool | None) -> str:
        return "-" if passed is None else "yes" if passed else "NO"

    novel_m, mix_m = measured(True), measured(False)
    for name, goal in result["targets"].items():
        text = ", ".join(f"{key} {value:g}" for key, value in goal.items())
        out.append(f"| {name} | {text} | {_fmt(novel_m[name])} | {verdict(result['pass'][name])} | "
                   f"{_fmt(mix_m[name])} | {verdict(result['pass_mix'][name])} |")
    p = result["profile_ms"]
    out += ["", f"profile (in-process, c=1, p50 ms): model embed {p['model_embed']['p50']}, stored-embedding "
                f"lookup {p['stored_lookup_cypher']['p50']}, retrieval Cypher {p['retrieval_cypher']['p50']} "
                f"({p['vector_candidates']} candidates)"]
    return "\n".join(out)
